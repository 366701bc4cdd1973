//! Projection: overlaps left after the drift are removed by moving positions only, so the
//! correction does no work and the energy ledger stays exact.

use crate::dynamics::{Lid, Material};
use crate::geometry::{CellGeometry, Wall};

use super::bodies::BodyPtr;
use super::constraints::{SlabContacts, WallContact};
use super::SolverSettings;

/// Overlaps found after the drift, before projection.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct OverlapStats {
    pub max_m: f64,
    pub sum_m: f64,
    pub count: u64,
    /// Contacts (bead-bead and bead-wall) checked.
    pub contacts: u64,
}

impl OverlapStats {
    pub(super) fn add(&mut self, o: &OverlapStats) {
        self.max_m = self.max_m.max(o.max_m);
        self.sum_m += o.sum_m;
        self.count += o.count;
        self.contacts += o.contacts;
    }

    #[inline(always)]
    fn overlap(&mut self, overlap_m: f64) {
        self.contacts += 1;
        if overlap_m > 0.0 {
            self.count += 1;
            self.sum_m += overlap_m;
            self.max_m = self.max_m.max(overlap_m);
        }
    }
}

/// Pushes the overlapping pairs of a slab apart symmetrically, and its beads out of the
/// kinematic walls, down to the slop.
pub(super) fn project_slab(
    slab: &SlabContacts,
    geometry: &CellGeometry,
    material: &Material,
    settings: &SolverSettings,
    bodies: BodyPtr,
    lid_height_m: f64,
) -> OverlapStats {
    let diameter = material.diameter_m();
    let radius = material.radius_m;
    let slop = settings.slop_m;
    let mut stats = OverlapStats::default();
    for c in &slab.pairs {
        // SAFETY: slab rule (`bodies`): i != j, both below the detected bead count, and no
        // other thread touches this slab's beads during this parity pass.
        let (pi, pj) = unsafe {
            (
                &mut *bodies.position.add(c.i as usize),
                &mut *bodies.position.add(c.j as usize),
            )
        };
        let d = geometry.separation(*pi, *pj);
        let distance = d.length();
        let overlap = diameter - distance;
        stats.overlap(overlap);
        if overlap > slop {
            let shift = d * (0.5 * (overlap - slop) / distance);
            // Wrapped again: a checkpoint taken after this step must lie in the box.
            *pj = geometry.wrap(*pj + shift);
            *pi = geometry.wrap(*pi - shift);
        }
    }
    for c in &slab.walls {
        // SAFETY: slab rule (`bodies`): the bead lies in this slab's own range.
        let p = unsafe { &mut *bodies.position.add(c.bead as usize) };
        let (coordinate, limit, sign) = match c.wall {
            Wall::Floor => (&mut p.y, radius, 1.0),
            Wall::Lid => (&mut p.y, lid_height_m - radius, -1.0),
            Wall::Inner => (&mut p.z, radius, 1.0),
            Wall::Outer => (&mut p.z, geometry.width_m - radius, -1.0),
        };
        let overlap = sign * (limit - *coordinate);
        stats.overlap(overlap);
        if overlap > slop {
            *coordinate += sign * (overlap - slop);
        }
    }
    stats
}

/// Projection against the inertial lid: the overlap is shared by bead and lid in inverse
/// proportion to their masses.
pub(super) fn project_lid(
    contacts: &[WallContact],
    material: &Material,
    settings: &SolverSettings,
    bodies: BodyPtr,
    lid: &mut Lid,
) -> OverlapStats {
    let share_lid = material.mass_kg / (material.mass_kg + lid.mass_kg());
    let mut stats = OverlapStats::default();
    for c in contacts {
        // SAFETY: the lid pass runs alone, after both parity passes have joined; the bead
        // is below the detected count.
        let p = unsafe { &mut *bodies.position.add(c.bead as usize) };
        let overlap = p.y + material.radius_m - lid.height_m;
        stats.overlap(overlap);
        if overlap > settings.slop_m {
            let excess = overlap - settings.slop_m;
            lid.height_m += excess * share_lid;
            p.y -= excess * (1.0 - share_lid);
        }
    }
    stats
}

#[cfg(test)]
mod tests {
    use glam::DVec3;

    use super::super::testing::{material, pair, settings, wall, Bodies};
    use super::*;
    use crate::dynamics::LidDynamics;

    fn geometry() -> CellGeometry {
        CellGeometry {
            length_m: 10e-3,
            width_m: 5e-3,
            height_m: 4e-3,
            periodic_y: false,
            periodic_z: false,
            inner_radius_m: 0.07,
            mean_radius_m: 0.0725,
        }
    }

    #[test]
    fn overlaps_beyond_the_slop_are_removed_down_to_it() {
        let m = material();
        let s = settings();
        let d = m.diameter_m();
        let mut bodies = Bodies::at_rest(3);
        // An overlapping pair across the periodic end, and a bead sunk into the floor.
        bodies.position[0] = DVec3::new(0.2e-3, 2e-3, 2e-3);
        bodies.position[1] = DVec3::new(10e-3 - (d - 0.2e-3) + 1e-5, 2e-3, 2e-3);
        bodies.position[2] = DVec3::new(5e-3, m.radius_m - 2e-5, 2e-3);
        let mut slab = SlabContacts::default();
        slab.push_pair(pair(0, 1, DVec3::X));
        slab.walls.push(wall(2, Wall::Floor));
        let g = geometry();
        let stats = project_slab(&slab, &g, &m, &s, bodies.ptr(), 4e-3);
        assert_eq!((stats.contacts, stats.count), (2, 2));
        assert!((stats.max_m - 2e-5).abs() < 1e-12);
        assert!((stats.sum_m - 3e-5).abs() < 1e-12);
        let left = d - g
            .separation(bodies.position[0], bodies.position[1])
            .length();
        assert!((left - s.slop_m).abs() < 1e-12, "{left}");
        assert!((bodies.position[2].y - (m.radius_m - s.slop_m)).abs() < 1e-15);
        // Positions stay in the box.
        assert!(bodies
            .position
            .iter()
            .all(|p| p.x >= 0.0 && p.x < g.length_m));
        // A second pass finds no more than the slop.
        let again = project_slab(&slab, &g, &m, &s, bodies.ptr(), 4e-3);
        assert!(again.max_m <= s.slop_m * (1.0 + 1e-6));
    }

    #[test]
    fn the_inertial_lid_takes_its_mass_share_of_an_overlap() {
        let m = material();
        let s = settings();
        let mut bodies = Bodies::at_rest(1);
        let mut lid = Lid {
            height_m: 4e-3,
            velocity_m_s: 0.0,
            dynamics: LidDynamics::Inertial {
                mass_kg: 3.0 * m.mass_kg,
            },
            filtered_force_n: 0.0,
            max_height_m: 5e-3,
        };
        let overlap = 4e-5;
        bodies.position[0] = DVec3::new(1e-3, 4e-3 - m.radius_m + overlap, 1e-3);
        let stats = project_lid(&[wall(0, Wall::Lid)], &m, &s, bodies.ptr(), &mut lid);
        assert_eq!(stats.count, 1);
        let excess = overlap - s.slop_m;
        assert!((lid.height_m - (4e-3 + 0.25 * excess)).abs() < 1e-15);
        let left = bodies.position[0].y + m.radius_m - lid.height_m;
        assert!((left - s.slop_m).abs() < 1e-15);
    }
}
