//! Where the drones are: the positioning system seen through a [`PositionSource`]. Today's
//! source is the drones' own estimate (Lighthouse or Loco on board, the paper's setup), logged
//! at 100 Hz; motion capture can be another source behind the same trait.

use std::sync::{Arc, Mutex};

use crazyflie_lib::subsystems::log::LogPeriod;
use crazyflie_lib::{Crazyflie, Value};
use nalgebra::Vector3;
use tokio::task::JoinHandle;
use tokio::time::Instant;

/// One position sample of one tracked object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Position, m.
    pub p: Vector3<f64>,
    /// Velocity, m/s.
    pub v: Vector3<f64>,
    /// The source's own timestamp (the firmware's ms clock, 24 bits, for the onboard estimate).
    pub source_ms: u32,
    /// When the ground station received it.
    pub received: Instant,
}

/// A positioning system: the latest sample of every tracked object.
pub trait PositionSource: Send + Sync {
    /// The latest sample of object `k` (the mission's object order), if any has arrived.
    fn latest(&self, k: usize) -> Option<Sample>;

    /// Moves every sample that arrived since the last call into `out` as (object, sample),
    /// in arrival order, for the recording. A source that keeps none adds nothing.
    fn drain_new(&self, out: &mut Vec<(usize, Sample)>) {
        let _ = out;
    }
}

/// Why the positioning system could not start.
#[derive(Debug, thiserror::Error)]
#[error("{name}: cannot log the state estimate: {detail}")]
pub struct PositionError {
    /// The drone.
    pub name: String,
    /// What crazyflie-lib said.
    pub detail: String,
}

/// Variables of the estimate log block (24 bytes, one packet).
pub const ESTIMATE_VARS: [&str; 6] = [
    "stateEstimate.x",
    "stateEstimate.y",
    "stateEstimate.z",
    "stateEstimate.vx",
    "stateEstimate.vy",
    "stateEstimate.vz",
];

/// Samples waiting for the recording: (object, sample).
type SampleQueue = Arc<Mutex<Vec<(usize, Sample)>>>;

/// The drones' onboard state estimate, logged at a fixed rate.
pub struct OnboardEstimate {
    slots: Arc<Vec<Mutex<Option<Sample>>>>,
    /// Every sample since the last [`PositionSource::drain_new`], when asked to keep them.
    new: Option<SampleQueue>,
    tasks: Vec<JoinHandle<()>>,
}

impl Drop for OnboardEstimate {
    fn drop(&mut self) {
        for t in &self.tasks {
            t.abort();
        }
    }
}

fn f(v: Option<&Value>) -> f64 {
    match v {
        Some(Value::F32(x)) => *x as f64,
        _ => f64::NAN,
    }
}

impl OnboardEstimate {
    /// Starts a log block of the estimate every `period_ms` on each `(object index, name,
    /// drone)`; `objects` is the number of tracked objects. With `keep`, every sample is also
    /// kept for [`PositionSource::drain_new`] (a recording flight).
    pub async fn start(
        drones: &[(usize, String, Arc<Crazyflie>)],
        objects: usize,
        period_ms: u64,
        keep: bool,
    ) -> Result<Self, PositionError> {
        let slots: Arc<Vec<Mutex<Option<Sample>>>> =
            Arc::new((0..objects).map(|_| Mutex::new(None)).collect());
        let new = keep.then(|| Arc::new(Mutex::new(Vec::new())));
        let mut tasks = Vec::new();
        for (k, name, cf) in drones {
            let err = |e: crazyflie_lib::Error| PositionError {
                name: name.clone(),
                detail: e.to_string(),
            };
            let mut block = cf.log.create_block().await.map_err(err)?;
            for v in ESTIMATE_VARS {
                block.add_variable(v).await.map_err(err)?;
            }
            let period = LogPeriod::from_millis(period_ms).map_err(err)?;
            let stream = block.start(period).await.map_err(err)?;
            let (slots, new, k) = (slots.clone(), new.clone(), *k);
            tasks.push(tokio::spawn(async move {
                // Ends when the link does: the samples then go stale, which the safety
                // rules notice.
                while let Ok(d) = stream.next().await {
                    let g = |n: &str| f(d.data.get(n));
                    let p = Vector3::new(
                        g(ESTIMATE_VARS[0]),
                        g(ESTIMATE_VARS[1]),
                        g(ESTIMATE_VARS[2]),
                    );
                    let v = Vector3::new(
                        g(ESTIMATE_VARS[3]),
                        g(ESTIMATE_VARS[4]),
                        g(ESTIMATE_VARS[5]),
                    );
                    let sample = Sample {
                        p,
                        v,
                        source_ms: d.timestamp,
                        received: Instant::now(),
                    };
                    if p.iter().chain(v.iter()).all(|x| x.is_finite())
                        && let Ok(mut s) = slots[k].lock()
                    {
                        *s = Some(sample);
                    }
                    // The recording keeps even a sample the law cannot use.
                    if let Some(new) = &new
                        && let Ok(mut q) = new.lock()
                    {
                        q.push((k, sample));
                    }
                }
            }));
        }
        Ok(OnboardEstimate { slots, new, tasks })
    }
}

impl PositionSource for OnboardEstimate {
    fn latest(&self, k: usize) -> Option<Sample> {
        self.slots.get(k)?.lock().ok().and_then(|s| *s)
    }

    fn drain_new(&self, out: &mut Vec<(usize, Sample)>) {
        if let Some(new) = &self.new
            && let Ok(mut q) = new.lock()
        {
            out.append(&mut q);
        }
    }
}
