//! cfbridge: a ground station for swarms of Crazyflie nano-quadrotors flying the
//! collision-free formation law of Nguyen, Lee, Nguyen and Hong.
//!
//! The pure core is [`law`] (the control law) and [`theorem`] (the gain check); [`mission`]
//! reads and validates mission files and [`uri`] names the link to each drone. [`check`] and
//! [`bench`] back the `cfbridge check` and `cfbridge bench` commands; [`sim_server`] runs
//! virtual Crazyflies behind UDP endpoints. See `ARCHITECTURE.md`.

pub mod airspace;
pub mod bench;
pub mod campaign;
pub mod check;
pub mod colours;
pub mod export;
pub mod fault;
pub mod figures;
pub mod flight_log;
pub mod foxglove;
pub mod law;
pub mod metrics;
pub mod mission;
pub mod mocap;
pub mod radio_load;
pub mod record;
pub mod record_bounds;
pub mod replay;
pub mod report;
pub mod retune;
pub mod scan;
pub mod separation;
pub mod sim_server;
pub mod station;
pub mod theorem;
pub mod uri;
