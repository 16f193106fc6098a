//! The radio model, pure: each virtual Crazyradio carries one packet per slot (its packets-per-
//! second budget is shared by every drone on it), a lost packet is retried in the next slot as
//! the real link does, and a delivered packet arrives `latency` after its slot. Times are
//! microseconds on the caller's clock.

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

/// The radio's behaviour.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RadioModel {
    /// Packets per second one radio carries, both directions together.
    pub packets_per_second: f64,
    /// One-way latency after the slot, µs.
    pub latency_us: u64,
    /// Probability that one attempt is lost (and retried).
    pub loss: f64,
    /// Attempts before a packet is given up (the link layer then counts a failed ack).
    pub max_attempts: u32,
    /// Longest queue, µs of airtime: packets beyond are dropped. Unbounded by default:
    /// crazyflie-link retries until a packet is acknowledged, and crazyflie-lib has no
    /// timeouts of its own, so a dropped request would hang it; a full radio is slow, not
    /// lossy.
    pub max_backlog_us: u64,
}

impl Default for RadioModel {
    fn default() -> Self {
        RadioModel {
            packets_per_second: 1000.0,
            latency_us: 1000,
            loss: 0.0,
            max_attempts: 100,
            max_backlog_us: u64::MAX,
        }
    }
}

/// Counters of one radio since it was made.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RadioCounters {
    /// Attempts made.
    pub attempts: u64,
    /// Attempts acknowledged.
    pub acks: u64,
    /// Packets given up after `max_attempts`.
    pub dropped: u64,
}

/// One virtual radio's schedule.
#[derive(Debug, Clone)]
pub struct Radio {
    model: RadioModel,
    next_free_us: u64,
    rng: Pcg64,
    counters: RadioCounters,
}

impl Radio {
    /// A radio with `model`, its losses drawn from `seed`.
    pub fn new(model: RadioModel, seed: u64) -> Self {
        Radio {
            model,
            next_free_us: 0,
            rng: Pcg64::seed_from_u64(seed),
            counters: RadioCounters::default(),
        }
    }

    /// The model.
    pub fn model(&self) -> &RadioModel {
        &self.model
    }

    /// Counters so far.
    pub fn counters(&self) -> RadioCounters {
        self.counters
    }

    /// A packet handed to the radio at `now_us`: when it arrives, or None when every attempt
    /// was lost (or the link is cut, `reachable` false).
    pub fn transmit(&mut self, now_us: u64, reachable: bool) -> Option<u64> {
        let slot = (1e6 / self.model.packets_per_second.max(1.0))
            .round()
            .max(1.0) as u64;
        if self.next_free_us > now_us.saturating_add(self.model.max_backlog_us) {
            self.counters.dropped += 1;
            return None;
        }
        let mut start = now_us.max(self.next_free_us);
        // A drone out of reach costs the radio its hardware retries (3), not the link layer's
        // patience: the others on the radio keep their share.
        let attempts = if reachable {
            self.model.max_attempts.max(1)
        } else {
            self.model.max_attempts.clamp(1, 3)
        };
        for _ in 0..attempts {
            self.next_free_us = start + slot;
            self.counters.attempts += 1;
            let lost = !reachable
                || (self.model.loss > 0.0 && self.rng.random_bool(self.model.loss.min(1.0)));
            if !lost {
                self.counters.acks += 1;
                return Some(start + slot + self.model.latency_us);
            }
            start += slot;
        }
        self.counters.dropped += 1;
        None
    }
}

impl Radio {
    /// A broadcast (no acknowledgement, no retry) handed to the radio at `now_us`: it takes
    /// one slot, and arrives at the returned time at every receiver for which `delivered`
    /// draws true.
    pub fn broadcast(&mut self, now_us: u64) -> u64 {
        let slot = (1e6 / self.model.packets_per_second.max(1.0))
            .round()
            .max(1.0) as u64;
        let start = now_us.max(self.next_free_us);
        self.next_free_us = start + slot;
        self.counters.attempts += 1;
        start + slot + self.model.latency_us
    }

    /// Whether one receiver got a broadcast (each is lost on its own, as an attempt is).
    pub fn delivered(&mut self) -> bool {
        !(self.model.loss > 0.0 && self.rng.random_bool(self.model.loss.min(1.0)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_broadcast_takes_one_slot_and_is_never_retried() {
        let mut r = Radio::new(RadioModel::default(), 1);
        assert_eq!(r.broadcast(0), 2000, "one 1 ms slot, then the latency");
        assert_eq!(r.broadcast(0), 3000, "the next waits for the slot");
        assert_eq!(r.counters().attempts, 2);
        assert!(r.delivered(), "no loss by default");
        let mut lossy = Radio::new(
            RadioModel {
                loss: 1.0,
                ..RadioModel::default()
            },
            1,
        );
        lossy.broadcast(0);
        assert!(!lossy.delivered());
    }

    #[test]
    fn the_budget_is_shared_and_packets_queue() {
        let mut r = Radio::new(RadioModel::default(), 1);
        // Three packets at once: 1 ms slots, then 1 ms latency.
        assert_eq!(r.transmit(0, true), Some(2000));
        assert_eq!(r.transmit(0, true), Some(3000));
        assert_eq!(r.transmit(0, true), Some(4000));
        // Later, the radio is free again.
        assert_eq!(r.transmit(10_000, true), Some(12_000));
        assert_eq!(r.counters().acks, 4);
    }

    #[test]
    fn losses_are_retried_and_a_cut_link_drops() {
        let model = RadioModel {
            loss: 0.5,
            ..RadioModel::default()
        };
        let mut r = Radio::new(model, 7);
        let mut late = 0;
        for k in 0..1000 {
            let t = k * 100_000;
            let at = r
                .transmit(t, true)
                .expect("ten attempts at 50 % nearly always pass");
            late += u64::from(at > t + 2000);
        }
        assert!(
            late > 400 && late < 600,
            "about half needed a retry: {late}"
        );
        assert!(r.counters().attempts > 1500);
        let mut cut = Radio::new(RadioModel::default(), 1);
        assert_eq!(cut.transmit(0, false), None);
        assert_eq!(cut.counters().dropped, 1);
    }

    #[test]
    fn same_seed_same_losses() {
        let model = RadioModel {
            loss: 0.3,
            ..RadioModel::default()
        };
        let run = |seed| {
            let mut r = Radio::new(model, seed);
            (0..100)
                .map(|k| r.transmit(k * 5000, true))
                .collect::<Vec<_>>()
        };
        assert_eq!(run(5), run(5));
    }
}
