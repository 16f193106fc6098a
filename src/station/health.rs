//! The drones' health (battery, supervisor, estimator variance, logged at 10 Hz) and the
//! pre-flight checks on it: each drone's verdict is a pure function of its readings.

use std::sync::Arc;
use std::time::Duration;

use crazyflie_lib::Value;
use crazyflie_lib::subsystems::log::LogPeriod;
use nalgebra::Vector3;
use tokio::time::{Instant, sleep};

use super::connect::Flyer;
use super::flight::{FlightError, FlightOptions};
use super::position::{PositionSource, Sample};

/// Battery voltage, supervisor.info and the largest Kalman position variance of one drone.
pub type HealthSample = (f64, u16, f64);

/// Battery, supervisor and Kalman health of every Crazyflie, logged at 10 Hz.
pub struct Health {
    slots: Arc<Vec<std::sync::Mutex<Option<HealthSample>>>>,
    tasks: Vec<tokio::task::JoinHandle<()>>,
}

impl Drop for Health {
    fn drop(&mut self) {
        for t in &self.tasks {
            t.abort();
        }
    }
}

impl Health {
    /// Starts the health log of every flyer.
    pub async fn start(flyers: &[Flyer]) -> Result<Self, FlightError> {
        let slots: Arc<Vec<std::sync::Mutex<Option<HealthSample>>>> = Arc::new(
            (0..flyers.len())
                .map(|_| std::sync::Mutex::new(None))
                .collect(),
        );
        let mut tasks = Vec::new();
        for (k, f) in flyers.iter().enumerate() {
            let err = |e: crazyflie_lib::Error| FlightError::Connect {
                name: f.spec.name.clone(),
                detail: format!("cannot log battery and estimator health: {e}"),
            };
            let mut block = f.cf.log.create_block().await.map_err(err)?;
            for v in [
                "pm.vbat",
                "supervisor.info",
                "kalman.varX",
                "kalman.varY",
                "kalman.varZ",
            ] {
                block.add_variable(v).await.map_err(err)?;
            }
            let stream = block
                .start(LogPeriod::from_millis(100).map_err(err)?)
                .await
                .map_err(err)?;
            let slots = slots.clone();
            tasks.push(tokio::spawn(async move {
                let num = |v: Option<&Value>| match v {
                    Some(Value::F32(x)) => *x as f64,
                    Some(Value::U16(x)) => *x as f64,
                    _ => f64::NAN,
                };
                while let Ok(d) = stream.next().await {
                    let var = ["kalman.varX", "kalman.varY", "kalman.varZ"]
                        .iter()
                        .map(|n| num(d.data.get(*n)))
                        .fold(0.0, f64::max);
                    if let Ok(mut s) = slots[k].lock() {
                        *s = Some((
                            num(d.data.get("pm.vbat")),
                            num(d.data.get("supervisor.info")) as u16,
                            var,
                        ));
                    }
                }
            }));
        }
        Ok(Health { slots, tasks })
    }

    /// Flyer `k`'s newest reading.
    pub fn get(&self, k: usize) -> Option<HealthSample> {
        self.slots.get(k)?.lock().ok().and_then(|s| *s)
    }
}

/// Why flyer `spec` cannot take off on these readings, if it cannot: the check that failed
/// and by how much. Pure; NaN readings fail.
pub fn preflight_failure(
    spec: &crate::mission::Crazyflie,
    health: Option<HealthSample>,
    sample: Option<Sample>,
    geofence: Option<(Vector3<f64>, Vector3<f64>)>,
    opts: &FlightOptions,
) -> Option<(&'static str, String)> {
    let Some((vbat, info, var)) = health else {
        return Some(("telemetry", "no battery and estimator log yet".into()));
    };
    let Some(s) = sample else {
        return Some(("position estimate present", "no position sample yet".into()));
    };
    let at = |p: &Vector3<f64>| format!("({:.2}, {:.2}, {:.2})", p.x, p.y, p.z);
    let from_start = (s.p - spec.initial_position).norm();
    if vbat.is_nan() || vbat < opts.min_battery {
        Some((
            "battery",
            format!("{vbat:.2} V, below {:.2} V", opts.min_battery),
        ))
    } else if info & super::supervisor::CAN_FLY == 0 {
        Some((
            "supervisor can fly",
            format!(
                "supervisor.info = {info:#06x} ({})",
                super::supervisor::flags(info).join(", ")
            ),
        ))
    } else if var.is_nan() || var > opts.max_variance {
        Some((
            "position settled",
            format!("variance {var:.2e} m^2 above {:.1e}", opts.max_variance),
        ))
    } else if let Some((lo, hi)) = geofence
        && (0..3).any(|k| !(s.p[k] >= lo[k] && s.p[k] <= hi[k]))
    {
        Some((
            "inside the geofence",
            format!("estimate {} is outside it", at(&s.p)),
        ))
    } else if from_start.is_nan() || from_start > 0.5 {
        Some((
            "at its start",
            format!(
                "estimate {} is {from_start:.2} m from the mission's initial position",
                at(&s.p)
            ),
        ))
    } else {
        None
    }
}

/// Waits until every Crazyflie passes the pre-flight checks, or names the first that fails.
/// A drone whose supervisor says it can be armed and is neither armed nor arming itself
/// (a Crazyflie 2.1 Brushless, a Bolt) is sent one arming request.
pub async fn preflight(
    flyers: &[Flyer],
    health: &Health,
    source: &dyn PositionSource,
    geofence: Option<(Vector3<f64>, Vector3<f64>)>,
    opts: &FlightOptions,
) -> Result<(), FlightError> {
    let deadline = Instant::now() + opts.preflight_timeout;
    let mut armed = vec![false; flyers.len()];
    loop {
        let mut failing = None;
        for (k, f) in flyers.iter().enumerate() {
            let reading = health.get(k);
            if let Some((_, info, _)) = reading
                && needs_arming(info)
                && !armed[k]
            {
                armed[k] = true;
                tracing::info!(drone = %f.spec.name, "arming");
                f.cf.supervisor
                    .send_arming_request(true)
                    .await
                    .map_err(|e| FlightError::Link {
                        name: f.spec.name.clone(),
                        detail: format!("cannot arm: {e}"),
                    })?;
            }
            let sample = source.latest(f.spec.object);
            if let Some((check, detail)) =
                preflight_failure(&f.spec, reading, sample, geofence, opts)
            {
                failing = Some((f.spec.name.clone(), check, detail));
                break;
            }
        }
        match failing {
            None => return Ok(()),
            Some((name, check, detail)) if Instant::now() >= deadline => {
                return Err(FlightError::Preflight {
                    name,
                    check,
                    detail,
                });
            }
            Some(_) => sleep(Duration::from_millis(100)).await,
        }
    }
}

/// Whether a supervisor that says `info` waits to be armed: it can be, and it is neither
/// armed nor arming by itself (auto-arm).
pub fn needs_arming(info: u16) -> bool {
    info & 0b1 != 0 && info & 0b110 == 0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> crate::mission::Crazyflie {
        let m =
            crate::mission::Mission::parse(include_str!("../../config/paper.toml"), "paper.toml")
                .unwrap();
        m.crazyflies().remove(0)
    }

    fn sample(p: Vector3<f64>) -> Option<Sample> {
        let now = Instant::now();
        Some(Sample {
            p,
            v: Vector3::zeros(),
            source_ms: 0,
            received: now,
            taken: now,
        })
    }

    #[tokio::test(start_paused = true)]
    async fn each_preflight_check_names_itself() {
        let s = spec();
        let opts = FlightOptions::default();
        let fence = Some((Vector3::new(-3.0, -3.0, -0.1), Vector3::new(3.0, 3.0, 2.0)));
        let ok = (3.9, 0b1_1000, 1e-5);
        let at_start = sample(s.initial_position);
        let check = |h, smp| preflight_failure(&s, h, smp, fence, &opts).map(|f| f.0);
        assert_eq!(check(Some(ok), at_start), None);
        assert_eq!(check(None, at_start), Some("telemetry"));
        assert_eq!(check(Some(ok), None), Some("position estimate present"));
        assert_eq!(check(Some((3.5, ok.1, ok.2)), at_start), Some("battery"));
        assert_eq!(
            check(Some((f64::NAN, ok.1, ok.2)), at_start),
            Some("battery")
        );
        assert_eq!(
            check(Some((3.9, 0b1, ok.2)), at_start),
            Some("supervisor can fly")
        );
        assert_eq!(
            check(Some((3.9, ok.1, f64::NAN)), at_start),
            Some("position settled")
        );
        let out = sample(Vector3::new(5.0, 0.0, 0.0));
        assert_eq!(check(Some(ok), out), Some("inside the geofence"));
        let nan = sample(Vector3::new(f64::NAN, 0.0, 0.0));
        assert_eq!(check(Some(ok), nan), Some("inside the geofence"));
        let away = sample(s.initial_position + Vector3::new(0.6, 0.0, 0.0));
        assert_eq!(check(Some(ok), away), Some("at its start"));
    }

    #[test]
    fn only_a_supervisor_waiting_to_be_armed_is_armed() {
        assert!(needs_arming(0b001));
        assert!(!needs_arming(0b011), "armed");
        assert!(!needs_arming(0b101), "auto-arm");
        assert!(!needs_arming(0b000), "cannot be armed yet");
        assert!(!needs_arming(0b1_1101));
    }
}
