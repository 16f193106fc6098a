//! The finite cut-off potential of the paper: `f`, the smooth step `g`, `Phi = f + lambda g`
//! and its derivative `Phi'`, for one drone's zones against one other object.
//!
//! Everything here is a pure function of a distance; see `formation-law.md`, "Potential and
//! zones", for the formulas and why they read as they do.

use serde::{Deserialize, Serialize};

/// The zones and potential constants that drone `i` applies to one other object `j`:
/// the risky radius `d_r`, the cautionary radius `d_c`, and `mu_ij > lambda_ij > 0`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Zones {
    /// Risky radius d_r (m): inside it the potential repels and the formation term is off.
    pub d_r: f64,
    /// Cautionary radius d_c (m): beyond it the object has no effect at all.
    pub d_c: f64,
    /// mu: the potential's maximum, reached at distance 0.
    pub mu: f64,
    /// lambda: the potential's value beyond d_c (the height of the smooth step).
    pub lambda: f64,
}

/// The values the control law needs for one pair at one distance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairTerms {
    /// g(d): the smooth step, 0 inside d_r, 1 beyond d_c.
    pub g: f64,
    /// Phi'(d).
    pub dphi: f64,
}

impl Zones {
    /// The paper's experiment: d_r 0.4 m, d_c 0.7 m, mu 0.5, lambda 1e-3.
    pub const PAPER: Zones = Zones {
        d_r: 0.4,
        d_c: 0.7,
        mu: 0.5,
        lambda: 1e-3,
    };

    /// d_r^3 / mu, the constant in the denominator of f.
    #[inline]
    fn c(&self) -> f64 {
        self.d_r * self.d_r * self.d_r / self.mu
    }

    /// x = (d - d_r) / (d_c - d_r), the position inside the cautionary ring.
    #[inline]
    fn x(&self, d: f64) -> f64 {
        (d - self.d_r) / (self.d_c - self.d_r)
    }

    /// f(d) = (d_r - d)^3 / (d + d_r^3 / mu) on [0, d_r], else 0.
    pub fn f(&self, d: f64) -> f64 {
        if d <= self.d_r {
            let a = self.d_r - d;
            a * a * a / (d + self.c())
        } else {
            0.0
        }
    }

    /// The smooth step g(d): 0 up to d_r, x^3 (10 - 15x + 6x^2) between, 1 from d_c on.
    pub fn g(&self, d: f64) -> f64 {
        if d <= self.d_r {
            0.0
        } else if d < self.d_c {
            let x = self.x(d);
            x * x * x * (10.0 + x * (-15.0 + 6.0 * x))
        } else {
            1.0
        }
    }

    /// g'(d) = 30 x^2 (1 - x)^2 / (d_c - d_r) inside the cautionary ring, else 0.
    pub fn dg(&self, d: f64) -> f64 {
        if d <= self.d_r || d >= self.d_c {
            0.0
        } else {
            let x = self.x(d);
            let y = 1.0 - x;
            30.0 * x * x * y * y / (self.d_c - self.d_r)
        }
    }

    /// Phi(d) = f(d) + lambda g(d).
    pub fn phi(&self, d: f64) -> f64 {
        self.f(d) + self.lambda * self.g(d)
    }

    /// Phi'(d): f'(d) below d_r, lambda g'(d) in [d_r, d_c), 0 beyond.
    pub fn dphi(&self, d: f64) -> f64 {
        if d < self.d_r {
            let a = self.d_r - d;
            let c = self.c();
            let den = d + c;
            -a * a * (2.0 * d + 3.0 * c + self.d_r) / (den * den)
        } else {
            self.lambda * self.dg(d)
        }
    }

    /// g and Phi' together (see [`Prepared::terms`]).
    #[inline]
    pub fn terms(&self, d: f64) -> PairTerms {
        Prepared::from(*self).terms(d)
    }

    /// The problems with these constants, each with the name of the constant to blame:
    /// each must be finite and 0 < d_r < d_c, 0 < lambda < mu (the paper's conditions).
    pub fn problems(&self) -> Vec<(&'static str, String)> {
        let mut out = Vec::new();
        for (name, v) in [
            ("d_r", self.d_r),
            ("d_c", self.d_c),
            ("mu", self.mu),
            ("lambda", self.lambda),
        ] {
            if !v.is_finite() || v <= 0.0 {
                out.push((name, format!("{name} must be a positive number, got {v}")));
            }
        }
        if out.is_empty() {
            if self.d_r >= self.d_c {
                out.push((
                    "d_r",
                    format!("d_r ({}) must be smaller than d_c ({})", self.d_r, self.d_c),
                ));
            }
            if self.lambda >= self.mu {
                out.push((
                    "lambda",
                    format!(
                        "lambda ({}) must be smaller than mu ({})",
                        self.lambda, self.mu
                    ),
                ));
            }
        }
        out
    }
}

/// [`Zones`] with the constants of the formulas worked out once, for the control law's inner
/// loop: [`Prepared::terms`] costs at most one division.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prepared {
    d_r: f64,
    d_c: f64,
    /// d_r^3 / mu.
    c: f64,
    /// 3 c + d_r.
    three_c_dr: f64,
    /// 1 / (d_c - d_r).
    inv_w: f64,
    /// 30 lambda / (d_c - d_r).
    ring: f64,
}

impl From<Zones> for Prepared {
    fn from(z: Zones) -> Self {
        let c = z.d_r * z.d_r * z.d_r / z.mu;
        let inv_w = 1.0 / (z.d_c - z.d_r);
        Prepared {
            d_r: z.d_r,
            d_c: z.d_c,
            c,
            three_c_dr: 3.0 * c + z.d_r,
            inv_w,
            ring: 30.0 * z.lambda * inv_w,
        }
    }
}

impl Prepared {
    /// The cautionary radius.
    #[inline]
    pub fn d_c(&self) -> f64 {
        self.d_c
    }

    /// g(d) and Phi'(d) in one branch.
    #[inline]
    pub fn terms(&self, d: f64) -> PairTerms {
        if d < self.d_r {
            let a = self.d_r - d;
            let den = d + self.c;
            PairTerms {
                g: 0.0,
                dphi: -a * a * (2.0 * d + self.three_c_dr) / (den * den),
            }
        } else if d < self.d_c {
            let x = (d - self.d_r) * self.inv_w;
            let y = 1.0 - x;
            PairTerms {
                g: x * x * x * (10.0 + x * (-15.0 + 6.0 * x)),
                dphi: self.ring * x * x * y * y,
            }
        } else {
            PairTerms { g: 1.0, dphi: 0.0 }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const Z: Zones = Zones::PAPER;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
    }

    #[test]
    fn paper_values_at_landmarks() {
        assert!(close(Z.phi(0.0), Z.mu, 1e-15), "Phi(0) = mu");
        assert_eq!(Z.phi(Z.d_r), 0.0);
        assert!(close(Z.phi(Z.d_c), Z.lambda, 1e-15));
        assert_eq!(Z.phi(10.0), Z.lambda);
        // Midway through the ring g is exactly one half (the step is symmetric).
        assert!(close(Z.g((Z.d_r + Z.d_c) / 2.0), 0.5, 1e-15));
        assert!(Zones::PAPER.problems().is_empty());
    }

    #[test]
    fn branches_at_exactly_d_r_and_d_c() {
        assert_eq!(Z.terms(Z.d_r), PairTerms { g: 0.0, dphi: 0.0 });
        assert_eq!(Z.terms(Z.d_c), PairTerms { g: 1.0, dphi: 0.0 });
        assert_eq!((Z.dphi(Z.d_r), Z.dphi(Z.d_c)), (0.0, 0.0));
        assert_eq!((Z.g(Z.d_r), Z.g(Z.d_c)), (0.0, 1.0));
    }

    #[test]
    fn terms_agree_with_the_separate_functions() {
        for k in 0..=1000 {
            let d = k as f64 * 0.001;
            let t = Z.terms(d);
            assert!(close(t.g, Z.g(d), 1e-14), "g at {d}");
            assert!(close(t.dphi, Z.dphi(d), 1e-14), "Phi' at {d}");
        }
    }

    #[test]
    fn derivative_matches_finite_differences() {
        let h = 1e-6;
        for k in 1..700 {
            let d = k as f64 * 0.001 + 0.0003;
            let numeric = (Z.phi(d + h) - Z.phi(d - h)) / (2.0 * h);
            assert!(
                (numeric - Z.dphi(d)).abs() < 1e-6,
                "Phi'({d}) = {} but finite difference gives {numeric}",
                Z.dphi(d)
            );
        }
    }

    #[test]
    fn bad_constants_are_named() {
        let z = Zones {
            d_r: 0.7,
            d_c: 0.4,
            mu: 1e-3,
            lambda: 0.5,
        };
        let p = z.problems();
        assert_eq!(p.len(), 2, "{p:?}");
        assert_eq!((p[0].0, p[1].0), ("d_r", "lambda"));
        let z = Zones {
            d_r: f64::NAN,
            ..Zones::PAPER
        };
        assert_eq!(z.problems()[0].0, "d_r");
    }

    /// Arbitrary valid zones: 0 < d_r < d_c, 0 < lambda < mu.
    fn zones() -> impl Strategy<Value = Zones> {
        (0.05f64..2.0, 0.01f64..2.0, 0.01f64..10.0, 0.001f64..0.999).prop_map(
            |(d_r, gap, mu, frac)| Zones {
                d_r,
                d_c: d_r + gap,
                mu,
                lambda: mu * frac,
            },
        )
    }

    proptest! {
        /// A.1: 0 <= f <= mu.
        #[test]
        fn a1_f_is_between_zero_and_mu(z in zones(), d in 0.0f64..5.0) {
            let f = z.f(d);
            prop_assert!(f >= 0.0 && f <= z.mu * (1.0 + 1e-12), "f({d}) = {f}");
        }

        /// A.2: f' exists and is continuous (f' at d_r from the left tends to 0, f is C1).
        #[test]
        fn a2_f_derivative_continuous(z in zones(), s in 0.0f64..1.0) {
            let d = s * z.d_r;
            let h = 1e-7 * z.d_r;
            let left = z.dphi(d);
            let right = z.dphi((d + h).min(z.d_r));
            prop_assert!((left - right).abs() <= 1e-4 * (1.0 + left.abs()) * (z.mu / z.d_r).max(1.0));
            prop_assert!(z.dphi(z.d_r - 1e-9 * z.d_r).abs() < 1e-9);
        }

        /// A.3: g is continuous and 0 < g < 1 inside the ring.
        #[test]
        fn a3_g_strictly_inside_ring(z in zones(), s in 0.001f64..0.999) {
            let d = z.d_r + s * (z.d_c - z.d_r);
            let g = z.g(d);
            prop_assert!(g > 0.0 && g < 1.0, "g({d}) = {g}");
        }

        /// A.4 and A.5: g' continuous, > 0 inside the ring, 0 outside it.
        #[test]
        fn a4_a5_g_derivative(z in zones(), s in 0.001f64..0.999, far in 0.0f64..3.0, near in 0.0f64..1.0) {
            let d = z.d_r + s * (z.d_c - z.d_r);
            prop_assert!(z.dg(d) > 0.0);
            prop_assert_eq!(z.dg(z.d_c + far), 0.0);
            prop_assert_eq!(z.dg(near * z.d_r), 0.0);
            // Continuity at both ends of the ring.
            let eps = 1e-9 * (z.d_c - z.d_r);
            prop_assert!(z.dg(z.d_r + eps) < 1e-6);
            prop_assert!(z.dg(z.d_c - eps) < 1e-6);
        }

        /// A.6: 0 <= Phi < mu for d > 0.
        #[test]
        fn a6_phi_bounded(z in zones(), d in 1e-6f64..5.0) {
            let p = z.phi(d);
            prop_assert!(p >= 0.0 && p < z.mu, "Phi({d}) = {p}, mu = {}", z.mu);
        }

        /// A.7: the maximum of Phi over d >= 0 is Phi(0) = mu.
        #[test]
        fn a7_phi_max_at_zero(z in zones(), d in 0.0f64..5.0) {
            prop_assert!((z.phi(0.0) - z.mu).abs() <= 1e-12 * z.mu);
            prop_assert!(z.phi(d) <= z.phi(0.0));
        }

        /// A.8: Phi' bounded and continuous on (0, inf): |Phi'| <= |Phi'(0)|.
        #[test]
        fn a8_phi_derivative_bounded(z in zones(), d in 0.0f64..5.0) {
            let bound = z.dphi(0.0).abs();
            prop_assert!(z.dphi(d).is_finite());
            prop_assert!(z.dphi(d).abs() <= bound.max(z.lambda * 30.0 / 16.0 / (z.d_c - z.d_r)) * (1.0 + 1e-12));
        }

        /// A.9: Phi' < 0 on (0, d_r), > 0 on (d_r, d_c), = 0 beyond d_c.
        #[test]
        fn a9_phi_derivative_signs(z in zones(), s in 0.001f64..0.999, far in 0.0f64..3.0) {
            prop_assert!(z.dphi(s * z.d_r) < 0.0);
            prop_assert!(z.dphi(z.d_r + s * (z.d_c - z.d_r)) > 0.0);
            prop_assert_eq!(z.dphi(z.d_c + far), 0.0);
        }

        /// Phi and Phi' are continuous at d_r and at d_c.
        #[test]
        fn continuity_at_both_radii(z in zones()) {
            let eps = 1e-10;
            for r in [z.d_r, z.d_c] {
                let (a, b) = (r - eps * r, r + eps * r);
                prop_assert!((z.phi(a) - z.phi(b)).abs() < 1e-7 * (1.0 + z.mu), "Phi jumps at {r}");
                prop_assert!((z.dphi(a) - z.dphi(b)).abs() < 1e-6 * (1.0 + z.mu / z.d_r), "Phi' jumps at {r}");
            }
        }
    }
}
