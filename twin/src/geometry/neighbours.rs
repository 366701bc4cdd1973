//! Verlet neighbour list built on a cell grid, and the slab partition that lets the contact
//! solver run in parallel without races and with results independent of the thread count.
//!
//! The box is cut along x into `K` slabs (K even, each at least one cutoff wide, fixed by
//! the geometry, never by the thread count). Every bead belongs to one slab from one
//! rebuild to the next. A pair belongs to the slab of its lower bead in the cyclic order,
//! so the pairs of slab `s` touch only beads of slabs `s` and `s + 1`: all even slabs can
//! be solved at once, then all odd slabs.

use glam::DVec3;
use rayon::prelude::*;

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
    /// The common drift `c` the next test measures displacements from: the bed's drift
    /// since the rebuild as the last test found it, advanced by one step of its velocity.
    drift_m: DVec3,
    /// One step of the bed's common velocity, as the last test found it.
    step_drift_m: DVec3,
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
    ///
    /// Any `c` and `w` fixed before the pass are rigorous, so one pass both tests against
    /// the previous test's estimates and updates them (centres of the bounding boxes, which
    /// minimise the largest deviation along each axis). `d - c` is taken as the minimum
    /// image of `p - (anchor + c)`: a drift of many periods wraps no bead's image apart
    /// from the others'; any image is rigorous, a wrong one only costs a rebuild.
    pub fn needs_rebuild(
        &mut self,
        geometry: &CellGeometry,
        positions: &[DVec3],
        velocities: &[DVec3],
        step_s: f64,
        margin_m: f64,
    ) -> bool {
        if self.anchor.len() != positions.len() {
            // No list yet: the bed's velocity still gives the next test its drift.
            let (lo, hi) = bounds(velocities.iter());
            self.step_drift_m = centre(lo, hi) * step_s;
            return true;
        }
        let (c, w) = (
            self.drift_m,
            self.step_drift_m / step_s.max(f64::MIN_POSITIVE),
        );
        let (mut lo_d, mut hi_d) = (DVec3::INFINITY, DVec3::NEG_INFINITY);
        let (mut lo_v, mut hi_v) = (DVec3::INFINITY, DVec3::NEG_INFINITY);
        let (mut moved, mut closing) = (TopTwo::default(), TopTwo::default());
        for (k, (p, a)) in positions.iter().zip(&self.anchor).enumerate() {
            let e = geometry.separation(*a + c, *p);
            (lo_d, hi_d) = (lo_d.min(e), hi_d.max(e));
            moved.add(e.length_squared());
            if let Some(&v) = velocities.get(k) {
                (lo_v, hi_v) = (lo_v.min(v), hi_v.max(v));
                closing.add((v - w).length_squared());
            }
        }
        self.step_drift_m = centre(lo_v, hi_v) * step_s;
        // Kept within half a period of zero, so `anchor + c` is one image shift from the box.
        self.drift_m = geometry.separation(DVec3::ZERO, c + centre(lo_d, hi_d) + self.step_drift_m);
        moved.sum_of_roots() + closing.sum_of_roots() * step_s + margin_m > self.skin_m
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
        let cutoff2 = self.cutoff_m * self.cutoff_m;
        let k = self.slabs.count;
        let bead_start = &self.slabs.bead_start;
        // The pair search, slab by slab of the lower bead, in parallel. A pair belongs to
        // the slab of its lower bead in the cyclic order: bead i's own slab, except a pair
        // that wraps from slab 0 to the last slab, which the last slab owns. Each slab's
        // list is then its own pairs in the order of i, after the wrapping ones if it is the
        // last slab (their i lie in slab 0): the order of a search bead by bead, for any
        // thread count.
        // Per slab: (its own pairs, the pairs that wrap to the last slab).
        type Found = (Vec<(u32, u32)>, Vec<(u32, u32)>);
        let found: Vec<Found> = (0..k)
            .into_par_iter()
            .map(|s| {
                let (mut own, mut wrapping) = (Vec::new(), Vec::new());
                let mut neighbour_cells = Vec::with_capacity(27);
                for i in bead_start[s]..bead_start[s + 1] {
                    let pi = positions[i];
                    grid.neighbour_cells(pi, &mut neighbour_cells);
                    for &c in &neighbour_cells {
                        let mut j = heads[c];
                        while j != u32::MAX {
                            let ju = j as usize;
                            if ju > i
                                && geometry.separation(pi, positions[ju]).length_squared() < cutoff2
                            {
                                let sj = slab_of[ju];
                                if sj == s || sj == (s + 1) % k {
                                    own.push((i as u32, j));
                                } else {
                                    assert!(s == 0 && sj == k - 1, "pair from slab {s} to {sj}");
                                    wrapping.push((i as u32, j));
                                }
                            }
                            j = next[ju];
                        }
                    }
                }
                (own, wrapping)
            })
            .collect();
        let (mut lists, wraps): (Vec<_>, Vec<_>) = found.into_iter().unzip();
        // Only slab 0's pairs wrap; they go first in the last slab's list.
        if let Some(mut wrapping) = wraps.into_iter().next().filter(|w| !w.is_empty()) {
            let last = lists.last_mut().expect("a pair wraps, so there are slabs");
            wrapping.append(last);
            *last = wrapping;
        }
        self.pairs = lists;
        // Once per rebuild, in release builds too: the parallel sweeps rely on it.
        if let Err(breach) = self.check_slab_rule(n) {
            panic!("slab rule broken: {breach}");
        }
        self.anchor.clear();
        self.anchor.extend_from_slice(positions);
        // The bed moves on from here by the step the last test measured.
        self.drift_m = self.step_drift_m;
        self.rebuilds += 1;
    }
}

impl NeighbourList {
    /// The slab rule the parallel contact sweeps rest on, checked on bead indices (what
    /// the solver dereferences): the slab count is 1 or even; the slabs' bead ranges
    /// cover `0..beads` in order; every pair of slab `s` joins two distinct beads, each in
    /// the bead range of slab `s` or `s + 1` (cyclically). Then the contacts of two slabs
    /// of equal parity never share a bead, and neither do a slab's wall contacts (beads
    /// of the slab itself) with another slab of its parity. Returns the first breach.
    pub fn check_slab_rule(&self, beads: usize) -> Result<(), String> {
        let slabs = &self.slabs;
        let k = slabs.count;
        if k != 1 && !k.is_multiple_of(2) {
            return Err(format!("{k} slabs: neither 1 nor even"));
        }
        let starts = &slabs.bead_start;
        if starts.len() != k + 1
            || starts.first() != Some(&0)
            || starts.last() != Some(&beads)
            || starts.windows(2).any(|w| w[0] > w[1])
        {
            return Err(format!("bead ranges {starts:?} do not cover {beads} beads"));
        }
        if self.pairs.len() != k {
            return Err(format!("{} pair lists for {k} slabs", self.pairs.len()));
        }
        for (s, pairs) in self.pairs.iter().enumerate() {
            let (own, next) = (slabs.beads(s), slabs.beads((s + 1) % k));
            let owned = |b: u32| own.contains(&(b as usize)) || next.contains(&(b as usize));
            if let Some(&(i, j)) = pairs
                .iter()
                .find(|&&(i, j)| i == j || !owned(i) || !owned(j))
            {
                return Err(format!(
                    "pair ({i}, {j}) of slab {s} is not two beads of slabs {s} and {}",
                    (s + 1) % k
                ));
            }
        }
        Ok(())
    }
}

/// The bounding box of `vectors`.
fn bounds<'a>(vectors: impl Iterator<Item = &'a DVec3>) -> (DVec3, DVec3) {
    vectors.fold((DVec3::INFINITY, DVec3::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(*v), hi.max(*v))
    })
}

/// The centre of a bounding box (zero for an empty one): it minimises the largest
/// deviation along each axis, and follows a sheared bed better than the mean (20 to 30 %
/// fewer rebuilds on `small.toml`).
fn centre(lo: DVec3, hi: DVec3) -> DVec3 {
    if lo.x <= hi.x {
        0.5 * (lo + hi)
    } else {
        DVec3::ZERO
    }
}

/// The two largest of some squared distances (squares order the same way: two square
/// roots in all, not one per bead).
#[derive(Debug, Clone, Copy, Default)]
struct TopTwo {
    largest: f64,
    second: f64,
}

impl TopTwo {
    fn add(&mut self, x: f64) {
        if x > self.second {
            (self.largest, self.second) = if x > self.largest {
                (x, self.largest)
            } else {
                (self.largest, x)
            };
        }
    }

    fn sum_of_roots(self) -> f64 {
        self.largest.sqrt() + self.second.sqrt()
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

    /// Beads in the order the list sorts them (sorting them again changes nothing).
    fn sorted(geometry: &CellGeometry, positions: &[DVec3]) -> Vec<DVec3> {
        NeighbourList::new(geometry, D, SKIN)
            .sort_order(geometry, positions)
            .iter()
            .map(|&k| positions[k as usize])
            .collect()
    }

    /// A list of sorted `positions`, built as the twin builds its first: after a test
    /// with the velocities of the coming step.
    fn listed(geometry: &CellGeometry, positions: &[DVec3], velocities: &[DVec3]) -> NeighbourList {
        let mut list = NeighbourList::new(geometry, D, SKIN);
        assert!(list.needs_rebuild(geometry, positions, velocities, STEP_S, MARGIN));
        list.rebuild(geometry, positions);
        list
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

    const STEPS: usize = 40;
    const STEP_S: f64 = 1.0e-6;

    /// Moves the bed from `start` by `total` in [`STEPS`] equal steps, testing before each
    /// step as the twin does, with that step's velocities plus `noise` (the twin tests with
    /// the velocities before the solve). Checks that no contact is missed whenever no
    /// rebuild is asked for; returns whether one was.
    fn walk(geometry: &CellGeometry, start: &[DVec3], total: &[DVec3], noise: &[DVec3]) -> bool {
        let velocities: Vec<DVec3> = total
            .iter()
            .zip(noise)
            .map(|(t, n)| *t / (STEPS as f64 * STEP_S) + *n)
            .collect();
        let mut list = listed(geometry, start, &velocities);
        for step in 1..=STEPS {
            let f = step as f64 / STEPS as f64;
            let now: Vec<DVec3> = start
                .iter()
                .zip(total)
                .map(|(p, t)| geometry.wrap(*p + f * *t))
                .collect();
            if list.needs_rebuild(geometry, &now, &velocities, STEP_S, MARGIN) {
                return true;
            }
            assert_eq!(
                missed(&list, geometry, &now, &velocities, STEP_S),
                0,
                "a contact is not listed at step {step}"
            );
        }
        false
    }

    #[test]
    fn a_drifting_bed_rebuilds_for_its_relative_motion_only() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (geometry, start) = bed(&mut rng);
        let start = sorted(&geometry, &start);
        // Carried by more than a period, each bead also moving by up to 0.45 skin of its
        // own: no rebuild.
        let drift = DVec3::new(1.7 * geometry.length_m, 0.2 * D, 0.3 * geometry.width_m);
        let jitter: Vec<DVec3> = (0..start.len())
            .map(|_| drift + 0.45 * SKIN * random_in_ball(&mut rng))
            .collect();
        let quiet = vec![DVec3::ZERO; start.len()];
        assert!(!walk(&geometry, &start, &jitter, &quiet));
        // Two beads heading for each other by 0.55 skin each: their separation may have
        // shrunk by more than the skin.
        let (a, b) = (3, 40);
        let towards = geometry.separation(start[a], start[b]).normalize();
        let mut closing = vec![drift; start.len()];
        closing[a] += 0.55 * SKIN * towards;
        closing[b] -= 0.55 * SKIN * towards;
        assert!(walk(&geometry, &start, &closing, &quiet));
        // One bead alone moving by 0.9 skin relative to the rest cannot close a pair by
        // more than that.
        let mut alone = vec![drift; start.len()];
        alone[a] += 0.9 * SKIN * towards;
        assert!(!walk(&geometry, &start, &alone, &quiet));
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
        let start = sorted(&geometry, &start);
        // The first two have come 0.65 skin closer, and close 0.5 skin more in the step.
        let towards: Vec<DVec3> = start
            .iter()
            .map(|p| match p.x {
                x if x < 2.5 * D => DVec3::X,
                x if x < 4.0 * D => -DVec3::X,
                _ => DVec3::ZERO,
            })
            .collect();
        let now: Vec<DVec3> = start
            .iter()
            .zip(&towards)
            .map(|(p, t)| *p + 0.325 * SKIN * *t)
            .collect();
        let v = 0.25 * SKIN / STEP_S;
        let velocities: Vec<DVec3> = towards.iter().map(|t| v * *t).collect();
        let mut list = listed(&geometry, &start, &velocities);
        assert!(list.pairs.iter().all(|p| p.is_empty()), "nothing is listed");
        assert!(missed(&list, &geometry, &now, &velocities, STEP_S) > 0);
        assert!(!list.needs_rebuild(&geometry, &now, &[], STEP_S, MARGIN));
        assert!(list.needs_rebuild(&geometry, &now, &velocities, STEP_S, MARGIN));
    }

    #[test]
    fn whenever_no_rebuild_is_asked_for_no_contact_is_missing() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let (mut kept, mut asked) = (0, 0);
        for _ in 0..100 {
            let (geometry, start) = bed(&mut rng);
            let start = sorted(&geometry, &start);
            let drift = DVec3::new(
                rng.random_range(-1.5..1.5) * geometry.length_m,
                rng.random_range(-0.2..0.2) * D,
                rng.random_range(-1.5..1.5) * geometry.width_m,
            );
            let spread = rng.random_range(0.05..0.9) * SKIN;
            let total: Vec<DVec3> = (0..start.len())
                .map(|_| drift + spread * random_in_ball(&mut rng))
                .collect();
            let noise_m_s = rng.random_range(0.0..0.1) * SKIN / STEP_S;
            let noise: Vec<DVec3> = (0..start.len())
                .map(|_| noise_m_s * random_in_ball(&mut rng))
                .collect();
            if walk(&geometry, &start, &total, &noise) {
                asked += 1;
            } else {
                kept += 1;
            }
        }
        // Both branches were exercised.
        assert!(kept > 20 && asked > 20, "kept {kept}, rebuilt {asked}");
    }

    #[test]
    fn the_slab_rule_holds_after_a_rebuild_and_a_breach_is_caught() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (geometry, start) = bed(&mut rng);
        let start = sorted(&geometry, &start);
        let list = listed(&geometry, &start, &vec![DVec3::ZERO; start.len()]);
        let k = list.slabs.count;
        assert!(k >= 4, "{k} slabs: too few to test parity");
        assert_eq!(list.check_slab_rule(start.len()), Ok(()));
        // A pair joining slabs two apart would be swept by two threads at once.
        let mut bad = list.clone();
        let (a, b) = (bad.slabs.beads(0).start, bad.slabs.beads(2).start);
        bad.pairs[0].push((a as u32, b as u32));
        assert!(bad.check_slab_rule(start.len()).is_err());
        // A bead paired with itself would be borrowed twice.
        let mut bad = list.clone();
        bad.pairs[1].push((a as u32 + 1, a as u32 + 1));
        assert!(bad.check_slab_rule(start.len()).is_err());
        // An odd slab count would put slabs 0 and K - 1 (neighbours) in one parity.
        let mut bad = list.clone();
        bad.slabs.count = k - 1;
        assert!(bad.check_slab_rule(start.len()).is_err());
        // Bead ranges that do not cover the beads the solver is given.
        assert!(list.check_slab_rule(start.len() + 1).is_err());
    }

    #[test]
    fn the_pair_search_finds_every_pair_in_bead_order_on_any_thread_count() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let (geometry, start) = bed(&mut rng);
        let start = sorted(&geometry, &start);
        let build = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| listed(&geometry, &start, &vec![DVec3::ZERO; start.len()]))
        };
        let list = build(1);
        assert_eq!(list.pairs, build(3).pairs);
        // Every pair within the cutoff, once.
        let cutoff2 = list.cutoff_m * list.cutoff_m;
        let mut expected = Vec::new();
        for i in 0..start.len() {
            for j in i + 1..start.len() {
                if geometry.separation(start[i], start[j]).length_squared() < cutoff2 {
                    expected.push((i as u32, j as u32));
                }
            }
        }
        let mut found: Vec<(u32, u32)> = list.pairs.iter().flatten().copied().collect();
        found.sort_unstable();
        assert_eq!(found, expected);
        // Bead order within each slab; the last slab's pairs that wrap from slab 0 first.
        let k = list.slabs.count;
        let wraps = |&(i, j): &(u32, u32)| {
            list.slabs.beads(0).contains(&(i as usize))
                && list.slabs.beads(k - 1).contains(&(j as usize))
        };
        assert!(
            list.pairs[k - 1].iter().any(wraps),
            "no pair wraps around x"
        );
        for pairs in &list.pairs {
            let first_own = if std::ptr::eq(pairs, &list.pairs[k - 1]) {
                pairs.iter().take_while(|p| wraps(p)).count()
            } else {
                0
            };
            assert!(!pairs[first_own..].iter().any(wraps));
            assert!(pairs[..first_own].windows(2).all(|w| w[0].0 <= w[1].0));
            assert!(pairs[first_own..].windows(2).all(|w| w[0].0 <= w[1].0));
        }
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
