//! The undirected communication graph: weights a_ij, its Laplacian L = D - A, connectivity,
//! and the consensus sums the law needs, sum_j a_ij (x_i - x_j), for every drone at once.
//!
//! A complete graph with one weight is kept in closed form, so its consensus sums cost O(N)
//! instead of O(N^2): sum_j a (x_i - x_j) = a (N x_i - sum_k x_k).

use nalgebra::{DMatrix, Vector3};

/// Why a set of edges is not a graph over the drones.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GraphError {
    /// An edge names a drone index that does not exist.
    #[error("edge ({a}, {b}) names a drone outside 0..{n}")]
    OutOfRange {
        /// First end.
        a: usize,
        /// Second end.
        b: usize,
        /// Number of drones.
        n: usize,
    },
    /// An edge joins a drone to itself.
    #[error("edge ({a}, {a}) joins a drone to itself")]
    SelfLoop {
        /// The drone.
        a: usize,
    },
    /// A weight is negative, zero or not finite.
    #[error("edge ({a}, {b}) has weight {weight}; weights must be positive and finite")]
    BadWeight {
        /// First end.
        a: usize,
        /// Second end.
        b: usize,
        /// The weight.
        weight: f64,
    },
    /// The same edge appears twice.
    #[error("edge ({a}, {b}) is given twice")]
    Duplicate {
        /// First end.
        a: usize,
        /// Second end.
        b: usize,
    },
}

#[derive(Debug, Clone, PartialEq)]
enum Adjacency {
    /// Every pair joined with the same weight.
    Complete { weight: f64 },
    /// Compressed rows: `nbrs[offsets[i]..offsets[i + 1]]` are drone i's (neighbour, weight).
    Sparse {
        offsets: Vec<usize>,
        nbrs: Vec<(u32, f64)>,
    },
}

/// An undirected weighted graph over `n` drones.
#[derive(Debug, Clone, PartialEq)]
pub struct Graph {
    n: usize,
    adj: Adjacency,
}

impl Graph {
    /// Every drone talks to every other, with weight `weight`.
    pub fn complete(n: usize, weight: f64) -> Result<Self, GraphError> {
        if !(weight.is_finite() && weight > 0.0) {
            return Err(GraphError::BadWeight { a: 0, b: 1, weight });
        }
        Ok(Graph {
            n,
            adj: Adjacency::Complete { weight },
        })
    }

    /// Drone i talks to i - 1 and i + 1 (wrapping), with weight `weight`.
    pub fn ring(n: usize, weight: f64) -> Result<Self, GraphError> {
        let edges: Vec<(usize, usize, f64)> = match n {
            0 | 1 => Vec::new(),
            2 => vec![(0, 1, weight)],
            _ => (0..n).map(|i| (i, (i + 1) % n, weight)).collect(),
        };
        Self::from_edges(n, &edges)
    }

    /// An explicit list of undirected edges (a, b, weight).
    pub fn from_edges(n: usize, edges: &[(usize, usize, f64)]) -> Result<Self, GraphError> {
        let mut rows: Vec<Vec<(u32, f64)>> = vec![Vec::new(); n];
        for &(a, b, weight) in edges {
            if a >= n || b >= n {
                return Err(GraphError::OutOfRange { a, b, n });
            }
            if a == b {
                return Err(GraphError::SelfLoop { a });
            }
            if !(weight.is_finite() && weight > 0.0) {
                return Err(GraphError::BadWeight { a, b, weight });
            }
            if rows[a].iter().any(|&(j, _)| j as usize == b) {
                return Err(GraphError::Duplicate { a, b });
            }
            rows[a].push((b as u32, weight));
            rows[b].push((a as u32, weight));
        }
        let mut offsets = Vec::with_capacity(n + 1);
        let mut nbrs = Vec::new();
        offsets.push(0);
        for mut row in rows {
            // Ascending neighbour order: the sums come out the same however edges were listed.
            row.sort_by_key(|&(j, _)| j);
            nbrs.extend(row);
            offsets.push(nbrs.len());
        }
        Ok(Graph {
            n,
            adj: Adjacency::Sparse { offsets, nbrs },
        })
    }

    /// Number of drones.
    pub fn len(&self) -> usize {
        self.n
    }

    /// True for a graph over no drones.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// a_ij.
    pub fn weight(&self, i: usize, j: usize) -> f64 {
        if i == j || i >= self.n || j >= self.n {
            return 0.0;
        }
        match &self.adj {
            Adjacency::Complete { weight } => *weight,
            Adjacency::Sparse { offsets, nbrs } => nbrs[offsets[i]..offsets[i + 1]]
                .iter()
                .find(|&&(k, _)| k as usize == j)
                .map_or(0.0, |&(_, w)| w),
        }
    }

    /// The weighted degree sum_j a_ij of drone i.
    pub fn degree(&self, i: usize) -> f64 {
        match &self.adj {
            Adjacency::Complete { weight } => weight * (self.n.saturating_sub(1)) as f64,
            Adjacency::Sparse { offsets, nbrs } => nbrs[offsets[i]..offsets[i + 1]]
                .iter()
                .map(|&(_, w)| w)
                .sum(),
        }
    }

    /// The number of edges.
    pub fn edge_count(&self) -> usize {
        match &self.adj {
            Adjacency::Complete { .. } => self.n * self.n.saturating_sub(1) / 2,
            Adjacency::Sparse { nbrs, .. } => nbrs.len() / 2,
        }
    }

    /// The Laplacian L = D - A as a dense matrix.
    pub fn laplacian(&self) -> DMatrix<f64> {
        let mut l = DMatrix::zeros(self.n, self.n);
        for i in 0..self.n {
            for j in 0..self.n {
                if i != j {
                    l[(i, j)] = -self.weight(i, j);
                }
            }
            l[(i, i)] = self.degree(i);
        }
        l
    }

    /// The connected components, each a sorted list of drone indices, in order of their
    /// smallest member.
    pub fn components(&self) -> Vec<Vec<usize>> {
        let (offsets, nbrs) = match &self.adj {
            Adjacency::Complete { .. } => {
                return if self.n == 0 {
                    Vec::new()
                } else {
                    vec![(0..self.n).collect()]
                };
            }
            Adjacency::Sparse { offsets, nbrs } => (offsets, nbrs),
        };
        let mut seen = vec![false; self.n];
        let mut out = Vec::new();
        for s in 0..self.n {
            if seen[s] {
                continue;
            }
            let mut comp = vec![s];
            seen[s] = true;
            let mut k = 0;
            while k < comp.len() {
                let i = comp[k];
                k += 1;
                for &(j, _) in &nbrs[offsets[i]..offsets[i + 1]] {
                    let j = j as usize;
                    if !seen[j] {
                        seen[j] = true;
                        comp.push(j);
                    }
                }
            }
            comp.sort_unstable();
            out.push(comp);
        }
        out
    }

    /// True when there is a path between any two drones (and there is at least one drone).
    pub fn is_connected(&self) -> bool {
        self.n > 0 && self.components().len() == 1
    }

    /// The same over the drones with `active[j]` true only (an empty `active`: all).
    pub fn consensus_active(
        &self,
        x: &[Vector3<f64>],
        active: &[bool],
        out: &mut Vec<Vector3<f64>>,
    ) {
        if active.is_empty() || active.iter().all(|&a| a) {
            return self.consensus(x, out);
        }
        out.clear();
        match &self.adj {
            Adjacency::Complete { weight } => {
                let (mut total, mut count) = (Vector3::zeros(), 0.0);
                for (xi, _) in x.iter().zip(active).filter(|(_, a)| **a) {
                    total += xi;
                    count += 1.0;
                }
                out.extend(x.iter().map(|xi| (xi * count - total) * *weight));
            }
            Adjacency::Sparse { offsets, nbrs } => {
                out.extend((0..self.n).map(|i| {
                    let xi = x[i];
                    nbrs[offsets[i]..offsets[i + 1]]
                        .iter()
                        .filter(|(j, _)| active[*j as usize])
                        .fold(Vector3::zeros(), |acc, &(j, w)| {
                            acc + (xi - x[j as usize]) * w
                        })
                }));
            }
        }
    }

    /// Writes sum_j a_ij (x_i - x_j) for every drone i into `out` (cleared first).
    pub fn consensus(&self, x: &[Vector3<f64>], out: &mut Vec<Vector3<f64>>) {
        debug_assert_eq!(x.len(), self.n);
        out.clear();
        match &self.adj {
            Adjacency::Complete { weight } => {
                let total: Vector3<f64> = x.iter().sum();
                let n = self.n as f64;
                out.extend(x.iter().map(|xi| (xi * n - total) * *weight));
            }
            Adjacency::Sparse { offsets, nbrs } => {
                out.extend((0..self.n).map(|i| {
                    let xi = x[i];
                    nbrs[offsets[i]..offsets[i + 1]]
                        .iter()
                        .fold(Vector3::zeros(), |acc, &(j, w)| {
                            acc + (xi - x[j as usize]) * w
                        })
                }));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn complete_graph_laplacian() {
        let g = Graph::complete(4, 1.0).unwrap();
        let l = g.laplacian();
        assert_eq!(l[(0, 0)], 3.0);
        assert_eq!(l[(0, 3)], -1.0);
        assert_eq!(g.edge_count(), 6);
        assert!(g.is_connected());
    }

    #[test]
    fn ring_and_explicit_graphs() {
        let g = Graph::ring(5, 2.0).unwrap();
        assert_eq!(g.weight(0, 4), 2.0);
        assert_eq!(g.weight(0, 2), 0.0);
        assert_eq!(g.degree(3), 4.0);
        assert!(g.is_connected());
        let g = Graph::from_edges(4, &[(0, 1, 1.0), (2, 3, 1.0)]).unwrap();
        assert_eq!(g.components(), vec![vec![0, 1], vec![2, 3]]);
        assert!(!g.is_connected());
        assert!(matches!(
            Graph::from_edges(3, &[(0, 3, 1.0)]),
            Err(GraphError::OutOfRange { .. })
        ));
        assert!(matches!(
            Graph::from_edges(3, &[(1, 1, 1.0)]),
            Err(GraphError::SelfLoop { a: 1 })
        ));
        assert!(matches!(
            Graph::from_edges(3, &[(0, 1, -1.0)]),
            Err(GraphError::BadWeight { .. })
        ));
        assert!(matches!(
            Graph::from_edges(3, &[(0, 1, 1.0), (1, 0, 1.0)]),
            Err(GraphError::Duplicate { .. })
        ));
    }

    #[test]
    fn inactive_drones_leave_the_sums() {
        let x = vec![
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(5.0, 0.0, 0.0),
            Vector3::new(-2.0, 0.0, 0.0),
        ];
        let active = [true, false, true];
        for g in [
            Graph::complete(3, 2.0).unwrap(),
            Graph::from_edges(3, &[(0, 1, 2.0), (1, 2, 2.0), (0, 2, 2.0)]).unwrap(),
        ] {
            let mut out = Vec::new();
            g.consensus_active(&x, &active, &mut out);
            assert_eq!(
                out[0],
                Vector3::new(6.0, 0.0, 0.0),
                "only drone 2 counts: 2 (1 - -2)"
            );
            assert_eq!(out[2], Vector3::new(-6.0, 0.0, 0.0));
        }
    }

    proptest! {
        /// The closed form for the complete graph equals the sparse sum over all edges.
        #[test]
        fn complete_closed_form_matches_edges(xs in prop::collection::vec(prop::array::uniform3(-5.0f64..5.0), 1..12), w in 0.1f64..3.0) {
            let n = xs.len();
            let x: Vec<Vector3<f64>> = xs.into_iter().map(Vector3::from).collect();
            let mut edges = Vec::new();
            for i in 0..n { for j in i + 1..n { edges.push((i, j, w)); } }
            let (mut a, mut b) = (Vec::new(), Vec::new());
            Graph::complete(n, w).unwrap().consensus(&x, &mut a);
            Graph::from_edges(n, &edges).unwrap().consensus(&x, &mut b);
            for (p, q) in a.iter().zip(&b) {
                prop_assert!((p - q).norm() < 1e-9 * (1.0 + q.norm()));
            }
        }

        /// The consensus sums are L x.
        #[test]
        fn consensus_is_laplacian_times_x(xs in prop::collection::vec(prop::array::uniform3(-5.0f64..5.0), 2..8)) {
            let n = xs.len();
            let g = Graph::ring(n, 1.5).unwrap();
            let x: Vec<Vector3<f64>> = xs.into_iter().map(Vector3::from).collect();
            let mut out = Vec::new();
            g.consensus(&x, &mut out);
            let l = g.laplacian();
            for i in 0..n {
                let lx: Vector3<f64> = (0..n).map(|j| x[j] * l[(i, j)]).sum();
                prop_assert!((lx - out[i]).norm() < 1e-9);
            }
        }
    }
}
