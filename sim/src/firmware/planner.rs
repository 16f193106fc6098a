//! The high-level commander's planner: take-off, land and go-to as one 7th-order polynomial
//! per axis (zero velocity, acceleration and jerk at both ends) over the requested duration,
//! sampled as position, velocity and acceleration. Pure: times are the firmware clock in ms.

use nalgebra::Vector3;

/// What the planner is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlannerState {
    /// No plan: the high-level commander's output is "motors off".
    Idle,
    /// Following or holding a plan.
    Flying,
    /// Following a landing plan; Idle when it ends.
    Landing,
}

/// A planner setpoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanPoint {
    /// Position, m.
    pub p: Vector3<f64>,
    /// Velocity, m/s.
    pub v: Vector3<f64>,
    /// Acceleration, m/s^2.
    pub a: Vector3<f64>,
    /// Yaw, rad.
    pub yaw: f64,
}

/// One piece of a poly4d trajectory: 7th-order polynomials (coefficients from t^0 up) in x, y,
/// z and yaw, over `duration` seconds. On the wire (trajectory memory): 33 f32, 132 bytes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Poly4d {
    /// x coefficients.
    pub x: [f32; 8],
    /// y coefficients.
    pub y: [f32; 8],
    /// z coefficients.
    pub z: [f32; 8],
    /// yaw coefficients (rad).
    pub yaw: [f32; 8],
    /// Duration, s.
    pub duration: f32,
}

/// Bytes of one poly4d piece in trajectory memory.
pub const POLY4D_BYTES: usize = 132;

impl Poly4d {
    /// Reads a piece from 132 bytes of trajectory memory.
    pub fn parse(b: &[u8]) -> Option<Poly4d> {
        let b = b.get(..POLY4D_BYTES)?;
        let f = |k: usize| f32::from_le_bytes([b[4 * k], b[4 * k + 1], b[4 * k + 2], b[4 * k + 3]]);
        let coeffs = |start: usize| std::array::from_fn(|i| f(start + i));
        let p = Poly4d {
            x: coeffs(0),
            y: coeffs(8),
            z: coeffs(16),
            yaw: coeffs(24),
            duration: f(32),
        };
        (p.duration.is_finite() && p.duration > 0.0).then_some(p)
    }

    pub(crate) fn eval(c: &[f32; 8], t: f64) -> (f64, f64, f64) {
        // Horner's rule on the polynomial and on its first two derivatives.
        let (mut p, mut v, mut a) = (0.0, 0.0, 0.0);
        for k in (0..8).rev() {
            p = p * t + c[k] as f64;
        }
        for k in (1..8).rev() {
            v = v * t + c[k] as f64 * k as f64;
        }
        for k in (2..8).rev() {
            a = a * t + c[k] as f64 * (k * (k - 1)) as f64;
        }
        (p, v, a)
    }
}

#[derive(Debug, Clone, PartialEq)]
struct Trajectory {
    start_ms: u64,
    pieces: Vec<Poly4d>,
    time_scale: f64,
    offset: Vector3<f64>,
    yaw_offset: f64,
    reversed: bool,
}

impl Trajectory {
    fn total(&self) -> f64 {
        self.pieces.iter().map(|p| p.duration as f64).sum()
    }

    fn sample(&self, now_ms: u64) -> (PlanPoint, bool) {
        let total = self.total();
        let elapsed = now_ms.saturating_sub(self.start_ms) as f64 / 1000.0 / self.time_scale;
        let done = elapsed >= total;
        let mut t = elapsed.min(total);
        if self.reversed {
            t = total - t;
        }
        let mut k = 0;
        while k + 1 < self.pieces.len() && t > self.pieces[k].duration as f64 {
            t -= self.pieces[k].duration as f64;
            k += 1;
        }
        let piece = &self.pieces[k];
        let t = t.min(piece.duration as f64);
        let (x, vx, ax) = Poly4d::eval(&piece.x, t);
        let (y, vy, ay) = Poly4d::eval(&piece.y, t);
        let (z, vz, az) = Poly4d::eval(&piece.z, t);
        let (yaw, _, _) = Poly4d::eval(&piece.yaw, t);
        let sign = if self.reversed { -1.0 } else { 1.0 };
        let (vs, as_) = (
            sign / self.time_scale,
            1.0 / (self.time_scale * self.time_scale),
        );
        let still = done;
        (
            PlanPoint {
                p: Vector3::new(x, y, z) + self.offset,
                v: if still {
                    Vector3::zeros()
                } else {
                    Vector3::new(vx, vy, vz) * vs
                },
                a: if still {
                    Vector3::zeros()
                } else {
                    Vector3::new(ax, ay, az) * as_
                },
                yaw: yaw + self.yaw_offset,
            },
            done,
        )
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Segment {
    start_ms: u64,
    duration_ms: u64,
    from: Vector3<f64>,
    to: Vector3<f64>,
    yaw_from: f64,
    yaw_to: f64,
    /// Straight, at constant speed (a linear go-to), instead of the smooth profile.
    linear: bool,
    /// The smooth profile's velocity and acceleration at its start (a go-to from a plan
    /// under way starts from where that plan was going); it ends at rest.
    v0: Vector3<f64>,
    a0: Vector3<f64>,
}

/// Why the planner refuses a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PlannerError {
    /// Take-off while already flying, or a go-to while idle.
    #[error("the planner is busy or idle for this command")]
    Busy,
    /// A duration that is not positive and finite, or a target that is not finite.
    #[error("invalid argument")]
    Invalid,
}

/// The planner.
#[derive(Debug, Clone, PartialEq)]
pub struct Planner {
    state: PlannerState,
    segment: Option<Segment>,
    trajectory: Option<Trajectory>,
    hold: PlanPoint,
}

/// The signed turn from `from` to `to` (rad) the short way round, in [-pi, pi).
pub fn shortest_turn(from: f64, to: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    (to - from + PI).rem_euclid(TAU) - PI
}

/// s(t), s'(t), s''(t) of the rest-to-rest 7th-order polynomial on t in [0, 1].
pub fn smooth_step(t: f64) -> (f64, f64, f64) {
    let t = t.clamp(0.0, 1.0);
    let (t2, t3) = (t * t, t * t * t);
    let t4 = t2 * t2;
    let s = t4 * (35.0 + t * (-84.0 + t * (70.0 - 20.0 * t)));
    let ds = t3 * (140.0 + t * (-420.0 + t * (420.0 - 140.0 * t)));
    let dds = t2 * (420.0 + t * (-1680.0 + t * (2100.0 - 840.0 * t)));
    (s, ds, dds)
}

/// h(t), h'(t), h''(t) of the 7th-order polynomials on t in [0, 1] that start with unit
/// velocity (`hv`) or unit acceleration (`ha`), everything else zero at both ends: added to
/// [`smooth_step`], a piece from a moving start to rest, as the firmware's
/// `piecewise_plan_7th_order_no_jerk` plans it.
pub fn moving_start(t: f64) -> ((f64, f64, f64), (f64, f64, f64)) {
    let t = t.clamp(0.0, 1.0);
    let (t2, t3) = (t * t, t * t * t);
    let (t4, t5) = (t2 * t2, t2 * t3);
    let hv = (
        t - 20.0 * t4 + 45.0 * t5 - 36.0 * t3 * t3 + 10.0 * t4 * t3,
        1.0 - 80.0 * t3 + 225.0 * t4 - 216.0 * t5 + 70.0 * t3 * t3,
        -240.0 * t2 + 900.0 * t3 - 1080.0 * t4 + 420.0 * t5,
    );
    let ha = (
        0.5 * t2 - 5.0 * t4 + 10.0 * t5 - 7.5 * t3 * t3 + 2.0 * t4 * t3,
        t - 20.0 * t3 + 50.0 * t4 - 45.0 * t5 + 14.0 * t3 * t3,
        1.0 - 60.0 * t2 + 200.0 * t3 - 225.0 * t4 + 84.0 * t5,
    );
    (hv, ha)
}

impl Default for Planner {
    fn default() -> Self {
        Self::new()
    }
}

impl Planner {
    /// An idle planner.
    pub fn new() -> Self {
        Planner {
            state: PlannerState::Idle,
            segment: None,
            trajectory: None,
            hold: PlanPoint {
                p: Vector3::zeros(),
                v: Vector3::zeros(),
                a: Vector3::zeros(),
                yaw: 0.0,
            },
        }
    }

    /// The state.
    pub fn state(&self) -> PlannerState {
        self.state
    }

    /// True when the current plan has ended (or there is none).
    pub fn finished(&self, now_ms: u64) -> bool {
        if let Some(t) = &self.trajectory {
            return t.sample(now_ms).1;
        }
        self.segment
            .is_none_or(|s| now_ms >= s.start_ms.saturating_add(s.duration_ms))
    }

    /// Flies `pieces` from now, shifted by `offset` and `yaw_offset`, `time_scale` times
    /// slower, backwards when `reversed`. Not while landing... any state is allowed, as in the
    /// firmware.
    pub fn start_trajectory(
        &mut self,
        now_ms: u64,
        pieces: Vec<Poly4d>,
        time_scale: f64,
        offset: Vector3<f64>,
        yaw_offset: f64,
        reversed: bool,
    ) -> Result<(), PlannerError> {
        if pieces.is_empty() || !(time_scale.is_finite() && time_scale > 0.0) {
            return Err(PlannerError::Invalid);
        }
        self.segment = None;
        self.trajectory = Some(Trajectory {
            start_ms: now_ms,
            pieces,
            time_scale,
            offset,
            yaw_offset,
            reversed,
        });
        self.state = PlannerState::Flying;
        Ok(())
    }

    fn plan(
        &mut self,
        now_ms: u64,
        from: Vector3<f64>,
        yaw_from: f64,
        to: Vector3<f64>,
        yaw_to: f64,
        duration_s: f64,
    ) -> Result<(), PlannerError> {
        let valid = duration_s.is_finite()
            && duration_s > 0.0
            && to.iter().all(|v| v.is_finite())
            && yaw_to.is_finite();
        if !valid {
            return Err(PlannerError::Invalid);
        }
        self.trajectory = None;
        self.segment = Some(Segment {
            start_ms: now_ms,
            // At most a day: the sums of times below stay far from overflow.
            duration_ms: (duration_s * 1000.0).round().clamp(1.0, 86_400_000.0) as u64,
            from,
            to,
            yaw_from,
            yaw_to,
            linear: false,
            v0: Vector3::zeros(),
            a0: Vector3::zeros(),
        });
        Ok(())
    }

    /// Take off from `here` (with yaw `yaw_now`) to absolute height `height` in `duration_s`.
    /// Only from Idle.
    pub fn takeoff(
        &mut self,
        now_ms: u64,
        here: Vector3<f64>,
        yaw_now: f64,
        height: f64,
        yaw: Option<f64>,
        duration_s: f64,
    ) -> Result<(), PlannerError> {
        if self.state != PlannerState::Idle {
            return Err(PlannerError::Busy);
        }
        let to = Vector3::new(here.x, here.y, height);
        self.plan(
            now_ms,
            here,
            yaw_now,
            to,
            yaw.unwrap_or(yaw_now),
            duration_s,
        )?;
        self.state = PlannerState::Flying;
        Ok(())
    }

    /// Land from `here` to absolute height `height` in `duration_s`; Idle at the end. Refused
    /// only while already landing.
    pub fn land(
        &mut self,
        now_ms: u64,
        here: Vector3<f64>,
        yaw_now: f64,
        height: f64,
        yaw: Option<f64>,
        duration_s: f64,
    ) -> Result<(), PlannerError> {
        if self.state == PlannerState::Landing {
            return Err(PlannerError::Busy);
        }
        let to = Vector3::new(here.x, here.y, height);
        self.plan(
            now_ms,
            here,
            yaw_now,
            to,
            yaw.unwrap_or(yaw_now),
            duration_s,
        )?;
        self.state = PlannerState::Landing;
        Ok(())
    }

    /// Go to `target` (absolute, or relative to `here`) in `duration_s`, from any state;
    /// `linear`: on a straight line at constant speed, as the firmware's `plan_go_to_from`
    /// plans it (a 7th-order piece whose ends both move at the mean velocity, no acceleration:
    /// the line itself), else on the smooth profile from `moving` (the velocity and
    /// acceleration at `here`: where a plan under way was going) to rest.
    #[allow(clippy::too_many_arguments)]
    pub fn go_to(
        &mut self,
        now_ms: u64,
        here: Vector3<f64>,
        moving: (Vector3<f64>, Vector3<f64>),
        yaw_now: f64,
        target: Vector3<f64>,
        yaw: f64,
        relative: bool,
        linear: bool,
        duration_s: f64,
    ) -> Result<(), PlannerError> {
        let (to, yaw_to) = if relative {
            (here + target, yaw_now + yaw)
        } else {
            (target, yaw)
        };
        let moving_ok = moving
            .0
            .iter()
            .chain(moving.1.iter())
            .all(|c| c.is_finite());
        self.plan(now_ms, here, yaw_now, to, yaw_to, duration_s)?;
        if let Some(s) = self.segment.as_mut() {
            s.linear = linear;
            if !linear && moving_ok {
                (s.v0, s.a0) = moving;
            }
        }
        self.state = PlannerState::Flying;
        Ok(())
    }

    /// Stop: back to Idle (motors off).
    pub fn stop(&mut self) {
        self.state = PlannerState::Idle;
        self.segment = None;
        self.trajectory = None;
    }

    /// The setpoint at `now_ms`, or None when Idle. A landing plan that has ended makes the
    /// planner Idle.
    pub fn sample(&mut self, now_ms: u64) -> Option<PlanPoint> {
        if self.state == PlannerState::Idle {
            return None;
        }
        if let Some(t) = &self.trajectory {
            return Some(t.sample(now_ms).0);
        }
        let seg = self.segment?;
        let t_ms = now_ms.saturating_sub(seg.start_ms);
        if t_ms >= seg.duration_ms {
            self.hold = PlanPoint {
                p: seg.to,
                v: Vector3::zeros(),
                a: Vector3::zeros(),
                yaw: seg.yaw_from + shortest_turn(seg.yaw_from, seg.yaw_to),
            };
            if self.state == PlannerState::Landing {
                self.stop();
                return None;
            }
            return Some(self.hold);
        }
        let dur = seg.duration_ms as f64 / 1000.0;
        let u = t_ms as f64 / seg.duration_ms as f64;
        let (s, ds, dds) = if seg.linear {
            (u, 1.0, 0.0)
        } else {
            smooth_step(u)
        };
        let delta = seg.to - seg.from;
        let ((hv, dhv, ddhv), (ha, dha, ddha)) = moving_start(u);
        let (v0, a0) = (seg.v0 * dur, seg.a0 * (dur * dur));
        Some(PlanPoint {
            p: seg.from + delta * s + v0 * hv + a0 * ha,
            v: (delta * ds + v0 * dhv + a0 * dha) / dur,
            a: (delta * dds + v0 * ddhv + a0 * ddha) / (dur * dur),
            yaw: seg.yaw_from + shortest_turn(seg.yaw_from, seg.yaw_to) * s,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smooth_step_ends_at_rest() {
        assert_eq!(smooth_step(0.0), (0.0, 0.0, 0.0));
        let (s, ds, dds) = smooth_step(1.0);
        assert!((s - 1.0).abs() < 1e-12 && ds.abs() < 1e-9 && dds.abs() < 1e-9);
        let h = 1e-6;
        for k in 1..100 {
            let t = k as f64 / 100.0;
            let (s0, d0, a0) = smooth_step(t);
            let (s1, d1, _) = smooth_step(t + h);
            assert!(((s1 - s0) / h - d0).abs() < 1e-4);
            assert!(((d1 - d0) / h - a0).abs() < 1e-3);
        }
    }

    #[test]
    fn takeoff_hover_land_cycle() {
        let mut p = Planner::new();
        assert_eq!(p.sample(0), None);
        let ground = Vector3::new(1.0, 2.0, 0.0);
        p.takeoff(1000, ground, 0.0, 0.5, None, 2.0).unwrap();
        assert_eq!(
            p.takeoff(1000, ground, 0.0, 0.5, None, 2.0),
            Err(PlannerError::Busy)
        );
        let mid = p.sample(2000).unwrap();
        assert!(
            (mid.p.z - 0.25).abs() < 1e-12,
            "half way in time is half way up"
        );
        assert!(mid.v.z > 0.0);
        let top = p.sample(3500).unwrap();
        assert_eq!(top.p, Vector3::new(1.0, 2.0, 0.5));
        assert_eq!(p.state(), PlannerState::Flying);
        p.land(4000, top.p, 0.0, 0.0, None, 1.0).unwrap();
        assert_eq!(
            p.land(4100, top.p, 0.0, 0.0, None, 1.0),
            Err(PlannerError::Busy),
            "refused while landing"
        );
        assert!(p.sample(4500).unwrap().p.z < 0.5);
        assert_eq!(p.sample(5000), None);
        assert_eq!(p.state(), PlannerState::Idle);
        assert!(
            p.land(6000, top.p, 0.0, 0.0, None, 1.0).is_ok(),
            "allowed from Idle"
        );
    }

    #[test]
    fn yaw_turns_the_short_way() {
        let d = 170f64.to_radians();
        assert!((shortest_turn(d, -d) - 20f64.to_radians()).abs() < 1e-12);
        assert!((shortest_turn(-d, d) + 20f64.to_radians()).abs() < 1e-12);
        let mut p = Planner::new();
        p.takeoff(0, Vector3::zeros(), d, 1.0, Some(-d), 1.0)
            .unwrap();
        let mid = p.sample(500).unwrap();
        assert!(
            (mid.yaw - 180f64.to_radians()).abs() < 1e-9,
            "{}",
            mid.yaw.to_degrees()
        );
    }

    #[test]
    fn huge_durations_do_not_overflow() {
        let mut p = Planner::new();
        p.takeoff(u64::MAX / 2, Vector3::zeros(), 0.0, 1.0, None, 1e30)
            .unwrap();
        assert!(!p.finished(u64::MAX / 2 + 1000));
        assert!(p.finished(u64::MAX));
        assert!(p.sample(u64::MAX).is_some());
    }

    #[test]
    fn poly4d_trajectory() {
        // x(t) = t (1 m/s), z = 1, two pieces of 1 s; bytes as in trajectory memory.
        let mut bytes = Vec::new();
        for _ in 0..2 {
            let mut c = [0f32; 33];
            c[1] = 1.0;
            c[16] = 1.0;
            c[32] = 1.0;
            bytes.extend(c.iter().flat_map(|v| v.to_le_bytes()));
        }
        let pieces: Vec<Poly4d> = bytes
            .chunks(POLY4D_BYTES)
            .filter_map(Poly4d::parse)
            .collect();
        assert_eq!(pieces.len(), 2);
        let mut p = Planner::new();
        p.start_trajectory(
            0,
            pieces.clone(),
            1.0,
            Vector3::new(0.0, 1.0, 0.0),
            0.0,
            false,
        )
        .unwrap();
        let s = p.sample(500).unwrap();
        assert!((s.p - Vector3::new(0.5, 1.0, 1.0)).norm() < 1e-9 && (s.v.x - 1.0).abs() < 1e-9);
        let s = p.sample(1500).unwrap();
        assert!(
            (s.p.x - 0.5).abs() < 1e-9,
            "the second piece restarts its own clock"
        );
        assert!(p.finished(2000));
        p.start_trajectory(0, pieces, 2.0, Vector3::zeros(), 0.0, true)
            .unwrap();
        let s = p.sample(1000).unwrap();
        assert!(
            (s.v.x + 0.5).abs() < 1e-9,
            "reversed and twice as slow: {s:?}"
        );
        assert!(Poly4d::parse(&[0; 10]).is_none());
    }

    #[test]
    fn go_to_relative_and_bad_arguments() {
        let mut p = Planner::new();
        p.takeoff(0, Vector3::zeros(), 0.0, 1.0, None, 1.0).unwrap();
        let here = p.sample(1000).unwrap().p;
        let rest = (Vector3::zeros(), Vector3::zeros());
        p.go_to(
            1000,
            here,
            rest,
            0.0,
            Vector3::new(1.0, 0.0, 0.0),
            0.0,
            true,
            false,
            2.0,
        )
        .unwrap();
        assert_eq!(p.sample(3000).unwrap().p, Vector3::new(1.0, 0.0, 1.0));
        assert_eq!(
            p.go_to(
                3000,
                here,
                rest,
                0.0,
                Vector3::zeros(),
                0.0,
                false,
                false,
                f64::NAN
            ),
            Err(PlannerError::Invalid)
        );
    }

    #[test]
    fn a_linear_go_to_flies_the_straight_line_at_constant_speed() {
        let mut p = Planner::new();
        p.takeoff(0, Vector3::zeros(), 0.0, 1.0, None, 1.0).unwrap();
        let here = p.sample(1000).unwrap().p;
        let to = Vector3::new(2.0, 0.0, 1.0);
        let rest = (Vector3::zeros(), Vector3::zeros());
        p.go_to(1000, here, rest, 0.0, to, 0.0, false, true, 2.0)
            .unwrap();
        for t in [1000, 1500, 2000, 2900] {
            let s = p.sample(t).unwrap();
            let u = (t - 1000) as f64 / 2000.0;
            assert!(
                (s.p - (here + (to - here) * u)).norm() < 1e-12,
                "{t}: {:?}",
                s.p
            );
            assert!((s.v - (to - here) / 2.0).norm() < 1e-12, "{t}: {:?}", s.v);
            assert_eq!(s.a, Vector3::zeros());
        }
        let end = p.sample(3000).unwrap();
        assert_eq!((end.p, end.v), (to, Vector3::zeros()));
        // The smooth one from rest starts at rest.
        p.go_to(3000, to, rest, 0.0, here, 0.0, false, false, 2.0)
            .unwrap();
        assert_eq!(p.sample(3000).unwrap().v, Vector3::zeros());
    }

    #[test]
    fn a_smooth_go_to_from_a_moving_plan_starts_at_its_velocity_and_acceleration() {
        let mut p = Planner::new();
        let (here, to) = (Vector3::new(0.0, 0.0, 1.0), Vector3::new(1.0, 0.0, 1.0));
        let moving = (Vector3::new(0.5, -0.2, 0.1), Vector3::new(-1.0, 0.3, 0.0));
        p.go_to(1000, here, moving, 0.0, to, 0.0, false, false, 2.0)
            .unwrap();
        let start = p.sample(1000).unwrap();
        assert!((start.p - here).norm() < 1e-12);
        assert!((start.v - moving.0).norm() < 1e-12, "{:?}", start.v);
        assert!((start.a - moving.1).norm() < 1e-12, "{:?}", start.a);
        // Its samples are continuous, and it ends at rest at the target.
        let mut last = start;
        for t in 1001..3000 {
            let s = p.sample(t).unwrap();
            assert!((s.p - (last.p + last.v * 0.001)).norm() < 1e-5, "{t}");
            last = s;
        }
        let end = p.sample(2999).unwrap();
        assert!((end.p - to).norm() < 1e-6 && end.v.norm() < 1e-3, "{end:?}");
        // Moving numbers that are not finite: from rest.
        let nan = Vector3::repeat(f64::NAN);
        p.go_to(4000, here, (nan, nan), 0.0, to, 0.0, false, false, 2.0)
            .unwrap();
        assert_eq!(p.sample(4000).unwrap().v, Vector3::zeros());
    }
}
