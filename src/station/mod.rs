//! The ground station: links to the drones, the positioning system, the outer loop that turns
//! the law's inputs into setpoints, and the mission's phases.
//!
//! The same code flies `radio://`, `sim://` and `udp://` drones: only [`transport`] looks at
//! the URI scheme.

pub mod connect;
pub mod effects;
pub mod events;
pub mod flight;
pub mod guard;
pub mod health;
pub mod log_watch;
pub mod machine;
pub mod output;
pub mod position;
pub mod radio_link;
pub mod reconnect;
pub mod records;
pub mod round_trip;
pub mod steer;
pub mod supervisor;
pub mod toc_cache;
pub mod transport;
pub mod unseen;
