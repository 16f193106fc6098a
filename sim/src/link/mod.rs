//! Links to virtual Crazyflies: the radio model, the simulated world that steps every vehicle in
//! (tokio) time, and the connections: crazyflie-link's `ConnectionTrait` for the unmodified
//! crazyflie-lib, and raw packet links for the UDP endpoint.

pub mod connection;
pub mod fault;
pub mod radio;
pub mod truth;
pub mod udp;
pub mod uplink;
pub mod world;

pub use connection::SimConnection;
pub use fault::{Fault, Scheduled};
pub use radio::{DongleKind, RadioModel};
pub use truth::Truth;
pub use world::{Handed, RawLink, SimAddress, World, WorldConfig, WorldError};
