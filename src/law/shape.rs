//! Formation shapes: each drone's offset f_p,i(t) from the reference, with its exact
//! derivatives f_v,i = f_p,i' and f_a,i = f_p,i'' (the law's feed-forward).
//!
//! A constant shape has f_v = f_a = 0 (the paper's case). Two time-varying families are
//! offered: the shape rotating about an axis through the reference point at a constant rate,
//! and the shape breathing (scaled by 1 + A sin(2 pi t / T)).

use nalgebra::{Rotation3, Unit, Vector3};
use serde::{Deserialize, Serialize};

/// How the drones' nominal offsets change with law-phase time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "shape", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Shape {
    /// f_p,i(t) = offset_i.
    Constant,
    /// The whole shape turns about `axis` (through the reference point) at `rate_deg_s`.
    Rotating {
        /// Turn rate, degrees per second (positive: counter-clockwise about the axis).
        rate_deg_s: f64,
        /// Rotation axis; defaults to +z.
        #[serde(default = "z_axis")]
        axis: [f64; 3],
    },
    /// The shape grows and shrinks: f_p,i(t) = (1 + amplitude sin(2 pi t / period_s)) offset_i.
    Scaling {
        /// Relative amplitude, |amplitude| < 1 so the shape never folds through its centre.
        amplitude: f64,
        /// Period of one breath, seconds.
        period_s: f64,
    },
}

fn z_axis() -> [f64; 3] {
    [0.0, 0.0, 1.0]
}

/// f_p, f_v and f_a of one drone at one time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShapeState {
    /// Offset from the reference, m.
    pub p: Vector3<f64>,
    /// Its rate of change, m/s.
    pub v: Vector3<f64>,
    /// Its second derivative, m/s^2.
    pub a: Vector3<f64>,
}

impl std::fmt::Display for Shape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Shape::Constant => f.write_str("constant"),
            Shape::Rotating { rate_deg_s, axis } => write!(
                f,
                "rotating at {rate_deg_s} deg/s about ({}, {}, {})",
                axis[0], axis[1], axis[2]
            ),
            Shape::Scaling {
                amplitude,
                period_s,
            } => write!(f, "scaling by 1 +- {amplitude} every {period_s} s"),
        }
    }
}

impl Shape {
    /// What is wrong with this shape's constants, if anything.
    pub fn problems(&self) -> Vec<String> {
        let mut out = Vec::new();
        match *self {
            Shape::Constant => {}
            Shape::Rotating { rate_deg_s, axis } => {
                if !rate_deg_s.is_finite() {
                    out.push(format!(
                        "rate_deg_s must be a finite number, got {rate_deg_s}"
                    ));
                }
                let a = Vector3::from(axis);
                if !a.iter().all(|v| v.is_finite()) || a.norm() < 1e-9 {
                    out.push("axis must be a finite, non-zero vector".to_string());
                }
            }
            Shape::Scaling {
                amplitude,
                period_s,
            } => {
                if !amplitude.is_finite() || amplitude.abs() >= 1.0 {
                    out.push(format!(
                        "amplitude must be between -1 and 1 (exclusive), got {amplitude}"
                    ));
                }
                if !period_s.is_finite() || period_s <= 0.0 {
                    out.push(format!("period_s must be positive, got {period_s}"));
                }
            }
        }
        out
    }

    /// True when f_v and f_a are zero at all times.
    pub fn is_constant(&self) -> bool {
        matches!(self, Shape::Constant)
    }

    /// f_p, f_v, f_a for a drone whose nominal offset is `offset`, at law-phase time `t`.
    pub fn eval(&self, offset: &Vector3<f64>, t: f64) -> ShapeState {
        match *self {
            Shape::Constant => ShapeState {
                p: *offset,
                v: Vector3::zeros(),
                a: Vector3::zeros(),
            },
            Shape::Rotating { rate_deg_s, axis } => {
                let axis = Unit::new_normalize(Vector3::from(axis));
                let w = rate_deg_s.to_radians();
                let p = Rotation3::from_axis_angle(&axis, w * t) * offset;
                let omega = axis.into_inner() * w;
                let v = omega.cross(&p);
                let a = omega.cross(&v);
                ShapeState { p, v, a }
            }
            Shape::Scaling {
                amplitude,
                period_s,
            } => {
                let k = std::f64::consts::TAU / period_s;
                let (s, c) = (k * t).sin_cos();
                ShapeState {
                    p: offset * (1.0 + amplitude * s),
                    v: offset * (amplitude * k * c),
                    a: offset * (-amplitude * k * k * s),
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn shapes() -> impl Strategy<Value = Shape> {
        prop_oneof![
            Just(Shape::Constant),
            (-90.0f64..90.0, -1.0f64..1.0, -1.0f64..1.0).prop_map(|(r, x, y)| Shape::Rotating {
                rate_deg_s: r,
                axis: [x, y, 1.0]
            }),
            (-0.9f64..0.9, 0.5f64..30.0).prop_map(|(a, p)| Shape::Scaling {
                amplitude: a,
                period_s: p
            }),
        ]
    }

    proptest! {
        /// f_v and f_a are the exact derivatives of f_p (checked by central differences).
        #[test]
        fn derivatives_are_exact(shape in shapes(), o in prop::array::uniform3(-2.0f64..2.0), t in 0.0f64..30.0) {
            let o = Vector3::from(o);
            let h = 1e-5;
            let s = shape.eval(&o, t);
            let (sm, sp) = (shape.eval(&o, t - h), shape.eval(&o, t + h));
            let v_num = (sp.p - sm.p) / (2.0 * h);
            let a_num = (sp.v - sm.v) / (2.0 * h);
            prop_assert!((v_num - s.v).norm() < 1e-6 * (1.0 + s.v.norm()), "f_v {:?} vs {:?}", s.v, v_num);
            prop_assert!((a_num - s.a).norm() < 1e-6 * (1.0 + s.a.norm()), "f_a {:?} vs {:?}", s.a, a_num);
        }
    }

    #[test]
    fn rotation_keeps_distance_and_turns() {
        let shape = Shape::Rotating {
            rate_deg_s: 90.0,
            axis: [0.0, 0.0, 1.0],
        };
        let o = Vector3::new(1.0, 0.0, 0.0);
        let s = shape.eval(&o, 1.0);
        assert!((s.p - Vector3::new(0.0, 1.0, 0.0)).norm() < 1e-12);
        assert!((s.p.norm() - 1.0).abs() < 1e-12);
        // Centripetal: f_a points back to the centre with magnitude w^2 r.
        let w = 90f64.to_radians();
        assert!((s.a + s.p * w * w).norm() < 1e-12);
    }

    #[test]
    fn constant_shape_has_no_feed_forward() {
        let o = Vector3::new(0.4, 0.45, 0.0);
        let s = Shape::Constant.eval(&o, 12.0);
        assert_eq!((s.p, s.v, s.a), (o, Vector3::zeros(), Vector3::zeros()));
        assert!(Shape::Constant.is_constant());
    }

    #[test]
    fn bad_constants_are_named() {
        let s = Shape::Scaling {
            amplitude: 1.5,
            period_s: 0.0,
        };
        assert_eq!(s.problems().len(), 2);
        let s = Shape::Rotating {
            rate_deg_s: 1.0,
            axis: [0.0; 3],
        };
        assert!(s.problems()[0].contains("axis"));
    }
}
