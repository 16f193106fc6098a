//! The radio model, pure: a Crazyradio dongle as the real one works. Every exchange is a
//! transaction: one packet up (the host's next queued packet, or a null packet when it has
//! none) and one acknowledgement down, which carries the head of the Crazyflie's transmit
//! queue or nothing. The downlink therefore moves only when the host sends. crazyflie-link
//! polls every open link continuously, and the links that share a dongle take turns through
//! its one radio thread, so each of N links gets about 1/N of the dongle's transactions, busy or
//! idle. A transaction that gets no acknowledgement (after the radio's hardware retries) is
//! made again with the same packet at the link's next turn, with no limit but the link's
//! timeout. Broadcasts take one transaction's time and are never acknowledged.
//!
//! What a transaction costs depends on the dongle (see [`DongleKind`]): its USB round trip,
//! and on dongles without the Crazyradio 2.0's inline mode a control transfer for every
//! setting (address, channel, acknowledgement) that changes between two transactions, which
//! is every transaction once two Crazyflies share a dongle. [`load`] gives a mission's
//! pre-flight budget from the same numbers the simulated radio runs on. Times are
//! microseconds on the caller's clock; nothing here reads one.

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

/// The kinds of Crazyradio, and what one transaction costs on each. The figures are the
/// published ones (`spec/radio.md`, "Capacity"):
/// - Crazyradio 2.0 in inline mode (its firmware 5.1 or later; crazyradio-rs turns it on at
///   open): the released firmware shares "the 1000+ pk/s radio capacity" among its Crazyflies,
///   about 500 packets/s each with two (crazyradio2-firmware PR #25), so 1 ms a transaction (the
///   prototype of issue #23 measured more, 1274/s to one and 1370/s to two or three); the
///   settings travel in each packet's header, so changing them costs nothing.
/// - Crazyradio 2.0 without inline mode (older firmware): a bulk OUT and IN about 0.7 ms, a
///   control transfer (one setting changed) about 2.5 ms (crazyradio2-firmware issue #9: "~300
///   packets/s when every packet needs a setting change, > 1000 without").
/// - Crazyradio PA: "about 400ish packets per second" on one link (cflib issue #467, Bitcraze's
///   own figure), 2.5 ms a transaction; a setting change "takes about 1ms"
///   (crazyradio2-firmware `docs/development/compatible-usb-protocol.md`, the protocol the PA
///   defined).
///
/// Retries: crazyradio-rs opens every dongle with 3 hardware retries (ARC); the Crazyradio
/// 2.0 waits a fixed 500 us for each acknowledgement and the PA's "ack payload length" wait
/// for 32 bytes at 2 Mbit/s comes to about the same; with the packet sent again and the radio's
/// ramp-up, a retry costs about 750 us on each.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum DongleKind {
    /// Crazyradio 2.0 with inline mode (firmware 5.1+): the default.
    #[default]
    Crazyradio2,
    /// Crazyradio 2.0 on a firmware before 5.1 (no inline mode).
    Crazyradio2Legacy,
    /// Crazyradio PA.
    CrazyradioPa,
}

/// What one transaction costs on a kind of dongle, us.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DongleTiming {
    /// One transaction that is acknowledged at the first attempt (USB round trip included).
    pub transaction_us: u64,
    /// One setting (address, channel, acknowledgement on or off) changed before it.
    pub setting_us: u64,
    /// One hardware retry (the acknowledgement's wait and the packet again).
    pub retry_us: u64,
    /// Hardware retries before a transaction is reported unacknowledged (ARC).
    pub retries: u32,
}

impl DongleKind {
    /// Every kind, for listings and errors.
    pub const ALL: [DongleKind; 3] = [
        DongleKind::Crazyradio2,
        DongleKind::Crazyradio2Legacy,
        DongleKind::CrazyradioPa,
    ];

    /// Its name in a mission file (`[radio] kind`).
    pub fn name(self) -> &'static str {
        match self {
            DongleKind::Crazyradio2 => "2.0",
            DongleKind::Crazyradio2Legacy => "2.0-legacy",
            DongleKind::CrazyradioPa => "pa",
        }
    }

    /// The kind named `name`, if any.
    pub fn from_name(name: &str) -> Option<DongleKind> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }

    /// What a transaction costs on it (the figures and their sources: [`DongleKind`]).
    pub fn timing(self) -> DongleTiming {
        match self {
            DongleKind::Crazyradio2 => DongleTiming {
                transaction_us: 1000,
                setting_us: 0,
                retry_us: 750,
                retries: 3,
            },
            DongleKind::Crazyradio2Legacy => DongleTiming {
                transaction_us: 700,
                setting_us: 2500,
                retry_us: 750,
                retries: 3,
            },
            DongleKind::CrazyradioPa => DongleTiming {
                transaction_us: 2500,
                setting_us: 1000,
                retry_us: 750,
                retries: 3,
            },
        }
    }
}

impl std::fmt::Display for DongleKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One dongle's behaviour.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RadioModel {
    /// The kind of dongle.
    pub kind: DongleKind,
    /// Probability that one attempt (the packet or its acknowledgement) is lost: it is
    /// retried by the radio up to its hardware retries, each costing time, and a transaction
    /// whose every attempt is lost is made again at the link's next turn.
    pub loss: f64,
    /// Extra one-way latency between the ground station and the dongle's queue, us: a
    /// loaded host or USB stack delays every packet each way without slowing the dongle
    /// (the world applies it; the transactions' own times do not include it).
    pub latency_us: u64,
}

impl Default for RadioModel {
    fn default() -> Self {
        RadioModel {
            kind: DongleKind::default(),
            loss: 0.0,
            latency_us: 0,
        }
    }
}

/// Counters of one dongle since it was opened.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RadioCounters {
    /// Unicast transactions made (acknowledged or not).
    pub attempts: u64,
    /// Unicast transactions acknowledged.
    pub acks: u64,
    /// Hardware retries spent.
    pub retries: u64,
    /// Broadcasts sent.
    pub broadcasts: u64,
}

/// What the dongle is set to: a control transfer changes each part that differs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Setting {
    /// Radio channel.
    pub channel: u8,
    /// 5-byte address.
    pub address: [u8; 5],
    /// Whether the packet is acknowledged.
    pub ack: bool,
}

/// The Crazyflies' broadcast address: logical address 1 of every Crazyflie, which it listens on
/// besides its own without acknowledging (crazyflie2-nrf-firmware `esb.c`).
pub const BROADCAST_ADDRESS: [u8; 5] = [0xFF, 0xE7, 0xE7, 0xE7, 0xE7];

impl Setting {
    /// Settings that differ between `self` and `to`.
    fn changes(&self, to: &Setting) -> u64 {
        u64::from(self.channel != to.channel)
            + u64::from(self.address != to.address)
            + u64::from(self.ack != to.ack)
    }
}

/// One transaction's outcome.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Transaction {
    /// When its answer is back on the host (and its packet at the Crazyflie), us.
    pub done_us: u64,
    /// Whether it was acknowledged.
    pub acked: bool,
}

/// One dongle: when it is next free, what it is set to, whose turn is next.
#[derive(Debug, Clone)]
pub struct Radio {
    model: RadioModel,
    free_us: u64,
    setting: Option<Setting>,
    turn: usize,
    rng: Pcg64,
    /// The broadcasts' own losses, so that a broadcast changes no later transaction's draw.
    broadcast_rng: Pcg64,
    counters: RadioCounters,
}

impl Radio {
    /// A dongle with `model`, its losses drawn from `seed`.
    pub fn new(model: RadioModel, seed: u64) -> Self {
        Radio {
            model,
            free_us: 0,
            setting: None,
            turn: 0,
            rng: Pcg64::seed_from_u64(seed),
            broadcast_rng: Pcg64::seed_from_u64(seed ^ 0xB0AD_CA57),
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

    /// When the dongle can start its next transaction, us.
    pub fn free_us(&self) -> u64 {
        self.free_us
    }

    /// The dongle has had nothing to do until `now_us`: its next transaction starts no
    /// earlier (an idle dongle does not save up time).
    pub fn idle_until(&mut self, now_us: u64) {
        self.free_us = self.free_us.max(now_us);
    }

    /// Whose turn it is among `links` links (round robin, as crazyflie-link's link tasks
    /// take turns on the dongle's one radio thread), the turn then passing on.
    pub fn next_turn(&mut self, links: usize) -> usize {
        let k = self.turn % links.max(1);
        self.turn = k + 1;
        k
    }

    /// The time the settings change to `to` costs, us, the dongle then set to it.
    fn set(&mut self, to: Setting) -> u64 {
        let changes = self.setting.map_or(3, |s| s.changes(&to));
        self.setting = Some(to);
        changes * self.model.kind.timing().setting_us
    }

    /// One unicast transaction to `to`, at the dongle's next free time: each attempt lost
    /// with the model's loss (every one when the Crazyflie is out of reach, `reachable`
    /// false) and retried up to the hardware's limit, each retry costing its time.
    pub fn transact(&mut self, to: Setting, reachable: bool) -> Transaction {
        let t = self.model.kind.timing();
        let setup = self.set(to);
        let mut retries = 0;
        let acked = loop {
            let lost = !reachable
                || (self.model.loss > 0.0 && self.rng.random_bool(self.model.loss.min(1.0)));
            if !lost {
                break true;
            }
            if retries == u64::from(t.retries) {
                break false;
            }
            retries += 1;
        };
        let done = self.free_us + setup + t.transaction_us + retries * t.retry_us;
        self.free_us = done;
        self.counters.attempts += 1;
        self.counters.retries += retries;
        self.counters.acks += u64::from(acked);
        Transaction {
            done_us: done,
            acked,
        }
    }

    /// A broadcast on `channel` at the dongle's next free time (no acknowledgement, no
    /// retry): when it reaches the receivers, each of which [`Radio::delivered`] draws.
    pub fn broadcast(&mut self, channel: u8) -> u64 {
        let t = self.model.kind.timing();
        let setup = self.set(Setting {
            channel,
            address: BROADCAST_ADDRESS,
            ack: false,
        });
        self.free_us += setup + t.transaction_us;
        self.counters.broadcasts += 1;
        self.free_us
    }

    /// Whether one receiver got a broadcast (each is lost on its own).
    pub fn delivered(&mut self) -> bool {
        !(self.model.loss > 0.0 && self.broadcast_rng.random_bool(self.model.loss.min(1.0)))
    }
}

/// What one Crazyflie's link asks of its dongle, per second.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkDemand {
    /// Its radio channel.
    pub channel: u8,
    /// Its address.
    pub address: [u8; 5],
    /// Packets up (setpoints, commands).
    pub up_per_s: f64,
    /// Packets down (log data).
    pub down_per_s: f64,
}

/// A dongle's load: what its links need and what it carries.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Load {
    /// Transactions per second the dongle must make for every link to get what it needs:
    /// links take equal turns, so it is the number of links times the neediest link's
    /// packets (one up and one down per transaction).
    pub transactions_per_s: f64,
    /// Transactions per second the dongle makes with these links taking turns.
    pub capacity_per_s: f64,
}

/// The share of a dongle's capacity a mission may plan on: the rest is headroom for retries,
/// parameter and TOC traffic, and the firmware's transmit queue to drain (at 100 % it never
/// does, and the samples come later and later).
pub const USABLE: f64 = 0.8;

impl Load {
    /// Whether the links fit in the [`USABLE`] share of the capacity.
    pub fn fits(&self) -> bool {
        self.transactions_per_s <= USABLE * self.capacity_per_s
    }
}

/// The load on a dongle of `kind` of `links` (in the order they take turns), from the same
/// timing [`Radio`] runs on: each transaction costs its round trip and the settings that
/// change from the link before (none with one link).
pub fn load(kind: DongleKind, links: &[LinkDemand]) -> Load {
    let t = kind.timing();
    let n = links.len();
    let setting = |l: &LinkDemand| Setting {
        channel: l.channel,
        address: l.address,
        ack: true,
    };
    let changes = (0..n)
        .map(|i| setting(&links[i]).changes(&setting(&links[(i + 1) % n])))
        .sum::<u64>();
    let changes_per_turn = if n == 0 {
        0.0
    } else {
        changes as f64 / n as f64
    };
    let cost_us = t.transaction_us as f64 + changes_per_turn * t.setting_us as f64;
    let neediest = links
        .iter()
        .map(|l| l.up_per_s.max(l.down_per_s))
        .fold(0.0, f64::max);
    Load {
        transactions_per_s: n as f64 * neediest,
        capacity_per_s: 1e6 / cost_us,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn to(address: u8) -> Setting {
        Setting {
            channel: 80,
            address: [0xE7, 0xE7, 0xE7, 0xE7, address],
            ack: true,
        }
    }

    fn drone(address: u8, channel: u8) -> LinkDemand {
        LinkDemand {
            channel,
            address: [0xE7, 0xE7, 0xE7, 0xE7, address],
            up_per_s: 100.0,
            down_per_s: 110.0,
        }
    }

    #[test]
    fn an_inline_dongle_makes_the_published_1000_transactions_a_second() {
        let mut r = Radio::new(RadioModel::default(), 1);
        let mut n = 0;
        while r.free_us() < 1_000_000 {
            r.transact(to(1 + (n % 3) as u8), true);
            n += 1;
        }
        assert_eq!(n, 1000, "no cost for the settings in inline mode");
        assert_eq!(r.counters().acks, 1000);
    }

    #[test]
    fn a_legacy_dongle_pays_a_control_transfer_per_address_change() {
        let model = RadioModel {
            kind: DongleKind::Crazyradio2Legacy,
            ..RadioModel::default()
        };
        let mut one = Radio::new(model, 1);
        one.transact(to(1), true);
        let first = one.free_us();
        assert_eq!(one.transact(to(1), true).done_us, first + 700, "no change");
        assert_eq!(
            one.transact(to(2), true).done_us,
            first + 700 + 2500 + 700,
            "a new address costs a control transfer"
        );
        // Two links taking turns: about 300 packets/s, the published figure.
        let l = load(DongleKind::Crazyradio2Legacy, &[drone(1, 80), drone(2, 80)]);
        assert!((l.capacity_per_s - 312.5).abs() < 1e-9, "{l:?}");
        assert_eq!(l.transactions_per_s, 220.0);
        assert!(l.fits(), "220 of 250 usable");
        // One link pays nothing; alternating channels cost a second transfer.
        let alone = load(DongleKind::Crazyradio2Legacy, &[drone(1, 80)]);
        assert!((alone.capacity_per_s - 1e6 / 700.0).abs() < 1e-9);
        let mixed = load(DongleKind::Crazyradio2Legacy, &[drone(1, 80), drone(2, 90)]);
        assert!((mixed.capacity_per_s - 1e6 / (700.0 + 2.0 * 2500.0)).abs() < 1e-9);
        // The same address on two channels changes the channel only.
        let same = load(DongleKind::Crazyradio2Legacy, &[drone(1, 80), drone(1, 90)]);
        assert!((same.capacity_per_s - 1e6 / 3200.0).abs() < 1e-9);
    }

    #[test]
    fn the_budget_refuses_four_drones_on_a_pa_and_takes_seven_on_a_2_0() {
        let pa = load(
            DongleKind::CrazyradioPa,
            &[drone(1, 80), drone(2, 80), drone(3, 80), drone(4, 80)],
        );
        assert!(!pa.fits(), "{pa:?}");
        assert!((pa.capacity_per_s - 1e6 / 3500.0).abs() < 1e-9);
        let crowd = |n: u8| (1..=n).map(|a| drone(a, 80)).collect::<Vec<_>>();
        let seven = load(DongleKind::Crazyradio2, &crowd(7));
        assert!(seven.fits(), "770 of 800 usable: {seven:?}");
        assert!(!load(DongleKind::Crazyradio2, &crowd(8)).fits());
    }

    #[test]
    fn a_lost_attempt_is_retried_at_a_cost_and_an_unreachable_drone_costs_every_retry() {
        let mut r = Radio::new(RadioModel::default(), 1);
        let t = r.transact(to(1), false);
        assert!(!t.acked);
        assert_eq!(t.done_us, 1000 + 3 * 750);
        assert_eq!(r.counters().retries, 3);
        assert_eq!(r.counters().acks, 0);
        let mut lossy = Radio::new(
            RadioModel {
                loss: 0.5,
                ..RadioModel::default()
            },
            7,
        );
        let n = 10_000;
        let acked = (0..n).filter(|_| lossy.transact(to(1), true).acked).count();
        // Four attempts at 50 %: 1/16 of the transactions get no acknowledgement.
        assert!((9250..9500).contains(&acked), "{acked}");
        let retries = lossy.counters().retries as f64 / n as f64;
        assert!(
            (0.8..1.0).contains(&retries),
            "15/16 retries a transaction: {retries}"
        );
        assert!(
            lossy.free_us() > n as u64 * 1000 + 8_000 * 750,
            "retries cost time"
        );
    }

    #[test]
    fn turns_go_round_and_an_idle_dongle_saves_no_time() {
        let mut r = Radio::new(RadioModel::default(), 1);
        let turns: Vec<_> = (0..5).map(|_| r.next_turn(3)).collect();
        assert_eq!(turns, [0, 1, 2, 0, 1]);
        assert_eq!(r.next_turn(2), 0, "a link gone: the turn wraps");
        r.idle_until(10_000);
        assert_eq!(r.transact(to(1), true).done_us, 11_000);
        r.idle_until(5_000);
        assert_eq!(r.free_us(), 11_000, "never back in time");
    }

    #[test]
    fn a_broadcast_takes_one_transaction_and_draws_no_unicast_loss() {
        let mut r = Radio::new(RadioModel::default(), 1);
        assert_eq!(r.broadcast(80), 1000);
        assert_eq!(r.broadcast(80), 2000, "the next waits for the dongle");
        assert_eq!(r.counters().broadcasts, 2);
        assert_eq!(r.counters().attempts, 0);
        assert!(r.delivered(), "no loss by default");
        let model = RadioModel {
            loss: 0.3,
            ..RadioModel::default()
        };
        let draws = |broadcasts: bool| {
            let mut r = Radio::new(model, 3);
            (0..50)
                .map(|k| {
                    if broadcasts && k % 5 == 0 {
                        r.delivered();
                    }
                    r.transact(to(1), true).acked
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(draws(true), draws(false));
        let mut lossy = Radio::new(
            RadioModel {
                loss: 1.0,
                ..RadioModel::default()
            },
            1,
        );
        lossy.broadcast(80);
        assert!(!lossy.delivered());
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
                .map(|k| r.transact(to(1 + k % 2), true))
                .collect::<Vec<_>>()
        };
        assert_eq!(run(5), run(5));
    }

    #[test]
    fn kinds_are_named_as_in_a_mission() {
        for k in DongleKind::ALL {
            assert_eq!(DongleKind::from_name(k.name()), Some(k));
        }
        assert_eq!(DongleKind::from_name("3.0"), None);
    }
}
