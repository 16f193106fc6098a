//! crazyflie-link's `ConnectionTrait` over the simulated radio, so that the unmodified
//! crazyflie-lib connects to a virtual Crazyflie with
//! `Crazyflie::connect_from_link(Connection::new(Box::new(sim)), cache)`.
//!
//! `recv_packet` is cancel-safe (a tokio mpsc receive behind a tokio mutex), and returns an
//! error only once the link is down for good, as crazyflie-lib's dispatcher expects.

use std::sync::Arc;

use async_trait::async_trait;
use crazyflie_link::{
    ConnectionStatus, ConnectionTrait, Error, Packet as LinkPacket, RadioLinkStatistics,
};
use tokio::sync::{Mutex, mpsc, watch};

use super::world::{Handed, RawLink, Shared, close_raw, send_raw};
use crate::crtp::Packet;

/// A connection to one virtual Crazyflie.
pub struct SimConnection {
    shared: Arc<Shared>,
    slot: usize,
    id: u64,
    rx: Mutex<mpsc::UnboundedReceiver<Packet>>,
    status: watch::Receiver<ConnectionStatus>,
    counters: std::sync::Mutex<(u64, u64)>,
    /// Where the statistics' measurement window starts, and the last complete window's
    /// statistics.
    window: std::sync::Mutex<(Window, Option<RadioLinkStatistics>)>,
}

/// Counters at the start of a statistics window.
#[derive(Debug, Clone, Copy)]
struct Window {
    at: tokio::time::Instant,
    sent: u64,
    received: u64,
    attempts: u64,
    acks: u64,
}

/// How long a sender waits before it tries a full uplink again.
const FULL_RETRY: std::time::Duration = std::time::Duration::from_millis(1);

/// Statistics windows are at least this long, s (crazyflie-link measures about a second).
const WINDOW_S: f64 = 1.0;

impl SimConnection {
    /// Wraps a raw link.
    pub fn new(link: RawLink) -> Self {
        let (shared, slot, id) = link.parts();
        let RawLink { rx, status, .. } = link;
        let (attempts, acks) = radio_counters(&shared, slot);
        SimConnection {
            shared,
            slot,
            id,
            rx: Mutex::new(rx),
            status,
            counters: std::sync::Mutex::new((0, 0)),
            window: std::sync::Mutex::new((
                Window {
                    at: tokio::time::Instant::now(),
                    sent: 0,
                    received: 0,
                    attempts,
                    acks,
                },
                None,
            )),
        }
    }

    /// As a crazyflie-link connection.
    pub fn into_connection(self) -> crazyflie_link::Connection {
        crazyflie_link::Connection::new(Box::new(self))
    }

    fn down(&self) -> Option<String> {
        match &*self.status.borrow() {
            ConnectionStatus::Disconnected(why) => Some(why.clone()),
            _ => None,
        }
    }
}

/// Attempts and acknowledgements of the radio that `slot` is on (shared by its Crazyflies).
fn radio_counters(shared: &Shared, slot: usize) -> (u64, u64) {
    let mut st = shared.lock();
    let radio = st.slots[slot].addr.radio;
    let c = st.radio(radio).counters();
    (c.attempts, c.acks)
}

impl Drop for SimConnection {
    fn drop(&mut self) {
        close_raw(&self.shared, self.slot, self.id);
    }
}

#[async_trait]
impl ConnectionTrait for SimConnection {
    async fn wait_close(&self) -> String {
        let mut status = self.status.clone();
        loop {
            if let Some(why) = self.down() {
                return why;
            }
            if status.changed().await.is_err() {
                return self.down().unwrap_or_else(|| "simulator stopped".into());
            }
        }
    }

    async fn close(&self) {
        close_raw(&self.shared, self.slot, self.id);
    }

    async fn status(&self) -> ConnectionStatus {
        self.status.borrow().clone()
    }

    async fn wait_disconnect(&self) {
        self.wait_close().await;
    }

    async fn send_packet(&self, packet: LinkPacket) -> crazyflie_link::error::Result<()> {
        if self.down().is_some() {
            return Err(Error::Timeout);
        }
        // A payload the firmware cannot take (31 bytes on the app channel) is lost on the way,
        // as on a radio; an error here would end crazyflie-lib's uplink for good.
        let Ok(pkt) = Packet::new(packet.get_port(), packet.get_channel(), packet.get_data())
        else {
            return Ok(());
        };
        // A full uplink (packets that are not setpoints, waiting for a radio that does not
        // keep up) makes the sender wait for room, as the ground station's radio link does:
        // an error would end crazyflie-lib's uplink.
        loop {
            match send_raw(&self.shared, self.slot, self.id, &pkt) {
                Handed::Queued => break,
                Handed::Full => tokio::time::sleep(FULL_RETRY).await,
                Handed::Down => return Err(Error::Timeout),
            }
        }
        if let Ok(mut c) = self.counters.lock() {
            c.0 += 1;
        }
        Ok(())
    }

    async fn recv_packet(&self) -> crazyflie_link::error::Result<LinkPacket> {
        let mut rx = self.rx.lock().await;
        let mut status = self.status.clone();
        loop {
            tokio::select! {
                biased;
                p = rx.recv() => {
                    let p = p.ok_or(Error::Timeout)?;
                    if let Ok(mut c) = self.counters.lock() {
                        c.1 += 1;
                    }
                    return Ok(LinkPacket::new(p.port(), p.channel(), p.payload().to_vec()));
                }
                changed = status.changed() => {
                    if changed.is_err() || self.down().is_some() {
                        // Deliver what already arrived, then report the link down.
                        return match rx.try_recv() {
                            Ok(p) => Ok(LinkPacket::new(p.port(), p.channel(), p.payload().to_vec())),
                            Err(_) => Err(Error::Timeout),
                        };
                    }
                }
            }
        }
    }

    /// A snapshot refreshed once a window of at least [`WINDOW_S`] of tokio time is over, as
    /// crazyflie-link's: until the first window ends, the rates so far. The uplink and
    /// downlink rates are this connection's; quality, retries and the radio send rate are
    /// its radio's, which the Crazyflies on one dongle share (the simulated radio counts
    /// attempts per dongle).
    async fn link_statistics(&self) -> Option<RadioLinkStatistics> {
        let (sent, received) = self.counters.lock().map(|c| *c).unwrap_or_default();
        let (attempts, acks) = radio_counters(&self.shared, self.slot);
        let now = tokio::time::Instant::now();
        let mut guard = self.window.lock().ok()?;
        let (w, last) = &mut *guard;
        let dt = now.saturating_duration_since(w.at).as_secs_f64();
        if dt < WINDOW_S
            && let Some(last) = last
        {
            return Some(last.clone());
        }
        let (d_sent, d_received) = (
            sent.saturating_sub(w.sent),
            received.saturating_sub(w.received),
        );
        let (d_attempts, d_acks) = (
            attempts.saturating_sub(w.attempts),
            acks.saturating_sub(w.acks),
        );
        let rate = |n: u64| {
            if dt > 0.0 {
                (n as f64 / dt) as f32
            } else {
                0.0
            }
        };
        let stats = RadioLinkStatistics {
            link_quality: if d_attempts == 0 {
                1.0
            } else {
                d_acks as f32 / d_attempts as f32
            },
            uplink_rate: rate(d_sent),
            downlink_rate: rate(d_received),
            radio_send_rate: rate(d_attempts),
            avg_retries: if d_acks == 0 {
                0.0
            } else {
                d_attempts.saturating_sub(d_acks) as f32 / d_acks as f32
            },
            power_detector_rate: 0.0,
            rssi: Some(-40.0),
        };
        if dt >= WINDOW_S {
            *w = Window {
                at: now,
                sent,
                received,
                attempts,
                acks,
            };
            *last = Some(stats.clone());
        }
        Some(stats)
    }
}
