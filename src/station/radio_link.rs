//! The ground station's own link to a Crazyflie over a Crazyradio, in place of crazyflie-link
//! 0.5.1's: the same protocol on the air (safelink's counters, continuous polling with null
//! packets, a packet resent until acknowledged, the link down after `timeout` without an
//! acknowledgement), but an uplink that cannot grow: at most
//! [`cfbridge_sim::link::uplink::UPLINK_CAPACITY`] packets wait, and a new setpoint
//! replaces one still waiting ([`Uplink`]). crazyflie-link queues every packet without bound,
//! so on a loaded dongle each setpoint is flown later than the last and a landing command
//! waits behind them all.
//!
//! [`LinkProtocol`] is the protocol, pure (the time is passed in); [`RadioLink`] carries it
//! out on a dongle shared with the other links (crazyflie-link's `SharedCrazyradio`, whose
//! one thread takes the links' transactions in turn) as a crazyflie-link `ConnectionTrait`, so
//! that the unmodified crazyflie-lib connects through it. The simulated radio's host side
//! queues through the same [`Uplink`].

use std::sync::Arc;
use std::time::Duration;

use async_trait::async_trait;
use cfbridge_sim::link::uplink::{Uplink, UplinkError};
use crazyflie_lib::crazyflie_link::crazyradio::Channel;
use crazyflie_lib::crazyflie_link::{
    self, ConnectionStatus, ConnectionTrait, Packet, RadioLinkStatistics, SharedCrazyradio,
};
use tokio::sync::{Mutex, Notify, mpsc, watch};
use tokio::time::Instant;

/// crazyflie-link's safelink handshake: the Crazyflie echoes it and resets its counters.
pub const SAFELINK_HANDSHAKE: [u8; 3] = [0xFF, 0x05, 0x01];
/// Handshakes tried before the link goes on without safelink (crazyflie-link's 10).
pub const HANDSHAKE_TRIES: usize = 10;
/// The null packet a link sends when it has nothing: it polls the Crazyflie for its data.
pub const NULL_PACKET: [u8; 1] = [0xFF];
/// The link is down after this long without an acknowledgement (crazyflie-link's default).
pub const DEFAULT_TIMEOUT: Duration = Duration::from_secs(1);

/// One transaction's packet.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Outgoing {
    /// The bytes on the air (header first, safelink bits set).
    pub bytes: Vec<u8>,
    /// Whether it carries the station's data (not a null packet, not a resend).
    pub data: bool,
}

/// The link protocol of one Crazyflie, pure.
#[derive(Debug, Clone)]
pub struct LinkProtocol {
    safelink: bool,
    ack_filter: bool,
    up: u8,
    down: u8,
    resend: Option<Vec<u8>>,
    last_ack: Instant,
    timeout: Duration,
}

impl LinkProtocol {
    /// A link opened at `now`: with safelink when the handshake was echoed, acknowledgements
    /// without payload dropped when `ack_filter` (crazyflie-link's defaults: both).
    pub fn new(safelink: bool, ack_filter: bool, timeout: Duration, now: Instant) -> Self {
        LinkProtocol {
            safelink,
            ack_filter,
            up: 0,
            down: 0,
            resend: None,
            last_ack: now,
            timeout,
        }
    }

    /// Whether `answer` (the acknowledgement's payload) echoes the safelink handshake.
    pub fn echoes_handshake(acked: bool, answer: &[u8]) -> bool {
        acked && answer == SAFELINK_HANDSHAKE
    }

    /// The next transaction's packet: the unacknowledged one again, else the uplink's next,
    /// else a null packet.
    pub fn next<T>(&mut self, uplink: &mut Uplink<T>) -> Outgoing {
        let (mut bytes, data) = match self.resend.take() {
            Some(b) => (b, false),
            None => match uplink.pop() {
                Some((_, b)) if !b.is_empty() => (b, true),
                _ => (NULL_PACKET.to_vec(), false),
            },
        };
        if self.safelink {
            bytes[0] = (bytes[0] & 0xF3) | (self.up << 3) | (self.down << 2);
        }
        self.resend = Some(bytes.clone());
        Outgoing { bytes, data }
    }

    /// The answer to the packet [`LinkProtocol::next`] gave, at `now`: the packet for the
    /// station, if it carries one (safelink bits cleared).
    pub fn answer(&mut self, acked: bool, mut payload: Vec<u8>, now: Instant) -> Option<Vec<u8>> {
        if !acked {
            // Sent again at the next transaction.
            return None;
        }
        self.resend = None;
        self.last_ack = now;
        if self.safelink {
            self.up ^= 1;
            let fresh = payload
                .first()
                .is_some_and(|b| (b & 0x04) >> 2 == self.down);
            if !fresh {
                // A repeated acknowledgement: its payload was delivered already.
                return None;
            }
            self.down ^= 1;
            // A payload that is only the header's 0xF3 bits is empty.
            if payload[0] & 0xF3 == 0xF3 {
                return None;
            }
            payload[0] &= 0xF3;
            return Some(payload);
        }
        if !payload.is_empty() {
            return Some(payload);
        }
        (!self.ack_filter).then(|| NULL_PACKET.to_vec())
    }

    /// Whether the link is down at `now`: no acknowledgement for its timeout.
    pub fn timed_out(&self, now: Instant) -> bool {
        now.saturating_duration_since(self.last_ack) >= self.timeout
    }
}

/// Counts over a window of about a second, crazyflie-link's statistics.
#[derive(Debug, Clone)]
struct Stats {
    since: Instant,
    sent: u64,
    data: u64,
    acked: u64,
    received: u64,
    retries: u64,
    power: u64,
    rssi: (i64, u64),
    snapshot: RadioLinkStatistics,
}

impl Stats {
    fn new(now: Instant) -> Self {
        Stats {
            since: now,
            sent: 0,
            data: 0,
            acked: 0,
            received: 0,
            retries: 0,
            power: 0,
            rssi: (0, 0),
            snapshot: RadioLinkStatistics::default(),
        }
    }

    fn roll(&mut self, now: Instant) {
        let secs = now.saturating_duration_since(self.since).as_secs_f32();
        if secs < 1.0 {
            return;
        }
        let per_ack = |n: u64| {
            if self.acked > 0 {
                n as f32 / self.acked as f32
            } else {
                0.0
            }
        };
        self.snapshot = RadioLinkStatistics {
            link_quality: if self.sent > 0 {
                self.acked as f32 / self.sent as f32
            } else {
                1.0
            },
            uplink_rate: self.data as f32 / secs,
            downlink_rate: self.received as f32 / secs,
            radio_send_rate: self.sent as f32 / secs,
            avg_retries: per_ack(self.retries),
            power_detector_rate: per_ack(self.power),
            rssi: (self.rssi.1 > 0).then(|| self.rssi.0 as f32 / self.rssi.1 as f32),
        };
        *self = Stats {
            snapshot: std::mem::take(&mut self.snapshot),
            ..Stats::new(now)
        };
    }
}

/// What the link task and the connection share.
struct Shared {
    uplink: std::sync::Mutex<Uplink>,
    /// Woken whenever a packet leaves the uplink.
    room: Notify,
    stats: std::sync::Mutex<Stats>,
    closing: std::sync::atomic::AtomicBool,
}

/// A link to one Crazyflie on a shared Crazyradio.
pub struct RadioLink {
    shared: Arc<Shared>,
    downlink: Mutex<mpsc::UnboundedReceiver<Vec<u8>>>,
    status: watch::Receiver<ConnectionStatus>,
}

impl RadioLink {
    /// Opens the link to `address` on `channel` of `radio`: the safelink handshake, then the
    /// polling task.
    pub async fn open(
        mut radio: SharedCrazyradio,
        channel: u8,
        address: [u8; 5],
        timeout: Duration,
    ) -> Result<RadioLink, crazyflie_link::Error> {
        let channel = Channel::from_number(channel)?;
        let mut safelink = false;
        for _ in 0..HANDSHAKE_TRIES {
            let (ack, answer) = radio
                .send_packet_async(channel, address, SAFELINK_HANDSHAKE.to_vec())
                .await?;
            if LinkProtocol::echoes_handshake(ack.received, &answer) {
                safelink = true;
                break;
            }
        }
        let now = Instant::now();
        let shared = Arc::new(Shared {
            uplink: std::sync::Mutex::new(Uplink::default()),
            room: Notify::new(),
            stats: std::sync::Mutex::new(Stats::new(now)),
            closing: std::sync::atomic::AtomicBool::new(false),
        });
        let (down_tx, down_rx) = mpsc::unbounded_channel();
        let (status_tx, status) = watch::channel(ConnectionStatus::Connected);
        let protocol = LinkProtocol::new(safelink, true, timeout, now);
        let task = LinkTask {
            radio,
            channel,
            address,
            protocol,
            shared: shared.clone(),
            downlink: down_tx,
        };
        tokio::spawn(async move {
            // However the task ends (a panic in the radio layer included), the link says so.
            let mut ended = Ended {
                status: status_tx,
                shared: task.shared.clone(),
                why: None,
            };
            ended.why = Some(task.run().await);
        });
        Ok(RadioLink {
            shared,
            downlink: Mutex::new(down_rx),
            status,
        })
    }

    fn down(&self) -> Option<String> {
        match &*self.status.borrow() {
            ConnectionStatus::Disconnected(why) => Some(why.clone()),
            // The task is gone without a word: down all the same.
            _ if self.status.has_changed().is_err() => Some("Link task ended".into()),
            _ => None,
        }
    }
}

impl Drop for RadioLink {
    fn drop(&mut self) {
        self.shared
            .closing
            .store(true, std::sync::atomic::Ordering::Relaxed);
    }
}

/// Marks the link down when its task ends, and wakes every sender waiting for room.
struct Ended {
    status: watch::Sender<ConnectionStatus>,
    shared: Arc<Shared>,
    why: Option<String>,
}

impl Drop for Ended {
    fn drop(&mut self) {
        let why = self.why.take().unwrap_or_else(|| "Link task ended".into());
        self.status
            .send_replace(ConnectionStatus::Disconnected(why));
        self.shared.room.notify_waiters();
    }
}

/// The task that makes one link's transactions.
struct LinkTask {
    radio: SharedCrazyradio,
    channel: Channel,
    address: [u8; 5],
    protocol: LinkProtocol,
    shared: Arc<Shared>,
    downlink: mpsc::UnboundedSender<Vec<u8>>,
}

impl LinkTask {
    /// Transactions until the link is down; why it is.
    async fn run(mut self) -> String {
        loop {
            if self
                .shared
                .closing
                .load(std::sync::atomic::Ordering::Relaxed)
            {
                return "Connection closed".into();
            }
            let out = {
                let mut up = self.shared.uplink.lock().unwrap_or_else(|e| e.into_inner());
                self.protocol.next(&mut up)
            };
            if out.data {
                self.shared.room.notify_waiters();
            }
            let answer = self
                .radio
                .send_packet_async(self.channel, self.address, out.bytes)
                .await;
            let (ack, payload) = match answer {
                Ok(a) => a,
                Err(e) => return format!("Connection error: {e:?}"),
            };
            let now = Instant::now();
            let delivered = self.protocol.answer(ack.received, payload, now);
            {
                let mut s = self.shared.stats.lock().unwrap_or_else(|e| e.into_inner());
                s.sent += 1;
                s.data += u64::from(out.data);
                if ack.received {
                    s.acked += 1;
                    s.retries += ack.retry as u64;
                    s.power += u64::from(ack.power_detector);
                    if let Some(r) = ack.rssi_dbm {
                        s.rssi = (s.rssi.0 + i64::from(r), s.rssi.1 + 1);
                    }
                }
                s.received += u64::from(delivered.is_some());
                s.roll(now);
            }
            if let Some(p) = delivered
                && self.downlink.send(p).is_err()
            {
                return "Connection closed".into();
            }
            if self.protocol.timed_out(now) {
                return "Connection timeout".into();
            }
        }
    }
}

#[async_trait]
impl ConnectionTrait for RadioLink {
    async fn wait_close(&self) -> String {
        self.wait_disconnect().await;
        self.down().unwrap_or_else(|| "Still connected!".into())
    }

    async fn close(&self) {
        self.shared
            .closing
            .store(true, std::sync::atomic::Ordering::Relaxed);
        self.wait_disconnect().await;
    }

    async fn status(&self) -> ConnectionStatus {
        self.status.borrow().clone()
    }

    async fn wait_disconnect(&self) {
        let mut status = self.status.clone();
        let _ = status
            .wait_for(|s| matches!(s, ConnectionStatus::Disconnected(_)))
            .await;
    }

    /// Queues `packet`; a full uplink (only packets that are not setpoints waiting, for a
    /// radio that does not keep up) makes the caller wait for room: an error would end
    /// crazyflie-lib's uplink for good. (While it waits, crazyflie-lib's own queue in front of
    /// this one holds what comes next, setpoints included: a full uplink needs 64 packets
    /// whose order matters waiting, parameter and TOC requests, which crazyflie-lib sends one
    /// at a time, so in flight it does not fill.)
    async fn send_packet(&self, packet: Packet) -> crazyflie_link::error::Result<()> {
        let mut bytes: Vec<u8> = packet.into();
        loop {
            if self.down().is_some() {
                return Err(crazyflie_link::Error::Timeout);
            }
            let room = self.shared.room.notified();
            let pushed = {
                let mut up = self.shared.uplink.lock().unwrap_or_else(|e| e.into_inner());
                up.push((), bytes)
            };
            match pushed {
                Ok(_) => return Ok(()),
                Err(UplinkError::Full { bytes: back, .. }) => {
                    bytes = back;
                    // Woken when a packet leaves, or looked at again in a while (the link may
                    // have gone down meanwhile).
                    let _ = tokio::time::timeout(Duration::from_millis(100), room).await;
                }
            }
        }
    }

    async fn recv_packet(&self) -> crazyflie_link::error::Result<Packet> {
        let mut rx = self.downlink.lock().await;
        match rx.recv().await {
            Some(bytes) => Ok(bytes.into()),
            None => Err(crazyflie_link::Error::Timeout),
        }
    }

    async fn link_statistics(&self) -> Option<RadioLinkStatistics> {
        let s = self.shared.stats.lock().unwrap_or_else(|e| e.into_inner());
        Some(s.snapshot.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cfbridge_sim::link::uplink::PacketKind;

    fn at(ms: u64) -> Instant {
        // Instants from one base: the protocol only compares them.
        static BASE: std::sync::OnceLock<Instant> = std::sync::OnceLock::new();
        *BASE.get_or_init(Instant::now) + Duration::from_millis(ms)
    }

    #[test]
    fn safelink_counters_go_in_the_header_and_flip_only_when_acknowledged() {
        let mut p = LinkProtocol::new(true, true, DEFAULT_TIMEOUT, at(0));
        let mut up = Uplink::<()>::default();
        up.push((), vec![0x70, 0x01, 0xAA]).unwrap();
        // Up 0, down 0: the header as given, safelink bits clear.
        let a = p.next(&mut up);
        assert_eq!(
            a,
            Outgoing {
                bytes: vec![0x70, 0x01, 0xAA],
                data: true
            }
        );
        // Lost: the same bytes again, not counted as data.
        assert_eq!(p.answer(false, vec![], at(1)), None);
        let b = p.next(&mut up);
        assert_eq!(
            b,
            Outgoing {
                bytes: vec![0x70, 0x01, 0xAA],
                data: false
            }
        );
        // Acknowledged with a log packet (port 5, channel 2: 0x52) carrying down bit 0.
        assert_eq!(p.answer(true, vec![0x52, 7], at(2)), Some(vec![0x52, 7]));
        // Up 1, down 1: a null packet now, 0xFF with bits 3 and 2 as the counters say.
        let c = p.next(&mut up);
        assert_eq!(
            c,
            Outgoing {
                bytes: vec![0xFF],
                data: false
            }
        );
        // The same log packet again (down bit still 0): a repeat, dropped.
        assert_eq!(p.answer(true, vec![0x52, 7], at(3)), None);
        // Up 0 again, down 1: 0xF7 = 0xFF with bit 3 clear.
        assert_eq!(p.next(&mut up).bytes, vec![0xF7]);
        // A fresh empty answer (0xF3 | down bit 1 = 0xF7): nothing for the station.
        assert_eq!(p.answer(true, vec![0xF7], at(4)), None);
        // A fresh packet with its safelink bits set arrives with them cleared.
        assert_eq!(p.next(&mut up).bytes, vec![0xFB]);
        assert_eq!(p.answer(true, vec![0x5A, 1], at(5)), Some(vec![0x52, 1]));
    }

    #[test]
    fn without_safelink_empty_acknowledgements_are_dropped_unless_the_filter_is_off() {
        let mut up = Uplink::<()>::default();
        let mut p = LinkProtocol::new(false, true, DEFAULT_TIMEOUT, at(0));
        assert_eq!(p.next(&mut up).bytes, NULL_PACKET.to_vec());
        assert_eq!(p.answer(true, vec![], at(1)), None);
        p.next(&mut up);
        assert_eq!(p.answer(true, vec![0x52, 1], at(2)), Some(vec![0x52, 1]));
        let mut p = LinkProtocol::new(false, false, DEFAULT_TIMEOUT, at(0));
        p.next(&mut up);
        assert_eq!(p.answer(true, vec![], at(1)), Some(NULL_PACKET.to_vec()));
    }

    #[test]
    fn the_link_times_out_only_after_its_timeout_without_an_acknowledgement() {
        let mut up = Uplink::<()>::default();
        let mut p = LinkProtocol::new(true, true, DEFAULT_TIMEOUT, at(0));
        for ms in [100, 500, 999] {
            p.next(&mut up);
            p.answer(false, vec![], at(ms));
            assert!(!p.timed_out(at(ms)));
        }
        p.next(&mut up);
        p.answer(true, vec![0xF3], at(1500));
        assert!(!p.timed_out(at(2499)));
        assert!(p.timed_out(at(2500)));
        assert!(LinkProtocol::echoes_handshake(true, &SAFELINK_HANDSHAKE));
        assert!(!LinkProtocol::echoes_handshake(false, &SAFELINK_HANDSHAKE));
        assert!(!LinkProtocol::echoes_handshake(true, &[0xFF]));
    }

    #[test]
    fn a_setpoint_waiting_behind_a_transaction_is_replaced_by_the_newest() {
        let mut up = Uplink::<()>::default();
        let mut p = LinkProtocol::new(true, true, DEFAULT_TIMEOUT, at(0));
        up.push((), vec![0x70, 0x01, 1]).unwrap();
        // Taken by the transaction under way: it cannot be replaced any more.
        let first = p.next(&mut up);
        up.push((), vec![0x70, 0x01, 2]).unwrap();
        up.push((), vec![0x70, 0x01, 3]).unwrap();
        assert_eq!(up.len(), 1);
        p.answer(true, vec![0xF3], at(1));
        let second = p.next(&mut up);
        assert_eq!((first.bytes[2], second.bytes[2]), (1, 3));
        assert_eq!(PacketKind::of(&second.bytes), PacketKind::Setpoint);
    }
}
