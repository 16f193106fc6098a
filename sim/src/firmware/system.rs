//! The firmware as a whole: every CRTP service wired to the commander, the high-level planner,
//! the supervisor, the battery and the log, advanced one 1 kHz tick at a time.
//!
//! [`Firmware::handle`] takes a packet at the current firmware time; [`Firmware::tick`] takes
//! what the sensors say and returns the setpoint for the onboard controller. Replies and log
//! data wait in the CRTP transmit queue, which the radio empties one packet per acknowledged
//! transaction ([`Firmware::pop_tx`]): log data is sent with the firmware's non-blocking
//! `crtpSendPacket` and is dropped when the queue holds [`TX_QUEUE`] packets; replies use the
//! blocking form, so they wait rather than drop. Pure: the firmware clock is the tick count.

use nalgebra::{UnitQuaternion, Vector3};

use super::calibration::Calibration;
use super::commander::{Commander, PRIORITY_CRTP, PRIORITY_HIGH_LEVEL};
use super::logging::Logging;
use super::memory::{MemOutcome, Memories};
use super::params::{Params, default_params};
use super::planner::{POLY4D_BYTES, Planner, PlannerState, Poly4d};
use super::supervisor::{self, Supervisor};
use super::telemetry::Telemetry;
use crate::control::{Estimate, Setpoint, Vertical};
use crate::crtp::hlc::{self, HlCommand};
use crate::crtp::setpoint::{self as sp, Generic};
use crate::crtp::{CrtpError, Packet, Writer, port};

/// The CRTP transmit queue's size, packets (`CRTP_TX_QUEUE_SIZE`, crazyflie-firmware
/// `src/modules/src/crtp.c`).
pub const TX_QUEUE: usize = 200;

/// The CRTP protocol version this firmware speaks.
pub const PROTOCOL_VERSION: i32 = 12;
/// The firmware version string the platform port reports.
pub const FIRMWARE_VERSION: &str = "2026.08";
/// The device type name the platform port reports.
pub const DEVICE_TYPE: &str = "Crazyflie 2.1";
/// After this long without a packet the firmware counts the link as lost, ms.
pub const LINK_TIMEOUT_MS: u64 = 1000;

const NUM_TRAJECTORIES: usize = 31;

/// Fixed facts about one virtual Crazyflie.
#[derive(Debug, Clone, PartialEq)]
pub struct FirmwareConfig {
    /// Radio address; its last byte is the id in packed position broadcasts.
    pub address: [u8; 5],
    /// Battery state of charge at boot, 0..1.
    pub battery_charge: f64,
    /// Standard deviation of the positioning system, m (the Kalman variance floor).
    pub position_sigma: f64,
}

impl Default for FirmwareConfig {
    fn default() -> Self {
        FirmwareConfig {
            address: [0xE7; 5],
            battery_charge: 0.95,
            position_sigma: 0.002,
        }
    }
}

/// What the sensors tell the firmware on one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sensed {
    /// The state estimate.
    pub estimate: Estimate,
    /// Estimated acceleration, world frame, m/s^2 (gravity excluded).
    pub accel: Vector3<f64>,
    /// Estimated attitude.
    pub attitude: UnitQuaternion<f64>,
    /// Accelerometer reading, body frame, in G.
    pub acc_body_g: Vector3<f64>,
    /// Seconds since the positioning system last fixed the estimate (0: it does).
    pub unfixed_s: f64,
}

/// How often the Kalman filter adds its process noise, s: every pass of the estimator loop,
/// one per IMU sample at 1 kHz, not every (100 Hz) prediction (crazyflie-firmware
/// `estimator_kalman.c`, `kalmanCoreAddProcessNoise` with the time since its last call).
const NOISE_DT: f64 = 0.001;

/// The Kalman filter's process noise on acceleration, m/s^2, horizontal and vertical
/// (`kalman_core_params_defaults.h`: `procNoiseAcc_xy` 0.5, `procNoiseAcc_z` 1.0).
const PROC_NOISE_ACC: (f64, f64) = (0.5, 1.0);

/// How much a position variance has grown, m^2, `t` s after the last position measurement:
/// each pass adds `(q dt)^2` to the velocity variance (`addProcessNoiseDt`), which the
/// position integrates twice: `q^2 dt t^3 / 3`.
pub fn unfixed_variance(q: f64, t: f64) -> f64 {
    q * q * NOISE_DT * t.powi(3) / 3.0
}

/// What the firmware asks of the controller on one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Control {
    /// The setpoint after the supervisor's overrides.
    pub setpoint: Setpoint,
    /// stabilizer.controller: 1 PID, 2 Mellinger (others fall back to PID).
    pub controller: u8,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct TrajectoryDef {
    kind: u8,
    offset: u32,
    pieces: u8,
}

#[derive(Debug, Clone, PartialEq)]
struct Battery {
    charge: f64,
    current: f64,
}

impl Battery {
    const CAPACITY_AH: f64 = 0.25;
    const RESISTANCE: f64 = 0.1;

    fn open_circuit(&self) -> f64 {
        3.0 + 1.2 * self.charge.clamp(0.0, 1.0)
    }

    fn voltage(&self) -> f64 {
        self.open_circuit() - Self::RESISTANCE * self.current
    }

    /// One millisecond with the motors at `pwm`.
    fn drain(&mut self, pwm: &[u16; 4]) {
        let load: f64 = pwm.iter().map(|&p| p as f64).sum::<f64>() / (4.0 * 36000.0);
        self.current = 0.05 + 2.0 * load;
        self.charge -= self.current * 0.001 / 3600.0 / Self::CAPACITY_AH;
        self.charge = self.charge.max(0.0);
    }
}

/// The firmware.
#[derive(Debug, Clone)]
pub struct Firmware {
    cfg: FirmwareConfig,
    now_ms: u64,
    log: Logging,
    params: Params,
    mem: Memories,
    commander: Commander,
    planner: Planner,
    supervisor: Supervisor,
    trajectories: [Option<TrajectoryDef>; NUM_TRAJECTORIES],
    battery: Battery,
    last_rx_ms: Option<u64>,
    kalman_reset_ms: u64,
    loc: (Vector3<f64>, u16),
    /// An external position (or a pose's) that arrived and the estimator has not yet fused.
    external: Option<Vector3<f64>>,
    sensed: Option<Sensed>,
    motors: [u16; 4],
    outbox: std::collections::VecDeque<Packet>,
    /// Log data packets dropped on a full transmit queue.
    log_dropped: u64,
    /// A scratch buffer for the log's packets of one tick.
    fresh: Vec<Packet>,
    reboots: u32,
    /// The sensors' calibration: until it is done the stabilizer does not run.
    calibration: Calibration,
    /// Broadcast packets received (the firmware's `radio.numRxBc`, not wrapped).
    broadcasts: u32,
    controller: u8,
}

fn yaw_rad(s: &Sensed) -> f64 {
    s.estimate.rpy_deg.z.to_radians()
}

impl Firmware {
    /// Boots a firmware.
    pub fn new(cfg: FirmwareConfig) -> Self {
        let address = cfg
            .address
            .iter()
            .fold(0u64, |acc, &b| (acc << 8) | b as u64);
        Firmware {
            battery: Battery {
                charge: cfg.battery_charge,
                current: 0.05,
            },
            cfg,
            now_ms: 0,
            log: Logging::new(),
            params: Params::new(default_params(address)),
            mem: Memories::new(),
            commander: Commander::new(),
            planner: Planner::new(),
            supervisor: Supervisor::new(),
            trajectories: [None; NUM_TRAJECTORIES],
            last_rx_ms: None,
            kalman_reset_ms: 0,
            loc: (Vector3::zeros(), 0),
            external: None,
            sensed: None,
            motors: [0; 4],
            outbox: Default::default(),
            log_dropped: 0,
            fresh: Vec::new(),
            reboots: 0,
            calibration: Calibration::done(),
            broadcasts: 0,
            controller: 1,
        }
    }

    /// Firmware time, ms since boot.
    pub fn now_ms(&self) -> u64 {
        self.now_ms
    }

    /// The parameters.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// The supervisor, to configure it (a test's build of the firmware).
    pub fn supervisor_mut(&mut self) -> &mut Supervisor {
        &mut self.supervisor
    }

    /// The supervisor.
    pub fn supervisor(&self) -> &Supervisor {
        &self.supervisor
    }

    /// The planner's state.
    pub fn planner_state(&self) -> PlannerState {
        self.planner.state()
    }

    /// How many times the firmware rebooted on a malformed packet.
    pub fn reboots(&self) -> u32 {
        self.reboots
    }

    /// Battery voltage now, V.
    pub fn vbat(&self) -> f64 {
        self.battery.voltage()
    }

    /// The radio link is up (a real link polls the drone continuously with null packets, so
    /// an open link counts as traffic).
    pub fn link_alive(&mut self) {
        self.last_rx_ms = Some(self.now_ms);
    }

    /// Takes the packets waiting to go to the ground.
    pub fn drain(&mut self, out: &mut Vec<Packet>) {
        out.extend(self.outbox.drain(..));
    }

    /// The packet at the head of the transmit queue: what the next acknowledgement carries.
    pub fn pop_tx(&mut self) -> Option<Packet> {
        self.outbox.pop_front()
    }

    /// Packets waiting in the transmit queue.
    pub fn tx_queued(&self) -> usize {
        self.outbox.len()
    }

    /// Log data packets dropped because the transmit queue was full.
    pub fn log_dropped(&self) -> u64 {
        self.log_dropped
    }

    /// Tells the firmware what the motors are doing (for telemetry, the battery and the
    /// supervisor's "flying" detection).
    pub fn set_motors(&mut self, pwm: [u16; 4]) {
        self.motors = pwm;
    }

    /// The firmware restarts now (a brown-out, a watchdog reset): what [`Firmware::reboot`]
    /// does after an assert, for fault campaigns.
    pub fn restart(&mut self) {
        self.reboot();
    }

    /// The battery sags to a nearly empty cell's 3.1 V at rest (an old or damaged cell, for
    /// fault campaigns): below the 3.2 V at which a ground station lands a drone.
    pub fn sag_battery(&mut self) {
        self.battery.charge = self.battery.charge.min(0.1 / 1.2);
    }

    /// A malformed packet made the firmware assert: it restarts, losing all state but the
    /// battery (and the body, which keeps falling or standing). Its clock starts again at
    /// zero, as the firmware's tick count does.
    fn reboot(&mut self) {
        let battery = self.battery.clone();
        let reboots = self.reboots + 1;
        *self = Firmware::new(self.cfg.clone());
        self.battery = battery;
        self.reboots = reboots;
        self.calibration = Calibration::after_boot();
    }

    fn reply(&mut self, p: Packet) {
        self.outbox.push_back(p);
    }

    /// Broadcast packets received since boot.
    pub fn broadcasts(&self) -> u32 {
        self.broadcasts
    }

    /// Handles one broadcast packet (no acknowledgement: what it answers waits in the queue
    /// for the next unicast packet's).
    pub fn handle_broadcast(&mut self, pkt: &Packet) {
        self.broadcasts = self.broadcasts.wrapping_add(1);
        self.handle(pkt);
    }

    /// Handles one packet from the ground at the current time.
    pub fn handle(&mut self, pkt: &Packet) {
        self.last_rx_ms = Some(self.now_ms);
        let data = pkt.payload();
        match (pkt.port(), pkt.channel()) {
            (port::PARAM, ch) => {
                let h = self.params.handle(ch, data);
                if let Some(r) = h.reply {
                    self.reply(r);
                }
                if let Some(name) = h.written {
                    self.param_written(&name);
                }
            }
            (port::COMMANDER, 0) => {
                let r = sp::decode_rpyt(data);
                let thrust = self.commander.rpyt_thrust(r.thrust);
                self.crtp_setpoint(Setpoint::Attitude {
                    roll: r.roll as f64,
                    pitch: -(r.pitch as f64),
                    yaw_rate: -(r.yaw_rate as f64),
                    vertical: Vertical::Thrust(thrust),
                });
            }
            (port::MEM, ch) => match self.mem.handle(ch, data) {
                MemOutcome::Reply(Some(r)) => self.reply(r),
                MemOutcome::Reply(None) => {}
                MemOutcome::Reboot => self.reboot(),
            },
            (port::LOG, 0) => {
                if let Some(r) = self.log.toc(data) {
                    self.reply(r);
                }
            }
            (port::LOG, 1) => {
                if let Some(r) = self.log.control(data, self.now_ms) {
                    self.reply(r);
                }
            }
            (port::LOCALIZATION, ch) => self.localization(ch, data),
            (port::GENERIC_SETPOINT, 0) => match sp::decode_generic(data) {
                Ok(Generic::Stop) | Ok(Generic::Unsupported(_)) => {
                    self.crtp_setpoint(Setpoint::Off)
                }
                Ok(Generic::Setpoint(s)) | Ok(Generic::Manual(s)) => self.crtp_setpoint(s),
                Err(_) => self.reboot(),
            },
            (port::GENERIC_SETPOINT, 1) => match sp::decode_meta(data) {
                Ok(_) => self.commander.notify_stop(),
                Err(CrtpError::Unknown { .. }) => {}
                Err(_) => self.reboot(),
            },
            (port::HIGH_LEVEL_COMMANDER, 0) => {
                let ret = self.high_level(data);
                self.reply(hlc::reply(data, ret));
            }
            (port::SUPERVISOR, ch) => self.supervisor_port(ch, data),
            (port::PLATFORM, ch) => self.platform(ch, data),
            (port::LINK, 0) => self.reply(*pkt),
            (port::LINK, 1) => {
                let mut b = b"Bitcraze Crazyflie".to_vec();
                b.resize(30, 0);
                self.reply(Packet::new(port::LINK, 1, &b).expect("30 bytes"));
            }
            _ => {}
        }
    }

    fn crtp_setpoint(&mut self, s: Setpoint) {
        // The firmware would fly a NaN into the controllers; the simulator drops it instead
        // so that the physics stays meaningful.
        if !s.is_finite() {
            return;
        }
        if self.commander.offer(s, PRIORITY_CRTP, self.now_ms) {
            // Any CRTP setpoint stops the high-level planner.
            self.planner.stop();
        }
    }

    fn param_written(&mut self, name: &str) {
        if name == "stabilizer.controller" {
            self.controller = self.params.f(name) as u8;
        }
        if name == "kalman.resetEstimation" && self.params.f(name) != 0.0 {
            self.kalman_reset_ms = self.now_ms;
            self.params.set(name, 0.0);
        }
    }

    /// An external position at firmware tick `tick`: logged (`locSrv`), and handed to the
    /// estimator ([`Firmware::take_external`]). A non-finite one is dropped here (the
    /// firmware's Kalman filter would take a NaN into its state, and reset on an infinity).
    fn external_position(&mut self, p: Vector3<f64>, tick: u16) {
        if p.iter().all(|c| c.is_finite()) {
            self.loc = (p, tick);
            self.external = Some(p);
        }
    }

    /// The external position that arrived since the last call, for the estimator to fuse.
    pub fn take_external(&mut self) -> Option<Vector3<f64>> {
        self.external.take()
    }

    fn localization(&mut self, ch: u8, data: &[u8]) {
        let f = |b: &[u8], k: usize| {
            b.get(k..k + 4)
                .map(|s| f32::from_le_bytes([s[0], s[1], s[2], s[3]]) as f64)
        };
        let my_id = self.cfg.address[4];
        let tick = self.now_ms as u16;
        match ch {
            0 => {
                if let (Some(x), Some(y), Some(z)) = (f(data, 0), f(data, 4), f(data, 8)) {
                    self.external_position(Vector3::new(x, y, z), tick);
                }
            }
            1 => match data.first() {
                Some(2) => {
                    let dest = data.get(1).copied().unwrap_or(0);
                    self.reply(
                        Writer::new(port::LOCALIZATION, 1)
                            .u8(2)
                            .u8(dest)
                            .u8(0)
                            .build(),
                    );
                }
                Some(3) => self.supervisor.emergency_stop(),
                Some(4) => self.supervisor.keepalive(self.now_ms),
                Some(8) => {
                    if let (Some(x), Some(y), Some(z)) = (f(data, 1), f(data, 5), f(data, 9)) {
                        self.external_position(Vector3::new(x, y, z), tick);
                    }
                }
                Some(9) => {
                    for item in data[1..].chunks_exact(11) {
                        if item[0] == my_id {
                            let mm = |k: usize| {
                                i16::from_le_bytes([item[k], item[k + 1]]) as f64 / 1000.0
                            };
                            self.external_position(Vector3::new(mm(1), mm(3), mm(5)), tick);
                        }
                    }
                }
                Some(11) => self.reply(Writer::new(port::LOCALIZATION, 1).u8(11).u8(0).build()),
                _ => {}
            },
            2 => {
                for item in data.chunks_exact(7) {
                    if item[0] == my_id {
                        let mm =
                            |k: usize| i16::from_le_bytes([item[k], item[k + 1]]) as f64 / 1000.0;
                        self.external_position(Vector3::new(mm(1), mm(3), mm(5)), tick);
                    }
                }
            }
            _ => {}
        }
    }

    fn supervisor_port(&mut self, ch: u8, data: &[u8]) {
        let w = Writer::new(port::SUPERVISOR, ch);
        match (ch, data) {
            (0, [0x0C, ..]) => {
                let info = self.info();
                self.reply(w.u8(0x8C).u16(info).build());
            }
            (0, [cmd @ 0x01..=0x0B, ..]) => {
                let bit = (self.info() >> (cmd - 1)) & 1;
                self.reply(w.u8(0x80 | cmd).u8(bit as u8).build());
            }
            (1, [0x01, arm, ..]) => {
                let (ok, armed) = self.supervisor.arm(*arm != 0);
                self.reply(w.u8(0x81).u8(ok.into()).u8(armed.into()).build());
            }
            (1, [0x02, ..]) => {
                let (ok, not_crashed) = self.supervisor.recover();
                self.reply(w.u8(0x82).u8(ok.into()).u8(not_crashed.into()).build());
            }
            (1, [0x03, ..]) => self.supervisor.emergency_stop(),
            (1, [0x04, ..]) => self.supervisor.keepalive(self.now_ms),
            _ => {}
        }
    }

    fn platform(&mut self, ch: u8, data: &[u8]) {
        match (ch, data) {
            (1, [0, ..]) => self.reply(
                Writer::new(port::PLATFORM, 1)
                    .u8(0)
                    .i32(PROTOCOL_VERSION)
                    .build(),
            ),
            (1, [1, ..]) => self.reply(
                Writer::new(port::PLATFORM, 1)
                    .u8(1)
                    .bytes(FIRMWARE_VERSION.as_bytes())
                    .build(),
            ),
            (1, [2, ..]) => self.reply(
                Writer::new(port::PLATFORM, 1)
                    .u8(2)
                    .bytes(DEVICE_TYPE.as_bytes())
                    .build(),
            ),
            (0, [1, rest @ ..]) => {
                let (ok, armed) = match rest.first() {
                    Some(&a) => self.supervisor.arm(a != 0),
                    None => (false, self.supervisor.is_armed()),
                };
                self.reply(
                    Writer::new(port::PLATFORM, 0)
                        .u8(1)
                        .u8(ok.into())
                        .u8(armed.into())
                        .build(),
                );
            }
            (0, [2, ..]) => {
                let (ok, not_crashed) = self.supervisor.recover();
                self.reply(
                    Writer::new(port::PLATFORM, 0)
                        .u8(2)
                        .u8(ok.into())
                        .u8(not_crashed.into())
                        .build(),
                );
            }
            (0, [3, ..]) => self.reply(Writer::new(port::PLATFORM, 0).build()),
            (0, _) => {
                if let Ok(p) = Packet::new(port::PLATFORM, 0, data) {
                    self.reply(p);
                }
            }
            _ => {}
        }
    }

    /// Where the planner starts from: the estimate when idle, else the current plan point.
    fn plan_origin(&mut self) -> (Vector3<f64>, f64) {
        let (p, _, yaw) = self.plan_state();
        (p, yaw)
    }

    /// Where a new plan starts: the current plan's point (position, velocity and
    /// acceleration, yaw), or, with none under way, the estimate's position and velocity
    /// (no acceleration), as `plan_go_to_from` takes them.
    fn plan_state(&mut self) -> (Vector3<f64>, (Vector3<f64>, Vector3<f64>), f64) {
        let s = self.sensed;
        let est = s.map_or((Vector3::zeros(), Default::default(), 0.0), |s| {
            let v = s.estimate.v;
            (s.estimate.p, (v, Vector3::zeros()), yaw_rad(&s))
        });
        if self.planner.state() == PlannerState::Idle {
            return est;
        }
        self.planner
            .sample(self.now_ms)
            .map_or(est, |p| (p.p, (p.v, p.a), p.yaw))
    }

    fn high_level(&mut self, data: &[u8]) -> u8 {
        let cmd = match hlc::decode(data) {
            Ok(c) => c,
            Err(_) => return hlc::ENOEXEC,
        };
        let mask = self.params.f("hlCommander.groupmask") as u8;
        let in_group = |g: u8| g == 0 || g & mask != 0;
        let blocked = !self.supervisor.can_fly();
        let now = self.now_ms;
        let refused = |r: Result<(), super::planner::PlannerError>| match r {
            Ok(()) => hlc::OK,
            Err(super::planner::PlannerError::Busy) => hlc::REFUSED,
            Err(super::planner::PlannerError::Invalid) => hlc::ENOEXEC,
        };
        match cmd {
            HlCommand::SetGroupMask(m) => {
                self.params.set("hlCommander.groupmask", m as f64);
                hlc::OK
            }
            HlCommand::Stop { group } => {
                if in_group(group) {
                    self.planner.stop();
                }
                hlc::OK
            }
            HlCommand::DefineTrajectory {
                id,
                location: _,
                kind,
                offset,
                pieces,
            } => match self.trajectories.get_mut(id as usize) {
                Some(slot) => {
                    *slot = Some(TrajectoryDef {
                        kind,
                        offset,
                        pieces,
                    });
                    hlc::OK
                }
                None => hlc::ENOEXEC,
            },
            // The firmware answers EBUSY before it looks at the group.
            _ if blocked => {
                self.planner.stop();
                hlc::EBUSY
            }
            HlCommand::Takeoff { group, .. }
            | HlCommand::Land { group, .. }
            | HlCommand::GoTo { group, .. }
            | HlCommand::Spiral { group }
            | HlCommand::StartTrajectory { group, .. }
                if !in_group(group) =>
            {
                hlc::OK
            }
            HlCommand::Takeoff {
                height,
                relative,
                yaw,
                duration,
                by_velocity,
                ..
            } => {
                let (here, yaw_now) = self.plan_origin();
                let (target, duration) = self.vertical_plan(
                    here.z,
                    height,
                    relative,
                    1.0,
                    duration,
                    by_velocity,
                    "hlCommander.vtoff",
                );
                refused(self.planner.takeoff(
                    now,
                    here,
                    yaw_now,
                    target,
                    yaw.map(|y| y as f64),
                    duration,
                ))
            }
            HlCommand::Land {
                height,
                relative,
                yaw,
                duration,
                by_velocity,
                ..
            } => {
                let (here, yaw_now) = self.plan_origin();
                let (target, duration) = self.vertical_plan(
                    here.z,
                    height,
                    relative,
                    -1.0,
                    duration,
                    by_velocity,
                    "hlCommander.vland",
                );
                refused(self.planner.land(
                    now,
                    here,
                    yaw_now,
                    target,
                    yaw.map(|y| y as f64),
                    duration,
                ))
            }
            HlCommand::GoTo {
                relative,
                linear,
                x,
                y,
                z,
                yaw,
                duration,
                ..
            } => {
                let (here, moving, yaw_now) = self.plan_state();
                refused(self.planner.go_to(
                    now,
                    here,
                    moving,
                    yaw_now,
                    Vector3::new(x as f64, y as f64, z as f64),
                    yaw as f64,
                    relative,
                    linear,
                    duration as f64,
                ))
            }
            HlCommand::Spiral { .. } => hlc::ENOEXEC,
            HlCommand::StartTrajectory {
                relative_position,
                relative_yaw,
                reversed,
                id,
                time_scale,
                ..
            } => {
                let Some(Some(def)) = self.trajectories.get(id as usize).copied() else {
                    return hlc::OK;
                };
                if def.pieces == 0 {
                    return hlc::ENOEXEC;
                }
                if def.kind != 0 {
                    // Compressed trajectories are not emulated.
                    return hlc::ENOEXEC;
                }
                let start = def.offset as usize;
                let end = start + def.pieces as usize * POLY4D_BYTES;
                let Some(bytes) = self.mem.trajectory().get(start..end) else {
                    return hlc::ENOEXEC;
                };
                let pieces: Vec<Poly4d> = bytes
                    .chunks(POLY4D_BYTES)
                    .filter_map(Poly4d::parse)
                    .collect();
                if pieces.len() != def.pieces as usize {
                    return hlc::ENOEXEC;
                }
                let (here, yaw_now) = self.plan_origin();
                // Where the trajectory starts: its first point, or flown reversed its last
                // (crazyflie-firmware `startTrajectory`: `piecewise_eval_reversed` at its
                // beginning when reversed).
                let Some((start_p, start_yaw)) = trajectory_start(&pieces, reversed) else {
                    return hlc::ENOEXEC;
                };
                let offset = if relative_position {
                    here - start_p
                } else {
                    Vector3::zeros()
                };
                // As in the firmware, the yaw is relative only with the position.
                let yaw_offset = if relative_position && relative_yaw {
                    yaw_now - start_yaw
                } else {
                    0.0
                };
                refused(self.planner.start_trajectory(
                    now,
                    pieces,
                    time_scale as f64,
                    offset,
                    yaw_offset,
                    reversed,
                ))
            }
        }
    }

    /// Target height and duration of a take-off (`sign` 1) or landing (`sign` -1): the height
    /// is absolute, or relative to `z` (up for take-off, down for landing); `duration` is in
    /// seconds, or a velocity when `by_velocity` (0 or less: the `default_v` param).
    #[allow(clippy::too_many_arguments)]
    fn vertical_plan(
        &self,
        z: f64,
        height: f32,
        relative: bool,
        sign: f64,
        duration: f32,
        by_velocity: bool,
        default_v: &str,
    ) -> (f64, f64) {
        let target = if relative {
            z + sign * height as f64
        } else {
            height as f64
        };
        let duration = if by_velocity {
            let v = if duration > 0.0 {
                duration as f64
            } else {
                self.params.f(default_v)
            };
            (target - z).abs() / v
        } else {
            duration as f64
        };
        (target, duration)
    }

    fn info(&self) -> u16 {
        self.supervisor
            .info(self.planner.state(), self.planner.finished(self.now_ms))
    }

    /// What the log variables read now.
    pub fn telemetry(&self) -> Telemetry {
        let s = self.sensed;
        // Until the sensors are calibrated the stabilizer, the estimator with it, has not
        // run (stabilizer.c waits for `sensorsAreCalibrated`): the state estimate reads what
        // it booted with, zero, wherever the drone is.
        let running = self.calibration.is_done();
        let est = s.map(|s| s.estimate).filter(|_| running);
        // Not yet running (before the calibration): still its initial uncertainty.
        let dt = if running {
            self.now_ms.saturating_sub(self.kalman_reset_ms) as f64 / 1000.0
        } else {
            0.0
        };
        let floor = self.cfg.position_sigma.powi(2);
        let decay = (-dt / 0.15).exp();
        let t = s.map_or(0.0, |s| s.unfixed_s);
        let (qxy, qz) = PROC_NOISE_ACC;
        let (vxy, vz) = (unfixed_variance(qxy, t), unfixed_variance(qz, t));
        let unfixed = Vector3::new(vxy, vxy, vz);
        let (p, v, a, _) = match self.commander.setpoint() {
            Setpoint::Position { p, v, a, yaw_deg } => (*p, *v, *a, *yaw_deg),
            _ => (Vector3::zeros(), Vector3::zeros(), Vector3::zeros(), 0.0),
        };
        let vbat = self.battery.voltage();
        let pm_state = if vbat < self.params.f("pm.criticalLowVoltage") {
            4
        } else if vbat < self.params.f("pm.lowVoltage") {
            3
        } else {
            0
        };
        Telemetry {
            p: est.map_or(Vector3::zeros(), |e| e.p),
            v: est.map_or(Vector3::zeros(), |e| e.v),
            a_g: s.map_or(Vector3::zeros(), |s| s.accel / 9.81),
            rpy_deg: est.map_or(Vector3::zeros(), |e| e.rpy_deg),
            q: s.map_or([0.0, 0.0, 0.0, 1.0], |s| {
                let q = s.attitude.quaternion();
                [q.i, q.j, q.k, q.w]
            }),
            rates_deg: est.map_or(Vector3::zeros(), |e| e.rates_deg),
            vbat,
            pm_state,
            battery_level: (self.battery.charge * 100.0).round() as u8,
            supervisor_info: self.info(),
            var_pos: Vector3::new(10000.0, 10000.0, 1.0) * decay + Vector3::repeat(floor) + unfixed,
            var_vel: 1e-4 * decay + floor,
            var_att: 1e-4 * decay + 1e-6,
            loc_srv: self.loc.0,
            loc_srv_tick: self.loc.1,
            rssi: 40,
            target: [p, v, a],
            stabilizer: [
                0.0,
                0.0,
                0.0,
                self.motors.iter().map(|&m| m as f64).sum::<f64>() / 4.0,
            ],
            motors: self.motors,
        }
    }

    /// One 1 kHz tick: the high-level commander (100 Hz), the supervisor (25 Hz), the
    /// watchdog, the battery and the log; returns the controller's setpoint.
    pub fn tick(&mut self, sensed: &Sensed) -> Control {
        self.now_ms += 1;
        let now = self.now_ms;
        self.sensed = Some(*sensed);
        self.battery.drain(&self.motors);
        let was_calibrated = self.calibration.is_done();
        if !self.calibration.update(now, &sensed.estimate.rates_deg) {
            // The stabilizer waits for the sensors: no control, motors off; the rest runs.
            return self.uncalibrated(now);
        }
        if !was_calibrated {
            // The estimator starts now, from its initial uncertainty.
            self.kalman_reset_ms = now;
        }

        if now.is_multiple_of(10) && self.commander.priority() <= PRIORITY_HIGH_LEVEL {
            if !self.supervisor.can_fly() {
                self.planner.stop();
            }
            let hl = match self.planner.sample(now) {
                Some(pt) => Setpoint::Position {
                    p: pt.p,
                    v: pt.v,
                    a: pt.a,
                    yaw_deg: pt.yaw.to_degrees(),
                },
                None => Setpoint::Off,
            };
            self.commander.offer(hl, PRIORITY_HIGH_LEVEL, now);
        }
        if now.is_multiple_of(40) {
            let acc = sensed.acc_body_g;
            let inputs = supervisor::Inputs {
                now_ms: now,
                setpoint_age_ms: self.commander.age_ms(now),
                motors_running: self.motors.iter().any(|&m| m > 0),
                acc_z_g: acc.z,
                free_fall: acc.iter().all(|a| a.abs() < 0.1),
                tumble_check: self.params.f("supervisor.tmblChckEn") != 0.0,
                stop_param: self.params.f("stabilizer.stop") != 0.0,
                preflight_timeout_ms: self.params.f("supervisor.prefltTimeout") as u64,
                landed_timeout_ms: self.params.f("supervisor.landedTimeout") as u64,
            };
            self.supervisor.update(&inputs);
        }

        let setpoint = if !self.supervisor.motors_allowed() {
            Setpoint::Off
        } else if self.supervisor.levelling_out() {
            level_out(self.commander.setpoint())
        } else {
            *self.commander.setpoint()
        };

        self.logs(now);
        Control {
            setpoint,
            controller: self.controller,
        }
    }

    /// A tick before the sensors are calibrated: the log task runs, the stabilizer does not.
    fn uncalibrated(&mut self, now: u64) -> Control {
        self.logs(now);
        Control {
            setpoint: Setpoint::Off,
            controller: self.controller,
        }
    }

    /// The log task's share of tick `now`: due blocks into the transmit queue.
    fn logs(&mut self, now: u64) {
        let linked = self
            .last_rx_ms
            .is_some_and(|t| now.saturating_sub(t) <= LINK_TIMEOUT_MS);
        if self.log.due(now) {
            let telemetry = self.telemetry();
            let mut fresh = std::mem::take(&mut self.fresh);
            self.log.tick(now, &telemetry, &mut fresh);
            if !linked && !fresh.is_empty() {
                // A block fired with no link: the firmware deletes every block and flushes
                // the transmit queue (`logReset`, `crtpReset`).
                fresh.clear();
                self.outbox.clear();
                self.log.reset();
            }
            for p in fresh.drain(..) {
                if self.outbox.len() < TX_QUEUE {
                    self.outbox.push_back(p);
                } else {
                    self.log_dropped += 1;
                }
            }
            self.fresh = fresh;
        }
    }
}

/// Where a trajectory of `pieces` starts (position, yaw): the start of its first piece, or,
/// flown `reversed`, the end of its last.
fn trajectory_start(pieces: &[Poly4d], reversed: bool) -> Option<(Vector3<f64>, f64)> {
    if reversed {
        let last = pieces.last()?;
        let t = last.duration as f64;
        let at = |c: &[f32; 8]| Poly4d::eval(c, t).0;
        Some((
            Vector3::new(at(&last.x), at(&last.y), at(&last.z)),
            at(&last.yaw),
        ))
    } else {
        let first = pieces.first()?;
        let p = Vector3::new(first.x[0] as f64, first.y[0] as f64, first.z[0] as f64);
        Some((p, first.yaw[0] as f64))
    }
}

/// The watchdog's level-out: roll and pitch 0, no yaw rate, the vertical command kept.
fn level_out(s: &Setpoint) -> Setpoint {
    let vertical = match *s {
        Setpoint::Position { p, .. } => Vertical::Height(p.z),
        Setpoint::Velocity { z: Some(z), .. } => Vertical::Height(z),
        Setpoint::Velocity { v, .. } => Vertical::Rate(v.z),
        Setpoint::Attitude { vertical, .. } => vertical,
        Setpoint::Off => return Setpoint::Off,
    };
    Setpoint::Attitude {
        roll: 0.0,
        pitch: 0.0,
        yaw_rate: 0.0,
        vertical,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_reversed_trajectory_starts_where_its_last_piece_ends() {
        // One piece, 2 s: x = 1 + 0.5 t, yaw = 0.1 t.
        let mut c = [0.0f32; 8];
        c[0] = 1.0;
        c[1] = 0.5;
        let mut yaw = [0.0f32; 8];
        yaw[1] = 0.1;
        let piece = Poly4d {
            x: c,
            y: [0.0; 8],
            z: [0.0; 8],
            yaw,
            duration: 2.0,
        };
        let (p, y) = trajectory_start(&[piece], false).unwrap();
        assert_eq!((p, y), (Vector3::new(1.0, 0.0, 0.0), 0.0));
        let (p, y) = trajectory_start(&[piece], true).unwrap();
        assert!((p - Vector3::new(2.0, 0.0, 0.0)).norm() < 1e-6, "{p:?}");
        assert!((y - 0.2).abs() < 1e-6, "{y}");
        assert_eq!(trajectory_start(&[], true), None);
    }
}
