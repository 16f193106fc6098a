//! The formation's reference trajectory r(t): piecewise linear through waypoints (the paper's
//! Remark 1), so r'(t) = v0 is constant on each leg. A leg without a target holds.
//!
//! Time is the law phase's clock, starting at 0; before 0 r holds the start point, after the
//! last leg it holds the last point.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// What one leg of the reference asks for: move to `to` (or hold, when `to` is `None`)
/// so as to arrive at law-phase time `until` (seconds).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LegSpec {
    /// The leg's end point; `None` holds the previous point.
    pub to: Option<[f64; 3]>,
    /// The law-phase time at which the leg ends (s).
    pub until: f64,
}

/// Why a list of legs is not a reference trajectory.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReferenceError {
    /// The reference has no legs at all.
    #[error("the reference needs at least one leg")]
    NoLegs,
    /// A leg ends at or before the previous one (or before time 0).
    #[error("leg {leg} ends at {until} s, not after the previous leg's end ({previous} s)")]
    NotIncreasing {
        /// Index of the leg (0-based).
        leg: usize,
        /// Its end time.
        until: f64,
        /// The previous leg's end time (0 for the first leg).
        previous: f64,
    },
    /// A coordinate or time is NaN or infinite.
    #[error("leg {leg} has a value that is not a finite number")]
    NotFinite {
        /// Index of the leg (0-based).
        leg: usize,
    },
}

/// One straight leg, resolved: from `from` at `t0` to `to` at `t1`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Leg {
    t0: f64,
    t1: f64,
    from: Vector3<f64>,
    velocity: Vector3<f64>,
}

/// r(t) and its derivative v0 at one time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefState {
    /// r(t), m.
    pub p: Vector3<f64>,
    /// v0 = r'(t), m/s (constant on a leg, 0 on a hold and outside the legs).
    pub v: Vector3<f64>,
}

/// A piecewise-linear reference trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    start: Vector3<f64>,
    end: Vector3<f64>,
    legs: Vec<Leg>,
}

impl Reference {
    /// Builds the trajectory that starts at `start` (time 0) and follows `legs` in order.
    pub fn new(start: [f64; 3], legs: &[LegSpec]) -> Result<Self, ReferenceError> {
        if legs.is_empty() {
            return Err(ReferenceError::NoLegs);
        }
        let mut here = Vector3::from(start);
        if !here.iter().all(|v| v.is_finite()) {
            return Err(ReferenceError::NotFinite { leg: 0 });
        }
        let mut t = 0.0;
        let mut out = Vec::with_capacity(legs.len());
        for (k, spec) in legs.iter().enumerate() {
            let to = spec.to.map(Vector3::from).unwrap_or(here);
            if !spec.until.is_finite() || !to.iter().all(|v| v.is_finite()) {
                return Err(ReferenceError::NotFinite { leg: k });
            }
            if spec.until <= t {
                return Err(ReferenceError::NotIncreasing {
                    leg: k,
                    until: spec.until,
                    previous: t,
                });
            }
            out.push(Leg {
                t0: t,
                t1: spec.until,
                from: here,
                velocity: (to - here) / (spec.until - t),
            });
            here = to;
            t = spec.until;
        }
        Ok(Reference {
            start: Vector3::from(start),
            end: here,
            legs: out,
        })
    }

    /// The time at which the last leg ends (s): the law phase's length.
    pub fn duration(&self) -> f64 {
        self.legs.last().map_or(0.0, |l| l.t1)
    }

    /// The start point r(0).
    pub fn start(&self) -> Vector3<f64> {
        self.start
    }

    /// The end point of the last leg.
    pub fn end(&self) -> Vector3<f64> {
        self.end
    }

    /// The legs' (start time, end time, velocity) in order.
    pub fn legs(&self) -> impl Iterator<Item = (f64, f64, Vector3<f64>)> + '_ {
        self.legs.iter().map(|l| (l.t0, l.t1, l.velocity))
    }

    /// r(t) and v0 at law-phase time `t`. Legs are half-open, [t0, t1): at a corner the
    /// velocity is the next leg's.
    pub fn at(&self, t: f64) -> RefState {
        if t < 0.0 || t.is_nan() {
            return RefState {
                p: self.start,
                v: Vector3::zeros(),
            };
        }
        // Few legs: a linear scan is faster than a binary search and has no edge cases.
        match self.legs.iter().find(|l| t < l.t1) {
            Some(l) => RefState {
                p: l.from + l.velocity * (t - l.t0),
                v: l.velocity,
            },
            None => RefState {
                p: self.end,
                v: Vector3::zeros(),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> Reference {
        Reference::new(
            [-1.5, 0.0, 1.0],
            &[
                LegSpec {
                    to: None,
                    until: 14.0,
                },
                LegSpec {
                    to: Some([1.5, 0.0, 1.0]),
                    until: 21.5,
                },
                LegSpec {
                    to: None,
                    until: 28.0,
                },
            ],
        )
        .unwrap()
    }

    #[test]
    fn paper_reference_holds_moves_and_holds() {
        let r = paper();
        assert_eq!(r.duration(), 28.0);
        assert_eq!(r.at(0.0).p, Vector3::new(-1.5, 0.0, 1.0));
        assert_eq!(r.at(13.9).v, Vector3::zeros());
        let mid = r.at(17.75);
        assert!((mid.p - Vector3::new(0.0, 0.0, 1.0)).norm() < 1e-12);
        assert!((mid.v - Vector3::new(0.4, 0.0, 0.0)).norm() < 1e-12);
        assert!((r.at(21.5).p - Vector3::new(1.5, 0.0, 1.0)).norm() < 1e-12);
        assert_eq!(r.at(21.5).v, Vector3::zeros());
        assert_eq!(r.at(99.0).p, Vector3::new(1.5, 0.0, 1.0));
        assert_eq!(r.at(-1.0).p, r.start());
    }

    #[test]
    fn position_is_continuous_across_corners() {
        let r = paper();
        for t in [14.0, 21.5] {
            let before = r.at(t - 1e-9).p;
            let after = r.at(t).p;
            assert!((before - after).norm() < 1e-8, "jump at {t}");
        }
    }

    #[test]
    fn bad_legs_are_refused() {
        assert_eq!(Reference::new([0.0; 3], &[]), Err(ReferenceError::NoLegs));
        let legs = [
            LegSpec {
                to: None,
                until: 5.0,
            },
            LegSpec {
                to: None,
                until: 5.0,
            },
        ];
        assert!(matches!(
            Reference::new([0.0; 3], &legs),
            Err(ReferenceError::NotIncreasing { leg: 1, .. })
        ));
        let legs = [LegSpec {
            to: Some([f64::NAN, 0.0, 0.0]),
            until: 1.0,
        }];
        assert_eq!(
            Reference::new([0.0; 3], &legs),
            Err(ReferenceError::NotFinite { leg: 0 })
        );
    }
}
