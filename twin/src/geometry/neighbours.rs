//! Verlet neighbour list built on a cell grid, and the slab partition that lets the contact
//! solver run in parallel without races and with results independent of the thread count.
//!
//! The box is cut along x into `K` slabs (K even, each at least one cutoff wide, fixed by
//! the geometry, never by the thread count). Every bead belongs to one slab from one
//! rebuild to the next. A pair belongs to the slab of its lower bead in the cyclic order,
//! so the pairs of slab `s` touch only beads of slabs `s` and `s + 1`: all even slabs can
//! be solved at once, then all odd slabs.

use glam::DVec3;

use super::CellGeometry;

/// The slab partition of one rebuild.
#[derive(Debug, Clone, Default)]
pub struct Slabs {
    pub count: usize,
    pub width_m: f64,
    /// Beads of slab `s` are `bead_start[s]..bead_start[s + 1]` (beads are sorted by slab).
    pub bead_start: Vec<usize>,
}

impl Slabs {
    pub fn new(geometry: &CellGeometry, cutoff_m: f64) -> Self {
        let fit = (geometry.length_m / cutoff_m).floor() as usize;
        let count = match fit {
            0..=1 => 1,
            n if n % 2 == 0 => n,
            n => n - 1,
        };
        Slabs {
            count,
            width_m: geometry.length_m / count as f64,
            bead_start: Vec::new(),
        }
    }

    #[inline]
    pub fn slab_of(&self, x_m: f64) -> usize {
        ((x_m / self.width_m) as usize).min(self.count - 1)
    }

    pub fn beads(&self, slab: usize) -> std::ops::Range<usize> {
        self.bead_start[slab]..self.bead_start[slab + 1]
    }
}

/// Candidate pairs within `cutoff` at the last rebuild, grouped by slab.
#[derive(Debug, Clone, Default)]
pub struct NeighbourList {
    pub cutoff_m: f64,
    pub skin_m: f64,
    pub slabs: Slabs,
    /// Pairs `(i, j)` of each slab, in a fixed order.
    pub pairs: Vec<Vec<(u32, u32)>>,
    /// Positions at the last rebuild (for the displacement test).
    anchor: Vec<DVec3>,
    pub rebuilds: u64,
}

impl NeighbourList {
    pub fn new(geometry: &CellGeometry, diameter_m: f64, skin_m: f64) -> Self {
        let cutoff_m = diameter_m + skin_m;
        NeighbourList {
            cutoff_m,
            skin_m,
            slabs: Slabs::new(geometry, cutoff_m),
            ..Default::default()
        }
    }

    /// Whether any bead moved more than half the skin since the last rebuild.
    pub fn needs_rebuild(&self, geometry: &CellGeometry, positions: &[DVec3]) -> bool {
        if self.anchor.len() != positions.len() {
            return true;
        }
        let limit2 = (0.5 * self.skin_m).powi(2);
        positions
            .iter()
            .zip(&self.anchor)
            .any(|(p, a)| geometry.separation(*a, *p).length_squared() > limit2)
    }

    /// The order that sorts beads by slab, then by grid cell (for locality). The caller
    /// permutes its bead arrays by it, then calls [`NeighbourList::rebuild`].
    pub fn sort_order(&self, geometry: &CellGeometry, positions: &[DVec3]) -> Vec<u32> {
        let grid = Grid::new(geometry, positions, self.cutoff_m);
        let mut keys: Vec<(usize, usize, u32)> = positions
            .iter()
            .enumerate()
            .map(|(i, p)| (self.slabs.slab_of(p.x), grid.cell_of(*p), i as u32))
            .collect();
        keys.sort_unstable();
        keys.into_iter().map(|(_, _, i)| i).collect()
    }

    /// Rebuilds the pair lists. Beads must already be sorted by [`NeighbourList::sort_order`].
    pub fn rebuild(&mut self, geometry: &CellGeometry, positions: &[DVec3]) {
        let n = positions.len();
        let slabs = &mut self.slabs;
        let slab_of: Vec<usize> = positions.iter().map(|p| slabs.slab_of(p.x)).collect();
        debug_assert!(
            slab_of.windows(2).all(|w| w[0] <= w[1]),
            "beads not sorted by slab"
        );
        slabs.bead_start = (0..=slabs.count)
            .map(|s| slab_of.partition_point(|&b| b < s))
            .collect();

        let grid = Grid::new(geometry, positions, self.cutoff_m);
        let mut heads = vec![u32::MAX; grid.cells()];
        let mut next = vec![u32::MAX; n];
        // Reverse insertion keeps each cell's chain in increasing bead order.
        for i in (0..n).rev() {
            let c = grid.cell_of(positions[i]);
            next[i] = heads[c];
            heads[c] = i as u32;
        }
        for list in &mut self.pairs {
            list.clear();
        }
        self.pairs.resize(self.slabs.count, Vec::new());
        let cutoff2 = self.cutoff_m * self.cutoff_m;
        let k = self.slabs.count;
        let mut neighbour_cells = Vec::with_capacity(27);
        for i in 0..n {
            let pi = positions[i];
            grid.neighbour_cells(pi, &mut neighbour_cells);
            for &c in &neighbour_cells {
                let mut j = heads[c];
                while j != u32::MAX {
                    let ju = j as usize;
                    if ju > i && geometry.separation(pi, positions[ju]).length_squared() < cutoff2 {
                        let (si, sj) = (slab_of[i], slab_of[ju]);
                        let owner = if si == sj || sj == (si + 1) % k {
                            si
                        } else {
                            sj
                        };
                        debug_assert!(si == sj || sj == (si + 1) % k || si == (sj + 1) % k);
                        self.pairs[owner].push((i as u32, j));
                    }
                    j = next[ju];
                }
            }
        }
        self.anchor.clear();
        self.anchor.extend_from_slice(positions);
        self.rebuilds += 1;
    }
}

/// A uniform grid of cells at least one cutoff wide.
struct Grid {
    origin: DVec3,
    size: DVec3,
    dims: [usize; 3],
    periodic: [bool; 3],
}

impl Grid {
    fn new(geometry: &CellGeometry, positions: &[DVec3], cutoff_m: f64) -> Self {
        let (y0, y1) = if geometry.periodic_y {
            (0.0, geometry.height_m)
        } else {
            let lo = positions.iter().map(|p| p.y).fold(f64::INFINITY, f64::min);
            let hi = positions
                .iter()
                .map(|p| p.y)
                .fold(f64::NEG_INFINITY, f64::max);
            (lo.min(hi), hi.max(lo) + 1e-12)
        };
        let extent = DVec3::new(geometry.length_m, (y1 - y0).max(cutoff_m), geometry.width_m);
        let dims = [
            ((extent.x / cutoff_m).floor() as usize).max(1),
            ((extent.y / cutoff_m).floor() as usize).max(1),
            ((extent.z / cutoff_m).floor() as usize).max(1),
        ];
        Grid {
            origin: DVec3::new(0.0, y0, 0.0),
            size: DVec3::new(
                extent.x / dims[0] as f64,
                extent.y / dims[1] as f64,
                extent.z / dims[2] as f64,
            ),
            dims,
            periodic: [true, geometry.periodic_y, geometry.periodic_z],
        }
    }

    fn cells(&self) -> usize {
        self.dims[0] * self.dims[1] * self.dims[2]
    }

    fn coords(&self, p: DVec3) -> [usize; 3] {
        let r = (p - self.origin) / self.size;
        let clamp = |v: f64, n: usize| (v.floor().max(0.0) as usize).min(n - 1);
        [
            clamp(r.x, self.dims[0]),
            clamp(r.y, self.dims[1]),
            clamp(r.z, self.dims[2]),
        ]
    }

    fn index(&self, c: [usize; 3]) -> usize {
        (c[0] * self.dims[1] + c[1]) * self.dims[2] + c[2]
    }

    fn cell_of(&self, p: DVec3) -> usize {
        self.index(self.coords(p))
    }

    /// The distinct cells around `p` (itself included), wrapping periodic axes.
    fn neighbour_cells(&self, p: DVec3, out: &mut Vec<usize>) {
        out.clear();
        let c = self.coords(p);
        let axis = |a: usize, d: isize| -> Option<usize> {
            let n = self.dims[a] as isize;
            let v = c[a] as isize + d;
            if (0..n).contains(&v) {
                Some(v as usize)
            } else if self.periodic[a] {
                Some(v.rem_euclid(n) as usize)
            } else {
                None
            }
        };
        for dx in -1..=1 {
            let Some(x) = axis(0, dx) else { continue };
            for dy in -1..=1 {
                let Some(y) = axis(1, dy) else { continue };
                for dz in -1..=1 {
                    let Some(z) = axis(2, dz) else { continue };
                    let idx = self.index([x, y, z]);
                    if !out.contains(&idx) {
                        out.push(idx);
                    }
                }
            }
        }
    }
}
