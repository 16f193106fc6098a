//! The emulated Crazyflie firmware: CRTP services, commander, high-level planner, supervisor.

pub mod planner;
