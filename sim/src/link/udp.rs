//! The UDP endpoint cflib (>= 0.1.32) and CrazySim clients speak: one CRTP packet per
//! datagram (header byte + up to 30 payload bytes, no checksum, no handshake), replies sent from
//! the listening socket to the last sender. A lone `0xFF` (cflib's scan probe) is answered with
//! `0xFF`. Datagrams that are not CRTP packets are counted and dropped. The packets waiting for
//! the radio are at most [`UDP_QUEUE`]: a flood drops the oldest, so memory stays flat and a
//! client is answered again as soon as the flood stops.
//!
//! The endpoint's radio link opens with its client's first packet, as crazyflie-link only
//! polls the links a client opened: an endpoint nobody has talked to takes no turns on its
//! dongle. It then stays open (UDP has no close: a client that sends nothing for a while is
//! a crazyflie-link that polls on with empty packets, which UDP does not carry).

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use tokio::net::UdpSocket;
use tokio::task::JoinHandle;

use super::world::{Handed, RawLink, SimAddress, World, WorldError};
use crate::crtp::Packet;

/// Most packets of one endpoint waiting for the simulated radio (about a tenth of a second of
/// a link's turns on a shared dongle).
pub const UDP_QUEUE: usize = 32;

/// Why an endpoint could not start.
#[derive(Debug, thiserror::Error)]
pub enum UdpError {
    /// The socket could not be bound.
    #[error("cannot bind UDP {addr}: {source}")]
    Bind {
        /// Address asked for.
        addr: SocketAddr,
        /// The error.
        #[source]
        source: std::io::Error,
    },
    /// No vehicle at the address.
    #[error(transparent)]
    World(#[from] WorldError),
}

/// A running endpoint.
pub struct UdpEndpoint {
    /// Where it listens.
    pub local: SocketAddr,
    /// The vehicle it serves.
    pub vehicle: SimAddress,
    garbage: Arc<AtomicU64>,
    packets: Arc<AtomicU64>,
    task: JoinHandle<()>,
}

impl UdpEndpoint {
    /// Datagrams dropped because they were not CRTP packets.
    pub fn garbage(&self) -> u64 {
        self.garbage.load(Ordering::Relaxed)
    }

    /// CRTP packets received.
    pub fn packets(&self) -> u64 {
        self.packets.load(Ordering::Relaxed)
    }
}

impl Drop for UdpEndpoint {
    fn drop(&mut self) {
        self.task.abort();
    }
}

/// Serves the vehicle at `vehicle` on `bind` until the endpoint is dropped.
pub async fn serve(
    world: &World,
    vehicle: SimAddress,
    bind: SocketAddr,
) -> Result<UdpEndpoint, UdpError> {
    let socket = UdpSocket::bind(bind)
        .await
        .map_err(|source| UdpError::Bind { addr: bind, source })?;
    let local = socket
        .local_addr()
        .map_err(|source| UdpError::Bind { addr: bind, source })?;
    // A vehicle the world does not hold is refused now, not at the first packet.
    if !world.addresses().contains(&vehicle) {
        return Err(WorldError::NoVehicle(vehicle).into());
    }
    let garbage = Arc::new(AtomicU64::new(0));
    let packets = Arc::new(AtomicU64::new(0));
    let (g, n, world) = (garbage.clone(), packets.clone(), world.clone());
    let task = tokio::spawn(async move {
        let mut peer: Option<SocketAddr> = None;
        let mut link: Option<RawLink> = None;
        let mut buf = [0u8; 1500];
        loop {
            let from_vehicle = async {
                match link.as_mut() {
                    Some(l) => l.rx.recv().await,
                    None => std::future::pending().await,
                }
            };
            tokio::select! {
                r = socket.recv_from(&mut buf) => {
                    // Errors here are ICMP echoes of an earlier send to a client that has gone:
                    // nothing to do but keep listening.
                    let Ok((len, from)) = r else { continue };
                    let data = &buf[..len];
                    if data == [0xFF] {
                        let _ = socket.send_to(&[0xFF], from).await;
                        continue;
                    }
                    let Ok(pkt) = Packet::from_bytes(data) else {
                        g.fetch_add(1, Ordering::Relaxed);
                        continue;
                    };
                    n.fetch_add(1, Ordering::Relaxed);
                    peer = Some(from);
                    // A first packet, or a link the world replaced or timed out: (re)open.
                    if !link
                        .as_ref()
                        .is_some_and(|l| l.send(&pkt) == Handed::Queued)
                    {
                        link = world.open_bounded(&vehicle, UDP_QUEUE).ok();
                        if let Some(l) = &link {
                            l.send(&pkt);
                        }
                    }
                }
                p = from_vehicle => match p {
                    Some(pkt) => {
                        if let Some(to) = peer {
                            let _ = socket.send_to(&pkt.to_bytes(), to).await;
                        }
                    }
                    // Its link ended: the next packet opens another.
                    None => link = None,
                },
            }
        }
    });
    Ok(UdpEndpoint {
        local,
        vehicle,
        garbage,
        packets,
        task,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::WorldConfig;
    use crate::vehicle::VehicleConfig;
    use std::time::Duration;

    const ADDR: SimAddress = SimAddress {
        radio: 0,
        channel: 80,
        address: [0xE7; 5],
    };

    async fn ask(sock: &UdpSocket, data: &[u8]) -> Vec<u8> {
        sock.send(data).await.unwrap();
        let mut buf = [0u8; 64];
        let n = tokio::time::timeout(Duration::from_secs(2), sock.recv(&mut buf))
            .await
            .expect("an answer")
            .unwrap();
        buf[..n].to_vec()
    }

    /// A world of one vehicle served at an ephemeral port, and a client connected to it.
    async fn endpoint() -> (World, UdpEndpoint, UdpSocket) {
        let world = World::new(WorldConfig::default());
        world.add(ADDR, VehicleConfig::default()).unwrap();
        let ep = serve(&world, ADDR, "127.0.0.1:0".parse().unwrap())
            .await
            .unwrap();
        let client = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        client.connect(ep.local).await.unwrap();
        (world, ep, client)
    }

    #[tokio::test]
    async fn answers_scan_link_check_and_counts_garbage() {
        let (_world, ep, client) = endpoint().await;
        assert_eq!(ask(&client, &[0xFF]).await, vec![0xFF]);
        // cflib sets bits 2-3 of the header: 0xFD is link service channel 1.
        let r = ask(&client, &[0xFD, 0x00]).await;
        assert_eq!(&r[1..19], b"Bitcraze Crazyflie");
        assert_eq!(r.len(), 31);
        client.send(&[]).await.unwrap();
        client.send(&[0u8; 40]).await.unwrap();
        // Protocol version, to be sure the garbage did no harm.
        assert_eq!(
            ask(&client, &[0xDD, 0x00]).await,
            vec![0xD1, 0, 12, 0, 0, 0]
        );
        assert_eq!(ep.garbage(), 2);
        assert_eq!(ep.packets(), 2);
    }

    #[tokio::test]
    async fn a_flood_drops_the_oldest_and_the_next_question_is_answered_at_once() {
        let (world, _ep, client) = endpoint().await;
        // 50 000 packets to the link service's sink, as fast as they go: about 50 s of one
        // link's turns on a Crazyradio 2.0, were they all queued.
        for _ in 0..50_000 {
            client.send(&[0xFE, 1, 2, 3]).await.unwrap();
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
        assert!(world.queued(&ADDR).unwrap() <= UDP_QUEUE, "bounded");
        // Answered (within `ask`'s 2 s), not after the flood's 50 s.
        let r = ask(&client, &[0xDD, 0x00]).await;
        assert_eq!(r, vec![0xD1, 0, 12, 0, 0, 0]);
    }
}
