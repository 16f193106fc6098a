//! A dense Cholesky factor that grows and shrinks a row at a time, for the solver's
//! active-set polish: the binding set changes by a row or two per iteration, and refactoring
//! the whole system each time costs its size cubed where an update costs its square.
//!
//! `M = L L^T`, `L` lower triangular, kept row by row. [`Factor::push`] borders `M` with one
//! row and column; [`Factor::remove`] drops one and restores the trailing block by a rank-one
//! update (Givens-style, as in LINPACK's `dchud`), which cannot fail. Pure and deterministic:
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
    use nalgebra::{DMatrix, DVector};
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
    }
}
