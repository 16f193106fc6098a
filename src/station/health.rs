//! The drones' health (battery, supervisor, estimator variance, logged at 10 Hz) and the
//! pre-flight checks on it: each drone's verdict is a pure function of its readings.

use std::sync::Arc;
use std::time::Duration;

use crazyflie_lib::subsystems::log::LogPeriod;
use crazyflie_lib::{Crazyflie, Value};
use nalgebra::Vector3;
use tokio::time::{Instant, sleep};

use super::connect::Flyer;
use super::flight::{FlightError, FlightOptions};
use super::log_watch::{Heard, Trouble, Troubles, Watched};
use super::position::{PositionSource, Readers, Sample};

/// The health log block's period, ms (10 Hz).
pub const HEALTH_PERIOD_MS: u64 = 100;

/// Battery voltage, supervisor.info and the largest Kalman position variance of one drone.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HealthSample {
    /// Battery voltage, V (`pm.vbat`).
    pub vbat: f64,
    /// `supervisor.info`.
    pub info: u16,
    /// The largest Kalman position variance, m^2.
    pub variance: f64,
}

/// Battery, supervisor and Kalman health of every Crazyflie, logged at 10 Hz. Cloning
/// shares it.
#[derive(Clone)]
pub struct Health {
    slots: Arc<Vec<std::sync::Mutex<Option<HealthSample>>>>,
    readers: Arc<Readers>,
    troubles: Arc<Troubles>,
}

/// The health log's variables.
const HEALTH_VARS: [&str; 5] = [
    "pm.vbat",
    "supervisor.info",
    "kalman.varX",
    "kalman.varY",
    "kalman.varZ",
];

impl Health {
    /// Starts the health log of every flyer.
    pub async fn start(flyers: &[Flyer]) -> Result<Self, FlightError> {
        let health = Health {
            slots: Arc::new(
                (0..flyers.len())
                    .map(|_| std::sync::Mutex::new(None))
                    .collect(),
            ),
            readers: Arc::new(Readers::new(flyers.len())),
            troubles: Arc::new(Troubles::new(flyers.len())),
        };
        // Every drone at once (the first failure in mission order is the one said).
        let cfs: Vec<_> = flyers.iter().map(|f| f.cf()).collect();
        let each = (flyers.iter().zip(&cfs).enumerate())
            .map(|(k, (f, cf))| health.attach(k, &f.spec.name, cf));
        for r in futures::future::join_all(each).await {
            r?;
        }
        Ok(health)
    }

    /// Starts flyer `k`'s health log on `cf` (a new connection to drone `name`), replacing
    /// the reader of its old one; its reading is forgotten until the new log's first.
    pub async fn attach(&self, k: usize, name: &str, cf: &Crazyflie) -> Result<(), FlightError> {
        let err = |e: crazyflie_lib::Error| FlightError::Connect {
            name: name.to_string(),
            detail: format!("cannot log battery and estimator health: {e}"),
        };
        let mut block = cf.log.create_block().await.map_err(err)?;
        for v in HEALTH_VARS {
            block.add_variable(v).await.map_err(err)?;
        }
        let stream = block
            .start(LogPeriod::from_millis(HEALTH_PERIOD_MS).map_err(err)?)
            .await
            .map_err(err)?;
        let mut stream = Watched::new(stream, HEALTH_PERIOD_MS);
        if let Some(Ok(mut s)) = self.slots.get(k).map(|s| s.lock()) {
            *s = None;
        }
        let (slots, troubles) = (self.slots.clone(), self.troubles.clone());
        let task = tokio::spawn(async move {
            let num = |v: Option<&Value>| match v {
                Some(Value::F32(x)) => *x as f64,
                Some(Value::U16(x)) => *x as f64,
                _ => f64::NAN,
            };
            loop {
                let d = match stream.next().await {
                    Heard::Data(d) => d,
                    Heard::Trouble(t) => break troubles.set(k, t),
                    Heard::Ended => break,
                };
                let var = HEALTH_VARS[2..]
                    .iter()
                    .map(|n| num(d.data.get(*n)))
                    .fold(0.0, f64::max);
                if let Ok(mut s) = slots[k].lock() {
                    *s = Some(HealthSample {
                        vbat: num(d.data.get("pm.vbat")),
                        info: num(d.data.get("supervisor.info")) as u16,
                        variance: var,
                    });
                }
            }
        });
        self.readers.set(k, task);
        // What the old link's reader found is the old link's.
        let _ = self.troubles.take(k);
        Ok(())
    }

    /// What flyer `k`'s silent health log found wrong with its firmware since the last call.
    pub fn trouble(&self, k: usize) -> Option<Trouble> {
        self.troubles.take(k)
    }

    /// Forgets flyer `k`'s readings so far: its firmware restarted, they were the old one's.
    pub fn forget(&self, k: usize) {
        if let Some(Ok(mut s)) = self.slots.get(k).map(|s| s.lock()) {
            *s = None;
        }
    }

    /// Flyer `k`'s newest reading.
    pub fn get(&self, k: usize) -> Option<HealthSample> {
        self.slots.get(k)?.lock().ok().and_then(|s| *s)
    }
}

/// A pre-flight check.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PreflightCheck {
    /// The battery and estimator log is there.
    Telemetry,
    /// A position sample is there.
    PositionPresent,
    /// The battery is at `min_battery` or above.
    Battery,
    /// The supervisor lets the motors spin.
    SupervisorCanFly,
    /// The Kalman position variance is at most `max_variance`.
    PositionSettled,
    /// The estimate is inside the geofence.
    InsideGeofence,
    /// The estimate is within 0.5 m of the mission's initial position.
    AtStart,
}

impl PreflightCheck {
    /// As the error message says it.
    pub fn name(self) -> &'static str {
        match self {
            PreflightCheck::Telemetry => "telemetry",
            PreflightCheck::PositionPresent => "position estimate present",
            PreflightCheck::Battery => "battery",
            PreflightCheck::SupervisorCanFly => "supervisor can fly",
            PreflightCheck::PositionSettled => "position settled",
            PreflightCheck::InsideGeofence => "inside the geofence",
            PreflightCheck::AtStart => "at its start",
        }
    }
}

impl std::fmt::Display for PreflightCheck {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Why flyer `spec` cannot take off on these readings, if it cannot: the check that failed
/// and by how much. Pure; NaN readings fail. A supervisor waiting to be armed passes until
/// the arming request has gone out (`arming_asked`): drones are armed last, once every
/// other check passes, since an armed drone's propellers turn.
pub fn preflight_failure(
    spec: &crate::mission::Crazyflie,
    health: Option<HealthSample>,
    sample: Option<Sample>,
    geofence: Option<(Vector3<f64>, Vector3<f64>)>,
    opts: &FlightOptions,
    arming_asked: bool,
) -> Option<(PreflightCheck, String)> {
    let Some(HealthSample {
        vbat,
        info,
        variance: var,
    }) = health
    else {
        return Some((
            PreflightCheck::Telemetry,
            "no battery and estimator log yet".into(),
        ));
    };
    let Some(s) = sample else {
        return Some((
            PreflightCheck::PositionPresent,
            "no position sample yet".into(),
        ));
    };
    let at = |p: &Vector3<f64>| format!("({:.2}, {:.2}, {:.2})", p.x, p.y, p.z);
    let from_start = (s.p - spec.initial_position).norm();
    if vbat.is_nan() || vbat < opts.min_battery {
        Some((
            PreflightCheck::Battery,
            format!("{vbat:.2} V, below {:.2} V", opts.min_battery),
        ))
    } else if info & super::supervisor::CAN_FLY == 0 && (arming_asked || !needs_arming(info)) {
        Some((
            PreflightCheck::SupervisorCanFly,
            format!(
                "supervisor.info = {info:#06x} ({})",
                super::supervisor::flags(info).join(", ")
            ),
        ))
    } else if var.is_nan() || var > opts.max_variance {
        Some((
            PreflightCheck::PositionSettled,
            format!("variance {var:.2e} m^2 above {:.1e}", opts.max_variance),
        ))
    } else if let Some((lo, hi)) = geofence
        && (0..3).any(|k| !(s.p[k] >= lo[k] && s.p[k] <= hi[k]))
    {
        Some((
            PreflightCheck::InsideGeofence,
            format!("estimate {} is outside it", at(&s.p)),
        ))
    } else if from_start.is_nan() || from_start > 0.5 {
        Some((
            PreflightCheck::AtStart,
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
/// (a Crazyflie 2.1 Brushless, a Bolt) is sent an arming request once every other check of
/// every drone passes (and again each second until armed). Returns the drones it armed; on
/// a failure, it disarms them before returning.
pub async fn preflight(
    flyers: &[Flyer],
    health: &Health,
    source: &dyn PositionSource,
    geofence: Option<(Vector3<f64>, Vector3<f64>)>,
    opts: &FlightOptions,
) -> Result<Vec<bool>, FlightError> {
    let deadline = Instant::now() + opts.preflight_timeout;
    let mut asked: Vec<Option<Instant>> = vec![None; flyers.len()];
    loop {
        let failing = flyers.iter().enumerate().find_map(|(k, f)| {
            let sample = source.latest(f.spec.object);
            preflight_failure(
                &f.spec,
                health.get(k),
                sample,
                geofence,
                opts,
                asked[k].is_some(),
            )
            .map(|(check, detail)| (f.spec.name.clone(), check, detail))
        });
        let armed: Vec<bool> = asked.iter().map(Option::is_some).collect();
        match failing {
            None => {
                let waiting = arm_waiting(flyers, health, &mut asked).await;
                if let Err(e) = waiting {
                    disarm(flyers, &armed).await;
                    return Err(e);
                }
                if !waiting.unwrap_or(false) {
                    return Ok(asked.iter().map(Option::is_some).collect());
                }
            }
            Some((name, check, detail)) if Instant::now() >= deadline => {
                disarm(flyers, &armed).await;
                return Err(FlightError::Preflight {
                    name,
                    check,
                    detail,
                });
            }
            Some(_) => {}
        }
        sleep(Duration::from_millis(100)).await;
    }
}

/// Sends an arming request to every drone that waits to be armed (at most once a second
/// each); whether any waits.
async fn arm_waiting(
    flyers: &[Flyer],
    health: &Health,
    asked: &mut [Option<Instant>],
) -> Result<bool, FlightError> {
    let mut waiting = false;
    for (k, f) in flyers.iter().enumerate() {
        let Some(h) = health.get(k).filter(|h| needs_arming(h.info)) else {
            continue;
        };
        waiting = true;
        if asked[k].is_some_and(|t| t.elapsed() < Duration::from_secs(1)) {
            continue;
        }
        tracing::info!(drone = %f.spec.name, info = h.info, "arming");
        asked[k] = Some(Instant::now());
        f.cf()
            .supervisor
            .send_arming_request(true)
            .await
            .map_err(|e| FlightError::Link {
                name: f.spec.name.clone(),
                detail: format!("cannot arm: {e}"),
            })?;
    }
    Ok(waiting)
}

/// Disarms the drones `armed` says were armed (a run that ends before take-off: their
/// propellers would turn until the firmware's own timeout).
pub async fn disarm(flyers: &[Flyer], armed: &[bool]) {
    for (f, _) in flyers.iter().zip(armed).filter(|(_, a)| **a) {
        tracing::info!(drone = %f.spec.name, "disarming");
        if let Err(e) = f.cf().supervisor.send_arming_request(false).await {
            tracing::warn!(drone = %f.spec.name, "cannot disarm: {e}");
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
        let h = |vbat, info, variance| HealthSample {
            vbat,
            info,
            variance,
        };
        let ok = h(3.9, 0b1_1000, 1e-5);
        let at_start = sample(s.initial_position);
        let check = |h, smp| preflight_failure(&s, h, smp, fence, &opts, false).map(|f| f.0);
        assert_eq!(check(Some(ok), at_start), None);
        assert_eq!(check(None, at_start), Some(PreflightCheck::Telemetry));
        assert_eq!(check(Some(ok), None), Some(PreflightCheck::PositionPresent));
        assert_eq!(
            check(Some(h(3.5, ok.info, 1e-5)), at_start),
            Some(PreflightCheck::Battery)
        );
        assert_eq!(
            check(Some(h(f64::NAN, ok.info, 1e-5)), at_start),
            Some(PreflightCheck::Battery)
        );
        assert_eq!(
            check(Some(h(3.9, 0, 1e-5)), at_start),
            Some(PreflightCheck::SupervisorCanFly)
        );
        assert_eq!(
            check(Some(h(3.9, ok.info, f64::NAN)), at_start),
            Some(PreflightCheck::PositionSettled)
        );
        // Waiting to be armed passes, until the request has gone out.
        assert_eq!(check(Some(h(3.9, 0b1, 1e-5)), at_start), None);
        let asked = preflight_failure(&s, Some(h(3.9, 0b1, 1e-5)), at_start, fence, &opts, true);
        assert_eq!(asked.map(|f| f.0), Some(PreflightCheck::SupervisorCanFly));
        let out = sample(Vector3::new(5.0, 0.0, 0.0));
        assert_eq!(check(Some(ok), out), Some(PreflightCheck::InsideGeofence));
        let nan = sample(Vector3::new(f64::NAN, 0.0, 0.0));
        assert_eq!(check(Some(ok), nan), Some(PreflightCheck::InsideGeofence));
        let away = sample(s.initial_position + Vector3::new(0.6, 0.0, 0.0));
        assert_eq!(check(Some(ok), away), Some(PreflightCheck::AtStart));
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
