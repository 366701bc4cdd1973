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

    /// Whether some pair not in the list may touch within the coming step.
    ///
    /// The separation of beads `i` and `j` changed by `d_j - d_i` (`d`: displacement since
    /// the rebuild), so by at most `|d_i - c| + |d_j - c|` for any common drift `c`, and it
    /// closes within the step at most by `(|v_i - w| + |v_j - w|) dt` for any common
    /// velocity `w`. The list stays complete, speculative contacts (gap below closing
    /// speed x step + `margin_m`) included, while the two largest `|d - c|` and the two
    /// largest `|v - w|` dt sum to at most the skin less the margin. Taking `c` and `w` as
    /// the bed's common motion means a bed carried along by the floor (plug flow) rebuilds
    /// for its relative motion only, not every few steps for the drift. Wall contacts are
    /// found from absolute positions, never from this list, so they need no test here.
    /// With no `velocities` (packing) only the positions are tested.
    pub fn needs_rebuild(
        &self,
        geometry: &CellGeometry,
        positions: &[DVec3],
        velocities: &[DVec3],
        step_s: f64,
        margin_m: f64,
    ) -> bool {
        if self.anchor.len() != positions.len() {
            return true;
        }
        let Some(&first) = positions.first() else {
            return false;
        };
        // Displacements are taken relative to the first bead's, so that a drift of half a
        // period or more does not wrap some beads' minimum images and not others'. Any
        // reference is rigorous (it is part of `c`); a wrap only costs a rebuild.
        let reference = geometry.separation(self.anchor[0], first);
        let displacements = positions
            .iter()
            .zip(&self.anchor)
            .map(|(p, a)| geometry.separation(*a + reference, *p));
        let moved = two_largest_deviations(displacements);
        let closing = two_largest_deviations(velocities.iter().copied()) * step_s;
        moved + closing + margin_m > self.skin_m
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
        // The slab rule that makes the parallel sweeps race-free, checked in release builds
        // too (once per rebuild): beads are sorted by slab, so each slab owns an index range.
        assert!(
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
                        // And a pair joins neighbouring slabs only (slabs are a cutoff wide).
                        assert!(
                            si == sj || sj == (si + 1) % k || si == (sj + 1) % k,
                            "pair ({i}, {j}) joins slabs {si} and {sj} of {k}"
                        );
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

/// The sum of the two largest distances of `vectors` from the centre of their bounding box
/// (that centre minimises the largest deviation along each axis).
fn two_largest_deviations(vectors: impl Iterator<Item = DVec3> + Clone) -> f64 {
    let (lo, hi) = vectors
        .clone()
        .fold((DVec3::INFINITY, DVec3::NEG_INFINITY), |(lo, hi), d| {
            (lo.min(d), hi.max(d))
        });
    let centre = 0.5 * (lo + hi);
    let (mut largest, mut second) = (0.0f64, 0.0f64);
    for d in vectors {
        let deviation = (d - centre).length();
        if deviation > second {
            (largest, second) = if deviation > largest {
                (deviation, largest)
            } else {
                (largest, deviation)
            };
        }
    }
    largest + second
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

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;

    const D: f64 = 1.0e-3;
    const SKIN: f64 = 0.1 * D;
    const MARGIN: f64 = 1e-3 * D;

    /// A walled cell (periodic in x and z) and a random dilute bed in it.
    fn bed(rng: &mut ChaCha8Rng) -> (CellGeometry, Vec<DVec3>) {
        let geometry = CellGeometry {
            length_m: 8.0 * D,
            width_m: 5.0 * D,
            height_m: 0.0,
            periodic_y: false,
            periodic_z: true,
            inner_radius_m: 0.1,
            mean_radius_m: 0.1025,
        };
        let positions = (0..150)
            .map(|_| {
                DVec3::new(
                    rng.random_range(0.0..geometry.length_m),
                    rng.random_range(0.5 * D..5.5 * D),
                    rng.random_range(0.0..geometry.width_m),
                )
            })
            .collect();
        (geometry, positions)
    }

    fn listed(geometry: &CellGeometry, positions: &[DVec3]) -> NeighbourList {
        let mut list = NeighbourList::new(geometry, D, SKIN);
        let order = list.sort_order(geometry, positions);
        let sorted: Vec<DVec3> = order.iter().map(|&k| positions[k as usize]).collect();
        list.rebuild(geometry, &sorted);
        list
    }

    fn sorted(list: &NeighbourList, geometry: &CellGeometry, positions: &[DVec3]) -> Vec<DVec3> {
        list.sort_order(geometry, positions)
            .iter()
            .map(|&k| positions[k as usize])
            .collect()
    }

    /// Pairs the list lacks that detection would take: closer than a diameter plus the
    /// margin plus what they close within the step.
    fn missed(
        list: &NeighbourList,
        geometry: &CellGeometry,
        positions: &[DVec3],
        velocities: &[DVec3],
        step_s: f64,
    ) -> usize {
        let pairs: std::collections::HashSet<(u32, u32)> =
            list.pairs.iter().flatten().copied().collect();
        let n = positions.len();
        (0..n)
            .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
            .filter(|&(i, j)| {
                let d = geometry.separation(positions[i], positions[j]);
                let distance = d.length();
                let closing = -(velocities[j] - velocities[i]).dot(d / distance);
                distance - D < closing.max(0.0) * step_s + MARGIN
            })
            .filter(|&(i, j)| !pairs.contains(&(i as u32, j as u32)))
            .count()
    }

    fn moved(
        geometry: &CellGeometry,
        positions: &[DVec3],
        mut by: impl FnMut(usize) -> DVec3,
    ) -> Vec<DVec3> {
        positions
            .iter()
            .enumerate()
            .map(|(k, p)| geometry.wrap(*p + by(k)))
            .collect()
    }

    #[test]
    fn a_drifting_bed_rebuilds_for_its_relative_motion_only() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (geometry, start) = bed(&mut rng);
        let list = listed(&geometry, &start);
        let start = sorted(&list, &geometry, &start);
        // Carried by more than half a period (the minimum images of the displacements
        // wrap), each bead also moving by up to 0.45 skin of its own.
        let drift = DVec3::new(0.7 * geometry.length_m, 0.2 * D, 0.3 * geometry.width_m);
        let jitter: Vec<DVec3> = (0..start.len())
            .map(|_| 0.45 * SKIN * random_in_ball(&mut rng))
            .collect();
        let now = moved(&geometry, &start, |k| drift + jitter[k]);
        assert!(!list.needs_rebuild(&geometry, &now, &[], 0.0, 0.0));
        // Two beads heading for each other by 0.55 skin each: their separation may have
        // shrunk by more than the skin.
        let (a, b) = (3, 40);
        let towards = geometry.separation(start[a], start[b]).normalize();
        let now = moved(&geometry, &start, |k| {
            drift
                + towards
                    * if k == a {
                        0.55 * SKIN
                    } else if k == b {
                        -0.55 * SKIN
                    } else {
                        0.0
                    }
        });
        assert!(list.needs_rebuild(&geometry, &now, &[], 0.0, 0.0));
        // One bead alone moving by 0.9 skin relative to the rest cannot close a pair by
        // more than that.
        let now = moved(&geometry, &start, |k| {
            drift
                + if k == a {
                    0.9 * towards * SKIN
                } else {
                    DVec3::ZERO
                }
        });
        assert!(!list.needs_rebuild(&geometry, &now, &[], 0.0, 0.0));
    }

    #[test]
    fn a_pair_outside_the_list_that_closes_within_the_step_asks_for_a_rebuild() {
        let (geometry, _) = bed(&mut ChaCha8Rng::seed_from_u64(1));
        let far = 1.0 * D + 1.05 * SKIN;
        let start = vec![
            DVec3::new(2.0 * D, 2.0 * D, 2.0 * D),
            DVec3::new(2.0 * D + far, 2.0 * D, 2.0 * D),
            DVec3::new(6.0 * D, 4.0 * D, 4.0 * D),
        ];
        let list = listed(&geometry, &start);
        let start = sorted(&list, &geometry, &start);
        assert!(list.pairs.iter().all(|p| p.is_empty()), "nothing is listed");
        // The first two have come 0.65 skin closer, and close 0.5 skin more in the step.
        let ex = DVec3::X;
        let towards = [ex, -ex, DVec3::ZERO];
        let drift = DVec3::new(3.0 * D, 0.0, 0.0);
        let now = moved(&geometry, &start, |k| drift + 0.325 * SKIN * towards[k]);
        let step_s = 1.0e-6;
        let v = 0.25 * SKIN / step_s;
        let velocities: Vec<DVec3> = towards.iter().map(|t| 2.0 * ex + v * *t).collect();
        assert!(missed(&list, &geometry, &now, &velocities, step_s) > 0);
        assert!(!list.needs_rebuild(&geometry, &now, &[], 0.0, MARGIN));
        assert!(list.needs_rebuild(&geometry, &now, &velocities, step_s, MARGIN));
    }

    #[test]
    fn whenever_no_rebuild_is_asked_for_no_contact_is_missing() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let (mut kept, mut asked) = (0, 0);
        for _ in 0..200 {
            let (geometry, start) = bed(&mut rng);
            let list = listed(&geometry, &start);
            let start = sorted(&list, &geometry, &start);
            let drift = DVec3::new(
                rng.random_range(-1.0..1.0) * geometry.length_m,
                rng.random_range(-0.2..0.2) * D,
                rng.random_range(-1.0..1.0) * geometry.width_m,
            );
            let spread = rng.random_range(0.05..1.0) * SKIN;
            let now = moved(&geometry, &start, |_| {
                drift + spread * random_in_ball(&mut rng)
            });
            // Velocities: a common one and a spread; the step lets them close up to a skin.
            let common = DVec3::new(2.0, 0.1, -0.3);
            let spread_m_s = rng.random_range(0.1..1.0);
            let velocities: Vec<DVec3> = (0..now.len())
                .map(|_| common + spread_m_s * random_in_ball(&mut rng))
                .collect();
            let step_s = rng.random_range(0.0..0.6) * SKIN / spread_m_s;
            if list.needs_rebuild(&geometry, &now, &velocities, step_s, MARGIN) {
                asked += 1;
            } else {
                kept += 1;
                let missed = missed(&list, &geometry, &now, &velocities, step_s);
                assert_eq!(missed, 0, "a contact is not listed");
            }
        }
        // Both branches were exercised.
        assert!(kept > 20 && asked > 20, "kept {kept}, rebuilt {asked}");
    }

    fn random_in_ball(rng: &mut ChaCha8Rng) -> DVec3 {
        loop {
            let v = DVec3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            let l = v.length();
            if l > 0.1 && l <= 1.0 {
                return v / l * rng.random_range(0.0..1.0);
            }
        }
    }
}
