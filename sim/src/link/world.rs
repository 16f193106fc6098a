//! The simulated world: every virtual Crazyflie stepped on one 1 kHz clock, with the packets
//! between them and the ground carried by the radio model. The clock is tokio's: real time in a
//! normal runtime, virtual time under a paused clock (`start_paused`), where a 30 s flight takes
//! milliseconds. One task steps the world; it stops when the last [`World`] handle is dropped.

use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use crazyflie_link::ConnectionStatus;
use tokio::sync::{mpsc, watch};
use tokio::time::Instant;

use super::radio::{Radio, RadioCounters, RadioModel};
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
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WorldConfig {
    /// The radio model of every virtual radio.
    pub radio: RadioModel,
    /// Seed of the radios' losses.
    pub seed: u64,
}

struct LinkEnd {
    id: u64,
    tx: mpsc::UnboundedSender<Packet>,
    status: watch::Sender<ConnectionStatus>,
    last_ack_us: u64,
}

pub(crate) struct Slot {
    pub(crate) addr: SimAddress,
    vehicle: Vehicle,
    link: Option<LinkEnd>,
    cut: bool,
    /// Packets sent while the link was cut, in order, for the link they were sent on:
    /// crazyflie-link resends the packet at the head of its queue until it is acknowledged
    /// (and everything behind it waits), so a cut delays them; it drops nothing until the
    /// link times out.
    held: std::collections::VecDeque<(u64, Vec<u8>)>,
}

#[derive(PartialEq, Eq, PartialOrd, Ord)]
struct Pending {
    at_us: u64,
    seq: u64,
    slot: usize,
    link: u64,
    bytes: Vec<u8>,
}

pub(crate) struct State {
    t0: Instant,
    tick: u64,
    pub(crate) slots: Vec<Slot>,
    radios: HashMap<u8, Radio>,
    config: WorldConfig,
    uplink: BinaryHeap<Reverse<Pending>>,
    downlink: BinaryHeap<Reverse<Pending>>,
    seq: u64,
    next_link: u64,
    shutdown: bool,
    outgoing: Vec<Packet>,
}

impl State {
    fn now_us(&self) -> u64 {
        Instant::now().duration_since(self.t0).as_micros() as u64
    }

    pub(crate) fn radio(&mut self, id: u8) -> &mut Radio {
        let (model, seed) = (self.config.radio, self.config.seed);
        self.radios
            .entry(id)
            .or_insert_with(|| Radio::new(model, seed.wrapping_add(id as u64)))
    }

    /// Queues `bytes` from the station to the vehicle in `slot` over link `id`, arriving at
    /// `at_us`.
    fn send_up(&mut self, at_us: u64, slot: usize, id: u64, bytes: Vec<u8>) {
        self.seq += 1;
        let seq = self.seq;
        self.uplink.push(Reverse(Pending {
            at_us,
            seq,
            slot,
            link: id,
            bytes,
        }));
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
                        v.receive(&pkt);
                    }
                }
            }
            for k in 0..self.slots.len() {
                if self.slots[k].link.is_some() && !self.slots[k].cut {
                    self.slots[k].vehicle.link_alive();
                }
                self.slots[k].vehicle.step();
                let mut out = std::mem::take(&mut self.outgoing);
                self.slots[k].vehicle.drain(&mut out);
                let (radio_id, cut) = (self.slots[k].addr.radio, self.slots[k].cut);
                let link = self.slots[k].link.as_ref().map(|l| l.id);
                for pkt in out.drain(..) {
                    let Some(link) = link else { continue };
                    if let Some(at) = self.radio(radio_id).transmit(t_us, !cut) {
                        self.seq += 1;
                        self.downlink.push(Reverse(Pending {
                            at_us: at,
                            seq: self.seq,
                            slot: k,
                            link,
                            bytes: pkt.to_bytes(),
                        }));
                    }
                }
                self.outgoing = out;
            }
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
                l.last_ack_us = p.at_us;
                let _ = l.tx.send(pkt);
            }
        }
        // A cut link times out as crazyflie-link's does.
        for s in &mut self.slots {
            if s.cut
                && let Some(l) = &s.link
                && now_us.saturating_sub(l.last_ack_us) > LINK_TIMEOUT.as_micros() as u64
            {
                let _ = l.status.send(ConnectionStatus::Disconnected(
                    "Connection timeout".to_string(),
                ));
                s.link = None;
                s.held.clear();
            }
        }
    }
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
    /// Sends a packet to the vehicle over the radio model; false once the link is down.
    pub fn send(&self, pkt: &Packet) -> bool {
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

fn send_on(shared: &Shared, slot: usize, id: u64, pkt: &Packet) -> bool {
    let mut st = shared.lock();
    let (radio, cut, live) = {
        let s = &st.slots[slot];
        (
            s.addr.radio,
            s.cut,
            s.link.as_ref().is_some_and(|l| l.id == id),
        )
    };
    if !live || st.shutdown {
        return false;
    }
    let now = st.now_us();
    if cut {
        // The radio spends its retries on it; the packet waits at the head of the queue.
        let _ = st.radio(radio).transmit(now, false);
        st.slots[slot].held.push_back((id, pkt.to_bytes()));
        return true;
    }
    if let Some(at) = st.radio(radio).transmit(now, true) {
        st.send_up(at, slot, id, pkt.to_bytes());
    }
    true
}

fn close_link(shared: &Shared, slot: usize, id: u64, why: &str) {
    let mut st = shared.lock();
    let s = &mut st.slots[slot];
    if s.link.as_ref().is_some_and(|l| l.id == id)
        && let Some(l) = s.link.take()
    {
        let _ = l
            .status
            .send(ConnectionStatus::Disconnected(why.to_string()));
    }
}

pub(crate) fn send_raw(shared: &Shared, slot: usize, id: u64, pkt: &Packet) -> bool {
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
                radios: HashMap::new(),
                config,
                uplink: BinaryHeap::new(),
                downlink: BinaryHeap::new(),
                seq: 0,
                next_link: 1,
                shutdown: false,
                outgoing: Vec::new(),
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
            held: Default::default(),
        });
        Ok(())
    }

    /// Opens a link to the vehicle at `addr` (closing any link it had). A link opened while
    /// the vehicle is cut off ([`World::cut`]) carries nothing and times out after a second.
    pub fn open(&self, addr: &SimAddress) -> Result<RawLink, WorldError> {
        let mut st = self.shared.lock();
        let slot = st.find(addr).ok_or(WorldError::NoVehicle(*addr))?;
        let id = st.next_link;
        st.next_link += 1;
        let (tx, rx) = mpsc::unbounded_channel();
        let (status_tx, status) = watch::channel(ConnectionStatus::Connected);
        let now = st.now_us();
        if let Some(old) = st.slots[slot].link.replace(LinkEnd {
            id,
            tx,
            status: status_tx,
            last_ack_us: now,
        }) {
            let _ = old.status.send(ConnectionStatus::Disconnected(
                "replaced by a new link".into(),
            ));
        }
        // A cut link stays cut: the new link opens (crazyflie-link opens without waiting for
        // an acknowledgement) and times out like any other while the drone is out of reach.
        st.slots[slot].held.clear();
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
            .is_some_and(|k| !st.slots[k].cut && !st.shutdown)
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
        let at = st.radio(radio).broadcast(now);
        let mut got = 0;
        for k in 0..st.slots.len() {
            let s = &st.slots[k];
            if s.addr.radio != radio || s.addr.channel != channel || s.cut {
                continue;
            }
            if st.radio(radio).delivered() {
                st.send_up(at, k, BROADCAST_LINK, pkt.to_bytes());
                got += 1;
            }
        }
        got
    }

    /// Cuts (or restores) the radio link to `addr`: nothing gets through while cut (what
    /// the station sends waits, as in crazyflie-link's queue, and goes out in order when the
    /// link is restored), and an open link reports "Connection timeout" after a second.
    pub fn cut(&self, addr: &SimAddress, cut: bool) -> Result<(), WorldError> {
        let mut st = self.shared.lock();
        let slot = st.find(addr).ok_or(WorldError::NoVehicle(*addr))?;
        st.slots[slot].cut = cut;
        if !cut {
            let now = st.now_us();
            let radio = st.slots[slot].addr.radio;
            let live = st.slots[slot].link.as_ref().map(|l| l.id);
            let held = std::mem::take(&mut st.slots[slot].held);
            for (id, bytes) in held.into_iter().filter(|(id, _)| Some(*id) == live) {
                // Never dropped: crazyflie-link resends it until it is acknowledged.
                let at = st.radio(radio).transmit(now, true).unwrap_or(now);
                st.send_up(at, slot, id, bytes);
            }
        }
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
