//! A uniform spatial grid for finding every object within the cautionary radius.
//!
//! With the cell edge at least the largest d_c, every object that can affect a drone lies in
//! the 27 cells around it, so one law step costs O(N k) instead of O(N^2). The grid is rebuilt
//! for every snapshot by a counting sort into reused buffers: no allocation once warm.
//!
//! A swarm is compact, so the cells usually form a dense box over the objects' bounding box:
//! cells are numbered x-fastest and each query reads nine contiguous runs (three cells along x
//! at a time). When the box would be much larger than the number of objects (a far-away
//! outlier), the cells are hashed into a table instead and each entry's cell is compared.

use nalgebra::Vector3;

type Cell = [i32; 3];

#[derive(Debug, Clone, Copy, Default)]
enum Layout {
    /// Cells of the box `min + [0, dims)`, numbered x + dims.x (y + dims.y z).
    Dense { min: Cell, dims: [i64; 3] },
    /// Cells hashed into `mask + 1` buckets.
    #[default]
    Hashed,
}

/// Objects bucketed by cell; query the neighbourhood of any point.
#[derive(Debug, Clone, Default)]
pub struct NeighbourGrid {
    cell: f64,
    inv_cell: f64,
    layout: Layout,
    mask: usize,
    starts: Vec<u32>,
    // The objects sorted by cell, as columns: index, coordinates, cell.
    index: Vec<u32>,
    xs: Vec<f64>,
    ys: Vec<f64>,
    zs: Vec<f64>,
    cells: Vec<Cell>,
    scratch: Vec<(u32, Cell)>,
    fill: Vec<u32>,
}

/// floor(x) as i32 without a libm call. `as` saturates (and maps NaN to 0): far-away or
/// broken positions land in an edge cell rather than wrapping around.
#[inline]
fn floor_i32(x: f64) -> i32 {
    let t = x as i32;
    if (t as f64) > x {
        t.saturating_sub(1)
    } else {
        t
    }
}

#[inline]
fn cell_of(p: &Vector3<f64>, inv_cell: f64) -> Cell {
    [
        floor_i32(p.x * inv_cell),
        floor_i32(p.y * inv_cell),
        floor_i32(p.z * inv_cell),
    ]
}

#[inline]
fn hash(c: Cell, mask: usize) -> usize {
    let h = (c[0] as u32 as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (c[1] as u32 as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ (c[2] as u32 as u64).wrapping_mul(0x1656_67B1_9E37_79F9);
    (h.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 32) as usize & mask
}

/// Objects scanned per step of [`NeighbourGrid::scan`]; the columns carry this many pad entries.
const LANES: usize = 4;

/// Largest dense box, in cells per object: beyond it the grid hashes.
const DENSE_CELLS_PER_OBJECT: i64 = 8;

impl NeighbourGrid {
    /// An empty grid; call [`NeighbourGrid::rebuild`] before querying.
    pub fn new() -> Self {
        Self::default()
    }

    /// Buckets `positions` (object k has index k) into cells of edge `cell` metres.
    pub fn rebuild(&mut self, positions: &[Vector3<f64>], cell: f64) {
        assert!(cell > 0.0 && cell.is_finite(), "grid cell must be positive");
        self.cell = cell;
        self.inv_cell = 1.0 / cell;
        self.scratch.clear();
        let (mut lo, mut hi) = ([i32::MAX; 3], [i32::MIN; 3]);
        for p in positions {
            let c = cell_of(p, self.inv_cell);
            for a in 0..3 {
                lo[a] = lo[a].min(c[a]);
                hi[a] = hi[a].max(c[a]);
            }
            self.scratch.push((0, c));
        }
        let dims = [0, 1, 2].map(|a| (hi[a] as i64 - lo[a] as i64 + 1).max(1));
        let cells = dims[0].saturating_mul(dims[1]).saturating_mul(dims[2]);
        let buckets = if !positions.is_empty()
            && cells <= (positions.len() as i64 * DENSE_CELLS_PER_OBJECT).max(64)
        {
            self.layout = Layout::Dense { min: lo, dims };
            for (b, c) in self.scratch.iter_mut() {
                *b = ((c[0] as i64 - lo[0] as i64)
                    + dims[0]
                        * ((c[1] as i64 - lo[1] as i64) + dims[1] * (c[2] as i64 - lo[2] as i64)))
                    as u32;
            }
            cells as usize
        } else {
            self.layout = Layout::Hashed;
            let buckets = (positions.len() * 2).next_power_of_two().max(16);
            self.mask = buckets - 1;
            for (b, c) in self.scratch.iter_mut() {
                *b = hash(*c, self.mask) as u32;
            }
            buckets
        };
        self.starts.clear();
        self.starts.resize(buckets + 1, 0);
        for &(b, _) in &self.scratch {
            self.starts[b as usize + 1] += 1;
        }
        for b in 0..buckets {
            self.starts[b + 1] += self.starts[b];
        }
        let n = positions.len();
        for col in [&mut self.xs, &mut self.ys, &mut self.zs] {
            col.clear();
            col.resize(n + LANES, f64::NAN);
        }
        self.index.clear();
        self.index.resize(n + LANES, u32::MAX);
        self.cells.clear();
        self.cells.resize(n + LANES, [i32::MIN; 3]);
        // Counting sort, stable: within a bucket, objects stay in index order.
        self.fill.clear();
        self.fill.extend_from_slice(&self.starts[..buckets]);
        for (k, (&(b, c), p)) in self.scratch.iter().zip(positions).enumerate() {
            let slot = &mut self.fill[b as usize];
            let at = *slot as usize;
            *slot += 1;
            self.index[at] = k as u32;
            self.xs[at] = p.x;
            self.ys[at] = p.y;
            self.zs[at] = p.z;
            self.cells[at] = c;
        }
    }

    /// Scans sorted objects `s..e`, keeping those closer than sqrt(`reach2`) to `p` other than
    /// `skip`, in chunks of `LANES` with no data-dependent branch: runs are short (about two
    /// objects), so a branch per object or a loop exit per run would cost more than the
    /// arithmetic. Columns are padded by `LANES` entries; `buf` has room for `e - s + LANES`
    /// more past `count`.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn scan(
        &self,
        s: usize,
        e: usize,
        p: &Vector3<f64>,
        reach2: f64,
        skip: usize,
        cell: Option<Cell>,
        buf: &mut [u32],
        count: &mut usize,
    ) {
        let mut k = s;
        loop {
            for m in k..k + LANES {
                let (dx, dy, dz) = (p.x - self.xs[m], p.y - self.ys[m], p.z - self.zs[m]);
                let d2 = dx * dx + dy * dy + dz * dz;
                let index = self.index[m];
                buf[*count] = index;
                let same_cell = cell.is_none_or(|c| self.cells[m] == c);
                *count += usize::from(m < e && d2 < reach2 && index as usize != skip && same_cell);
            }
            k += LANES;
            if k >= e {
                break;
            }
        }
    }

    /// Writes into `buf[..count]` the index of every object closer than sqrt(`reach2`) to `p`,
    /// except object `skip`, and returns `count`; `reach2` must not exceed the cell edge squared.
    /// Objects come in no particular order, each at most once. `buf` only grows: reuse it.
    #[inline]
    pub fn gather_near(
        &self,
        p: &Vector3<f64>,
        reach2: f64,
        skip: usize,
        buf: &mut Vec<u32>,
    ) -> usize {
        let mut count = 0;
        let c = cell_of(p, self.inv_cell);
        debug_assert!(reach2 <= self.cell * self.cell * (1.0 + 1e-6));
        match self.layout {
            Layout::Dense { min, dims } => {
                let rel = [0, 1, 2].map(|a| c[a] as i64 - min[a] as i64);
                let x0 = (rel[0] - 1).max(0);
                let x1 = (rel[0] + 1).min(dims[0] - 1);
                if x0 > x1 {
                    return 0;
                }
                for z in (rel[2] - 1).max(0)..=(rel[2] + 1).min(dims[2] - 1) {
                    for y in (rel[1] - 1).max(0)..=(rel[1] + 1).min(dims[1] - 1) {
                        let row = dims[0] * (y + dims[1] * z);
                        let s = self.starts[(row + x0) as usize] as usize;
                        let e = self.starts[(row + x1 + 1) as usize] as usize;
                        if buf.len() < count + (e - s) + LANES {
                            buf.resize(count + (e - s) + LANES, 0);
                        }
                        self.scan(s, e, p, reach2, skip, None, buf, &mut count);
                    }
                }
            }
            Layout::Hashed => {
                for dz in -1i32..=1 {
                    for dy in -1i32..=1 {
                        for dx in -1i32..=1 {
                            let cc = [
                                c[0].wrapping_add(dx),
                                c[1].wrapping_add(dy),
                                c[2].wrapping_add(dz),
                            ];
                            let b = hash(cc, self.mask);
                            let (s, e) = (self.starts[b] as usize, self.starts[b + 1] as usize);
                            if buf.len() < count + (e - s) + LANES {
                                buf.resize(count + (e - s) + LANES, 0);
                            }
                            self.scan(s, e, p, reach2, skip, Some(cc), buf, &mut count);
                        }
                    }
                }
            }
        }
        count
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn floor_matches_the_library() {
        for x in [
            -2.5,
            -2.0,
            -1e-12,
            0.0,
            1e-12,
            0.99,
            1.0,
            7.3,
            1e12,
            -1e12,
            f64::NAN,
        ] {
            assert_eq!(floor_i32(x), x.floor() as i32, "{x}");
        }
    }

    proptest! {
        /// Every object within one cell edge is found, exactly once.
        #[test]
        fn finds_every_near_object_once(
            pts in prop::collection::vec(prop::array::uniform3(-3.0f64..3.0), 1..120),
            cell in 0.2f64..1.5,
            outlier in proptest::bool::ANY,
            queries in prop::collection::vec(prop::array::uniform3(-5.0f64..5.0), 0..20),
        ) {
            let mut pos: Vec<Vector3<f64>> = pts.into_iter().map(Vector3::from).collect();
            if outlier {
                // A far-away object makes the bounding box huge: the grid must hash.
                pos.push(Vector3::new(5000.0, -3000.0, 20.0));
            }
            let mut grid = NeighbourGrid::new();
            grid.rebuild(&pos, cell);
            prop_assert!(!outlier || matches!(grid.layout, Layout::Hashed));
            let queries: Vec<Vector3<f64>> = queries.into_iter().map(Vector3::from).collect();
            let mut buf = Vec::new();
            for (k, p) in pos.iter().enumerate().map(|(k, p)| (Some(k), p)).chain(queries.iter().map(|q| (None, q))) {
                let skip = k.unwrap_or(usize::MAX);
                let count = grid.gather_near(p, cell * cell, skip, &mut buf);
                let mut seen = vec![0u32; pos.len()];
                for &j in &buf[..count] {
                    let j = j as usize;
                    prop_assert!((p - pos[j]).norm_squared() < cell * cell * (1.0 + 1e-12));
                    seen[j] += 1;
                }
                for (j, q) in pos.iter().enumerate() {
                    let expected = u32::from((q - p).norm_squared() < cell * cell && j != skip);
                    prop_assert_eq!(seen[j], expected, "object {} at {:?}", j, q);
                }
            }
        }
    }
}
