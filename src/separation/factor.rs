//! A dense Cholesky factor that grows and shrinks a row at a time, for the solver's
//! active-set polish: the binding set changes by a row or two per iteration, and refactoring
//! the whole system each time costs its size cubed where an update costs its square.
//!
//! `M = L L^T`, `L` lower triangular, kept column by column. [`Factor::push`] borders `M`
//! with one row and column; [`Factor::remove`] drops one and restores the trailing block by
//! a rank-one update (the hyperbolic-free form that divides by `cos = r / l_kk >= 1`: at the
//! filter's 1/rho = 1e-4 as accurate as a plane rotation), which cannot fail. Pure and deterministic:
//! the same calls give the same bits.

/// The factor, with its columns' buffers kept for reuse.
#[derive(Debug, Clone, Default)]
pub struct Factor {
    /// Column `d` of `L` from its diagonal down: `cols[d][j - d]` is `L[j][d]`. (By columns,
    /// the updates and substitutions run down contiguous memory.)
    cols: Vec<Vec<f64>>,
    /// Buffers of removed columns.
    spare: Vec<Vec<f64>>,
    /// The bordering row, and the column a removal takes out.
    work: Vec<f64>,
}

impl Factor {
    /// Empties the factor.
    pub fn clear(&mut self) {
        self.spare.append(&mut self.cols);
    }

    /// The size of `M`.
    #[cfg(test)]
    pub fn len(&self) -> usize {
        self.cols.len()
    }

    /// Borders `M` with a row and column: `col[c]` is its entry against row `c` (one per
    /// existing row), `diag` its diagonal. False, and nothing changed, if the bordered matrix
    /// is not positive definite (to rounding) or a number is not finite.
    pub fn push(&mut self, col: &[f64], diag: f64) -> bool {
        let n = self.cols.len();
        debug_assert_eq!(col.len(), n);
        // The new row r solves L r = col (forward substitution by columns); its diagonal is
        // what is left of `diag`.
        let r = &mut self.work;
        r.clear();
        r.extend_from_slice(col);
        // r is zero up to col's first non-zero entry (the envelope: rows that share no
        // variable with the others cost nothing).
        let first = col.iter().position(|&v| v != 0.0).unwrap_or(n);
        for (d, c) in self.cols.iter().enumerate().skip(first) {
            let rd = r[d] / c[0];
            r[d] = rd;
            for (rj, l) in r[d + 1..].iter_mut().zip(&c[1..]) {
                *rj -= l * rd;
            }
        }
        let rest = diag - dot(&r[first..], &r[first..]);
        if !rest.is_finite() || rest <= f64::EPSILON * diag.abs() {
            return false;
        }
        for (c, &rd) in self.cols.iter_mut().zip(r.iter()) {
            c.push(rd);
        }
        let mut last = self.spare.pop().unwrap_or_default();
        last.clear();
        last.push(rest.sqrt());
        self.cols.push(last);
        true
    }

    /// Drops row and column `i` of `M`.
    pub fn remove(&mut self, i: usize) {
        let gone = self.cols.remove(i);
        // What the trailing block loses with column i, w w^T, goes back by a rank-one
        // update of that block; row i leaves the columns before it.
        let w = &mut self.work;
        w.clear();
        w.extend_from_slice(&gone[1..]);
        self.spare.push(gone);
        for (d, c) in self.cols[..i].iter_mut().enumerate() {
            c.remove(i - d);
        }
        for (k, c) in self.cols[i..].iter_mut().enumerate() {
            let lkk = c[0];
            let r = lkk.hypot(w[k]);
            let (cos, sin) = (r / lkk, w[k] / lkk);
            c[0] = r;
            for (l, wj) in c[1..].iter_mut().zip(&mut w[k + 1..]) {
                let next = (*l + sin * *wj) / cos;
                *l = next;
                *wj = cos * *wj - sin * next;
            }
        }
    }

    /// Solves `M x = b` in place.
    pub fn solve(&self, b: &mut [f64]) {
        debug_assert_eq!(b.len(), self.cols.len());
        for (d, c) in self.cols.iter().enumerate() {
            let bd = b[d] / c[0];
            b[d] = bd;
            for (bj, l) in b[d + 1..].iter_mut().zip(&c[1..]) {
                *bj -= l * bd;
            }
        }
        for (i, c) in self.cols.iter().enumerate().rev() {
            b[i] = (b[i] - dot(&c[1..], &b[i + 1..])) / c[0];
        }
    }
}

/// `a . b` over their common length, in four running sums (so that it pipelines; the
/// order is fixed, so the bits are too).
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut s = [0.0; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for k in 0..4 {
            s[k] += x[k] * y[k];
        }
    }
    let tail: f64 = ra.iter().zip(rb).map(|(x, y)| x * y).sum();
    (s[0] + s[1]) + (s[2] + s[3]) + tail
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector, Vector3};
    use proptest::prelude::*;

    /// A positive definite matrix from `g` (n x n entries): G G^T + I / 10.
    fn spd(n: usize, g: &[f64]) -> DMatrix<f64> {
        let g = DMatrix::from_row_slice(n, n, &g[..n * n]);
        &g * g.transpose() + DMatrix::identity(n, n) * 0.1
    }

    fn factor_of(m: &DMatrix<f64>) -> Factor {
        let mut f = Factor::default();
        for i in 0..m.nrows() {
            let col: Vec<f64> = (0..i).map(|c| m[(i, c)]).collect();
            assert!(f.push(&col, m[(i, i)]));
        }
        f
    }

    fn solves(f: &Factor, m: &DMatrix<f64>, b: &[f64]) {
        let mut x = b.to_vec();
        f.solve(&mut x);
        let r = m * DVector::from_column_slice(&x) - DVector::from_column_slice(b);
        assert!(r.amax() < 1e-8 * (1.0 + m.amax()), "residual {}", r.amax());
    }

    #[test]
    fn a_singular_border_is_refused_and_changes_nothing() {
        let mut f = Factor::default();
        assert!(f.push(&[], 4.0));
        // [[4, 2], [2, 1]] is singular.
        assert!(!f.push(&[2.0], 1.0));
        assert_eq!(f.len(), 1);
        assert!(!f.push(&[f64::NAN], 1.0));
        assert!(f.push(&[2.0], 2.0));
        let mut x = [6.0, 4.0];
        f.solve(&mut x);
        assert!(
            (x[0] - 1.0).abs() < 1e-12 && (x[1] - 1.0).abs() < 1e-12,
            "{x:?}"
        );
    }

    /// L L^T, rebuilt from the columns.
    fn product(f: &Factor) -> DMatrix<f64> {
        let n = f.cols.len();
        let mut l = DMatrix::zeros(n, n);
        for (d, c) in f.cols.iter().enumerate() {
            assert_eq!(c.len(), n - d, "column {d}");
            for (k, v) in c.iter().enumerate() {
                l[(d + k, d)] = *v;
            }
        }
        &l * l.transpose()
    }

    /// Rows as the filter's are: a pair of agents (or one), a unit direction scaled by a
    /// weight; M = C C^T + I / rho over the rows in the factor.
    fn filter_like(agents: usize, r: &[f64]) -> Vec<f64> {
        let a = (r[0] * agents as f64) as usize % agents;
        let other = (a + 1 + (r[1] * agents as f64) as usize % (agents - 1)) % agents;
        let c = Vector3::new(r[2] - 0.5, r[3] - 0.5, r[4] - 0.5 + 1e-3);
        let c = c.normalize() * (1.0 + 20.0 * r[5] * r[5]);
        let mut row = vec![0.0; 3 * agents];
        for k in 0..3 {
            row[3 * a + k] += c[k];
            if r[6] < 0.8 {
                row[3 * other + k] -= c[k];
            }
        }
        row
    }

    proptest! {
        #[test]
        fn pushes_and_removes_solve_what_they_factor(
            n in 1usize..12,
            g in prop::collection::vec(-2.0f64..2.0, 144),
            b in prop::collection::vec(-5.0f64..5.0, 12),
            drops in prop::collection::vec(0usize..12, 0..6),
        ) {
            let mut m = spd(n, &g);
            let mut f = factor_of(&m);
            solves(&f, &m, &b[..n]);
            for d in drops {
                if m.nrows() == 0 {
                    break;
                }
                let i = d % m.nrows();
                f.remove(i);
                m = m.remove_row(i).remove_column(i);
                prop_assert_eq!(f.len(), m.nrows());
                solves(&f, &m, &b[..m.nrows()]);
            }
        }

        /// Interleaved, as the polish does it: rows of the filter's shape (sparse, nearly
        /// dependent, heavily weighted) join at the end and leave from anywhere.
        #[test]
        fn interleaved_joins_and_leaves_keep_the_factor_exact(
            agents in 2usize..8,
            ops in prop::collection::vec((any::<bool>(), prop::collection::vec(0.0f64..1.0, 7)), 1..60),
        ) {
            let inv_rho = 1e-4;
            let mut rows: Vec<Vec<f64>> = Vec::new();
            let mut f = Factor::default();
            for (join, r) in ops {
                if join || rows.is_empty() {
                    let new = filter_like(agents, &r);
                    let dot = |x: &[f64], y: &[f64]| x.iter().zip(y).map(|(a, b)| a * b).sum::<f64>();
                    let col: Vec<f64> = rows.iter().map(|o| dot(o, &new)).collect();
                    prop_assert!(f.push(&col, dot(&new, &new) + inv_rho));
                    rows.push(new);
                } else {
                    let i = (r[0] * rows.len() as f64) as usize % rows.len();
                    f.remove(i);
                    rows.remove(i);
                }
                let n = rows.len();
                let m = DMatrix::from_fn(n, n, |i, j| {
                    rows[i].iter().zip(&rows[j]).map(|(a, b)| a * b).sum::<f64>()
                        + if i == j { inv_rho } else { 0.0 }
                });
                let err = (product(&f) - &m).amax();
                prop_assert!(err <= 1e-12 * m.amax().max(1.0), "L L^T off by {err}");
                let rhs: Vec<f64> = (0..n).map(|k| (k as f64 * 0.37).sin()).collect();
                let mut x = rhs.clone();
                f.solve(&mut x);
                let res = (&m * DVector::from_column_slice(&x) - DVector::from_column_slice(&rhs)).amax();
                prop_assert!(res <= 1e-9 * (1.0 + m.amax() * x.iter().fold(0.0f64, |a, v| a.max(v.abs()))), "residual {res}");
            }
        }
    }
}
