//! Contact detection (the narrow phase): which neighbour pairs and bead-wall pairs of a
//! slab may touch within the coming step, with their normals, gaps and relative
//! velocities. What a contact must do (its target, restitution, warm start) is the
//! solver's business ([`crate::dynamics::solver`]).

use glam::DVec3;

use super::{CellGeometry, NeighbourList, Wall, WallMotion};

/// Read-only inputs of contact detection.
pub struct DetectInput<'a> {
    pub geometry: &'a CellGeometry,
    pub neighbours: &'a NeighbourList,
    pub motion: &'a WallMotion,
    pub radius_m: f64,
    pub step_s: f64,
    /// Pairs closer than this (beyond what they close in one step) become contacts.
    pub margin_m: f64,
    /// Whether spin enters the contact-point velocities (some friction acts).
    pub spin_on: bool,
    /// The lid's height (`None`: no lid) and vertical velocity.
    pub lid_height_m: Option<f64>,
    pub lid_velocity_m_s: f64,
    pub position: &'a [DVec3],
    pub velocity: &'a [DVec3],
    pub spin: &'a [DVec3],
    /// Fastest bead speed this step: bounds how far any gap can close in one step.
    pub max_speed_m_s: f64,
}

/// A bead pair that may touch within the step.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PairCandidate {
    pub i: u32,
    pub j: u32,
    /// Index in the slab's neighbour pair list.
    pub pair: u32,
    /// Unit normal from i to j.
    pub n: DVec3,
    pub distance_m: f64,
    /// Surface gap (negative: overlap).
    pub gap_m: f64,
    /// Relative velocity of the contact points (j relative to i).
    pub u0: DVec3,
    /// Its normal component (negative: approaching).
    pub vn_m_s: f64,
}

/// A bead that may touch a wall within the step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WallCandidate {
    pub bead: u32,
    pub wall: Wall,
    /// The wall's velocity at the bead.
    pub w: DVec3,
    pub gap_m: f64,
    /// Velocity of the wall relative to the bead's contact point.
    pub u0: DVec3,
    pub vn_m_s: f64,
}

/// Relative velocity of the contact points of beads i and j (j relative to i), normal `n`
/// from i to j.
#[inline(always)]
pub fn pair_velocity(vi: DVec3, vj: DVec3, wi: DVec3, wj: DVec3, n: DVec3, radius: f64) -> DVec3 {
    vj - vi - (wi + wj).cross(n) * radius
}

/// Velocity of a wall moving at `w` relative to the contact point of a bead (velocity
/// `v`, spin `spin`), normal `n` from the bead into the wall.
#[inline(always)]
pub fn wall_velocity(w: DVec3, v: DVec3, spin: DVec3, n: DVec3, radius: f64) -> DVec3 {
    w - v - spin.cross(n) * radius
}

impl DetectInput<'_> {
    /// How far any gap can close within the step, plus the margin.
    #[inline]
    fn reach_m(&self) -> f64 {
        // The normal closing speed of a pair is at most twice the fastest bead's speed.
        (2.0 * self.max_speed_m_s + self.lid_velocity_m_s.abs()) * self.step_s + self.margin_m
    }

    /// Calls `each` for every pair of slab `s` that may touch within the step, in the
    /// slab's pair order.
    #[inline]
    pub fn pairs(&self, s: usize, mut each: impl FnMut(PairCandidate)) {
        /// Pairs screened at a time: their buffers stay in the first-level cache.
        const CHUNK: usize = 256;
        let diameter = 2.0 * self.radius_m;
        // No gap wider than the reach can close within the step, so farther pairs are
        // skipped before any square root.
        let reach2 = (diameter + self.reach_m()).powi(2);
        let mut near = [0u32; CHUNK];
        let mut near_d = [DVec3::ZERO; CHUNK];
        let mut found = [PairCandidate::default(); CHUNK];
        for (c, chunk) in self.neighbours.pairs[s].chunks(CHUNK).enumerate() {
            // Which pairs are within reach, and which of those close their gap within the
            // step, is close to random, so a branch on either would be mispredicted often:
            // each test writes its result and advances a count instead.
            let mut n = 0;
            for (k, &(i, j)) in chunk.iter().enumerate() {
                let d = self
                    .geometry
                    .separation(self.position[i as usize], self.position[j as usize]);
                near[n] = k as u32;
                near_d[n] = d;
                n += usize::from(d.length_squared() < reach2);
            }
            let mut m = 0;
            for (&k, &d) in near[..n].iter().zip(&near_d[..n]) {
                let (i, j) = chunk[k as usize];
                let (candidate, closes) = self.pair((c * CHUNK) as u32 + k, i, j, d, diameter);
                found[m] = candidate;
                m += usize::from(closes);
            }
            found[..m].iter().for_each(|&candidate| each(candidate));
        }
    }

    /// The candidate of a pair within reach, separation `d` from i to j, and whether its
    /// gap can close within the step (if not, it is no candidate).
    #[inline(always)]
    fn pair(&self, pair: u32, i: u32, j: u32, d: DVec3, diameter: f64) -> (PairCandidate, bool) {
        let (iu, ju) = (i as usize, j as usize);
        let distance = d.length_squared().sqrt();
        let gap = distance - diameter;
        let n = d / distance;
        let u0 = if self.spin_on {
            pair_velocity(
                self.velocity[iu],
                self.velocity[ju],
                self.spin[iu],
                self.spin[ju],
                n,
                self.radius_m,
            )
        } else {
            self.velocity[ju] - self.velocity[iu]
        };
        let vn = u0.dot(n);
        let candidate = PairCandidate {
            i,
            j,
            pair,
            n,
            distance_m: distance,
            gap_m: gap,
            u0,
            vn_m_s: vn,
        };
        (
            candidate,
            gap < (-vn).max(0.0) * self.step_s + self.margin_m,
        )
    }

    /// Calls `each` for every bead of slab `s` that may touch a wall within the step
    /// (bead by bead; floor, lid, inner, outer).
    #[inline]
    pub fn walls(&self, s: usize, mut each: impl FnMut(WallCandidate)) {
        if self.geometry.periodic_y && self.geometry.periodic_z {
            return;
        }
        let radius = self.radius_m;
        let reach = self.reach_m();
        let floor_and_lid = !self.geometry.periodic_y;
        let lid = self.lid_height_m.filter(|_| floor_and_lid);
        let sides = self.motion.side_walls;
        for b in self.neighbours.slabs.beads(s) {
            let p = self.position[b];
            // Most beads are beyond reach of every wall: that test stays in the loop, and
            // only a bead within reach pays for the candidate.
            if floor_and_lid && p.y - radius < reach {
                self.wall(b, Wall::Floor, p.y - radius, &mut each);
            }
            if let Some(h) = lid {
                if h - p.y - radius < reach {
                    self.wall(b, Wall::Lid, h - p.y - radius, &mut each);
                }
            }
            if sides {
                if p.z - radius < reach {
                    self.wall(b, Wall::Inner, p.z - radius, &mut each);
                }
                let outer = self.geometry.width_m - p.z - radius;
                if outer < reach {
                    self.wall(b, Wall::Outer, outer, &mut each);
                }
            }
        }
    }

    /// The candidate of bead `b` within reach of `wall` (surface gap `gap_m`), unless its
    /// gap cannot close within the step.
    #[inline(never)]
    fn wall(&self, b: usize, wall: Wall, gap_m: f64, each: &mut impl FnMut(WallCandidate)) {
        let n = wall.normal();
        let p = self.position[b];
        let w = self.motion.velocity(wall, p.z, self.lid_velocity_m_s);
        let u0 = if self.spin_on {
            wall_velocity(w, self.velocity[b], self.spin[b], n, self.radius_m)
        } else {
            w - self.velocity[b]
        };
        let vn = u0.dot(n);
        if gap_m >= (-vn).max(0.0) * self.step_s + self.margin_m {
            return;
        }
        each(WallCandidate {
            bead: b as u32,
            wall,
            w,
            gap_m,
            u0,
            vn_m_s: vn,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const D: f64 = 1e-3;
    const DT: f64 = 1e-5;

    fn geometry() -> CellGeometry {
        CellGeometry {
            length_m: 20.0 * D,
            width_m: 4.0 * D,
            height_m: 4.0 * D,
            periodic_y: false,
            periodic_z: false,
            inner_radius_m: 0.07,
            mean_radius_m: 0.072,
        }
    }

    fn motion() -> WallMotion {
        WallMotion {
            floor_speed_m_s: 1.0,
            radial_gradient: None,
            inner_speed_m_s: 0.0,
            outer_speed_m_s: 0.0,
            side_walls: true,
        }
    }

    struct Case {
        geometry: CellGeometry,
        neighbours: NeighbourList,
        motion: WallMotion,
        position: Vec<DVec3>,
        velocity: Vec<DVec3>,
        spin: Vec<DVec3>,
    }

    impl Case {
        fn new(position: Vec<DVec3>, velocity: Vec<DVec3>) -> Case {
            let geometry = geometry();
            let mut neighbours = NeighbourList::new(&geometry, D, 0.5 * D);
            let order = neighbours.sort_order(&geometry, &position);
            let position: Vec<DVec3> = order.iter().map(|&k| position[k as usize]).collect();
            let velocity: Vec<DVec3> = order.iter().map(|&k| velocity[k as usize]).collect();
            neighbours.rebuild(&geometry, &position);
            let spin = vec![DVec3::ZERO; position.len()];
            Case {
                geometry,
                neighbours,
                motion: motion(),
                position,
                velocity,
                spin,
            }
        }

        fn input(&self) -> DetectInput<'_> {
            let max_speed_m_s = self.velocity.iter().map(|v| v.length()).fold(0.0, f64::max);
            DetectInput {
                geometry: &self.geometry,
                neighbours: &self.neighbours,
                motion: &self.motion,
                radius_m: 0.5 * D,
                step_s: DT,
                margin_m: 1e-3 * D,
                spin_on: true,
                lid_height_m: Some(4.0 * D),
                lid_velocity_m_s: 0.0,
                position: &self.position,
                velocity: &self.velocity,
                spin: &self.spin,
                max_speed_m_s,
            }
        }

        fn pairs(&self) -> Vec<PairCandidate> {
            let input = self.input();
            let mut found = Vec::new();
            for s in 0..self.neighbours.slabs.count {
                input.pairs(s, |c| found.push(c));
            }
            found
        }

        fn walls(&self) -> Vec<WallCandidate> {
            let input = self.input();
            let mut found = Vec::new();
            for s in 0..self.neighbours.slabs.count {
                input.walls(s, |c| found.push(c));
            }
            found
        }
    }

    fn mid(x: f64) -> DVec3 {
        DVec3::new(x, 2.0 * D, 2.0 * D)
    }

    #[test]
    fn a_pair_that_closes_its_gap_within_the_step_is_a_candidate() {
        // Gap 1e-3 D, closing at 1 m/s: it closes 1e-2 D in the step.
        let case = Case::new(
            vec![mid(5.0 * D), mid(6.001 * D)],
            vec![DVec3::new(0.5, 0.0, 0.0), DVec3::new(-0.5, 0.0, 0.0)],
        );
        let found = case.pairs();
        assert_eq!(found.len(), 1);
        let c = found[0];
        assert!((c.gap_m - 1e-3 * D).abs() < 1e-12 * D);
        assert!((c.vn_m_s + 1.0).abs() < 1e-12);
        assert!((c.n.length() - 1.0).abs() < 1e-15);
        // The normal points from i to j.
        let d = case
            .geometry
            .separation(case.position[c.i as usize], case.position[c.j as usize]);
        assert!(d.dot(c.n) > 0.0);
    }

    #[test]
    fn separating_and_distant_pairs_are_not() {
        // Touching but separating faster than the margin matters: not a contact.
        let separating = Case::new(
            vec![mid(5.0 * D), mid(6.01 * D)],
            vec![DVec3::new(-0.5, 0.0, 0.0), DVec3::new(0.5, 0.0, 0.0)],
        );
        assert!(separating.pairs().is_empty());
        // In the neighbour list but too far to close within the step.
        let distant = Case::new(vec![mid(5.0 * D), mid(6.3 * D)], vec![DVec3::ZERO; 2]);
        assert_eq!(
            distant.neighbours.pairs.iter().map(Vec::len).sum::<usize>(),
            1
        );
        assert!(distant.pairs().is_empty());
        // Within the margin at rest: a (resting) contact.
        let resting = Case::new(vec![mid(5.0 * D), mid(6.0005 * D)], vec![DVec3::ZERO; 2]);
        assert_eq!(resting.pairs().len(), 1);
    }

    #[test]
    fn pairs_across_the_periodic_end_are_found() {
        let case = Case::new(vec![mid(0.2 * D), mid(19.2 * D)], vec![DVec3::ZERO; 2]);
        let found = case.pairs();
        assert_eq!(found.len(), 1);
        assert!((found[0].distance_m - D).abs() < 1e-12 * D);
    }

    #[test]
    fn beads_at_the_walls_are_candidates_with_the_walls_velocity() {
        // On the floor and against the inner wall, at rest.
        let case = Case::new(
            vec![DVec3::new(5.0 * D, 0.5 * D, 0.5 * D), mid(10.0 * D)],
            vec![DVec3::ZERO; 2],
        );
        let found = case.walls();
        let walls: Vec<Wall> = found.iter().map(|c| c.wall).collect();
        assert_eq!(walls, vec![Wall::Floor, Wall::Inner]);
        let floor = found[0];
        assert_eq!(floor.w, DVec3::new(1.0, 0.0, 0.0));
        // No spin: the floor slides past the bead at its own speed.
        assert_eq!(floor.u0, DVec3::new(1.0, 0.0, 0.0));
        assert_eq!(floor.vn_m_s, 0.0);
    }

    #[test]
    fn the_contact_point_velocity_includes_spin() {
        // A bead rolling on the floor at the floor's speed has no slip.
        let n = Wall::Floor.normal();
        let r = 0.5 * D;
        let v = DVec3::new(1.0, 0.0, 0.0);
        let spin = DVec3::new(0.0, 0.0, 1.0 / r);
        let w = DVec3::new(2.0, 0.0, 0.0);
        assert!(wall_velocity(w, v, spin, n, r).length() < 1e-12);
        // Spinning oppositely about z, two beads in contact along x mesh like gears;
        // spinning the same way their surfaces slide past each other at 2 r w.
        let n = DVec3::X;
        let u = pair_velocity(DVec3::ZERO, DVec3::ZERO, DVec3::Z, -DVec3::Z, n, r);
        assert_eq!(u, DVec3::ZERO);
        let u = pair_velocity(DVec3::ZERO, DVec3::ZERO, DVec3::Z, DVec3::Z, n, r);
        assert!((u - DVec3::new(0.0, -2.0 * r, 0.0)).length() < 1e-15);
    }
}
