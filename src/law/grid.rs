//! A uniform spatial hash grid for finding every object within the cautionary radius.
//!
//! With the cell edge at least the largest d_c, every object that can affect a drone lies in
//! the 27 cells around it, so one law step costs O(N k) instead of O(N^2). The grid is rebuilt
//! for every snapshot by a counting sort into reused buffers: no allocation once warm.

use nalgebra::Vector3;

type Cell = [i32; 3];

#[derive(Debug, Clone, Copy)]
struct Entry {
    index: u32,
    cell: Cell,
    p: Vector3<f64>,
}

/// Objects bucketed by cell; query the neighbourhood of any point.
#[derive(Debug, Clone, Default)]
pub struct NeighbourGrid {
    inv_cell: f64,
    mask: usize,
    starts: Vec<u32>,
    entries: Vec<Entry>,
    scratch: Vec<(u32, Cell)>,
    fill: Vec<u32>,
}

fn cell_of(p: &Vector3<f64>, inv_cell: f64) -> Cell {
    // `as` saturates (and maps NaN to 0): far-away or broken positions land in an edge cell
    // rather than wrapping around.
    [
        (p.x * inv_cell).floor() as i32,
        (p.y * inv_cell).floor() as i32,
        (p.z * inv_cell).floor() as i32,
    ]
}

#[inline]
fn bucket(c: Cell, mask: usize) -> usize {
    let h = (c[0] as u32).wrapping_mul(73_856_093)
        ^ (c[1] as u32).wrapping_mul(19_349_663)
        ^ (c[2] as u32).wrapping_mul(83_492_791);
    h as usize & mask
}

impl NeighbourGrid {
    /// An empty grid; call [`NeighbourGrid::rebuild`] before querying.
    pub fn new() -> Self {
        Self::default()
    }

    /// Buckets `positions` (object k has index k) into cells of edge `cell` metres.
    pub fn rebuild(&mut self, positions: &[Vector3<f64>], cell: f64) {
        assert!(cell > 0.0 && cell.is_finite(), "grid cell must be positive");
        self.inv_cell = 1.0 / cell;
        let buckets = (positions.len() * 2).next_power_of_two().max(16);
        self.mask = buckets - 1;
        self.starts.clear();
        self.starts.resize(buckets + 1, 0);
        self.scratch.clear();
        for p in positions {
            let c = cell_of(p, self.inv_cell);
            let b = bucket(c, self.mask);
            self.starts[b + 1] += 1;
            self.scratch.push((b as u32, c));
        }
        for b in 0..buckets {
            self.starts[b + 1] += self.starts[b];
        }
        self.entries.clear();
        self.entries.resize(
            positions.len(),
            Entry {
                index: 0,
                cell: [0; 3],
                p: Vector3::zeros(),
            },
        );
        // Counting sort, stable: within a bucket, objects stay in index order.
        self.fill.clear();
        self.fill.extend_from_slice(&self.starts[..buckets]);
        for (k, (&(b, c), p)) in self.scratch.iter().zip(positions).enumerate() {
            let slot = &mut self.fill[b as usize];
            self.entries[*slot as usize] = Entry {
                index: k as u32,
                cell: c,
                p: *p,
            };
            *slot += 1;
        }
    }

    /// Calls `visit(index, position)` for every object in the 27 cells around `p`: a superset
    /// of the objects within one cell edge of `p`. Each object is visited at most once.
    #[inline]
    pub fn for_each_near(&self, p: &Vector3<f64>, mut visit: impl FnMut(usize, &Vector3<f64>)) {
        let c = cell_of(p, self.inv_cell);
        for dx in -1i32..=1 {
            for dy in -1i32..=1 {
                for dz in -1i32..=1 {
                    let cc = [
                        c[0].wrapping_add(dx),
                        c[1].wrapping_add(dy),
                        c[2].wrapping_add(dz),
                    ];
                    let b = bucket(cc, self.mask);
                    let (s, e) = (self.starts[b] as usize, self.starts[b + 1] as usize);
                    for entry in &self.entries[s..e] {
                        if entry.cell == cc {
                            visit(entry.index as usize, &entry.p);
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// Every object within one cell edge is found, exactly once.
        #[test]
        fn finds_every_near_object_once(
            pts in prop::collection::vec(prop::array::uniform3(-3.0f64..3.0), 1..120),
            cell in 0.2f64..1.5,
        ) {
            let pos: Vec<Vector3<f64>> = pts.into_iter().map(Vector3::from).collect();
            let mut grid = NeighbourGrid::new();
            grid.rebuild(&pos, cell);
            for p in &pos {
                let mut seen = vec![0u32; pos.len()];
                grid.for_each_near(p, |k, q| {
                    assert_eq!(q, &pos[k]);
                    seen[k] += 1;
                });
                for (k, q) in pos.iter().enumerate() {
                    prop_assert!(seen[k] <= 1);
                    if (q - p).norm() < cell {
                        prop_assert_eq!(seen[k], 1, "missed object {} at {:?}", k, q);
                    }
                }
            }
        }
    }
}
