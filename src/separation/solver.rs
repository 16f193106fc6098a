//! A small quadratic-program solver for the filter's problem, by dual coordinate ascent
//! with the box kept in the primal:
//!
//! ```text
//! minimise   1/2 |x - x0|^2 + rho/2 |s|^2
//! subject to c_k . x + s_k >= b_k          (every row soft: s_k >= 0 is its slack)
//!            lo <= x <= hi                  (per variable, for the variables flagged `boxed`)
//! ```
//!
//! For multipliers lambda >= 0 the primal is x(lambda) = clip(x0 + C^T lambda), and the dual's
//! derivative along row k, b_k - c_k . x - lambda_k / rho, falls monotonically and piecewise
//! linearly: each coordinate step finds its zero exactly (a bracketed Newton iteration on the
//! pieces). Every row touches at most two blocks of three variables (one agent, or a pair),
//! so a step costs a few dozen flops, and rows far from binding never move. A row that the box
//! cannot satisfy ends with its slack in one step, since the box is no multiplier of its own.
//! Exact at the fixed point (the KKT conditions). Pure: no clock, no allocation once warm.

use nalgebra::Vector3;

/// One block of a row: `coeff . x[var]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Block {
    /// Which three-variable block (an agent).
    pub var: usize,
    /// Its coefficients.
    pub coeff: Vector3<f64>,
}

/// One linear constraint `sum(blocks) >= b`, soft.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    /// One or two blocks (the second is unused when `pair` is false).
    pub blocks: [Block; 2],
    /// Whether the second block is in use.
    pub pair: bool,
    /// Right-hand side.
    pub b: f64,
}

impl Row {
    /// The blocks in use.
    pub fn used(&self) -> &[Block] {
        &self.blocks[..1 + self.pair as usize]
    }

    /// The row's left-hand side at `x`.
    pub fn lhs(&self, x: &[Vector3<f64>]) -> f64 {
        self.used().iter().map(|b| b.coeff.dot(&x[b.var])).sum()
    }
}

/// How a solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Convergence {
    /// Every KKT condition holds to the tolerance.
    Converged,
    /// The sweep limit was reached first (the iterate is still the best found).
    SweepLimit,
}

/// Settings of the solver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// Penalty on the slack of the rows.
    pub rho: f64,
    /// Largest change of the primal in one sweep at which the solve stops, m/s^2.
    pub tolerance: f64,
    /// Most sweeps over the rows.
    pub max_sweeps: usize,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            rho: 1e4,
            tolerance: 1e-7,
            max_sweeps: 2000,
        }
    }
}

/// Reusable buffers.
#[derive(Debug, Clone, Default)]
pub struct Solver {
    lambda: Vec<f64>,
    z: Vec<Vector3<f64>>,
}

/// The box a solve holds.
#[derive(Debug, Clone, Copy)]
pub struct Bounds<'a> {
    /// Which variables are held.
    pub boxed: &'a [bool],
    /// Lowest corner.
    pub lo: Vector3<f64>,
    /// Highest corner.
    pub hi: Vector3<f64>,
}

impl Bounds<'_> {
    fn clip(&self, var: usize, z: &Vector3<f64>) -> Vector3<f64> {
        if self.boxed[var] {
            Vector3::from_fn(|a, _| z[a].clamp(self.lo[a], self.hi[a]))
        } else {
            *z
        }
    }
}

impl Solver {
    /// Solves in place: `x` holds x0 on entry and the solution on return. Returns how it
    /// ended and the sweeps it took; the rows' multipliers are in [`Solver::multipliers`].
    pub fn solve(
        &mut self,
        rows: &[Row],
        x: &mut [Vector3<f64>],
        bounds: &Bounds<'_>,
        settings: &Settings,
    ) -> (Convergence, usize) {
        let inv_rho = 1.0 / settings.rho;
        self.lambda.clear();
        self.lambda.resize(rows.len(), 0.0);
        self.z.clear();
        self.z.extend_from_slice(x);
        for (v, xv) in x.iter_mut().enumerate() {
            *xv = bounds.clip(v, &self.z[v]);
        }
        // Sweeps over every row alternate with sweeps over the rows that bind (positive
        // multiplier), which are the few that move; a full sweep decides convergence.
        let mut full = true;
        for sweep in 1..=settings.max_sweeps {
            let mut change: f64 = 0.0;
            for (k, row) in rows.iter().enumerate() {
                let lambda = self.lambda[k];
                if !full && lambda == 0.0 {
                    continue;
                }
                let t = self.step(row, lambda, inv_rho, bounds);
                if t != 0.0 {
                    self.lambda[k] = lambda + t;
                    for block in row.used() {
                        self.z[block.var] += block.coeff * t;
                        let next = bounds.clip(block.var, &self.z[block.var]);
                        change = change.max((next - x[block.var]).amax());
                        x[block.var] = next;
                    }
                }
            }
            if change <= settings.tolerance {
                if full {
                    return (Convergence::Converged, sweep);
                }
                full = true;
            } else {
                full = sweep % 8 == 0;
            }
        }
        (Convergence::SweepLimit, settings.max_sweeps)
    }

    /// The change t of the row's multiplier that zeroes the dual's derivative
    /// f(t) = b - c . clip(z + c t) - (lambda + t) / rho, kept to lambda + t >= 0.
    fn step(&self, row: &Row, lambda: f64, inv_rho: f64, bounds: &Bounds<'_>) -> f64 {
        // f and its slope at t (f falls: slope <= -1/rho < 0).
        let eval = |t: f64| -> (f64, f64) {
            let mut f = row.b - (lambda + t) * inv_rho;
            let mut slope = -inv_rho;
            for block in row.used() {
                let z = self.z[block.var] + block.coeff * t;
                for a in 0..3 {
                    let c = block.coeff[a];
                    let inside =
                        !bounds.boxed[block.var] || (z[a] > bounds.lo[a] && z[a] < bounds.hi[a]);
                    let x = if bounds.boxed[block.var] {
                        z[a].clamp(bounds.lo[a], bounds.hi[a])
                    } else {
                        z[a]
                    };
                    f -= c * x;
                    if inside {
                        slope -= c * c;
                    }
                }
            }
            (f, slope)
        };
        let (f0, s0) = eval(0.0);
        if f0 == 0.0 {
            return 0.0;
        }
        // Bracket [low, high] with f(low) > 0 > f(high).
        let (mut low, mut high) = if f0 > 0.0 {
            (0.0, f64::INFINITY)
        } else {
            let (fl, _) = eval(-lambda);
            if fl <= 0.0 {
                return -lambda;
            }
            (-lambda, 0.0)
        };
        let (mut t, mut f, mut slope) = (0.0, f0, s0);
        for _ in 0..64 {
            let newton = t - f / slope;
            // Newton stays inside the bracket unless the pieces turn it out (f falls with a
            // slope of at least 1/rho, so it is finite); then bisect.
            let next = if newton > low && newton < high {
                newton
            } else {
                0.5 * (low + high)
            };
            let (fn_, sn) = eval(next);
            if fn_ > 0.0 {
                low = next;
            } else {
                high = next;
            }
            (t, f, slope) = (next, fn_, sn);
            if f.abs() <= 1e-13 * (1.0 + row.b.abs()) || high - low <= 1e-15 * (1.0 + t.abs()) {
                break;
            }
        }
        t
    }

    /// The multipliers of the last solve's rows (positive: the row binds).
    pub fn multipliers(&self) -> &[f64] {
        &self.lambda
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one(var: usize, c: [f64; 3], b: f64) -> Row {
        Row {
            blocks: [
                Block {
                    var,
                    coeff: Vector3::from(c),
                },
                Block {
                    var,
                    coeff: Vector3::zeros(),
                },
            ],
            pair: false,
            b,
        }
    }

    fn bounds(boxed: &[bool], w: f64) -> Bounds<'_> {
        Bounds {
            boxed,
            lo: Vector3::repeat(-w),
            hi: Vector3::repeat(w),
        }
    }

    #[test]
    fn a_single_half_space_is_a_projection() {
        let mut s = Solver::default();
        let mut x = vec![Vector3::new(0.0, 0.0, 0.0)];
        let rows = [one(0, [1.0, 1.0, 0.0], 2.0)];
        let (c, _) = s.solve(&rows, &mut x, &bounds(&[true], 10.0), &Settings::default());
        assert_eq!(c, Convergence::Converged);
        // x = lambda c with lambda (|c|^2 + 1/rho) = b: the projection, less the tiny slack.
        let lambda = 2.0 / (2.0 + 1e-4);
        assert!(
            (x[0] - Vector3::new(lambda, lambda, 0.0)).norm() < 1e-12,
            "{:?}",
            x[0]
        );
        assert!(s.multipliers()[0] > 0.0);
    }

    #[test]
    fn the_box_caps_and_soft_rows_take_slack() {
        let mut s = Solver::default();
        let mut x = vec![Vector3::zeros()];
        // x_0 >= 5 cannot hold inside |x| <= 1: x_0 ends at the box, the slack takes the rest.
        let rows = [one(0, [1.0, 0.0, 0.0], 5.0)];
        let (c, _) = s.solve(&rows, &mut x, &bounds(&[true], 1.0), &Settings::default());
        assert_eq!(c, Convergence::Converged);
        assert!((x[0].x - 1.0).abs() < 1e-9 && x[0].y == 0.0, "{:?}", x[0]);
    }

    #[test]
    fn a_pair_row_shares_the_push() {
        let mut s = Solver::default();
        let mut x = vec![Vector3::zeros(), Vector3::zeros()];
        let row = Row {
            blocks: [
                Block {
                    var: 0,
                    coeff: Vector3::x(),
                },
                Block {
                    var: 1,
                    coeff: -Vector3::x(),
                },
            ],
            pair: true,
            b: 2.0,
        };
        s.solve(
            &[row],
            &mut x,
            &bounds(&[true, true], 10.0),
            &Settings::default(),
        );
        assert!((x[0].x - 1.0).abs() < 1e-3 && (x[1].x + 1.0).abs() < 1e-3);
    }
}
