//! The flight's effects: a plan's actions carried out on the drones, all drones at once, the
//! law's setpoints sent (one after the other: each only queues a packet on its drone's link,
//! crazyflie-lib's uplink is unbounded, so none waits for another, and a `join_all` of fifty
//! costs more than the sends), the links watched, and the landing after a failure. Thin:
//! what to do was decided by [`super::machine::Machine`].

use std::sync::Arc;
use std::time::Duration;

use crazyflie_lib::Crazyflie;
use crazyflie_lib::crazyflie_link::{ConnectionStatus, Packet};
use futures::future::join_all;
use tokio::time::sleep;
use tracing::warn;

use super::connect::{Flyer, LinkCell};
use super::guard::Airborne;
use super::machine::{Action, land_duration};
use super::output::Setpoint;
use super::transport::Broadcast;
use crate::mission::Mission;

/// Carries out `actions` (by flyer index) concurrently; the guard learns who is up. Returns
/// the sends that failed, with why.
pub async fn carry_out(
    flyers: &[Flyer],
    actions: &[(usize, Action)],
    mission: &Mission,
    airborne: &Airborne,
) -> Vec<(usize, String)> {
    let sends = actions.iter().map(|&(k, a)| async move {
        let f = &flyers[k];
        let cf = f.cf();
        let r = match a {
            Action::TakeOff => {
                // Up from now on for the guard, even if the send fails: it may have gone out.
                airborne.took_off(k);
                let z = f.spec.initial_position.z + mission.takeoff.height;
                let d = mission.takeoff.duration as f32;
                cf.high_level_commander
                    .take_off(z as f32, None, d, None)
                    .await
            }
            Action::Land { ms } => {
                let r = land(f, f64::from(ms) / 1000.0).await;
                if r.is_ok() {
                    airborne.landed(k);
                }
                r
            }
            Action::MoveAside { to_mm, ms } => move_aside(f, to_mm, ms).await,
            Action::Stop => stop(f).await,
            Action::EmergencyStop => {
                airborne.landed(k);
                cf.supervisor.send_emergency_stop().await
            }
            // Not a send: the flight's reconnector carries it out.
            Action::Reconnect { .. } => Ok(()),
        };
        r.err().map(|e| (k, e.to_string()))
    });
    join_all(sends).await.into_iter().flatten().collect()
}

/// Emergency-stop broadcasts per round (the machine sends three rounds, a tick apart: 15 in
/// all, as Crazyswarm2's `broadcasts.num_repeats` default; a broadcast is not acknowledged,
/// so it is repeated).
pub const ESTOP_BROADCASTS: usize = 5;

/// One round of emergency stops by broadcast, on every radio and channel of the flight (the
/// unicast ones go as well, by [`carry_out`]): supervisor port 9, channel 1, `[0x03]`, the
/// header's link bits set as cflib sets them.
async fn broadcast_estop(b: &mut Broadcast) {
    let packet = Packet::from(vec![(9 << 4) | 0x0C | 1, 0x03]);
    for _ in 0..ESTOP_BROADCASTS {
        for e in b.send(&packet).await {
            warn!("emergency-stop broadcast failed: {e}");
        }
    }
}

/// The emergency-stop broadcasts, sent by a task of their own: a broadcast waits its turn on
/// the shared radio behind the links' transactions, and must neither hold the flight's loop
/// nor, should the radio layer panic, cost the unicast stops (sent first, by the loop).
pub struct Broadcaster {
    tx: Option<tokio::sync::mpsc::UnboundedSender<()>>,
    task: tokio::task::JoinHandle<()>,
}

impl Broadcaster {
    /// Starts the task over `b`.
    pub fn start(mut b: Broadcast) -> Broadcaster {
        let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
        let task = tokio::spawn(async move {
            while rx.recv().await.is_some() {
                broadcast_estop(&mut b).await;
            }
        });
        Broadcaster { tx: Some(tx), task }
    }

    /// Queues one round of emergency-stop broadcasts.
    pub fn estop(&self) {
        if let Some(tx) = &self.tx {
            let _ = tx.send(());
        }
    }

    /// Waits until every round queued has gone out (at most 2 s).
    pub async fn finish(mut self) {
        self.tx = None;
        match tokio::time::timeout(Duration::from_secs(2), &mut self.task).await {
            Ok(Ok(())) => {}
            Ok(Err(e)) => warn!("the emergency-stop broadcasts failed: {e}"),
            Err(_) => {
                warn!("the emergency-stop broadcasts did not finish within 2 s");
                self.task.abort();
            }
        }
    }
}

/// Stops the motors (high-level stop), an agent first handed back from the low-level
/// setpoints: the firmware refuses the high-level commander's setpoints while theirs hold
/// the priority.
async fn stop(f: &Flyer) -> Result<(), crazyflie_lib::Error> {
    let cf = f.cf();
    if f.spec.agent {
        cf.commander.notify_setpoint_stop(0).await?;
    }
    cf.high_level_commander.stop(None).await
}

/// Hands the drone back to the high-level commander and moves it to `to_mm` (mm, world
/// frame, yaw 0) in `ms` milliseconds: the go_to first, then the hand-back, as [`land`].
async fn move_aside(f: &Flyer, to_mm: [i32; 3], ms: u32) -> Result<(), crazyflie_lib::Error> {
    let [x, y, z] = to_mm.map(|v| v as f32 / 1000.0);
    let cf = f.cf();
    cf.high_level_commander
        .go_to(x, y, z, 0.0, ms as f32 / 1000.0, false, false, None)
        .await?;
    hand_back(f).await
}

/// Hands the drone back to the high-level commander and lands it where it is, in `duration` s.
pub async fn land(f: &Flyer, duration: f64) -> Result<(), crazyflie_lib::Error> {
    // The land first, then the hand-back: the firmware's planner then has the landing plan
    // when the low-level setpoints' priority drops, so no tick flies its idle "motors off"
    // output (notify-stop first would leave one 10 ms tick of zero thrust).
    let z = f.spec.initial_position.z as f32;
    let cf = f.cf();
    cf.high_level_commander
        .land(z, None, duration as f32, None)
        .await?;
    hand_back(f).await
}

/// An agent's low-level setpoints stop: the high-level commander's plan, sent just before,
/// flies it (an obstacle drone never left the high-level commander).
async fn hand_back(f: &Flyer) -> Result<(), crazyflie_lib::Error> {
    if f.spec.agent {
        f.cf().commander.notify_setpoint_stop(0).await?;
    }
    Ok(())
}

/// Why a setpoint did not go out.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Unsent {
    /// crazyflie-lib refused to encode it (a full-state value beyond 16-bit millimetres, or
    /// not finite): the link is fine, the setpoint is not.
    Refused(String),
    /// The link failed.
    Link(String),
}

/// Sends each agent's setpoint (`setpoints[i]` to `agents[i]`, a flyer index);
/// `opened[i]`: its first went out already (the attitude mode's thrust lock opens with a
/// zero-thrust packet before the first). Returns the agents whose setpoint did not go out,
/// and why.
pub async fn send_setpoints(
    flyers: &[Flyer],
    agents: &[Option<usize>],
    setpoints: &[Option<Setpoint>],
    opened: &mut [bool],
) -> Vec<(usize, Unsent)> {
    let mut failed = Vec::new();
    for i in 0..setpoints.len() {
        let (Some(k), Some(sp)) = (agents[i], setpoints[i]) else {
            continue;
        };
        match send(&flyers[k], &sp, !opened[i]).await {
            Ok(()) => opened[i] = true,
            Err(e @ crazyflie_lib::Error::InvalidArgument(_)) => {
                failed.push((i, Unsent::Refused(e.to_string())))
            }
            Err(e) => failed.push((i, Unsent::Link(e.to_string()))),
        }
    }
    failed
}

/// Sends one setpoint.
async fn send(f: &Flyer, setpoint: &Setpoint, first: bool) -> Result<(), crazyflie_lib::Error> {
    let cf = f.cf();
    let c = &cf.commander;
    match *setpoint {
        Setpoint::FullState { p, v, a } => {
            c.setpoint_full_state(p, v, a, [0.0, 0.0, 0.0, 1.0], [0.0; 3])
                .await
        }
        Setpoint::VelocityWorld { v } => c.setpoint_velocity_world(v[0], v[1], v[2], 0.0).await,
        Setpoint::Rpyt {
            roll,
            pitch,
            thrust,
        } => {
            if first {
                c.setpoint_rpyt(0.0, 0.0, 0.0, 0).await?;
            }
            c.setpoint_rpyt(roll, pitch, 0.0, thrust).await
        }
    }
}

/// The flyers whose link has died since the last call (marked in `dead`), with the reason:
/// crazyflie-link's own verdict (no acknowledgement for its timeout).
pub async fn dead_links(flyers: &[Flyer], dead: &mut [bool]) -> Vec<(usize, String)> {
    // (Each status is a read of the link's state: nothing waits, so one after the other.)
    let mut out = Vec::new();
    for (k, f) in flyers.iter().enumerate() {
        if dead[k] {
            continue;
        }
        if let ConnectionStatus::Disconnected(reason) = f.link().status().await {
            dead[k] = true;
            out.push((k, reason));
        }
    }
    out
}

/// A task that sends something to some drones every 250 ms, until dropped.
pub struct Every250ms(tokio::task::JoinHandle<()>);

impl Every250ms {
    /// Runs `send` on each drone's current connection (all at once), then waits 250 ms, and
    /// again.
    fn start<F, Fut>(cells: Vec<LinkCell>, send: F) -> Every250ms
    where
        F: Fn(Arc<Crazyflie>) -> Fut + Send + 'static,
        Fut: std::future::Future<Output = ()> + Send,
    {
        Every250ms(tokio::spawn(async move {
            loop {
                join_all(cells.iter().map(|c| send(c.get().cf))).await;
                sleep(Duration::from_millis(250)).await;
            }
        }))
    }
}

impl Drop for Every250ms {
    fn drop(&mut self) {
        self.0.abort();
    }
}

/// The supervisor's emergency-stop watchdog keepalive to every flyer, until dropped.
pub fn keepalive(flyers: &[Flyer]) -> Every250ms {
    let cells = flyers.iter().map(Flyer::cell).collect();
    Every250ms::start(cells, |cf| async move {
        let _ = cf.supervisor.send_emergency_stop_watchdog().await;
    })
}

/// Pings the connected drones that do not fly (if any), until dropped: their links carry
/// nothing else from the station, and a `udp://` link (no acknowledgement) is only found dead
/// when what it sent goes unanswered. (A radio link polls by itself.)
pub fn pinger(flyers: &[Flyer]) -> Option<Every250ms> {
    let cells: Vec<LinkCell> = (flyers.iter())
        .filter(|f| !f.spec.flown)
        .map(Flyer::cell)
        .collect();
    (!cells.is_empty()).then(|| {
        Every250ms::start(cells, |cf| async move {
            let _ = tokio::time::timeout(Duration::from_secs(1), cf.link_service.ping()).await;
        })
    })
}

/// After a failure in the air: the drones `up` are landed where they are, the landing is
/// waited out (with the emergency-stop watchdog's keepalive, when the mission runs it: its
/// silence would stop them in the air), and their motors are stopped.
pub async fn land_after_failure(flyers: &[Flyer], up: Vec<usize>, mission: &Mission) {
    warn!("the flight failed with drones in the air: landing them");
    let up: Vec<&Flyer> = up.iter().filter_map(|&k| flyers.get(k)).collect();
    // Where they are is not known here: as slowly as from the geofence's top, if any.
    let top = mission.safety.geofence.map_or(f64::NAN, |(_, hi)| hi.z);
    let duration =
        |f: &Flyer| land_duration(mission.land.duration, top - f.spec.initial_position.z);
    let longest = up
        .iter()
        .map(|f| duration(f))
        .fold(mission.land.duration, f64::max);
    for (f, r) in up
        .iter()
        .zip(join_all(up.iter().map(|f| land(f, duration(f)))).await)
    {
        if let Err(e) = r {
            warn!(drone = %f.spec.name, "cannot land: {e}");
        }
    }
    let keepalive = mission.safety.estop_keepalive.then(|| keepalive(flyers));
    sleep(Duration::from_secs_f64(longest + 0.5)).await;
    drop(keepalive);
    join_all(up.iter().map(|f| stop(f))).await;
}

/// Waits until every link has carried what was sent before (a land, an emergency stop): a
/// ping goes behind them in the same queue, and its echo means they were acknowledged.
/// crazyflie-lib's `disconnect` drops what is still queued.
pub async fn drain(flyers: &[Flyer]) {
    join_all(flyers.iter().map(|f| async move {
        if let Err(e) = f.cf().link_service.ping().await {
            warn!(drone = %f.spec.name, "no answer before disconnecting: {e}");
        }
    }))
    .await;
}
