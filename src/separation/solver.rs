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
//! pieces; most steps stay on one piece and take one evaluation). Every row touches at most two blocks of three variables (one agent, or a pair),
//! so a step costs a few dozen flops, and rows far from binding never move. A row that the box
//! cannot satisfy ends with its slack in one step, since the box is no multiplier of its own.
//! Exact at the fixed point (the KKT conditions). Pure: no clock, no allocation once warm.
//!
//! Crowded scenes (dozens of rows binding at once, nearly dependent: a ring of agents
//! squeezing) make coordinate ascent crawl. After [`POLISH_AFTER`] sweeps without
//! convergence, a dual active-set polish takes the rows the ascent holds (and those still
//! violated) as equalities and the coordinates it finds at the box as fixed, solves that
//! problem exactly (a dense Cholesky factor over the binding rows, [`super::factor`], which
//! follows the binding set a row at a time instead of being refactored), steps towards its
//! multipliers as far as they stay >= 0 (a row whose multiplier reaches zero leaves), adds
//! the rows still violated after a full step, and repeats until nothing changes; the result
//! is kept only if it meets every KKT condition, else the ascent goes on from where it was.
//! (Block principal pivoting, which flips every infeasible row at once, was tried: on the
//! 50-agent crossing its binding set grew to 500 rows and it cycled.)
//! Deterministic: the same rows give the same bits.

use nalgebra::Vector3;

use super::factor::Factor;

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
    /// Whether the active-set polish is tried after [`POLISH_AFTER`] sweeps.
    pub polish: bool,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            rho: 1e4,
            tolerance: 1e-7,
            max_sweeps: 2000,
            polish: true,
        }
    }
}

/// Coordinate-ascent sweeps before the active-set polish is tried. (On the 50-agent
/// crossing of `cfbridge bench filter`: from 32 sweeps the polish needs twice the
/// iterations; 48 costs least at p99, 64 about 7 % more.)
pub const POLISH_AFTER: usize = 48;

/// Most active-set iterations of one polish. (Crowds, with their rows' rate lowered and
/// their weights spread by urgency, change the binding set many times over before it
/// settles: at 24, four polishes in five failed on the 50-agent crossing.)
const POLISH_ITERATIONS: usize = 200;

/// Most binding rows the polish takes on (its system grows as their square).
const POLISH_ROWS: usize = 600;

/// How far from zero the dual's derivative may be at the polish's solution, relative to
/// 1 + |b| (m/s^2).
const KKT_TOLERANCE: f64 = 1e-9;

/// Reusable buffers.
#[derive(Debug, Clone, Default)]
pub struct Solver {
    /// The rows with a positive multiplier after the last full sweep.
    held: Vec<usize>,
    lambda: Vec<f64>,
    z: Vec<Vector3<f64>>,
    polish: Polish,
}

/// The active-set polish's buffers.
#[derive(Debug, Clone, Default)]
struct Polish {
    /// The solve's starting point.
    x0: Vec<Vector3<f64>>,
    lambda: Vec<f64>,
    /// The equality problem's multipliers.
    trial: Vec<f64>,
    z: Vec<Vector3<f64>>,
    x: Vec<Vector3<f64>>,
    /// The coordinates at the box in the last equality problem.
    clipped_solved: Vec<[bool; 3]>,
    /// Each row's index among the binding ones (usize::MAX: not binding).
    slot: Vec<usize>,
    binding: Vec<usize>,
    /// Which coordinates sit at the box (per variable, per axis).
    clipped: Vec<[bool; 3]>,
    /// The factor of the equality problem's matrix, over `factored`'s rows in order.
    factor: Factor,
    factored: Vec<usize>,
    /// Whether each row is in `factored`.
    in_factor: Vec<bool>,
    /// The new row and the right-hand side of the equality problem.
    col: Vec<f64>,
    rhs: Vec<f64>,
    /// The binding rows in the rows' order.
    order: Vec<usize>,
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
        self.polish.x0.clear();
        self.polish.x0.extend_from_slice(x);
        for (v, xv) in x.iter_mut().enumerate() {
            *xv = bounds.clip(v, &self.z[v]);
        }
        // Sweeps over every row alternate with sweeps over the rows that bind (positive
        // multiplier), which are the few that move; a full sweep decides convergence.
        let mut full = true;
        self.held.clear();
        for sweep in 1..=settings.max_sweeps {
            let mut change: f64 = 0.0;
            // A full sweep visits every row; the others, the rows held after the last full
            // sweep (every other row's multiplier is zero, and stays so until visited).
            let visit = if full { rows.len() } else { self.held.len() };
            for n in 0..visit {
                let k = if full { n } else { self.held[n] };
                let row = &rows[k];
                let lambda = self.lambda[k];
                // A row whose multiplier is zero moves only if it is violated (the check
                // needs no slope: the cheap part of every full sweep).
                if lambda == 0.0 && (!full || !violated(row, x)) {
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
            if full {
                self.held.clear();
                self.held
                    .extend((0..rows.len()).filter(|&k| self.lambda[k] > 0.0));
            }
            if change <= settings.tolerance {
                if full {
                    return (Convergence::Converged, sweep);
                }
                full = true;
            } else {
                full = sweep % 8 == 0;
            }
            if settings.polish && sweep == POLISH_AFTER && self.polish(rows, x, bounds, inv_rho) {
                return (Convergence::Converged, sweep);
            }
        }
        (Convergence::SweepLimit, settings.max_sweeps)
    }

    /// The change t of the row's multiplier that zeroes the dual's derivative
    /// f(t) = b - c . clip(z + c t) - (lambda + t) / rho, kept to lambda + t >= 0.
    #[inline]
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
        // At t = 0, without the closure's general clip (the hot path of every sweep).
        let (mut f0, mut s0) = (row.b - lambda * inv_rho, -inv_rho);
        for block in row.used() {
            let (z, c) = (&self.z[block.var], &block.coeff);
            if bounds.boxed[block.var] {
                for a in 0..3 {
                    f0 -= c[a] * z[a].clamp(bounds.lo[a], bounds.hi[a]);
                    if z[a] > bounds.lo[a] && z[a] < bounds.hi[a] {
                        s0 -= c[a] * c[a];
                    }
                }
            } else {
                for a in 0..3 {
                    f0 -= c[a] * z[a];
                    s0 -= c[a] * c[a];
                }
            }
        }
        if f0 == 0.0 || (f0 < 0.0 && lambda == 0.0) {
            return 0.0;
        }
        // Most steps stay on one piece: then the Newton step from 0 is the zero itself.
        let newton = -f0 / s0;
        if newton >= -lambda && self.one_piece(row, newton, bounds) {
            return newton;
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

    /// Whether every coordinate of the row's blocks keeps its piece (inside the box, or
    /// clipped at the same side) from z to z + c t.
    #[inline]
    fn one_piece(&self, row: &Row, t: f64, bounds: &Bounds<'_>) -> bool {
        row.used().iter().all(|block| {
            if !bounds.boxed[block.var] {
                return true;
            }
            let z = &self.z[block.var];
            (0..3).all(|a| {
                let to = z[a] + block.coeff[a] * t;
                let piece = |v: f64| (v > bounds.lo[a]) as u8 + (v >= bounds.hi[a]) as u8;
                piece(z[a]) == piece(to) && z[a] != bounds.lo[a] && z[a] != bounds.hi[a]
            })
        })
    }

    /// The active-set polish from the ascent's multipliers: on success the multipliers, `z`
    /// and `x` are the exact solution's; on failure nothing is changed.
    fn polish(
        &mut self,
        rows: &[Row],
        x: &mut [Vector3<f64>],
        bounds: &Bounds<'_>,
        inv_rho: f64,
    ) -> bool {
        let p = &mut self.polish;
        p.drop_factor();
        p.lambda.clear();
        p.lambda.extend_from_slice(&self.lambda);
        // Binding to start with: the rows the ascent holds, and those still violated (in
        // the rows' order).
        p.binding.clear();
        p.binding
            .extend((0..rows.len()).filter(|&k| p.lambda[k] != 0.0));
        p.primal(rows, bounds);
        for (k, row) in rows.iter().enumerate() {
            if p.lambda[k] == 0.0
                && p.derivative(row, k, inv_rho) > KKT_TOLERANCE * (1.0 + row.b.abs())
            {
                p.binding.push(k);
            }
        }
        p.binding.sort_unstable();
        let mut solved = false;
        for _ in 0..POLISH_ITERATIONS {
            if p.binding.len() > POLISH_ROWS || !p.newton(rows, inv_rho) {
                return false;
            }
            // A dual active-set step: towards the equality problem's multipliers as far as
            // they stay >= 0; a row whose multiplier reaches zero leaves the binding set.
            let mut t: f64 = 1.0;
            for &k in &p.binding {
                let (now, next) = (p.lambda[k], p.trial[k]);
                if next < 0.0 {
                    t = t.min(now / (now - next));
                }
            }
            for &k in &p.binding {
                p.lambda[k] += t * (p.trial[k] - p.lambda[k]);
            }
            let full = t >= 1.0;
            let lambda = &mut p.lambda;
            p.binding.retain(|&k| {
                let keep = full || p.trial[k] >= 0.0 || lambda[k] > 1e-14;
                if !keep {
                    lambda[k] = 0.0;
                }
                keep
            });
            p.primal(rows, bounds);
            if !full {
                continue;
            }
            // Every multiplier >= 0: the rows still violated join, or it is solved.
            let before = p.binding.len();
            for (k, row) in rows.iter().enumerate() {
                if p.slot[k] == usize::MAX
                    && p.derivative(row, k, inv_rho) > KKT_TOLERANCE * (1.0 + row.b.abs())
                {
                    p.binding.push(k);
                }
            }
            if p.binding.len() == before && p.clipped == p.clipped_solved {
                solved = true;
                break;
            }
        }
        if !solved {
            return false;
        }
        // Kept only if it is the solution: every multiplier >= 0, every row's derivative
        // <= 0, zero where the multiplier is positive, the box consistent with z.
        if p.lambda.iter().any(|&l| l.is_nan() || l < -1e-12) {
            return false;
        }
        for l in &mut p.lambda {
            *l = l.max(0.0);
        }
        p.primal(rows, bounds);
        for (k, row) in rows.iter().enumerate() {
            let g = p.derivative(row, k, inv_rho);
            let scale = KKT_TOLERANCE * (1.0 + row.b.abs());
            if g.is_nan() || g > scale || (p.lambda[k] > 0.0 && g < -scale) {
                return false;
            }
        }
        self.lambda.clone_from(&p.lambda);
        self.z.clone_from(&p.z);
        x.copy_from_slice(&p.x);
        true
    }

    /// The multipliers of the last solve's rows (positive: the row binds).
    pub fn multipliers(&self) -> &[f64] {
        &self.lambda
    }
}

impl Polish {
    /// The dual's derivative along row `k` at the current multipliers (> 0: violated).
    fn derivative(&self, row: &Row, k: usize, inv_rho: f64) -> f64 {
        row.b - row.lhs(&self.x) - self.lambda[k] * inv_rho
    }

    /// z = x0 + C^T lambda, x = clip(z), and which coordinates the box holds. Only the
    /// binding rows' multipliers are non-zero, so only they are summed, in the rows' order
    /// (the bits of a sum over every row).
    fn primal(&mut self, rows: &[Row], bounds: &Bounds<'_>) {
        self.z.clear();
        self.z.extend_from_slice(&self.x0);
        self.order.clear();
        self.order.extend_from_slice(&self.binding);
        self.order.sort_unstable();
        for &k in &self.order {
            let l = self.lambda[k];
            if l != 0.0 {
                for b in rows[k].used() {
                    self.z[b.var] += b.coeff * l;
                }
            }
        }
        self.x.clear();
        self.clipped.clear();
        for (v, z) in self.z.iter().enumerate() {
            self.x.push(bounds.clip(v, z));
            let held = bounds.boxed[v];
            self.clipped.push(std::array::from_fn(|a| {
                held && (z[a] <= bounds.lo[a] || z[a] >= bounds.hi[a])
            }));
        }
    }

    /// Empties the factor: the next [`Polish::newton`] builds it again.
    fn drop_factor(&mut self) {
        self.factor.clear();
        self.factored.clear();
        self.in_factor.clear();
    }

    /// One Newton step: the binding rows held as equalities, the clipped coordinates at the
    /// box, solved for the binding rows' multipliers (the others zero). The factor follows
    /// the binding set (rows that left removed, rows that joined appended: `binding` is left
    /// in the factor's order), and is rebuilt when the box's clipping changed. False if the
    /// system cannot be factorised.
    fn newton(&mut self, rows: &[Row], inv_rho: f64) -> bool {
        if self.clipped != self.clipped_solved || self.in_factor.len() != rows.len() {
            self.drop_factor();
            self.in_factor.resize(rows.len(), false);
            self.clipped_solved.clone_from(&self.clipped);
        }
        self.slot.clear();
        self.slot.resize(rows.len(), usize::MAX);
        for (i, &k) in self.binding.iter().enumerate() {
            self.slot[k] = i;
        }
        for pos in (0..self.factored.len()).rev() {
            let k = self.factored[pos];
            if self.slot[k] == usize::MAX {
                self.factor.remove(pos);
                self.factored.remove(pos);
                self.in_factor[k] = false;
            }
        }
        for &k in &self.binding {
            if self.in_factor[k] {
                continue;
            }
            // M = C_F C_F^T + I / rho over the binding rows (F: the free coordinates).
            self.col.clear();
            let entry = |l: usize| gram(&rows[k], &rows[l], &self.clipped);
            self.col.extend(self.factored.iter().map(|&l| entry(l)));
            if !self.factor.push(&self.col, entry(k) + inv_rho) {
                self.drop_factor();
                return false;
            }
            self.factored.push(k);
            self.in_factor[k] = true;
        }
        self.binding.clone_from(&self.factored);
        // The right-hand side: b less what x0 (free) and the box (clipped) give.
        self.rhs.clear();
        for (i, &k) in self.binding.iter().enumerate() {
            self.slot[k] = i;
            let mut r = rows[k].b;
            for b in rows[k].used() {
                for a in 0..3 {
                    let fixed = if self.clipped[b.var][a] {
                        self.x[b.var][a]
                    } else {
                        self.x0[b.var][a]
                    };
                    r -= b.coeff[a] * fixed;
                }
            }
            self.rhs.push(r);
        }
        self.factor.solve(&mut self.rhs);
        if !self.rhs.iter().all(|s| s.is_finite()) {
            return false;
        }
        self.trial.clear();
        self.trial.resize(rows.len(), 0.0);
        for (&k, &s) in self.binding.iter().zip(&self.rhs) {
            self.trial[k] = s;
        }
        true
    }
}

/// Whether `row` is violated at `x`: for a row whose multiplier is zero, whether the dual
/// ascent has a step to take. (The sums of [`Solver::step`]'s derivative at t = 0 in the
/// same order, whose clip of z is `x`: the same decision, to the bit.)
#[inline]
fn violated(row: &Row, x: &[Vector3<f64>]) -> bool {
    let mut f = row.b;
    for block in row.used() {
        let (xv, c) = (&x[block.var], &block.coeff);
        for a in 0..3 {
            f -= c[a] * xv[a];
        }
    }
    f > 0.0
}

/// One entry of C_F C_F^T: the rows' coefficients on the free coordinates, dotted.
fn gram(k: &Row, l: &Row, clipped: &[[bool; 3]]) -> f64 {
    let mut sum = 0.0;
    for bk in k.used() {
        for bl in l.used() {
            if bk.var == bl.var {
                for (a, held) in clipped[bk.var].iter().enumerate() {
                    if !held {
                        sum += bk.coeff[a] * bl.coeff[a];
                    }
                }
            }
        }
    }
    sum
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

    /// A crowd: `n` agents on a ring, each pair of neighbours up to `reach` apart kept from
    /// closing (rows on u_i - u_j along their direction), every agent pushed to the centre.
    fn crowd(n: usize, reach: usize, push: f64) -> (Vec<Row>, Vec<Vector3<f64>>) {
        let at = |k: usize| {
            let a = std::f64::consts::TAU * k as f64 / n as f64;
            Vector3::new(a.cos(), a.sin(), 0.1 * (3.0 * a).sin())
        };
        let mut rows = Vec::new();
        for i in 0..n {
            for d in 1..=reach {
                let j = (i + d) % n;
                let dir = (at(i) - at(j)).normalize();
                rows.push(Row {
                    blocks: [
                        Block { var: i, coeff: dir },
                        Block {
                            var: j,
                            coeff: -dir,
                        },
                    ],
                    pair: true,
                    b: 0.5 / d as f64,
                });
            }
        }
        let x0 = (0..n).map(|k| -at(k) * push).collect();
        (rows, x0)
    }

    #[test]
    fn the_polish_finds_what_the_ascent_finds_given_time() {
        for (n, reach, push, w) in [(12, 2, 3.0, 10.0), (40, 4, 4.0, 4.2), (50, 6, 6.0, 4.2)] {
            let (rows, x0) = crowd(n, reach, push);
            let boxed = vec![true; n];
            let b = bounds(&boxed, w);
            let slow = Settings {
                polish: false,
                max_sweeps: 200_000,
                tolerance: 1e-12,
                ..Settings::default()
            };
            let mut plain = x0.clone();
            let (c, _) = Solver::default().solve(&rows, &mut plain, &b, &slow);
            assert_eq!(c, Convergence::Converged, "n {n}");
            let mut fast = x0.clone();
            let (c, sweeps) = Solver::default().solve(&rows, &mut fast, &b, &Settings::default());
            assert_eq!(c, Convergence::Converged, "n {n}");
            let diff = plain
                .iter()
                .zip(&fast)
                .map(|(a, b)| (a - b).amax())
                .fold(0.0, f64::max);
            assert!(diff < 1e-6, "n {n}: {diff} after {sweeps} sweeps");
            if n == 12 {
                assert_eq!(sweeps, POLISH_AFTER, "the polish solved it");
            }
        }
    }
}
