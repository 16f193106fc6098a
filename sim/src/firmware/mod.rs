//! The emulated Crazyflie firmware: CRTP services, commander, high-level planner, supervisor.

pub mod calibration;
pub mod commander;
pub mod logging;
pub mod memory;
pub mod params;
pub mod planner;
pub mod stock_toc;
pub mod supervisor;
pub mod system;
pub mod telemetry;
pub mod toc;
pub mod value;
