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

use super::world::{RawLink, Shared, close_raw, send_raw};
use crate::crtp::Packet;

/// A connection to one virtual Crazyflie.
pub struct SimConnection {
    shared: Arc<Shared>,
    slot: usize,
    id: u64,
    rx: Mutex<mpsc::UnboundedReceiver<Packet>>,
    status: watch::Receiver<ConnectionStatus>,
    counters: std::sync::Mutex<(u64, u64)>,
}

impl SimConnection {
    /// Wraps a raw link.
    pub fn new(link: RawLink) -> Self {
        let (shared, slot, id) = link.parts();
        let RawLink { rx, status, .. } = link;
        SimConnection {
            shared,
            slot,
            id,
            rx: Mutex::new(rx),
            status,
            counters: std::sync::Mutex::new((0, 0)),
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
        if !send_raw(&self.shared, self.slot, self.id, &pkt) {
            return Err(Error::Timeout);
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

    async fn link_statistics(&self) -> Option<RadioLinkStatistics> {
        let (sent, received) = self.counters.lock().map(|c| *c).unwrap_or_default();
        let (attempts, acks) = {
            let mut st = self.shared.lock();
            let radio = st.slots[self.slot].addr.radio;
            let c = st.radio(radio).counters();
            (c.attempts, c.acks)
        };
        Some(RadioLinkStatistics {
            link_quality: if attempts == 0 {
                1.0
            } else {
                acks as f32 / attempts as f32
            },
            uplink_rate: sent as f32,
            downlink_rate: received as f32,
            radio_send_rate: attempts as f32,
            avg_retries: if acks == 0 {
                0.0
            } else {
                (attempts - acks) as f32 / acks as f32
            },
            power_detector_rate: 0.0,
            rssi: Some(-40.0),
        })
    }
}
