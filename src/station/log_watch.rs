//! A log stream watched for silence, so that a firmware that restarted or stopped answering
//! on a link that still acknowledges is noticed, not taken for a late sample.
//!
//! When a Crazyflie's STM32 restarts in flight (a brown-out, the watchdog, an assert), the
//! nRF51 that runs the radio is not reset and keeps acknowledging every packet, so the link
//! looks alive; but the firmware's log blocks are gone, so nothing streams, and its motors are
//! off: it fell. A stream silent for [`silence()`] is therefore probed by stopping its block:
//! the firmware answers ENOENT for a block it does not know and 0 for one it knows
//! (crazyflie-firmware `src/modules/src/log.c`, the stop-block command), in which case the
//! block is started again (its data was lost on the way, or queued behind a full transmit
//! queue). No answer within [`PROBE_S`] is a firmware that does not answer at all.

use std::sync::Mutex;
use std::time::Duration;

use crazyflie_lib::subsystems::log::{LogData, LogPeriod, LogStream};
use tokio::time::timeout;

/// Silence that starts a probe, s, at least: 15 periods of the 100 Hz estimate log, short of
/// the default 0.25 s `max_sample_age`, so that a restart is known before the stale-sample
/// rule sends a land to a firmware that just booted (and would arm and spin for it).
pub const SILENCE_S: f64 = 0.15;

/// Periods of silence that start a probe, at least (a slow log gets this many).
pub const SILENT_PERIODS: u64 = 5;

/// How long the probe's answer is waited for, s: it queues behind whatever the link holds, and
/// a stall just short of crazyflie-link's 1 s link timeout leaves up to a second of setpoints
/// queued in crazyflie-lib and crazyflie-link, which drain at the radio's pace.
pub const PROBE_S: f64 = 2.0;

/// The firmware's "no such block" answer.
const ENOENT: u8 = 2;

/// What a silent stream's probe found wrong with the firmware.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Trouble {
    /// It answered "no such block": it restarted since the block was set up.
    Restarted,
    /// It answered nothing within [`PROBE_S`] (or nothing that makes sense).
    Unanswered,
}

impl Trouble {
    /// The graver of two findings (a restart outranks no answer), if either.
    pub fn graver(a: Option<Trouble>, b: Option<Trouble>) -> Option<Trouble> {
        if a == Some(Trouble::Restarted) {
            a
        } else {
            b.or(a)
        }
    }
}

/// What a watched stream heard.
#[derive(Debug)]
pub enum Heard {
    /// A packet of log data.
    Data(LogData),
    /// The stream was silent and its probe found the firmware in trouble.
    Trouble(Trouble),
    /// The link is gone (crazyflie-lib's own disconnect): the dead-link watch says so.
    Ended,
}

/// Each object's newest trouble, set by its reader tasks and taken once by the flight.
#[derive(Debug)]
pub struct Troubles(Vec<Mutex<Option<Trouble>>>);

impl Troubles {
    /// No trouble yet for `n` objects.
    pub fn new(n: usize) -> Troubles {
        Troubles((0..n).map(|_| Mutex::new(None)).collect())
    }

    /// Object `k`'s firmware is in trouble (a restart outranks no answer).
    pub fn set(&self, k: usize, t: Trouble) {
        if let Some(Ok(mut s)) = self.0.get(k).map(|s| s.lock()) {
            *s = Trouble::graver(*s, Some(t));
        }
    }

    /// Object `k`'s trouble since the last call.
    pub fn take(&self, k: usize) -> Option<Trouble> {
        self.0.get(k)?.lock().ok()?.take()
    }
}

/// What the probe got back.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Probe {
    /// The firmware's answer code (0: it knows the block).
    Answered(u8),
    /// No answer in time.
    Unanswered,
    /// crazyflie-lib says the link is gone.
    Disconnected,
    /// An answer crazyflie-lib could not read.
    Malformed,
}

/// What a probe's outcome means: `None` when the block is known (start it again and go on).
pub fn verdict(p: Probe) -> Option<Heard> {
    match p {
        Probe::Answered(0) => None,
        Probe::Answered(ENOENT) => Some(Heard::Trouble(Trouble::Restarted)),
        // Another refusal (the firmware is out of memory for blocks, say) or an answer that
        // makes no sense: the block does not stream, and the firmware is not known to be well.
        Probe::Answered(_) | Probe::Malformed | Probe::Unanswered => {
            Some(Heard::Trouble(Trouble::Unanswered))
        }
        Probe::Disconnected => Some(Heard::Ended),
    }
}

/// The probe's outcome from crazyflie-lib's result: its log errors carry the firmware's code
/// as their last word ("Error starting lock: 2").
fn probe_of<T>(
    r: Result<Result<T, crazyflie_lib::Error>, tokio::time::error::Elapsed>,
) -> (Probe, Option<T>) {
    match r {
        Err(_) => (Probe::Unanswered, None),
        Ok(Ok(t)) => (Probe::Answered(0), Some(t)),
        Ok(Err(crazyflie_lib::Error::Disconnected)) => (Probe::Disconnected, None),
        Ok(Err(crazyflie_lib::Error::LogError(m))) => {
            let code = m
                .rsplit(' ')
                .next()
                .and_then(|w| w.trim().parse::<u8>().ok());
            (code.map_or(Probe::Malformed, Probe::Answered), None)
        }
        Ok(Err(_)) => (Probe::Malformed, None),
    }
}

/// How long a stream of period `period_ms` may be silent before it is probed.
pub fn silence(period_ms: u64) -> Duration {
    Duration::from_secs_f64(SILENCE_S.max((SILENT_PERIODS * period_ms) as f64 / 1000.0))
}

/// A started log block, read with a watch for silence.
pub struct Watched {
    stream: Option<LogStream>,
    period_ms: u64,
}

impl Watched {
    /// Watches `stream`, started with a period of `period_ms`.
    pub fn new(stream: LogStream, period_ms: u64) -> Watched {
        Watched {
            stream: Some(stream),
            period_ms,
        }
    }

    /// The next packet of log data, or why there is none: once this returns anything but
    /// data, the block is gone and every later call says [`Heard::Ended`].
    pub async fn next(&mut self) -> Heard {
        let probe = Duration::from_secs_f64(PROBE_S);
        loop {
            let Some(stream) = self.stream.take() else {
                return Heard::Ended;
            };
            match timeout(silence(self.period_ms), stream.next()).await {
                Ok(Ok(d)) => {
                    self.stream = Some(stream);
                    return Heard::Data(d);
                }
                Ok(Err(_)) => return Heard::Ended,
                Err(_) => {}
            }
            let (p, block) = probe_of(timeout(probe, stream.stop()).await);
            if let Some(h) = verdict(p) {
                return h;
            }
            let (Some(block), Ok(period)) = (block, LogPeriod::from_millis(self.period_ms)) else {
                return Heard::Ended;
            };
            let (p, stream) = probe_of(timeout(probe, block.start(period)).await);
            if let Some(h) = verdict(p) {
                return h;
            }
            self.stream = stream;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_block_the_firmware_does_not_know_is_a_restart() {
        let t = |p| match verdict(p) {
            Some(Heard::Trouble(t)) => Some(t),
            _ => None,
        };
        assert_eq!(t(Probe::Answered(2)), Some(Trouble::Restarted));
        assert!(verdict(Probe::Answered(0)).is_none());
        assert_eq!(t(Probe::Answered(12)), Some(Trouble::Unanswered));
        assert_eq!(t(Probe::Unanswered), Some(Trouble::Unanswered));
        assert_eq!(t(Probe::Malformed), Some(Trouble::Unanswered));
        assert!(matches!(verdict(Probe::Disconnected), Some(Heard::Ended)));
    }

    #[test]
    fn the_firmware_code_is_read_from_crazyflie_libs_words() {
        let e = |m: &str| Ok::<Result<(), _>, _>(Err(crazyflie_lib::Error::LogError(m.into())));
        assert_eq!(probe_of(e("Error starting lock: 2")).0, Probe::Answered(2));
        assert_eq!(
            probe_of(e("Error starting lock: 12")).0,
            Probe::Answered(12)
        );
        assert_eq!(probe_of(e("garbled")).0, Probe::Malformed);
        let gone = Ok::<Result<(), _>, _>(Err(crazyflie_lib::Error::Disconnected));
        assert_eq!(probe_of(gone).0, Probe::Disconnected);
        assert_eq!(probe_of(Ok(Ok(()))).0, Probe::Answered(0));
    }

    #[test]
    fn a_restart_outranks_no_answer_and_is_taken_once() {
        let t = Troubles::new(2);
        t.set(1, Trouble::Restarted);
        t.set(1, Trouble::Unanswered);
        t.set(7, Trouble::Restarted);
        assert_eq!(t.take(0), None);
        assert_eq!(t.take(1), Some(Trouble::Restarted));
        assert_eq!(t.take(1), None);
    }

    #[test]
    fn a_slow_log_waits_five_periods() {
        assert_eq!(silence(10), Duration::from_secs_f64(0.15));
        assert_eq!(silence(100), Duration::from_secs_f64(0.5));
    }
}
