//! The sensors' calibration after a boot. crazyflie-firmware's stabilizer task waits, before
//! its first pass, until `sensorsAreCalibrated()` (`stabilizer.c`), so nothing drives the
//! motors until then; the gyroscope's bias is found from a window of
//! `SENSORS_NBR_OF_BIAS_SAMPLES` (512) samples whose variance is below
//! `GYRO_VARIANCE_THRESHOLD` and no sooner than `GYRO_MIN_BIAS_TIMEOUT_MS` (1 s) after boot
//! (`sensors_bmi088_bmp3xx.c`, 2026.08). A Crazyflie restarted in flight therefore falls with
//! its motors off and can fly again only after lying still for a while.
//!
//! Pure: firmware time and the gyroscope's rates in, whether the sensors are calibrated out.
//! "Still" here is a rate below [`STILL_DPS`] on every axis: the firmware asks a low variance
//! (its threshold is about 0.6 deg/s of spread), which a drone at rest meets and a tumbling or
//! bouncing one does not.

use nalgebra::Vector3;

/// The earliest calibration after boot, ms (`GYRO_MIN_BIAS_TIMEOUT_MS`).
pub const MIN_BIAS_MS: u64 = 1000;
/// The window of still samples the bias is taken from, ms (512 samples at the gyroscope's
/// 1 kHz).
pub const BIAS_WINDOW_MS: u64 = 512;
/// A rate below this on every axis counts as still, deg/s.
pub const STILL_DPS: f64 = 1.0;

/// Where the calibration stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Calibration {
    done: bool,
    /// Since when the gyroscope has been still, ms since boot.
    still_since: Option<u64>,
}

impl Calibration {
    /// Calibrated long ago: a Crazyflie switched on at rest before the simulation starts.
    pub fn done() -> Calibration {
        Calibration {
            done: true,
            still_since: None,
        }
    }

    /// Just booted: not calibrated.
    pub fn after_boot() -> Calibration {
        Calibration {
            done: false,
            still_since: None,
        }
    }

    /// Whether the sensors are calibrated at `now_ms` (since boot), the gyroscope reading
    /// `rates_deg`.
    pub fn update(&mut self, now_ms: u64, rates_deg: &Vector3<f64>) -> bool {
        if self.done {
            return true;
        }
        let still = rates_deg.iter().all(|r| r.abs() < STILL_DPS);
        if !still {
            self.still_since = None;
            return false;
        }
        let since = *self.still_since.get_or_insert(now_ms);
        self.done = now_ms >= MIN_BIAS_MS && now_ms - since >= BIAS_WINDOW_MS;
        self.done
    }

    /// Whether the sensors are calibrated.
    pub fn is_done(&self) -> bool {
        self.done
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn calibrated_only_after_lying_still_long_enough_and_not_before_a_second() {
        let still = Vector3::zeros();
        let spinning = Vector3::new(0.0, 30.0, 0.0);
        let mut c = Calibration::after_boot();
        assert!(!c.update(0, &still));
        assert!(
            !c.update(600, &still),
            "still for 0.6 s, but within the first second"
        );
        assert!(c.update(1000, &still));
        assert!(c.update(1001, &spinning), "once calibrated it stays so");

        let mut c = Calibration::after_boot();
        for ms in 0..1200 {
            assert!(!c.update(ms, &spinning), "tumbling: never");
        }
        assert!(!c.update(1200, &still));
        assert!(!c.update(1711, &still));
        assert!(c.update(1712, &still));
        assert!(c.is_done());

        assert!(Calibration::done().update(0, &spinning));
    }
}
