//! Opening a link by URI: `radio://` through the station's own link
//! ([`super::radio_link`]) on crazyflie-link's shared Crazyradio, `sim://` to the
//! in-process simulator, `udp://` to a simulator in another process (cfbridge sim-server,
//! CrazySim). This is the only place that looks at the scheme: the rest of the ground station
//! sees a crazyflie-link `Connection`.

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use async_trait::async_trait;
use cfbridge_sim::link::{SimConnection, World};
use crazyflie_lib::crazyflie_link::{
    self, Connection, ConnectionStatus, ConnectionTrait, LinkContext, Packet, RadioLinkStatistics,
};
use tokio::net::UdpSocket;
use tokio::sync::watch;
use tokio::time::Instant;

use super::radio_link::{self, LinkProtocol, RadioLink, SAFELINK_HANDSHAKE};
use crate::uri::LinkUri;

/// Why a link could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// No Crazyradio (or the USB stack could not be used at all).
    #[error("{uri}: no Crazyradio found ({detail})")]
    NoRadio {
        /// The URI.
        uri: String,
        /// What the radio layer said.
        detail: String,
    },
    /// The radio link failed otherwise.
    #[error("{uri}: {detail}")]
    Radio {
        /// The URI.
        uri: String,
        /// What the radio layer said.
        detail: String,
    },
    /// A `sim://` URI with no simulator running in this process.
    #[error("{uri}: sim:// links need the simulator (cfbridge sim)")]
    NoSimulator {
        /// The URI.
        uri: String,
    },
    /// No virtual Crazyflie at the address.
    #[error("{uri}: {detail}")]
    Sim {
        /// The URI.
        uri: String,
        /// Why.
        detail: String,
    },
    /// The UDP socket could not be set up.
    #[error("{uri}: {source}")]
    Udp {
        /// The URI.
        uri: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

/// Opens links. Holds the simulator world when the process runs one, and the radio context
/// (opened on first use).
pub struct Transport {
    world: Option<World>,
    radio: tokio::sync::OnceCell<Arc<LinkContext>>,
}

impl Transport {
    /// A transport; `world` serves `sim://` URIs.
    pub fn new(world: Option<World>) -> Self {
        Transport {
            world,
            radio: tokio::sync::OnceCell::new(),
        }
    }

    /// The simulator world, if any.
    pub fn world(&self) -> Option<&World> {
        self.world.as_ref()
    }

    /// Opens the link `uri` names.
    pub async fn open(&self, uri: &LinkUri) -> Result<Connection, TransportError> {
        let text = uri.to_string();
        match uri {
            LinkUri::Sim(a) => {
                let world = self
                    .world
                    .as_ref()
                    .ok_or(TransportError::NoSimulator { uri: text.clone() })?;
                let raw = world.open(&a.to_sim()).map_err(|e| TransportError::Sim {
                    uri: text,
                    detail: e.to_string(),
                })?;
                Ok(SimConnection::new(raw).into_connection())
            }
            LinkUri::Udp { host, port } => {
                let conn = UdpConnection::open(host, *port)
                    .await
                    .map_err(|source| TransportError::Udp { uri: text, source })?;
                Ok(Connection::new(Box::new(conn)))
            }
            LinkUri::Radio(a) => {
                // Without a USB bus the radio layer would panic inside libusb's set-up.
                if cfg!(target_os = "linux") && !std::path::Path::new("/dev/bus/usb").exists() {
                    return Err(TransportError::NoRadio {
                        uri: text,
                        detail: "this machine has no USB bus (/dev/bus/usb is missing)".into(),
                    });
                }
                let ctx = self
                    .radio
                    .get_or_init(|| async { Arc::new(LinkContext::new()) })
                    .await
                    .clone();
                let (dongle, channel, address) = (a.dongle, a.channel, a.address);
                // Without a USB stack the radio layer panics instead of failing; keep that
                // panic in its task and report it as "no radio". The link is the station's
                // own (bounded, the newest setpoint wins), on crazyflie-link's shared dongle.
                let opened = tokio::spawn(async move {
                    let radio = ctx.get_radio(usize::from(dongle)).await?;
                    RadioLink::open(radio, channel, address, radio_link::DEFAULT_TIMEOUT).await
                })
                .await;
                match opened {
                    Ok(Ok(c)) => Ok(Connection::new(Box::new(c))),
                    Ok(Err(crazyflie_link::Error::CrazyradioError(e))) => {
                        Err(TransportError::NoRadio {
                            uri: text,
                            detail: e.to_string(),
                        })
                    }
                    Ok(Err(e)) => Err(TransportError::Radio {
                        uri: text,
                        detail: e.to_string(),
                    }),
                    Err(join) => Err(TransportError::NoRadio {
                        uri: text,
                        detail: format!("the USB stack failed: {join}"),
                    }),
                }
            }
        }
    }
}

/// The address every Crazyflie listens on besides its own, without acknowledging: the radio
/// model's (crazyflie2-nrf-firmware `esb.c`: logical address 1, 0xFFE7E7E7E7).
pub use cfbridge_sim::link::radio::BROADCAST_ADDRESS;

/// Packets for every Crazyflie of a flight at once, without acknowledgement: one send per
/// radio and channel the flight's links use (the emergency stop). Over a Crazyradio through
/// crazyflie-link's shared radio (the async no-ack send: the dongle's other links are not
/// stalled), in the simulator through its radio model. `udp://` has no broadcast (cflib's
/// UDP protocol is one peer per endpoint): there, what is broadcast elsewhere goes unicast
/// only.
pub struct Broadcast {
    radios: Vec<(crazyflie_link::SharedCrazyradio, u8)>,
    sims: Vec<(World, u8, u8)>,
}

impl Broadcast {
    /// Sends `packet` once on every radio and channel. Returns the sends that failed (a
    /// radio unplugged), with why.
    pub async fn send(&mut self, packet: &Packet) -> Vec<String> {
        let mut bytes = vec![packet.get_header()];
        bytes.extend_from_slice(packet.get_data());
        let mut failed = Vec::new();
        for (radio, channel) in &mut self.radios {
            let sent = match crazyflie_link::crazyradio::Channel::from_number(*channel) {
                Ok(c) => radio
                    .send_packet_no_ack_async(c, BROADCAST_ADDRESS, bytes.clone())
                    .await
                    .map_err(|e| e.to_string()),
                Err(e) => Err(e.to_string()),
            };
            if let Err(e) = sent {
                failed.push(format!("channel {channel}: {e}"));
            }
        }
        if let Ok(p) = cfbridge_sim::crtp::Packet::from_bytes(&bytes) {
            for (world, radio, channel) in &self.sims {
                world.broadcast(*radio, *channel, &p);
            }
        }
        failed
    }

    /// Radios and channels it sends on.
    pub fn len(&self) -> usize {
        self.radios.len() + self.sims.len()
    }

    /// Whether it sends nowhere (every link is `udp://`).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

impl Transport {
    /// A broadcast to the drones at `uris`: one sender per radio dongle and channel among
    /// them (the radios the links opened already).
    pub async fn broadcast<'u>(
        &self,
        uris: impl IntoIterator<Item = &'u LinkUri>,
    ) -> Result<Broadcast, TransportError> {
        let mut radios = std::collections::BTreeSet::new();
        let mut sims = std::collections::BTreeSet::new();
        for uri in uris {
            match uri {
                LinkUri::Radio(a) => radios.insert((a.dongle, a.channel)),
                LinkUri::Sim(a) => sims.insert((a.dongle, a.channel)),
                LinkUri::Udp { .. } => false,
            };
        }
        let mut b = Broadcast {
            radios: Vec::new(),
            sims: Vec::new(),
        };
        if let Some(world) = &self.world {
            b.sims = sims
                .into_iter()
                .map(|(r, c)| (world.clone(), r, c))
                .collect();
        }
        if radios.is_empty() {
            return Ok(b);
        }
        let ctx = self
            .radio
            .get_or_init(|| async { Arc::new(LinkContext::new()) })
            .await
            .clone();
        for (dongle, channel) in radios {
            let radio =
                ctx.get_radio(dongle as usize)
                    .await
                    .map_err(|e| TransportError::NoRadio {
                        uri: format!("radio://{dongle}"),
                        detail: e.to_string(),
                    })?;
            b.radios.push((radio, channel));
        }
        Ok(b)
    }
}

impl Transport {
    /// Whether the drone at `uri` answers now, cheaply: one packet, not a link. Over a
    /// Crazyradio, the safelink handshake, which must be echoed: crazyflie-link opens a link
    /// even when the handshake goes unanswered (10 tries), and then talks without safelink to
    /// a drone whose radio still runs it from the last link, which drops every other packet;
    /// so a link is only opened to a drone that answered (its counters then reset). In the
    /// simulator, whether the vehicle is in reach. `udp://` has no such packet: true (the
    /// link's own watchdog tells). (The nRF answers a handshake through its service packet
    /// and leaves the next one unechoed: crazyflie-link's first try after a probe goes
    /// unanswered, its second is echoed. A probe whose ack was lost reads as no answer, and
    /// is made again.)
    pub async fn answers(&self, uri: &LinkUri) -> bool {
        match uri {
            LinkUri::Sim(a) => self.world.as_ref().is_some_and(|w| w.in_reach(&a.to_sim())),
            LinkUri::Udp { .. } => true,
            LinkUri::Radio(a) => {
                let Some(ctx) = self.radio.get() else {
                    return false;
                };
                let Ok(mut radio) = ctx.get_radio(a.dongle as usize).await else {
                    return false;
                };
                let Ok(channel) = crazyflie_link::crazyradio::Channel::from_number(a.channel)
                else {
                    return false;
                };
                match radio
                    .send_packet_async(channel, a.address, SAFELINK_HANDSHAKE.to_vec())
                    .await
                {
                    Ok((ack, payload)) => LinkProtocol::echoes_handshake(ack.received, &payload),
                    Err(_) => false,
                }
            }
        }
    }
}

/// How long a UDP peer may stay silent while the station sends before the link is dead, s
/// (crazyflie-link's radio timeout: 1 s without an acknowledgement).
pub const UDP_TIMEOUT: Duration = Duration::from_secs(1);

/// cflib's UDP link from the ground side: one CRTP packet per datagram. UDP has no
/// acknowledgement, so the link is dead when the peer has sent nothing for [`UDP_TIMEOUT`]
/// while the station kept sending (a Crazyflie in flight streams its logs; an idle station
/// expects nothing and declares nothing).
struct UdpConnection {
    socket: UdpSocket,
    status: Arc<watch::Sender<ConnectionStatus>>,
    heard: Arc<std::sync::Mutex<Heard>>,
    watchdog: tokio::task::JoinHandle<()>,
}

/// When the link last sent and last received, and whether it sent since.
#[derive(Debug, Clone, Copy)]
struct Heard {
    rx: Instant,
    sent_since: Option<Instant>,
}

impl Heard {
    /// Why the link is dead at `now`, if it is: something sent more than `timeout` ago is
    /// still unanswered and nothing came since.
    fn dead(&self, now: Instant, timeout: Duration) -> bool {
        self.sent_since
            .is_some_and(|t| now.saturating_duration_since(t) > timeout)
            && now.saturating_duration_since(self.rx) > timeout
    }
}

impl Drop for UdpConnection {
    fn drop(&mut self) {
        self.watchdog.abort();
    }
}

impl UdpConnection {
    async fn open(host: &str, port: u16) -> std::io::Result<Self> {
        let peer: SocketAddr = tokio::net::lookup_host((host, port))
            .await?
            .next()
            .ok_or_else(|| std::io::Error::other(format!("{host} has no address")))?;
        let local: SocketAddr = if peer.is_ipv4() {
            "0.0.0.0:0".parse().expect("literal")
        } else {
            "[::]:0".parse().expect("literal")
        };
        let socket = UdpSocket::bind(local).await?;
        socket.connect(peer).await?;
        let status = Arc::new(watch::channel(ConnectionStatus::Connected).0);
        let heard = Arc::new(std::sync::Mutex::new(Heard {
            rx: Instant::now(),
            sent_since: None,
        }));
        let watchdog = tokio::spawn(watch_udp(status.clone(), heard.clone(), peer));
        Ok(UdpConnection {
            socket,
            status,
            heard,
            watchdog,
        })
    }
}

#[async_trait]
impl ConnectionTrait for UdpConnection {
    async fn wait_close(&self) -> String {
        let mut rx = self.status.subscribe();
        loop {
            if let ConnectionStatus::Disconnected(why) = &*rx.borrow() {
                return why.clone();
            }
            if rx.changed().await.is_err() {
                return "closed".into();
            }
        }
    }

    async fn close(&self) {
        let _ = self
            .status
            .send(ConnectionStatus::Disconnected("closed".into()));
    }

    async fn status(&self) -> ConnectionStatus {
        self.status.borrow().clone()
    }

    async fn wait_disconnect(&self) {
        self.wait_close().await;
    }

    async fn send_packet(&self, packet: Packet) -> crazyflie_link::error::Result<()> {
        if matches!(*self.status.borrow(), ConnectionStatus::Disconnected(_)) {
            return Err(crazyflie_link::Error::Timeout);
        }
        if let Ok(mut h) = self.heard.lock() {
            h.sent_since.get_or_insert_with(Instant::now);
        }
        let mut d = vec![packet.get_header()];
        d.extend_from_slice(packet.get_data());
        // A datagram the peer refuses (nobody listening yet) is a lost packet, as on a radio.
        let _ = self.socket.send(&d).await;
        Ok(())
    }

    async fn recv_packet(&self) -> crazyflie_link::error::Result<Packet> {
        let mut buf = [0u8; 64];
        let mut rx = self.status.subscribe();
        loop {
            tokio::select! {
                r = self.socket.recv(&mut buf) => {
                    match r {
                        Ok(n) if (1..=32).contains(&n) => {
                            if let Ok(mut h) = self.heard.lock() {
                                *h = Heard { rx: Instant::now(), sent_since: None };
                            }
                            return Ok(Packet::from(buf[..n].to_vec()));
                        }
                        // Empty or oversized datagrams, and refusals of earlier sends: ignore.
                        _ => continue,
                    }
                }
                _ = rx.changed() => return Err(crazyflie_link::Error::Timeout),
            }
        }
    }

    async fn link_statistics(&self) -> Option<RadioLinkStatistics> {
        None
    }
}

/// Declares the UDP link to `peer` dead when [`Heard::dead`] says so (checked every 100 ms;
/// not on a late wake-up, when what came meanwhile is still unread).
async fn watch_udp(
    status: Arc<watch::Sender<ConnectionStatus>>,
    heard: Arc<std::sync::Mutex<Heard>>,
    peer: SocketAddr,
) {
    let period = Duration::from_millis(100);
    let mut last = Instant::now();
    loop {
        tokio::time::sleep(period).await;
        if matches!(*status.borrow(), ConnectionStatus::Disconnected(_)) {
            return;
        }
        // Woken late (the station stalled): the datagrams that came meanwhile are still in
        // the socket, unread. Judge next time, once the reader has had its turn.
        let now = Instant::now();
        let late = now.saturating_duration_since(last) > 3 * period;
        last = now;
        if late {
            continue;
        }
        let dead = heard
            .lock()
            .map(|h| h.dead(now, UDP_TIMEOUT))
            .unwrap_or(false);
        if dead {
            let _ = status.send(ConnectionStatus::Disconnected(format!(
                "Connection timeout: nothing from {peer} for {:.1} s",
                UDP_TIMEOUT.as_secs_f64()
            )));
            return;
        }
    }
}

/// A link that two owners hold: crazyflie-lib (which takes its `Connection` by value) and the
/// ground station, which asks the same link for its statistics during the flight; it notes
/// when a packet last came up it ([`LastHeard`]).
struct SharedLink(Arc<Connection>, LastHeard);

/// The (port, channel) of the null packet crazyflie-link delivers for an empty
/// acknowledgement (the link port, 15, channel 3: header 0xF3 or 0xFF).
const NULL_PACKET: (u8, u8) = (15, 3);

/// When a shared link last delivered a packet: a connect that keeps hearing its Crazyflie
/// (a cold TOC download, one round trip per entry) is still making progress.
#[derive(Debug, Clone)]
pub struct LastHeard(Arc<std::sync::Mutex<Option<Instant>>>);

impl LastHeard {
    fn new() -> LastHeard {
        LastHeard(Arc::new(std::sync::Mutex::new(None)))
    }

    fn heard(&self) {
        *self.0.lock().unwrap_or_else(|p| p.into_inner()) = Some(Instant::now());
    }

    /// When the link last delivered a packet (None: never).
    pub fn at(&self) -> Option<Instant> {
        *self.0.lock().unwrap_or_else(|p| p.into_inner())
    }
}

#[async_trait]
impl ConnectionTrait for SharedLink {
    async fn wait_close(&self) -> String {
        self.0.wait_close().await
    }

    async fn close(&self) {
        self.0.close().await
    }

    async fn status(&self) -> ConnectionStatus {
        self.0.status().await
    }

    async fn wait_disconnect(&self) {
        self.0.wait_disconnect().await
    }

    async fn send_packet(&self, packet: Packet) -> crazyflie_link::error::Result<()> {
        self.0.send_packet(packet).await
    }

    async fn recv_packet(&self) -> crazyflie_link::error::Result<Packet> {
        let p = self.0.recv_packet().await;
        // An empty acknowledgement's null packet is the radio chip answering, not the
        // firmware: a hung STM32 behind an acknowledging nRF51 sends them.
        if p.as_ref()
            .is_ok_and(|p| (p.get_port(), p.get_channel()) != NULL_PACKET)
        {
            self.1.heard();
        }
        p
    }

    async fn link_statistics(&self) -> Option<RadioLinkStatistics> {
        self.0.link_statistics().await
    }
}

/// `link` for crazyflie-lib, a handle on the same link for its statistics, and when it last
/// delivered a packet.
pub fn share(link: Connection) -> (Connection, Arc<Connection>, LastHeard) {
    let shared = Arc::new(link);
    let heard = LastHeard::new();
    (
        Connection::new(Box::new(SharedLink(shared.clone(), heard.clone()))),
        shared,
        heard,
    )
}

#[cfg(test)]
mod udp_tests {
    use super::*;

    #[test]
    fn a_udp_link_is_dead_only_when_what_it_sent_goes_unanswered() {
        let t0 = Instant::now();
        let s = |ms| t0 + Duration::from_millis(ms);
        let quiet = Heard {
            rx: t0,
            sent_since: None,
        };
        assert!(!quiet.dead(s(5000), UDP_TIMEOUT), "idle: nothing expected");
        let sending = Heard {
            rx: t0,
            sent_since: Some(s(100)),
        };
        assert!(!sending.dead(s(1000), UDP_TIMEOUT));
        assert!(sending.dead(s(1200), UDP_TIMEOUT));
        let answered_late = Heard {
            rx: s(1150),
            sent_since: Some(s(100)),
        };
        assert!(!answered_late.dead(s(1200), UDP_TIMEOUT));
    }
}
