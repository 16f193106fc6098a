//! `cfbridge sim-server`: the mission's Crazyflies as virtual ones in real time, each answering
//! cflib's UDP protocol (as CrazySim does) at `udp://HOST:(base + k)`, so that a ground station
//! in another process (cflib, cfbridge over `udp://`) can fly them. Drones come first in file
//! order, then the obstacles that are Crazyflies.

use std::net::{IpAddr, SocketAddr};

use cfbridge_sim::link::udp::{self, UdpEndpoint, UdpError};
use cfbridge_sim::link::{RadioModel, Scheduled, SimAddress, World, WorldConfig, WorldError};

use crate::fault::Faults;
use cfbridge_sim::vehicle::{Model, VehicleConfig};

use crate::mission::{Crazyflie, Mission};
use crate::uri::{DataRate, LinkUri, RadioAddress};

/// Why the server could not start.
#[derive(Debug, thiserror::Error)]
pub enum SimServerError {
    /// A UDP port could not be bound.
    #[error("{name}: {source}")]
    Udp {
        /// The drone.
        name: String,
        /// Why.
        #[source]
        source: UdpError,
    },
    /// Two drones of the mission map to one simulated address.
    #[error("{name}: {source}")]
    World {
        /// The drone.
        name: String,
        /// Why.
        #[source]
        source: WorldError,
    },
    /// base + k does not fit in a port number.
    #[error("base port {base} + {count} drones runs past 65535")]
    Ports {
        /// The base port.
        base: u16,
        /// Drones.
        count: usize,
    },
}

/// How to run the server.
#[derive(Debug, Clone)]
pub struct SimServerOptions {
    /// Address to bind.
    pub host: IpAddr,
    /// Port of the first drone; 0 gives each drone an ephemeral port.
    pub base_port: u16,
    /// Physics.
    pub model: Model,
    /// Seed of the noise and the radio.
    pub seed: u64,
    /// Faults on demand (`--fault`).
    pub faults: Faults,
}

/// A running server: one endpoint per Crazyflie.
pub struct SimServer {
    /// The world.
    pub world: World,
    /// (name, endpoint), in port order.
    pub endpoints: Vec<(String, UdpEndpoint)>,
}

/// A world with a virtual Crazyflie for every Crazyflie of `mission`, each on the ground at
/// its initial position, at the simulator address of its URI (see
/// [`LinkUri::sim_address`](crate::uri::LinkUri::sim_address); k counts the Crazyflies).
pub fn build_world(
    mission: &Mission,
    model: Model,
    seed: u64,
    faults: &Faults,
) -> Result<(World, Vec<(Crazyflie, SimAddress)>), SimServerError> {
    let world = World::new(WorldConfig {
        radio: RadioModel {
            kind: mission.radios.kind,
            ..faults.radio
        },
        kinds: mission.radios.dongles.clone(),
        seed,
    });
    let mut placed = Vec::new();
    for (k, cf) in mission.crazyflies().into_iter().enumerate() {
        let addr = cf.uri.sim_address(k as u8);
        let firmware = cfbridge_sim::firmware::system::FirmwareConfig {
            address: addr.address,
            ..Default::default()
        };
        world
            .add(
                addr,
                VehicleConfig {
                    model,
                    start: cf.initial_position,
                    firmware,
                    seed: seed.wrapping_add(k as u64),
                    ..VehicleConfig::default()
                },
            )
            .map_err(|source| SimServerError::World {
                name: cf.name.clone(),
                source,
            })?;
        placed.push((cf, addr));
    }
    let scheduled: Vec<Scheduled> = faults
        .drones
        .iter()
        .filter_map(|&(k, t_s, fault)| {
            placed.get(k).map(|(_, at)| Scheduled {
                at: *at,
                t_s,
                fault,
            })
        })
        .collect();
    world.schedule(&scheduled);
    Ok((world, placed))
}

/// Builds the world of `mission` (see [`build_world`]) and points every Crazyflie's URI at
/// its virtual Crazyflie (`sim://`): what `cfbridge sim` flies.
pub fn simulate(mission: &mut Mission, model: Model, seed: u64) -> Result<World, SimServerError> {
    simulate_with(mission, model, seed, &Faults::default())
}

/// [`simulate`] with faults on demand.
pub fn simulate_with(
    mission: &mut Mission,
    model: Model,
    seed: u64,
    faults: &Faults,
) -> Result<World, SimServerError> {
    let (world, placed) = build_world(mission, model, seed, faults)?;
    for (cf, addr) in &placed {
        mission.set_uri(
            cf.object,
            LinkUri::Sim(RadioAddress {
                dongle: addr.radio,
                channel: addr.channel,
                rate: DataRate::R2M,
                address: addr.address,
            }),
        );
    }
    Ok(world)
}

/// Starts the virtual Crazyflies of `mission` and their UDP endpoints (inside a tokio
/// runtime; real time unless the runtime's clock is paused).
pub async fn start(
    mission: &Mission,
    opts: &SimServerOptions,
) -> Result<SimServer, SimServerError> {
    let (world, placed) = build_world(mission, opts.model, opts.seed, &opts.faults)?;
    if opts.base_port != 0 && opts.base_port as usize + placed.len() > 65536 {
        return Err(SimServerError::Ports {
            base: opts.base_port,
            count: placed.len(),
        });
    }
    let mut endpoints = Vec::new();
    for (k, (cf, addr)) in placed.into_iter().enumerate() {
        let port = if opts.base_port == 0 {
            0
        } else {
            opts.base_port + k as u16
        };
        let ep = udp::serve(&world, addr, SocketAddr::new(opts.host, port))
            .await
            .map_err(|source| SimServerError::Udp {
                name: cf.name.clone(),
                source,
            })?;
        endpoints.push((cf.name, ep));
    }
    Ok(SimServer { world, endpoints })
}
