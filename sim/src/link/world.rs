//! The simulated world: every virtual Crazyflie stepped on one 1 kHz clock, with the packets
//! between them and the ground carried by the radio model ([`super::radio`]): every open link
//! polls its dongle in turn, each transaction carrying the head of the link's queue (or a null
//! packet) up and the head of the Crazyflie's transmit queue down. The clock is tokio's: real
//! time in a normal runtime, virtual time under a paused clock (`start_paused`), where a 30 s
//! flight takes milliseconds. One task steps the world; it stops when the last [`World`]
//! handle is dropped.

use std::cmp::Reverse;
use std::collections::{BTreeMap, BinaryHeap, VecDeque};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use crazyflie_link::ConnectionStatus;
use tokio::sync::{mpsc, watch};
use tokio::time::Instant;

use super::fault::{Effect, FaultPlan, Scheduled};
use super::radio::{DongleKind, Radio, RadioCounters, RadioModel, Setting, Transaction};
use super::truth::{Body, Truth};
use super::uplink::{UPLINK_CAPACITY, Uplink, UplinkError};
use crate::crtp::Packet;
use crate::physics::BodyState;
use crate::vehicle::{Vehicle, VehicleConfig};

/// After this long without an acknowledged packet the link layer gives up, as crazyflie-link
/// does ("Connection timeout").
pub const LINK_TIMEOUT: Duration = Duration::from_millis(1000);

/// The link id of broadcast packets (no link carries them).
const BROADCAST_LINK: u64 = u64::MAX;

/// Where a virtual Crazyflie listens: the same parts as a `radio://` URI.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct SimAddress {
    /// Which (virtual) radio dongle: drones on one radio share its packet budget.
    pub radio: u8,
    /// Radio channel.
    pub channel: u8,
    /// 5-byte address.
    pub address: [u8; 5],
}

impl std::fmt::Display for SimAddress {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "sim://{}/{}/2M/", self.radio, self.channel)?;
        for b in self.address {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

/// Why a world request failed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WorldError {
    /// Nothing listens at the address.
    #[error("no virtual Crazyflie at {0}")]
    NoVehicle(SimAddress),
    /// Two vehicles at one address.
    #[error("a virtual Crazyflie is already at {0}")]
    Taken(SimAddress),
}

/// How the world is built.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct WorldConfig {
    /// The radio model of every virtual dongle (its kind unless `kinds` names another).
    pub radio: RadioModel,
    /// Dongles of another kind than `radio.kind`, by index.
    pub kinds: BTreeMap<u8, DongleKind>,
    /// Seed of the radios' losses.
    pub seed: u64,
}

struct LinkEnd {
    id: u64,
    tx: mpsc::UnboundedSender<Packet>,
    status: watch::Sender<ConnectionStatus>,
    last_ack_us: u64,
    /// What the station sent and the radio has not yet carried, with when it was sent: the
    /// ground station's radio link's uplink (bounded, the newest setpoint replacing one still
    /// waiting; [`super::uplink`]). The head goes up with the link's next acknowledged
    /// transaction; an unacknowledged one leaves it at the head.
    queue: Uplink<u64>,
    /// What a full `queue` does with one more packet that is not a setpoint.
    overflow: Overflow,
    /// When crazyflie-link's link task last had its answer back, us: it takes the next packet
    /// of its queue then, and the transaction waits its turn on the dongle with it, so a packet
    /// sent later waits for the turn after.
    decided_us: u64,
    /// When its last transaction's answer is back on the host, us: its next transaction is
    /// not queued before.
    answered_us: u64,
}

pub(crate) struct Slot {
    pub(crate) addr: SimAddress,
    vehicle: Vehicle,
    link: Option<LinkEnd>,
    /// Cut by [`World::cut`].
    cut: bool,
    /// Stalls (faults) under way.
    stalls: u32,
    /// Dropped for good (a fault).
    dropped: bool,
    /// The packet the Crazyflie's radio chip holds for its next acknowledgement: the nRF51
    /// builds each acknowledgement as a packet arrives, and the STM32 hands it the next one
    /// after, so a packet leaves the transmit queue one transaction before it goes down.
    nrf: Option<Packet>,
}

impl Slot {
    /// Whether nothing gets through to it (cut, stalled or dropped).
    fn unreachable(&self) -> bool {
        self.cut || self.stalls > 0 || self.dropped
    }

    /// Ends its link (its status says `why`); what the radio chip held is thrown away, as the
    /// next link's safelink handshake does. Whether a link was open.
    fn end_link(&mut self, why: &str) -> bool {
        let Some(l) = self.link.take() else {
            return false;
        };
        let _ = l.status.send(ConnectionStatus::Disconnected(why.into()));
        self.nrf = None;
        true
    }
}

/// What a link whose uplink is full does with a packet that is not a setpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Overflow {
    /// Refuses it: the sender waits for room, as the ground station's radio link makes
    /// crazyflie-lib wait.
    Refuse,
    /// Drops the oldest packet for it: a server must not let a flood of datagrams queue.
    DropOldest,
}

/// What became of a packet handed to a link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Handed {
    /// Waiting for the radio (or it replaced a setpoint still waiting).
    Queued,
    /// Refused: the link's uplink is full of packets that are not setpoints; try again.
    Full,
    /// The link is down (or another replaced it).
    Down,
}

/// A broadcast handed to a dongle, waiting for its place in the dongle's command queue.
struct QueuedBroadcast {
    sent_us: u64,
    /// Link transactions still ahead of it (those the link tasks had queued when it came).
    ahead: usize,
    channel: u8,
    /// The vehicles that get it (each drawn when it was sent).
    to: Vec<usize>,
    bytes: Vec<u8>,
}

#[derive(PartialEq, Eq, PartialOrd, Ord)]
struct Pending {
    at_us: u64,
    seq: u64,
    slot: usize,
    link: u64,
    bytes: Vec<u8>,
}

impl Pending {
    /// A packet due at `at_us`, queued for the heap (earliest first).
    fn new(at_us: u64, seq: u64, slot: usize, link: u64, bytes: Vec<u8>) -> Reverse<Pending> {
        Reverse(Pending {
            at_us,
            seq,
            slot,
            link,
            bytes,
        })
    }
}

pub(crate) struct State {
    t0: Instant,
    tick: u64,
    pub(crate) slots: Vec<Slot>,
    radios: BTreeMap<u8, Radio>,
    /// The slots with an open link, by dongle, in the order they take turns (None: to be
    /// worked out again, a link having opened or closed).
    polling: Option<BTreeMap<u8, Vec<usize>>>,
    /// Broadcasts waiting for their dongle, by dongle.
    broadcasts: BTreeMap<u8, VecDeque<QueuedBroadcast>>,
    /// Faults still to happen.
    faults: FaultPlan,
    /// Every fault scheduled.
    scheduled: Vec<Scheduled>,
    /// When the first streaming setpoint reached a vehicle: the law phase's start, us.
    law_start_us: Option<u64>,
    config: WorldConfig,
    uplink: BinaryHeap<Reverse<Pending>>,
    downlink: BinaryHeap<Reverse<Pending>>,
    seq: u64,
    next_link: u64,
    shutdown: bool,
    /// The bodies' truth, when watched, and the geofence it is judged against.
    truth: Option<(Truth, Option<Fence>)>,
}

/// A geofence: lowest and highest corner, m.
pub type Fence = (nalgebra::Vector3<f64>, nalgebra::Vector3<f64>);

/// How often the truth is looked at, ms of world time.
const TRUTH_EVERY_MS: u64 = 10;

impl State {
    fn now_us(&self) -> u64 {
        Instant::now().duration_since(self.t0).as_micros() as u64
    }

    pub(crate) fn radio(&mut self, id: u8) -> &mut Radio {
        radio_of(&mut self.radios, &self.config, id)
    }

    fn find(&self, addr: &SimAddress) -> Option<usize> {
        self.slots.iter().position(|s| s.addr == *addr)
    }

    fn advance(&mut self, now_us: u64) {
        while (self.tick + 1) * 1000 <= now_us {
            self.tick += 1;
            let t_us = self.tick * 1000;
            while let Some(Reverse(p)) = self.uplink.peek() {
                if p.at_us > t_us {
                    break;
                }
                let Reverse(p) = self.uplink.pop().expect("peeked");
                if let Ok(pkt) = Packet::from_bytes(&p.bytes) {
                    let v = &mut self.slots[p.slot].vehicle;
                    if p.link == BROADCAST_LINK {
                        v.receive_broadcast(&pkt);
                    } else {
                        // A streaming setpoint (generic or roll-pitch-yaw-thrust, channel 0):
                        // the ground station's law phase has begun.
                        if matches!(pkt.port(), 3 | 7) && pkt.channel() == 0 {
                            self.law_start_us.get_or_insert(t_us);
                        }
                        v.receive(&pkt);
                    }
                }
            }
            self.faults_due(t_us);
            for s in &mut self.slots {
                s.vehicle.step();
            }
            self.watch_truth();
            self.transactions(t_us);
        }
        while let Some(Reverse(p)) = self.downlink.peek() {
            if p.at_us > now_us {
                break;
            }
            let Reverse(p) = self.downlink.pop().expect("peeked");
            if let Some(l) = &mut self.slots[p.slot].link
                && l.id == p.link
                && let Ok(pkt) = Packet::from_bytes(&p.bytes)
            {
                let _ = l.tx.send(pkt);
            }
        }
        // A link without an acknowledgement for its timeout is given up, as crazyflie-link's.
        for s in &mut self.slots {
            if s.link.as_ref().is_some_and(|l| {
                now_us.saturating_sub(l.last_ack_us) > LINK_TIMEOUT.as_micros() as u64
            }) && s.end_link("Connection timeout")
            {
                self.polling = None;
            }
        }
    }

    /// The bodies looked at, every [`TRUTH_EVERY_MS`], when the truth is watched.
    fn watch_truth(&mut self) {
        let Some((truth, fence)) = &mut self.truth else {
            return;
        };
        if !self.tick.is_multiple_of(TRUTH_EVERY_MS) {
            return;
        }
        let bodies: Vec<Body> = (self.slots.iter())
            .map(|s| Body {
                p: s.vehicle.body().p,
                v: s.vehicle.body().v,
                motors_on: s.vehicle.motors_on(),
            })
            .collect();
        truth.observe(self.tick as f64 / 1000.0, &bodies, *fence);
    }

    /// The faults due by `t_us`, carried out.
    fn faults_due(&mut self, t_us: u64) {
        let Some(start) = self.law_start_us else {
            return;
        };
        if self.faults.is_empty() {
            return;
        }
        let law_s = t_us.saturating_sub(start) as f64 / 1e6;
        for effect in self.faults.due(law_s) {
            let (Effect::Drop(a)
            | Effect::Stall(a, _)
            | Effect::Reboot(a)
            | Effect::Sag(a)
            | Effect::Dropout(a, _)) = effect;
            let Some(k) = self.find(&a) else { continue };
            let slot = &mut self.slots[k];
            match effect {
                Effect::Drop(_) => slot.dropped = true,
                Effect::Stall(_, true) => slot.stalls += 1,
                Effect::Stall(_, false) => slot.stalls = slot.stalls.saturating_sub(1),
                Effect::Reboot(_) => slot.vehicle.firmware_mut().restart(),
                Effect::Sag(_) => slot.vehicle.firmware_mut().sag_battery(),
                Effect::Dropout(_, d_s) => slot.vehicle.lose_fix(d_s),
            }
        }
    }

    /// Every dongle's transactions that start by `t_us`: the links on it in turn, one
    /// transaction each, and the broadcasts in their places, until the dongle is busy past
    /// `t_us`.
    fn transactions(&mut self, t_us: u64) {
        let polling = self.polling.take().unwrap_or_else(|| {
            let mut by: BTreeMap<u8, Vec<usize>> = BTreeMap::new();
            for (k, s) in self.slots.iter().enumerate() {
                if s.link.is_some() {
                    by.entry(s.addr.radio).or_default().push(k);
                }
            }
            by
        });
        let mut dongles: Vec<u8> = polling.keys().copied().collect();
        dongles.extend(self.broadcasts.keys().filter(|d| !polling.contains_key(d)));
        for dongle in dongles {
            let on = polling.get(&dongle).map_or(&[][..], |v| v.as_slice());
            self.dongle(dongle, on, t_us);
        }
        self.polling = Some(polling);
    }

    /// Dongle `dongle`'s transactions that start by `t_us`, its links `on` taking turns.
    fn dongle(&mut self, dongle: u8, on: &[usize], t_us: u64) {
        let radio = radio_of(&mut self.radios, &self.config, dongle);
        // A dongle that was idle (no link open) starts at this tick, not when it last worked:
        // it saves no time for later.
        radio.idle_until(t_us.saturating_sub(1000));
        let mut waiting = self.broadcasts.remove(&dongle).unwrap_or_default();
        if on.is_empty() {
            // No link task has anything queued ahead of them any more.
            for b in waiting.iter_mut() {
                b.ahead = 0;
            }
        }
        loop {
            if on.is_empty()
                && let Some(b) = waiting.front()
            {
                radio.idle_until(b.sent_us);
            }
            let start = radio.free_us();
            if start > t_us {
                break;
            }
            if waiting
                .front()
                .is_some_and(|b| b.sent_us <= start && b.ahead == 0)
            {
                let b = waiting.pop_front().expect("looked at");
                let at = radio.broadcast(b.channel);
                for k in b.to {
                    self.seq += 1;
                    let p = Pending::new(at, self.seq, k, BROADCAST_LINK, b.bytes.clone());
                    self.uplink.push(p);
                }
                continue;
            }
            if on.is_empty() {
                break;
            }
            // The next link whose task has its last answer back (with extra latency a task
            // waits for it before it queues its next transaction); none: the dongle waits.
            let Some(k) = (0..on.len())
                .map(|_| on[radio.next_turn(on.len())])
                .find(|&k| {
                    self.slots[k]
                        .link
                        .as_ref()
                        .is_some_and(|l| l.answered_us <= start)
                })
            else {
                let soonest = on
                    .iter()
                    .filter_map(|&k| self.slots[k].link.as_ref().map(|l| l.answered_us))
                    .min()
                    .unwrap_or(t_us + 1);
                radio.idle_until(soonest.max(start + 1));
                continue;
            };
            for b in waiting.iter_mut().filter(|b| b.sent_us <= start) {
                b.ahead = b.ahead.saturating_sub(1);
            }
            let slot = &self.slots[k];
            let setting = Setting {
                channel: slot.addr.channel,
                address: slot.addr.address,
                ack: true,
            };
            let done = radio.transact(setting, !slot.unreachable());
            let latency = radio.model().latency_us;
            let queues = (&mut self.seq, &mut self.uplink, &mut self.downlink);
            exchange(&mut self.slots[k], k, done, latency, queues);
        }
        if !waiting.is_empty() {
            self.broadcasts.insert(dongle, waiting);
        }
    }
}

/// The world's packet queues: the sequence counter (ties in time keep their order), the
/// packets on their way up and down.
type Queues<'a> = (
    &'a mut u64,
    &'a mut BinaryHeap<Reverse<Pending>>,
    &'a mut BinaryHeap<Reverse<Pending>>,
);

/// What transaction `done` to `slot` (slot `k`) carried: when acknowledged, the head of its
/// link's queue up (if the link's task had taken it) and what the radio chip held down
/// (`latency` later on the host), the chip then handed the next packet of the firmware's
/// transmit queue.
fn exchange(slot: &mut Slot, k: usize, done: Transaction, latency: u64, queues: Queues<'_>) {
    let (seq, uplink, downlink) = queues;
    let Some(link) = slot.link.as_mut() else {
        return;
    };
    link.answered_us = done.done_us;
    if !done.acked {
        // The same packet goes again at its next turn: nothing new is taken.
        return;
    }
    let decided = std::mem::replace(&mut link.decided_us, done.done_us);
    link.last_ack_us = done.done_us;
    slot.vehicle.link_alive();
    if link.queue.front().is_some_and(|(sent, _)| *sent <= decided) {
        let (_, bytes) = link.queue.pop().expect("looked at");
        *seq += 1;
        uplink.push(Pending::new(done.done_us, *seq, k, link.id, bytes));
    }
    if let Some(pkt) = std::mem::replace(&mut slot.nrf, slot.vehicle.pop_tx()) {
        *seq += 1;
        downlink.push(Pending::new(
            done.done_us + latency,
            *seq,
            k,
            link.id,
            pkt.to_bytes(),
        ));
    }
}

/// Dongle `id` of `radios`, opened with its model if it was not yet.
fn radio_of<'a>(
    radios: &'a mut BTreeMap<u8, Radio>,
    config: &WorldConfig,
    id: u8,
) -> &'a mut Radio {
    radios.entry(id).or_insert_with(|| {
        let model = RadioModel {
            kind: config.kinds.get(&id).copied().unwrap_or(config.radio.kind),
            ..config.radio
        };
        Radio::new(model, config.seed.wrapping_add(id as u64))
    })
}

pub(crate) struct Shared {
    state: Mutex<State>,
}

impl Shared {
    pub(crate) fn lock(&self) -> MutexGuard<'_, State> {
        // A panic while holding the lock cannot leave the world half-stepped in a way that
        // matters more than the panic itself: keep serving.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }
}

struct Stopper(Arc<Shared>);

impl Drop for Stopper {
    fn drop(&mut self) {
        self.0.lock().shutdown = true;
    }
}

/// A handle on the simulated world. Cloning shares the world; dropping the last handle stops it
/// (open links then report "Connection timeout").
#[derive(Clone)]
pub struct World {
    shared: Arc<Shared>,
    _stop: Arc<Stopper>,
}

/// A raw packet link to one vehicle: what the UDP endpoint and [`super::SimConnection`] use.
pub struct RawLink {
    shared: Arc<Shared>,
    slot: usize,
    id: u64,
    /// Packets from the vehicle.
    pub rx: mpsc::UnboundedReceiver<Packet>,
    /// The link's status.
    pub status: watch::Receiver<ConnectionStatus>,
}

impl RawLink {
    /// Hands a packet to the link, for the radio model to carry to the vehicle.
    pub fn send(&self, pkt: &Packet) -> Handed {
        send_on(&self.shared, self.slot, self.id, pkt)
    }

    /// Closes the link.
    pub fn close(&self) {
        close_link(&self.shared, self.slot, self.id, "closed");
    }

    /// The radio's counters (all links on the vehicle's radio).
    pub fn counters(&self) -> RadioCounters {
        let mut st = self.shared.lock();
        let radio = st.slots[self.slot].addr.radio;
        st.radio(radio).counters()
    }

    pub(crate) fn parts(&self) -> (Arc<Shared>, usize, u64) {
        (self.shared.clone(), self.slot, self.id)
    }
}

fn send_on(shared: &Shared, slot: usize, id: u64, pkt: &Packet) -> Handed {
    let mut st = shared.lock();
    if st.shutdown {
        return Handed::Down;
    }
    let now = st.now_us();
    let dongle = st.slots[slot].addr.radio;
    let latency = st.radio(dongle).model().latency_us;
    let Some(l) = st.slots[slot].link.as_mut().filter(|l| l.id == id) else {
        return Handed::Down;
    };
    // Queued: it goes up at the link's next acknowledged turn on the dongle (a cut link
    // leaves it waiting until the link times out). A loaded host hands it to the dongle's
    // queue `latency_us` later. The head is the link task's already once it was there when
    // the task last decided: a setpoint there is not replaced any more. One that is takes the
    // waiting one's place in the queue (and its time there): a setpoint that had to wait its
    // own latency again would never go up at a tick rate near the latency.
    let (waiting, decided) = (l.queue.len(), l.decided_us);
    let taken = |&at: &u64| waiting == 1 && at <= decided;
    match l
        .queue
        .push_with(now + latency, pkt.to_bytes(), |at| !taken(at))
    {
        Ok(_) => Handed::Queued,
        Err(UplinkError::Full { bytes, .. }) if l.overflow == Overflow::DropOldest => {
            l.queue.pop();
            // Room now, for anything.
            let _ = l.queue.push_with(now + latency, bytes, |at| !taken(at));
            Handed::Queued
        }
        Err(_) => Handed::Full,
    }
}

fn close_link(shared: &Shared, slot: usize, id: u64, why: &str) {
    let mut st = shared.lock();
    let s = &mut st.slots[slot];
    if s.link.as_ref().is_some_and(|l| l.id == id) && s.end_link(why) {
        st.polling = None;
    }
}

pub(crate) fn send_raw(shared: &Shared, slot: usize, id: u64, pkt: &Packet) -> Handed {
    send_on(shared, slot, id, pkt)
}

pub(crate) fn close_raw(shared: &Shared, slot: usize, id: u64) {
    close_link(shared, slot, id, "closed");
}

impl World {
    /// Starts a world with no vehicles; must be called inside a tokio runtime (time enabled).
    pub fn new(config: WorldConfig) -> World {
        let shared = Arc::new(Shared {
            state: Mutex::new(State {
                t0: Instant::now(),
                tick: 0,
                slots: Vec::new(),
                radios: BTreeMap::new(),
                polling: None,
                broadcasts: BTreeMap::new(),
                faults: FaultPlan::default(),
                scheduled: Vec::new(),
                law_start_us: None,
                config,
                uplink: BinaryHeap::new(),
                downlink: BinaryHeap::new(),
                seq: 0,
                next_link: 1,
                shutdown: false,
                truth: None,
            }),
        });
        tokio::spawn(run(shared.clone()));
        World {
            _stop: Arc::new(Stopper(shared.clone())),
            shared,
        }
    }

    /// Adds a vehicle at `addr`; it boots at the world's current time.
    pub fn add(&self, addr: SimAddress, config: VehicleConfig) -> Result<(), WorldError> {
        let mut st = self.shared.lock();
        if st.find(&addr).is_some() {
            return Err(WorldError::Taken(addr));
        }
        st.slots.push(Slot {
            addr,
            vehicle: Vehicle::new(config),
            link: None,
            cut: false,
            stalls: 0,
            dropped: false,
            nrf: None,
        });
        Ok(())
    }

    /// Opens a link to the vehicle at `addr` (closing any link it had). A link opened while
    /// the vehicle is cut off ([`World::cut`]) carries nothing and times out after a second.
    /// Its uplink holds [`UPLINK_CAPACITY`] packets; a full one refuses what is not a setpoint
    /// ([`Handed::Full`]).
    pub fn open(&self, addr: &SimAddress) -> Result<RawLink, WorldError> {
        self.open_with(addr, UPLINK_CAPACITY, Overflow::Refuse)
    }

    /// Opens a link as [`World::open`] does, whose queue holds at most `limit` packets (a
    /// packet beyond drops the oldest): for a server that must not let a flood of datagrams
    /// queue without bound.
    pub fn open_bounded(&self, addr: &SimAddress, limit: usize) -> Result<RawLink, WorldError> {
        self.open_with(addr, limit, Overflow::DropOldest)
    }

    fn open_with(
        &self,
        addr: &SimAddress,
        limit: usize,
        overflow: Overflow,
    ) -> Result<RawLink, WorldError> {
        let mut st = self.shared.lock();
        let slot = st.find(addr).ok_or(WorldError::NoVehicle(*addr))?;
        let id = st.next_link;
        st.next_link += 1;
        let (tx, rx) = mpsc::unbounded_channel();
        let (status_tx, status) = watch::channel(ConnectionStatus::Connected);
        let now = st.now_us();
        // What the radio chip held for the old link is thrown away by the new one's safelink
        // handshake (crazyflie-link drops every answer until its echo comes back).
        st.slots[slot].nrf = None;
        if let Some(old) = st.slots[slot].link.replace(LinkEnd {
            id,
            tx,
            status: status_tx,
            last_ack_us: now,
            queue: Uplink::new(limit),
            overflow,
            decided_us: now,
            answered_us: now,
        }) {
            let _ = old.status.send(ConnectionStatus::Disconnected(
                "replaced by a new link".into(),
            ));
        }
        // A cut link stays cut: the new link opens (crazyflie-link opens without waiting for
        // an acknowledgement) and times out like any other while the drone is out of reach.
        st.polling = None;
        Ok(RawLink {
            shared: self.shared.clone(),
            slot,
            id,
            rx,
            status,
        })
    }

    /// Whether the vehicle at `addr` is there and in reach (not cut): what a probe packet,
    /// acknowledged or not, tells.
    pub fn in_reach(&self, addr: &SimAddress) -> bool {
        let st = self.shared.lock();
        st.find(addr)
            .is_some_and(|k| !st.slots[k].unreachable() && !st.shutdown)
    }

    /// Broadcasts `pkt` from radio `radio` on `channel`, as to the Crazyflies' broadcast
    /// address: no acknowledgement, no retry, no reply; every vehicle on that radio and
    /// channel that is in reach (not cut) gets it, each lost on its own with the radio's
    /// loss, whether or not a link to it is open. Returns how many got it.
    pub fn broadcast(&self, radio: u8, channel: u8, pkt: &Packet) -> usize {
        let mut st = self.shared.lock();
        if st.shutdown {
            return 0;
        }
        let now = st.now_us();
        let latency = st.radio(radio).model().latency_us;
        let mut to = Vec::new();
        let mut polling = 0;
        for k in 0..st.slots.len() {
            let s = &st.slots[k];
            if s.addr.radio != radio {
                continue;
            }
            polling += usize::from(s.link.is_some());
            if s.addr.channel != channel || s.unreachable() {
                continue;
            }
            if st.radio(radio).delivered() {
                to.push(k);
            }
        }
        let got = to.len();
        // It joins the dongle's command queue behind what every other link task has queued.
        st.broadcasts
            .entry(radio)
            .or_default()
            .push_back(QueuedBroadcast {
                sent_us: now + latency,
                ahead: polling.saturating_sub(1),
                channel,
                to,
                bytes: pkt.to_bytes(),
            });
        got
    }

    /// Cuts (or restores) the radio link to `addr`: no transaction to it is acknowledged
    /// while cut (each costs the dongle its retries; what the station sends waits in the
    /// link's queue, as in crazyflie-link's, and goes out in order when the link is restored),
    /// and an open link reports "Connection timeout" after a second.
    pub fn cut(&self, addr: &SimAddress, cut: bool) -> Result<(), WorldError> {
        let mut st = self.shared.lock();
        let slot = st.find(addr).ok_or(WorldError::NoVehicle(*addr))?;
        st.slots[slot].cut = cut;
        Ok(())
    }

    /// Runs `f` on the vehicle at `addr` (its true state, its firmware).
    pub fn with<T>(
        &self,
        addr: &SimAddress,
        f: impl FnOnce(&Vehicle) -> T,
    ) -> Result<T, WorldError> {
        let st = self.shared.lock();
        let slot = st.find(addr).ok_or(WorldError::NoVehicle(*addr))?;
        Ok(f(&st.slots[slot].vehicle))
    }

    /// Runs `f` on the vehicle at `addr`, mutably (a test's configuration or fault).
    pub fn with_mut<T>(
        &self,
        addr: &SimAddress,
        f: impl FnOnce(&mut Vehicle) -> T,
    ) -> Result<T, WorldError> {
        let mut st = self.shared.lock();
        let slot = st.find(addr).ok_or(WorldError::NoVehicle(*addr))?;
        Ok(f(&mut st.slots[slot].vehicle))
    }

    /// The true body state of the vehicle at `addr`.
    pub fn body(&self, addr: &SimAddress) -> Result<BodyState, WorldError> {
        self.with(addr, |v| *v.body())
    }

    /// The addresses of every vehicle, in the order they were added.
    pub fn addresses(&self) -> Vec<SimAddress> {
        self.shared.lock().slots.iter().map(|s| s.addr).collect()
    }

    /// Faults to happen, in seconds of the law phase (which begins, for the world, when the
    /// first streaming setpoint reaches a vehicle); added to any scheduled before.
    pub fn schedule(&self, faults: &[Scheduled]) {
        let mut st = self.shared.lock();
        let mut all: Vec<Scheduled> = st.scheduled.clone();
        all.extend_from_slice(faults);
        st.faults = FaultPlan::new(&all);
        st.scheduled = all;
    }

    /// Fault effects scheduled that have not happened yet (a stall's start and its end count
    /// one each).
    pub fn faults_left(&self) -> usize {
        self.shared.lock().faults.len()
    }

    /// Watches the bodies' truth from now on (the closest pair, the geofence `fence`, falls,
    /// the end), in the order of [`World::addresses`].
    pub fn watch_truth(&self, fence: Option<Fence>) {
        self.shared.lock().truth = Some((Truth::default(), fence));
    }

    /// The truth so far, if it is watched.
    pub fn truth(&self) -> Option<Truth> {
        self.shared.lock().truth.as_ref().map(|(t, _)| t.clone())
    }

    /// Seconds since the law phase began, as the world saw it (None before).
    pub fn law_time(&self) -> Option<f64> {
        let st = self.shared.lock();
        st.law_start_us
            .map(|s| (st.tick * 1000).saturating_sub(s) as f64 / 1e6)
    }

    /// When the law phase began, s of world time (as [`super::Truth`] counts it).
    pub fn law_start_s(&self) -> Option<f64> {
        self.shared.lock().law_start_us.map(|s| s as f64 / 1e6)
    }

    /// Packets waiting in the queue of the link open to `addr` (0 with none open).
    pub fn queued(&self, addr: &SimAddress) -> Result<usize, WorldError> {
        let st = self.shared.lock();
        let slot = st.find(addr).ok_or(WorldError::NoVehicle(*addr))?;
        Ok(st.slots[slot].link.as_ref().map_or(0, |l| l.queue.len()))
    }

    /// World time, ms.
    pub fn now_ms(&self) -> u64 {
        self.shared.lock().tick
    }
}

async fn run(shared: Arc<Shared>) {
    loop {
        let next = {
            let st = shared.lock();
            if st.shutdown {
                break;
            }
            st.t0 + Duration::from_millis(st.tick + 1)
        };
        tokio::time::sleep_until(next).await;
        let mut st = shared.lock();
        let now = st.now_us();
        // A bug in a virtual Crazyflie must not leave every link "connected" to a world that
        // no longer moves: report it on every link and stop.
        let stepped = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| st.advance(now)));
        if stepped.is_err() {
            drop(st);
            stop_links(&shared, "simulator fault: a virtual Crazyflie panicked");
            return;
        }
    }
    stop_links(&shared, "simulator stopped");
}

fn stop_links(shared: &Shared, why: &str) {
    let mut st = shared.lock();
    st.shutdown = true;
    for s in &mut st.slots {
        if let Some(l) = s.link.take() {
            let _ = l.status.send(ConnectionStatus::Disconnected(why.into()));
        }
    }
}

/// Address `E7E7E7E7<last>` on dongle 0, channel 80 (tests).
#[cfg(test)]
pub(crate) fn test_address(last: u8) -> SimAddress {
    SimAddress {
        radio: 0,
        channel: 80,
        address: [0xE7, 0xE7, 0xE7, 0xE7, last],
    }
}

#[cfg(test)]
mod tests {
    use super::test_address as at;
    use super::*;
    use crate::vehicle::Model;

    fn world(n: u8) -> World {
        let w = World::new(WorldConfig::default());
        for k in 1..=n {
            let config = VehicleConfig {
                model: Model::PointMass,
                ..VehicleConfig::default()
            };
            w.add(at(k), config).unwrap();
        }
        w
    }

    async fn ms(n: u64) {
        tokio::time::sleep(Duration::from_millis(n)).await;
    }

    #[tokio::test(start_paused = true)]
    async fn a_link_out_of_reach_holds_one_setpoint_the_newest_and_refuses_a_flood() {
        let w = world(1);
        let link = w.open(&at(1)).unwrap();
        ms(10).await;
        w.cut(&at(1), true).unwrap();
        // A velocity-world setpoint numbered k, 100 of them: one waits, the newest.
        let setpoint = |k: u8| Packet::new(7, 0, &[1, k]).unwrap();
        for k in 0..100 {
            assert_eq!(link.send(&setpoint(k)), Handed::Queued);
        }
        // The one the link task had taken before the cut, and the newest.
        assert!(w.queued(&at(1)).unwrap() <= 2);
        // Parameter reads fill it; then it refuses them, and still takes a setpoint.
        let read = |k: u8| Packet::new(2, 1, &[k, 0]).unwrap();
        let mut taken = 0;
        while link.send(&read(taken as u8)) == Handed::Queued {
            taken += 1;
            assert!(taken <= UPLINK_CAPACITY, "bounded");
        }
        assert_eq!(w.queued(&at(1)).unwrap(), UPLINK_CAPACITY);
        assert_eq!(link.send(&setpoint(200)), Handed::Queued);
        assert_eq!(w.queued(&at(1)).unwrap(), UPLINK_CAPACITY);
        // Back in reach: the newest setpoint arrives last, after the reads.
        w.cut(&at(1), false).unwrap();
        ms(200).await;
        assert_eq!(w.queued(&at(1)).unwrap(), 0);
    }

    #[tokio::test(start_paused = true)]
    async fn a_dongle_first_used_late_does_not_make_up_for_its_idle_time() {
        let w = world(1);
        ms(5000).await;
        let link = w.open(&at(1)).unwrap();
        ms(10).await;
        let made = link.counters().attempts;
        assert!((8..=12).contains(&made), "about one a ms: {made}");
    }

    #[tokio::test(start_paused = true)]
    async fn links_take_turns_and_a_broadcast_waits_behind_the_queued_ones() {
        let w = world(3);
        let links: Vec<_> = (1..=3).map(|k| w.open(&at(k)).unwrap()).collect();
        ms(1000).await;
        // Three links, 1 ms a transaction: each had about a third.
        let total = links[0].counters().attempts;
        assert!((990..=1010).contains(&total), "{total}");
        let heard = |k: u8| w.with(&at(k), |v| v.firmware().broadcasts()).unwrap();
        let estop_keepalive = Packet::new(9, 1, &[0x04]).unwrap();
        assert_eq!(w.broadcast(0, 80, &estop_keepalive), 3);
        // The transaction under way and the two other links' go first.
        ms(2).await;
        assert_eq!(heard(1), 0, "not before the queued transactions");
        ms(4).await;
        assert_eq!((heard(1), heard(2), heard(3)), (1, 1, 1));
        assert_eq!(links[0].counters().broadcasts, 1);
    }

    #[tokio::test(start_paused = true)]
    async fn a_packet_goes_down_one_turn_after_it_left_the_transmit_queue() {
        let w = world(1);
        let mut link = w.open(&at(1)).unwrap();
        ms(100).await;
        while link.rx.try_recv().is_ok() {}
        // The link service's echo: the answer is queued by the firmware when the packet
        // arrives, handed to the radio chip at the next transaction, carried by the one after.
        let echo = Packet::new(15, 0, &[1, 2, 3]).unwrap();
        assert_eq!(link.send(&echo), Handed::Queued);
        let mut waited = 0;
        let back = loop {
            if let Ok(p) = link.rx.try_recv() {
                break p;
            }
            ms(1).await;
            waited += 1;
            assert!(waited < 100, "no echo");
        };
        assert_eq!(back.payload(), &[1, 2, 3]);
        // Up with the second transaction (the first was decided before it was sent), the
        // answer into the radio chip with the third, down with the fourth: 1 ms each.
        assert_eq!(waited, 4);
    }

    #[tokio::test(start_paused = true)]
    async fn host_latency_delays_every_packet_but_not_the_dongle() {
        let w = World::new(WorldConfig {
            radio: RadioModel {
                latency_us: 10_000,
                ..RadioModel::default()
            },
            ..WorldConfig::default()
        });
        w.add(at(1), VehicleConfig::default()).unwrap();
        let mut link = w.open(&at(1)).unwrap();
        ms(1000).await;
        let made = link.counters().attempts;
        assert!((990..=1010).contains(&made), "the dongle as fast: {made}");
        while link.rx.try_recv().is_ok() {}
        let echo = Packet::new(15, 0, &[7]).unwrap();
        assert_eq!(link.send(&echo), Handed::Queued);
        let mut waited = 0;
        while link.rx.try_recv().is_err() {
            ms(1).await;
            waited += 1;
            assert!(waited < 100, "no echo");
        }
        assert!(
            (24..=26).contains(&waited),
            "10 ms each way and 4 transactions: {waited}"
        );
    }
}
