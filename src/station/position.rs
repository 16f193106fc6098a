//! Where the drones are: the positioning system seen through a [`PositionSource`]. Today's
//! source is the drones' own estimate (Lighthouse or Loco on board, the paper's setup), logged
//! at 100 Hz; motion capture can be another source behind the same trait.

use std::sync::{Arc, Mutex};

use crazyflie_lib::subsystems::log::LogPeriod;
use crazyflie_lib::{Crazyflie, Value};
use nalgebra::Vector3;
use tokio::task::JoinHandle;
use tokio::time::Instant;

use super::log_watch::{Heard, Trouble, Troubles, Watched};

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
    /// When it was taken, on the ground station's clock: the source's timestamp mapped by a
    /// [`ClockMap`] (its age is `now - taken`, so a sample queued behind a backlog is old
    /// however recently it arrived).
    pub taken: Instant,
}

/// The firmware's log timestamps wrap at 24 bits of milliseconds (4.66 h).
const STAMP_WRAP: u32 = 1 << 24;

/// Maps a source's millisecond timestamps (24 bits, wrapping every 4.66 h) onto the ground
/// station's clock, pure: the offset is the smallest (receive time - timestamp) seen, the
/// sample that came through fastest, allowed to grow by [`ClockMap::DRIFT`] per second so
/// that a source clock running slow is followed (a fast one lowers the minimum by itself).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ClockMap {
    offset: Option<f64>,
    last_ms: u32,
    wraps: u64,
    last_received: f64,
}

impl ClockMap {
    /// Largest clock drift followed, s per s (crystals are within about 50 ppm).
    pub const DRIFT: f64 = 1e-4;

    /// A sample stamped `ms` by its source arrived at `received` s (station clock): when it
    /// was taken, on the station's clock, s. Never after `received`.
    pub fn map(&mut self, ms: u32, received: f64) -> f64 {
        const WRAP: u64 = STAMP_WRAP as u64;
        let ms = ms & (STAMP_WRAP - 1);
        if self.offset.is_some() && ms < self.last_ms && self.last_ms - ms > STAMP_WRAP / 2 {
            self.wraps += 1;
        }
        self.last_ms = ms;
        let source = (self.wraps * WRAP + ms as u64) as f64 / 1000.0;
        let seen = received - source;
        let offset = match self.offset {
            Some(o) => (o + Self::DRIFT * (received - self.last_received).max(0.0)).min(seen),
            None => seen,
        };
        self.offset = Some(offset);
        self.last_received = received;
        source + offset
    }
}

/// Whether a source stamping `after` (24-bit ms) after it stamped `before` restarted: its
/// clock went back (by less than half a wrap: more is the wrap itself, 4.66 h on).
pub fn restarted(before: u32, after: u32) -> bool {
    let (b, a) = (before & (STAMP_WRAP - 1), after & (STAMP_WRAP - 1));
    a < b && b - a < STAMP_WRAP / 2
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

    /// What a silent stream of object `k`'s own logs found wrong with its firmware since the
    /// last call (a source that does not read the drone's logs finds nothing).
    fn trouble(&self, k: usize) -> Option<Trouble> {
        let _ = k;
        None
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

/// The estimate log block's period, ms (100 Hz).
pub const ESTIMATE_PERIOD_MS: u64 = 10;

/// Variables of the estimate log block (24 bytes, one packet).
pub const ESTIMATE_VARS: [&str; 6] = [
    "stateEstimate.x",
    "stateEstimate.y",
    "stateEstimate.z",
    "stateEstimate.vx",
    "stateEstimate.vy",
    "stateEstimate.vz",
];

/// Each tracked object's newest sample, and (when kept) every sample not yet recorded.
struct Slots {
    latest: Vec<Mutex<Option<Sample>>>,
    /// Every sample since the last [`PositionSource::drain_new`], when asked to keep them.
    new: Option<Mutex<Vec<(usize, Sample)>>>,
}

/// Reader tasks, by object: aborted when replaced or when the last handle goes.
pub(crate) struct Readers(Mutex<Vec<Option<JoinHandle<()>>>>);

impl Readers {
    pub(crate) fn new(n: usize) -> Readers {
        Readers(Mutex::new((0..n).map(|_| None).collect()))
    }

    /// Puts `task` in slot `k`, aborting the one it replaces.
    pub(crate) fn set(&self, k: usize, task: JoinHandle<()>) {
        let mut t = self.0.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(old) = t.get_mut(k).and_then(|t| t.replace(task)) {
            old.abort();
        }
    }
}

impl Drop for Readers {
    fn drop(&mut self) {
        let t = self.0.get_mut().unwrap_or_else(|p| p.into_inner());
        for task in t.iter().flatten() {
            task.abort();
        }
    }
}

/// The drones' onboard state estimate, logged at a fixed rate. Cloning shares it.
#[derive(Clone)]
pub struct OnboardEstimate {
    slots: Arc<Slots>,
    readers: Arc<Readers>,
    troubles: Arc<Troubles>,
    period_ms: u64,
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
        let source = OnboardEstimate {
            slots: Arc::new(Slots {
                latest: (0..objects).map(|_| Mutex::new(None)).collect(),
                new: keep.then(|| Mutex::new(Vec::new())),
            }),
            readers: Arc::new(Readers::new(objects)),
            troubles: Arc::new(Troubles::new(objects)),
            period_ms,
        };
        // Every drone at once: each set-up is a few round trips, and one after another
        // they add up to seconds on a swarm over a slow link.
        let each = drones
            .iter()
            .map(|(k, name, cf)| source.attach(*k, name, cf));
        for r in futures::future::join_all(each).await {
            r?;
        }
        Ok(source)
    }

    /// Starts object `k`'s estimate log on `cf` (a new connection to drone `name`: the
    /// firmware forgets its log blocks when its link goes quiet), replacing the reader of
    /// its old one. Its samples' clock is mapped afresh (a rebooted firmware's clock starts
    /// again at zero).
    pub async fn attach(&self, k: usize, name: &str, cf: &Crazyflie) -> Result<(), PositionError> {
        let err = |e: crazyflie_lib::Error| PositionError {
            name: name.to_string(),
            detail: e.to_string(),
        };
        let mut block = cf.log.create_block().await.map_err(err)?;
        for v in ESTIMATE_VARS {
            block.add_variable(v).await.map_err(err)?;
        }
        let period = LogPeriod::from_millis(self.period_ms).map_err(err)?;
        let stream = block.start(period).await.map_err(err)?;
        let mut stream = Watched::new(stream, self.period_ms);
        let (slots, troubles) = (self.slots.clone(), self.troubles.clone());
        let epoch = Instant::now();
        self.readers.set(
            k,
            tokio::spawn(async move {
                let mut clock = ClockMap::default();
                // Ends when the link does, or when the firmware is in trouble (said): the
                // samples then go stale, which the safety rules notice.
                loop {
                    let d = match stream.next().await {
                        Heard::Data(d) => d,
                        Heard::Trouble(t) => break troubles.set(k, t),
                        Heard::Ended => break,
                    };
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
                    let received = Instant::now();
                    let at = received.saturating_duration_since(epoch).as_secs_f64();
                    let taken = clock.map(d.timestamp, at).max(0.0);
                    let sample = Sample {
                        p,
                        v,
                        source_ms: d.timestamp,
                        received,
                        taken: epoch + std::time::Duration::from_secs_f64(taken),
                    };
                    if p.iter().chain(v.iter()).all(|x| x.is_finite())
                        && let Ok(mut s) = slots.latest[k].lock()
                    {
                        *s = Some(sample);
                    }
                    // The recording keeps even a sample the law cannot use.
                    if let Some(new) = &slots.new
                        && let Ok(mut q) = new.lock()
                    {
                        q.push((k, sample));
                    }
                }
            }),
        );
        // What the old link's reader found is the old link's.
        let _ = self.troubles.take(k);
        Ok(())
    }
}

impl PositionSource for OnboardEstimate {
    fn latest(&self, k: usize) -> Option<Sample> {
        self.slots.latest.get(k)?.lock().ok().and_then(|s| *s)
    }

    fn trouble(&self, k: usize) -> Option<Trouble> {
        self.troubles.take(k)
    }

    fn drain_new(&self, out: &mut Vec<(usize, Sample)>) {
        if let Some(new) = &self.slots.new
            && let Ok(mut q) = new.lock()
        {
            out.append(&mut q);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sample_queued_behind_a_backlog_is_as_old_as_it_is() {
        let mut c = ClockMap::default();
        // Firmware clock at 5000 ms when the station's is at 0; 3 ms of transport.
        for k in 0..100u32 {
            let t = c.map(5000 + 10 * k, 0.003 + 0.01 * k as f64);
            assert!((t - 0.01 * k as f64).abs() < 0.0031);
        }
        // A sample taken at 1.00 s, arriving 0.3 s later: taken at 1.00 s, not 1.3 s.
        let t = c.map(6000, 1.3);
        assert!((t - 1.0).abs() < 0.004, "{t}");
        // A faster one lowers the offset at once.
        let t = c.map(6010, 1.0101);
        assert!((t - 1.0101).abs() < 1e-9, "{t}");
    }

    #[test]
    fn a_slow_source_clock_is_followed_and_the_24_bit_wrap_is_unwrapped() {
        let mut c = ClockMap::default();
        // The source runs 50 ppm slow: over 1000 s, 50 ms behind.
        let mut worst: f64 = 0.0;
        for k in 0..10_000u64 {
            let station = k as f64 * 0.1;
            let ms = ((station * (1.0 - 50e-6)) * 1000.0) as u64 + 16_777_000;
            let t = c.map((ms % (1 << 24)) as u32, station + 0.002);
            worst = worst.max((station + 0.002 - t).abs());
        }
        assert!(worst < 0.01, "the age stays within 10 ms: {worst}");
    }

    #[test]
    fn a_clock_that_went_back_restarted_but_a_wrap_did_not() {
        assert!(restarted(600_000, 1_200), "rebooted ten minutes in");
        assert!(!restarted(600_000, 600_010));
        assert!(!restarted((1 << 24) - 5, 3), "the 24-bit wrap");
        assert!(restarted(1 << 23, 10), "just under half a wrap back");
    }

    #[test]
    fn taken_is_never_after_received() {
        let mut c = ClockMap::default();
        for (ms, at) in [(100, 0.5), (90, 0.7), (5000, 0.8), (200, 9.0)] {
            assert!(c.map(ms, at) <= at);
        }
    }
}
