//! The VRPN server (`cfbridge::mocap::vrpn_server`) read by two clients that are not ours:
//! libmotioncapture's VRPN backend (the Python `motioncapture` package, which links the
//! VRPN library itself), in both of VRPN's ways to connect (`host:port`, the UDP "lob"
//! request and the server connecting back; `tcp://host:port`); and, always, our own codec
//! over a raw TCP stream, byte by byte as VRPN frames them.
//!
//! The Python test runs when the Python named by `CFBRIDGE_PYTHON` (default `python3`) has
//! `motioncapture`; `.ci/run` installs it and sets `CFBRIDGE_REQUIRE_MOTIONCAPTURE=1`, which
//! makes a missing package a failure rather than a skip.

use std::net::SocketAddr;
use std::process::Command;
use std::time::Duration;

use cfbridge::mocap::vrpn::{self, PosQuat, System};
use cfbridge::mocap::vrpn_server::{BodyPose, Frame, serve};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream, UdpSocket};
use tokio::sync::watch;

// (Its sim-server helpers are for the other end-to-end tests.)
#[allow(dead_code)]
mod common;
use common::{python, python_has};

const NAMES: [&str; 3] = ["cf1", "cf2", "obstacle"];

/// Body `k`'s pose: every quaternion component distinct and non-zero (an order swapped
/// shows).
fn pose(k: usize) -> BodyPose {
    let q = [0.1 + 0.01 * k as f64, -0.2, 0.3, 0.9];
    let n = q.iter().map(|c| c * c).sum::<f64>().sqrt();
    BodyPose {
        p: [1.0 + k as f64, -0.5 * k as f64, 0.25 + 0.01 * k as f64],
        q: q.map(|c| c / n),
    }
}

/// A server of [`NAMES`] on an ephemeral port (UDP and TCP on the same one), fed 100
/// frames/s.
async fn start() -> (SocketAddr, watch::Sender<Frame>) {
    start_with(NAMES.iter().map(|s| s.to_string()).collect()).await
}

async fn start_with(names: Vec<String>) -> (SocketAddr, watch::Sender<Frame>) {
    let (udp, tcp) = loop {
        let udp = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let port = udp.local_addr().unwrap().port();
        if let Ok(tcp) = TcpListener::bind(("127.0.0.1", port)).await {
            break (udp, tcp);
        }
    };
    let addr = tcp.local_addr().unwrap();
    let (tx, rx) = watch::channel(Frame::default());
    let n = names.len();
    tokio::spawn(serve(tcp, udp, names, rx));
    let feed = tx.clone();
    tokio::spawn(async move {
        let mut t = 0.0;
        loop {
            let frame = Frame {
                time: 1000.0 + t,
                bodies: (0..n).map(|k| Some(pose(k))).collect(),
            };
            if feed.send(frame).is_err() {
                return;
            }
            t += 0.01;
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    });
    (addr, tx)
}

/// The cookies swapped on `s`.
async fn handshake(s: &mut TcpStream) {
    let mut theirs = [0u8; vrpn::COOKIE_LEN];
    s.read_exact(&mut theirs).await.unwrap();
    let (matched, _) = vrpn::check_cookie(&theirs).unwrap();
    assert_eq!(matched, vrpn::CookieMatch::Exact);
    s.write_all(&vrpn::cookie(0)).await.unwrap();
}

/// Reads VRPN messages from `s` until every body's report came: the names learnt and the
/// reports by name.
async fn read_reports(s: &mut TcpStream) -> Vec<(String, PosQuat)> {
    handshake(s).await;
    let mut names = vrpn::Names::default();
    let mut got: Vec<(String, PosQuat)> = Vec::new();
    let mut inbox = Vec::new();
    let mut chunk = [0u8; 4096];
    while got.len() < NAMES.len() {
        let n = s.read(&mut chunk).await.unwrap();
        assert!(n > 0, "the server hung up");
        inbox.extend_from_slice(&chunk[..n]);
        let mut at = 0;
        while let Some((m, took)) = vrpn::decode(&inbox[at..]).unwrap() {
            match vrpn::read_system(&m).unwrap() {
                Some(sys @ (System::Sender { .. } | System::Type { .. })) => names.learn(&sys),
                Some(other) => panic!("unexpected {other:?}"),
                None => {
                    assert_eq!(names.kind(m.kind), Some(vrpn::POS_QUAT));
                    let name = names.sender(m.sender).expect("described").to_string();
                    if !got.iter().any(|(n, _)| *n == name) {
                        got.push((name, PosQuat::decode(m.payload).unwrap()));
                    }
                }
            }
            at += took;
        }
        inbox.drain(..at);
    }
    got.sort_by(|a, b| a.0.cmp(&b.0));
    got
}

fn check(got: &[(String, PosQuat)]) {
    for (name, r) in got {
        let k = NAMES.iter().position(|n| n == name).expect("one of ours");
        let want = pose(k);
        assert_eq!((r.p, r.q), (want.p, want.q), "{name}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn our_codec_reads_every_body_over_tcp_and_after_a_lob_request() {
    let (addr, _keep) = start().await;
    // tcp://: straight to the server's port.
    let mut s = TcpStream::connect(addr).await.unwrap();
    check(
        &tokio::time::timeout(Duration::from_secs(10), read_reports(&mut s))
            .await
            .unwrap(),
    );
    // host:port: a UDP request with a TCP port of ours, and the server connects back.
    let back = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let port = back.local_addr().unwrap().port();
    let ask = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    ask.send_to(&vrpn::lob_request("127.0.0.1", port), addr)
        .await
        .unwrap();
    let (mut s, _) = tokio::time::timeout(Duration::from_secs(10), back.accept())
        .await
        .unwrap()
        .unwrap();
    check(
        &tokio::time::timeout(Duration::from_secs(10), read_reports(&mut s))
            .await
            .unwrap(),
    );
    // A request that is not VRPN's is said and dropped; the server serves on.
    ask.send_to(b"not a request", addr).await.unwrap();
    let mut s = TcpStream::connect(addr).await.unwrap();
    check(
        &tokio::time::timeout(Duration::from_secs(10), read_reports(&mut s))
            .await
            .unwrap(),
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_with_a_bad_cookie_is_dropped_and_the_others_are_served() {
    let (addr, _keep) = start().await;
    let mut bad = TcpStream::connect(addr).await.unwrap();
    let mut theirs = [0u8; vrpn::COOKIE_LEN];
    bad.read_exact(&mut theirs).await.unwrap();
    bad.write_all(b"HTTP/1.1 GET / nonsense..").await.unwrap();
    let mut rest = Vec::new();
    let n = tokio::time::timeout(Duration::from_secs(10), bad.read_to_end(&mut rest))
        .await
        .unwrap()
        .unwrap_or(0);
    assert!(n < 10_000, "hung up on, not served ({n} bytes)");
    let mut s = TcpStream::connect(addr).await.unwrap();
    check(
        &tokio::time::timeout(Duration::from_secs(10), read_reports(&mut s))
            .await
            .unwrap(),
    );
}

#[test]
fn libmotioncapture_reads_every_body_in_both_of_vrpns_ways() {
    let py = python();
    if !python_has(&py, "import motioncapture") {
        assert!(
            std::env::var("CFBRIDGE_REQUIRE_MOTIONCAPTURE").is_err(),
            "motioncapture is required (CFBRIDGE_REQUIRE_MOTIONCAPTURE is set) but {py} has none"
        );
        eprintln!("skipped: {py} has no motioncapture (pip install motioncapture)");
        return;
    }
    let rt = tokio::runtime::Runtime::new().unwrap();
    let (addr, _keep) = rt.block_on(start());
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/mocap/read.py");
    for host in [
        format!("127.0.0.1:{}", addr.port()),
        format!("tcp://{addr}"),
    ] {
        let out = Command::new(&py)
            .args([script, "vrpn", &host, "20"])
            .args(NAMES)
            .output()
            .expect("run python");
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "motioncapture over {host} failed ({:?}):\n{stdout}\n{}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        );
        let read: serde_json::Value = serde_json::from_str(stdout.trim()).expect("its JSON");
        for (k, name) in NAMES.iter().enumerate() {
            let body = &read["bodies"][name];
            let want = pose(k);
            for a in 0..3 {
                let p = body["p"][a].as_f64().unwrap();
                // libmotioncapture keeps positions as f32.
                assert!((p - want.p[a]).abs() < 1e-6, "{host} {name} p[{a}] {p}");
            }
            for a in 0..4 {
                let q = body["q"][a].as_f64().unwrap();
                assert!((q - want.q[a]).abs() < 1e-6, "{host} {name} q[{a}] {q}");
            }
        }
    }
}

/// Appends a message to `out`.
fn message(out: &mut Vec<u8>, sender: i32, kind: i32, payload: &[u8]) {
    let m = vrpn::Message {
        time: vrpn::Stamp::default(),
        sender,
        kind,
        payload,
    };
    vrpn::encode(&m, 0, out).unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reports_go_by_udp_to_a_client_that_gives_its_port_sixteen_to_a_datagram() {
    let names: Vec<String> = (1..=40).map(|k| format!("cf{k}")).collect();
    let (addr, _keep) = start_with(names.clone()).await;
    let mut s = TcpStream::connect(addr).await.unwrap();
    handshake(&mut s).await;
    let udp = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let port = udp.local_addr().unwrap().port();
    // The host it names is not where the server sends: the TCP peer's address is.
    let mut out = Vec::new();
    let host = vrpn::udp_description("10.255.255.1");
    message(
        &mut out,
        i32::from(port),
        vrpn::system::UDP_DESCRIPTION,
        &host,
    );
    s.write_all(&out).await.unwrap();
    let mut seen = std::collections::BTreeMap::new();
    let mut sizes = Vec::new();
    let mut buf = [0u8; 2048];
    while seen.len() < names.len() {
        let n = tokio::time::timeout(Duration::from_secs(10), udp.recv(&mut buf))
            .await
            .expect("a datagram")
            .unwrap();
        let all = vrpn::datagram(&buf[..n]).unwrap();
        assert!(
            n <= 1472 && all.len() <= 16,
            "{n} bytes, {} reports",
            all.len()
        );
        sizes.push(all.len());
        for m in all {
            seen.insert(m.sender, PosQuat::decode(m.payload).unwrap());
        }
    }
    assert!(sizes.contains(&16) && sizes.contains(&8), "{sizes:?}");
    for (id, r) in &seen {
        let want = pose(*id as usize);
        assert_eq!((r.p, r.q), (want.p, want.q), "sender {id}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_ping_of_a_body_gets_a_pong_from_that_body() {
    let (addr, _keep) = start().await;
    let mut s = TcpStream::connect(addr).await.unwrap();
    handshake(&mut s).await;
    let mut out = Vec::new();
    let sender = vrpn::description("cf2").unwrap();
    message(&mut out, 7, vrpn::system::SENDER_DESCRIPTION, &sender);
    let ping = vrpn::description(cfbridge::mocap::vrpn_server::PING).unwrap();
    message(&mut out, 3, vrpn::system::TYPE_DESCRIPTION, &ping);
    message(&mut out, 7, 3, &[]);
    s.write_all(&out).await.unwrap();
    let mut names = vrpn::Names::default();
    let mut inbox = Vec::new();
    let mut chunk = [0u8; 4096];
    let pong = tokio::time::timeout(Duration::from_secs(10), async {
        loop {
            let n = s.read(&mut chunk).await.unwrap();
            assert!(n > 0, "the server hung up");
            inbox.extend_from_slice(&chunk[..n]);
            let mut at = 0;
            while let Some((m, took)) = vrpn::decode(&inbox[at..]).unwrap() {
                at += took;
                match vrpn::read_system(&m).unwrap() {
                    Some(sys) => names.learn(&sys),
                    None if names.kind(m.kind) == Some(cfbridge::mocap::vrpn_server::PONG) => {
                        return names.sender(m.sender).map(str::to_string);
                    }
                    None => {}
                }
            }
            inbox.drain(..at);
        }
    })
    .await
    .expect("a pong");
    assert_eq!(pong.as_deref(), Some("cf2"));
}
