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

#[derive(Debug, Clone, Copy, PartialEq)]
struct Segment {
    start_ms: u64,
    duration_ms: u64,
    from: Vector3<f64>,
    to: Vector3<f64>,
    yaw_from: f64,
    yaw_to: f64,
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
    hold: PlanPoint,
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
        self.segment
            .is_none_or(|s| now_ms >= s.start_ms + s.duration_ms)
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
        self.segment = Some(Segment {
            start_ms: now_ms,
            duration_ms: (duration_s * 1000.0).round().max(1.0) as u64,
            from,
            to,
            yaw_from,
            yaw_to,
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

    /// Land from `here` to absolute height `height` in `duration_s`; Idle at the end.
    pub fn land(
        &mut self,
        now_ms: u64,
        here: Vector3<f64>,
        yaw_now: f64,
        height: f64,
        yaw: Option<f64>,
        duration_s: f64,
    ) -> Result<(), PlannerError> {
        if self.state == PlannerState::Idle {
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

    /// Go to `target` (absolute, or relative to `here`) in `duration_s`. Not while Idle.
    #[allow(clippy::too_many_arguments)]
    pub fn go_to(
        &mut self,
        now_ms: u64,
        here: Vector3<f64>,
        yaw_now: f64,
        target: Vector3<f64>,
        yaw: f64,
        relative: bool,
        duration_s: f64,
    ) -> Result<(), PlannerError> {
        if self.state == PlannerState::Idle {
            return Err(PlannerError::Busy);
        }
        let (to, yaw_to) = if relative {
            (here + target, yaw_now + yaw)
        } else {
            (target, yaw)
        };
        self.plan(now_ms, here, yaw_now, to, yaw_to, duration_s)?;
        self.state = PlannerState::Flying;
        Ok(())
    }

    /// Stop: back to Idle (motors off).
    pub fn stop(&mut self) {
        self.state = PlannerState::Idle;
        self.segment = None;
    }

    /// The setpoint at `now_ms`, or None when Idle. A landing plan that has ended makes the
    /// planner Idle.
    pub fn sample(&mut self, now_ms: u64) -> Option<PlanPoint> {
        if self.state == PlannerState::Idle {
            return None;
        }
        let seg = self.segment?;
        let t_ms = now_ms.saturating_sub(seg.start_ms);
        if t_ms >= seg.duration_ms {
            self.hold = PlanPoint {
                p: seg.to,
                v: Vector3::zeros(),
                a: Vector3::zeros(),
                yaw: seg.yaw_to,
            };
            if self.state == PlannerState::Landing {
                self.stop();
                return None;
            }
            return Some(self.hold);
        }
        let dur = seg.duration_ms as f64 / 1000.0;
        let (s, ds, dds) = smooth_step(t_ms as f64 / seg.duration_ms as f64);
        let delta = seg.to - seg.from;
        Some(PlanPoint {
            p: seg.from + delta * s,
            v: delta * (ds / dur),
            a: delta * (dds / (dur * dur)),
            yaw: seg.yaw_from + (seg.yaw_to - seg.yaw_from) * s,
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
        assert!(p.sample(4500).unwrap().p.z < 0.5);
        assert_eq!(p.sample(5000), None);
        assert_eq!(p.state(), PlannerState::Idle);
        assert_eq!(
            p.land(6000, top.p, 0.0, 0.0, None, 1.0),
            Err(PlannerError::Busy)
        );
    }

    #[test]
    fn go_to_relative_and_bad_arguments() {
        let mut p = Planner::new();
        p.takeoff(0, Vector3::zeros(), 0.0, 1.0, None, 1.0).unwrap();
        let here = p.sample(1000).unwrap().p;
        p.go_to(1000, here, 0.0, Vector3::new(1.0, 0.0, 0.0), 0.0, true, 2.0)
            .unwrap();
        assert_eq!(p.sample(3000).unwrap().p, Vector3::new(1.0, 0.0, 1.0));
        assert_eq!(
            p.go_to(3000, here, 0.0, Vector3::zeros(), 0.0, false, f64::NAN),
            Err(PlannerError::Invalid)
        );
    }
}
