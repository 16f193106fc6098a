//! cfbridge-sim: virtual Crazyflies for cfbridge.
//!
//! Today it holds the physics model the formation law is checked against in isolation: the
//! paper's double integrator ([`point_mass`]). The CRTP firmware emulation, the quadrotor
//! model and the loopback radio grow here next (see issue 3); like this module they are pure
//! and driven by an explicit time step, never by a clock.

pub mod control;
pub mod crtp;
pub mod firmware;
pub mod link;
pub mod physics;
pub mod vehicle;
