//! A VRPN server on tokio sockets, as Vicon Tracker and Motive serve their bodies: one
//! tracker sender per rigid body (its name), each frame a `vrpn_Tracker Pos_Quat` report
//! per body, by UDP to a client that gave its UDP port, else on its TCP stream.
//!
//! Clients reach it both ways VRPN has ([`super::vrpn`]): `tcp://host:port` connects to its
//! TCP port; `host:port` ("lob" mode) sends a UDP request to its port with a TCP port of its
//! own, which the server connects back to. Either way the cookies are swapped, the server
//! describes its senders and types, and answers each client ping
//! (`vrpn_Base ping_message`) with a pong, as a VRPN tracker server does. This is an edge
//! module: it owns sockets; what it serves comes in as [`Frame`]s on a watch channel.

use std::collections::BTreeMap;
use std::io;
use std::net::SocketAddr;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::tcp::OwnedWriteHalf;
use tokio::net::{TcpListener, TcpStream, UdpSocket};
use tokio::sync::watch;

use super::vrpn::{self, Message, Names, PosQuat, Stamp, System, VrpnError};

/// The type a client pings a server's object with, and the answer.
const PING: &str = "vrpn_Base ping_message";
const PONG: &str = "vrpn_Base pong_message";
/// Our type ids.
const POS_QUAT_ID: i32 = 0;
const PONG_ID: i32 = 1;
/// Reports per UDP datagram: 88 bytes each within VRPN's 1472.
const PER_DATAGRAM: usize = 16;

/// One body's pose in a frame.
#[derive(Debug, Clone, PartialEq)]
pub struct BodyPose {
    /// Position, m, in the served frame.
    pub p: [f64; 3],
    /// Orientation, x, y, z, w.
    pub q: [f64; 4],
}

/// What the server serves at one instant: the time stamped on the reports (s), and each
/// body's pose (by the index of its name; None: not seen in this frame, so not sent, as a
/// mocap system sends nothing for a body it lost).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Frame {
    /// Seconds, as the reports carry them.
    pub time: f64,
    /// Each body's pose, in the order of the server's names.
    pub bodies: Vec<Option<BodyPose>>,
}

/// Serves `names`' bodies on `tcp` and `udp` (the same port, as VRPN has it) until the frames'
/// sender is dropped. Each client is served by its own task; a client that goes away, or
/// sends what is not VRPN, is dropped (and said with tracing), the others are not.
pub async fn serve(
    tcp: TcpListener,
    udp: UdpSocket,
    names: Vec<String>,
    frames: watch::Receiver<Frame>,
) -> io::Result<()> {
    for name in &names {
        vrpn::description(name).map_err(invalid)?;
    }
    let mut request = [0u8; 200];
    loop {
        let (stream, mode) = tokio::select! {
            accepted = tcp.accept() => (accepted?.0, "tcp"),
            got = udp.recv_from(&mut request) => {
                let (n, from) = got?;
                match lob_target(&request[..n], from) {
                    Ok(target) => match TcpStream::connect(target).await {
                        Ok(s) => (s, "lob"),
                        Err(e) => {
                            tracing::warn!(%target, "VRPN: cannot connect back to a client: {e}");
                            continue;
                        }
                    },
                    Err(e) => {
                        tracing::warn!(%from, "{e}");
                        continue;
                    }
                }
            }
            _ = closed(frames.clone()) => return Ok(()),
        };
        let (names, frames) = (names.clone(), frames.clone());
        tokio::spawn(async move {
            let peer = stream.peer_addr().ok();
            if let Err(e) = client(stream, names, frames).await {
                tracing::info!(?peer, mode, "VRPN client gone: {e}");
            }
        });
    }
}

/// Where a lob request asks to be connected back to (its host, as VRPN does; the datagram's
/// source if the host is no address).
fn lob_target(datagram: &[u8], from: SocketAddr) -> Result<SocketAddr, VrpnError> {
    let (host, port) = vrpn::read_lob_request(datagram)?;
    let ip = host.parse().unwrap_or(from.ip());
    Ok(SocketAddr::new(ip, port))
}

async fn closed(mut frames: watch::Receiver<Frame>) {
    while frames.changed().await.is_ok() {}
}

fn invalid(e: VrpnError) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidData, e)
}

/// One client: the cookies, our descriptions, then its messages read (its UDP port, its
/// pings) while the frames go out.
async fn client(
    stream: TcpStream,
    names: Vec<String>,
    mut frames: watch::Receiver<Frame>,
) -> io::Result<()> {
    stream.set_nodelay(true)?;
    let peer = stream.peer_addr()?;
    let (mut rx, mut tx) = stream.into_split();
    tx.write_all(&vrpn::cookie(0)).await?;
    let mut theirs = [0u8; vrpn::COOKIE_LEN];
    rx.read_exact(&mut theirs).await?;
    vrpn::check_cookie(&theirs).map_err(invalid)?;
    let mut out = Vec::new();
    let now = Stamp::from_secs(frames.borrow().time);
    for (id, name) in names.iter().enumerate() {
        system(
            &mut out,
            now,
            vrpn::system::SENDER_DESCRIPTION,
            id as i32,
            name,
        )?;
    }
    system(
        &mut out,
        now,
        vrpn::system::TYPE_DESCRIPTION,
        POS_QUAT_ID,
        vrpn::POS_QUAT,
    )?;
    system(&mut out, now, vrpn::system::TYPE_DESCRIPTION, PONG_ID, PONG)?;
    tx.write_all(&out).await?;
    let local = if peer.ip().is_loopback() {
        "127.0.0.1:0"
    } else {
        "0.0.0.0:0"
    };
    let udp = UdpSocket::bind(local).await?;
    let mut udp_to: Option<SocketAddr> = None;
    let mut theirs = Names::default();
    let mut inbox: Vec<u8> = Vec::new();
    let mut chunk = [0u8; 4096];
    loop {
        tokio::select! {
            read = rx.read(&mut chunk) => {
                let n = read?;
                if n == 0 {
                    return Ok(());
                }
                inbox.extend_from_slice(&chunk[..n]);
                let mut at = 0;
                while let Some((m, took)) = vrpn::decode(&inbox[at..]).map_err(invalid)? {
                    match vrpn::read_system(&m).map_err(invalid)? {
                        Some(System::Udp { host, port }) => {
                            let ip = host.parse().unwrap_or(peer.ip());
                            udp_to = Some(SocketAddr::new(ip, port));
                        }
                        Some(System::Disconnect) => return Ok(()),
                        Some(s) => theirs.learn(&s),
                        None => {
                            if theirs.kind(m.kind) == Some(PING) {
                                pong(&mut tx, &names, theirs.sender(m.sender), m.time).await?;
                            }
                        }
                    }
                    at += took;
                }
                inbox.drain(..at);
            }
            changed = frames.changed() => {
                if changed.is_err() {
                    return Ok(());
                }
                let frame = frames.borrow_and_update().clone();
                send_frame(&frame, &mut tx, &udp, udp_to).await?;
            }
        }
    }
}

fn system(out: &mut Vec<u8>, time: Stamp, kind: i32, id: i32, name: &str) -> io::Result<()> {
    let payload = vrpn::description(name).map_err(invalid)?;
    let m = Message {
        time,
        sender: id,
        kind,
        payload: &payload,
    };
    vrpn::encode(&m, 0, out).map_err(invalid)
}

/// A pong from our sender of the pinged name, if we have one.
async fn pong(
    tx: &mut OwnedWriteHalf,
    names: &[String],
    pinged: Option<&str>,
    time: Stamp,
) -> io::Result<()> {
    let Some(id) = pinged.and_then(|n| names.iter().position(|m| m == n)) else {
        return Ok(());
    };
    let mut out = Vec::new();
    let m = Message {
        time,
        sender: id as i32,
        kind: PONG_ID,
        payload: &[],
    };
    vrpn::encode(&m, 0, &mut out).map_err(invalid)?;
    tx.write_all(&out).await
}

/// One report per body seen, by UDP in datagrams of [`PER_DATAGRAM`] when the client gave
/// its UDP port, else on the TCP stream.
async fn send_frame(
    frame: &Frame,
    tx: &mut OwnedWriteHalf,
    udp: &UdpSocket,
    udp_to: Option<SocketAddr>,
) -> io::Result<()> {
    let time = Stamp::from_secs(frame.time);
    let reports: Vec<(i32, [u8; vrpn::POS_QUAT_LEN])> = frame
        .bodies
        .iter()
        .enumerate()
        .filter_map(|(id, b)| {
            let b = b.as_ref()?;
            let r = PosQuat {
                sensor: 0,
                p: b.p,
                q: b.q,
            };
            Some((id as i32, r.encode()))
        })
        .collect();
    let mut by_sender: BTreeMap<usize, Vec<u8>> = BTreeMap::new();
    for (n, (id, payload)) in reports.iter().enumerate() {
        let m = Message {
            time,
            sender: *id,
            kind: POS_QUAT_ID,
            payload,
        };
        vrpn::encode(&m, 0, by_sender.entry(n / PER_DATAGRAM).or_default()).map_err(invalid)?;
    }
    for bytes in by_sender.values() {
        match udp_to {
            Some(to) => {
                udp.send_to(bytes, to).await?;
            }
            None => tx.write_all(bytes).await?,
        }
    }
    Ok(())
}
