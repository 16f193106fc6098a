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
//!
//! Where VRPN trusts its peers, this server does not: it connects back, and sends UDP, only
//! to the address the request or the TCP stream came from (a VRPN client advertises that
//! address anyway, `vrpn_getmyIP` of its socket), not to a host a datagram names; a connect
//! back, a cookie exchange and every write have a deadline; at most [`MAX_CLIENTS`] are
//! served at once; a socket error is said and served through, never the end of the server.

use std::io;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::tcp::OwnedWriteHalf;
use tokio::net::{TcpListener, TcpStream, UdpSocket};
use tokio::sync::watch;
use tokio::time::timeout;

use super::vrpn::{self, Message, Names, PosQuat, Stamp, System, VrpnError};

/// The type a client pings a server's object with, and the answer.
pub const PING: &str = "vrpn_Base ping_message";
/// See [`PING`].
pub const PONG: &str = "vrpn_Base pong_message";
/// Our type ids.
const POS_QUAT_ID: i32 = 0;
const PONG_ID: i32 = 1;
/// Reports per UDP datagram: 88 bytes each within VRPN's 1472
/// (`vrpn_CONNECTION_UDP_BUFLEN`).
pub const PER_DATAGRAM: usize = 16;
/// Clients served at once (VRPN refuses beyond its endpoint table too).
pub const MAX_CLIENTS: usize = 64;
/// How long a connect back, or a client's cookie, may take.
const HANDSHAKE: Duration = Duration::from_secs(5);
/// How long one write to a client may take before it is dropped.
const WRITE: Duration = Duration::from_secs(1);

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

/// Serves `names`' bodies on `tcp` and `udp` (the same port, as VRPN has it) until the
/// frames' sender is dropped. Each client is served by its own task; a client that goes
/// away, or sends what is not VRPN, is dropped (and said with tracing), the others are not.
/// Errs only on a name no description can carry.
pub async fn serve(
    tcp: TcpListener,
    udp: UdpSocket,
    names: Vec<String>,
    frames: watch::Receiver<Frame>,
) -> io::Result<()> {
    for name in &names {
        vrpn::description(name).map_err(invalid)?;
    }
    let clients = Arc::new(AtomicUsize::new(0));
    let mut request = [0u8; 200];
    loop {
        tokio::select! {
            accepted = tcp.accept() => match accepted {
                Ok((stream, _)) => admit(stream, "tcp", &names, &frames, &clients),
                Err(e) => pause_on(e).await,
            },
            got = udp.recv_from(&mut request) => match got {
                Ok((n, from)) => match vrpn::read_lob_request(&request[..n]) {
                    // Back to where the request came from, whatever host it names.
                    Ok((_, port)) => {
                        let target = SocketAddr::new(from.ip().to_canonical(), port);
                        connect_back(target, &names, &frames, &clients);
                    }
                    Err(e) => tracing::warn!(%from, "{e}"),
                },
                Err(e) => pause_on(e).await,
            },
            _ = closed(frames.clone()) => return Ok(()),
        }
    }
}

/// Connects back to a lob request's client on a task of its own, within [`HANDSHAKE`].
fn connect_back(
    target: SocketAddr,
    names: &[String],
    frames: &watch::Receiver<Frame>,
    clients: &Arc<AtomicUsize>,
) {
    let (names, frames, clients) = (names.to_vec(), frames.clone(), clients.clone());
    tokio::spawn(async move {
        match timeout(HANDSHAKE, TcpStream::connect(target)).await {
            Ok(Ok(s)) => admit(s, "lob", &names, &frames, &clients),
            Ok(Err(e)) => tracing::warn!(%target, "VRPN: cannot connect back to a client: {e}"),
            Err(_) => tracing::warn!(%target, "VRPN: no answer connecting back to a client"),
        }
    });
}

/// A socket error of the listening sockets: said, and a short pause (out of descriptors,
/// the next accept would fail at once).
async fn pause_on(e: io::Error) {
    tracing::warn!("VRPN server: {e}");
    tokio::time::sleep(Duration::from_millis(100)).await;
}

/// Serves a new client on its own task, unless [`MAX_CLIENTS`] are served already.
fn admit(
    stream: TcpStream,
    mode: &'static str,
    names: &[String],
    frames: &watch::Receiver<Frame>,
    clients: &Arc<AtomicUsize>,
) {
    let peer = stream.peer_addr().ok();
    if clients.fetch_add(1, Ordering::SeqCst) >= MAX_CLIENTS {
        clients.fetch_sub(1, Ordering::SeqCst);
        tracing::warn!(
            ?peer,
            "VRPN: {MAX_CLIENTS} clients already, one more refused"
        );
        return;
    }
    let (names, frames, clients) = (names.to_vec(), frames.clone(), clients.clone());
    tokio::spawn(async move {
        if let Err(e) = client(stream, names, frames).await {
            tracing::info!(?peer, mode, "VRPN client gone: {e}");
        }
        clients.fetch_sub(1, Ordering::SeqCst);
    });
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
    let peer = stream.peer_addr()?.ip().to_canonical();
    let (mut rx, mut tx) = stream.into_split();
    write(&mut tx, &vrpn::cookie(0)).await?;
    let mut theirs = [0u8; vrpn::COOKIE_LEN];
    timeout(HANDSHAKE, rx.read_exact(&mut theirs))
        .await
        .map_err(|_| io::Error::new(io::ErrorKind::TimedOut, "no cookie"))??;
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
    write(&mut tx, &out).await?;
    let local = if peer.is_loopback() {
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
                        // To the TCP peer's address, whatever host it names (its own).
                        Some(System::Udp { port, .. }) => {
                            udp_to = Some(SocketAddr::new(peer, port));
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

/// One write to a client, within [`WRITE`] (a client that does not read is dropped).
async fn write(tx: &mut OwnedWriteHalf, bytes: &[u8]) -> io::Result<()> {
    timeout(WRITE, tx.write_all(bytes))
        .await
        .map_err(|_| io::Error::new(io::ErrorKind::TimedOut, "the client does not read"))?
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
    write(tx, &out).await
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
    let seen: Vec<(usize, &BodyPose)> = frame
        .bodies
        .iter()
        .enumerate()
        .filter_map(|(id, b)| b.as_ref().map(|b| (id, b)))
        .collect();
    let mut bytes = Vec::new();
    for group in seen.chunks(PER_DATAGRAM) {
        bytes.clear();
        for (id, b) in group {
            let r = PosQuat {
                sensor: 0,
                p: b.p,
                q: b.q,
            };
            let m = Message {
                time,
                sender: *id as i32,
                kind: POS_QUAT_ID,
                payload: &r.encode(),
            };
            vrpn::encode(&m, 0, &mut bytes).map_err(invalid)?;
        }
        match udp_to {
            Some(to) => {
                udp.send_to(&bytes, to).await?;
            }
            None => write(tx, &bytes).await?,
        }
    }
    Ok(())
}
