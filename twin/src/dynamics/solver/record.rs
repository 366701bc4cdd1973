//! What the solved contacts of a step did: wall impulses and work, dissipation, impacts,
//! the pair virial.

use glam::DVec3;

use crate::geometry::{pair_velocity, wall_velocity};

use super::constraints::{PairContact, SlabContacts, WallContact};

/// What the contacts of one step did, summed over the cell.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepRecord {
    /// Per wall (index `Wall as usize`): impulse of the wall on the beads.
    pub wall_impulse_n_s: [DVec3; 4],
    /// Per wall: work done by the wall on the beads.
    pub wall_work_j: [f64; 4],
    /// Energy dissipated by normal impulses (restitution) and by friction.
    pub dissipation_normal_j: f64,
    pub dissipation_friction_j: f64,
    /// Bead-bead impacts (collisions that bounced) in this step.
    pub impacts: u64,
    /// Sum over bead-bead contacts of normal impulse times centre distance (virial).
    pub pair_virial_n_m_s: f64,
    pub pair_contacts: u64,
    pub wall_contacts: u64,
    /// Sweeps used, and whether the tolerance was met.
    pub sweeps: u32,
    pub converged: bool,
}

impl StepRecord {
    /// Adds another part of the cell's contacts (sweeps and convergence are the caller's).
    pub(super) fn add(&mut self, o: &StepRecord) {
        for k in 0..4 {
            self.wall_impulse_n_s[k] += o.wall_impulse_n_s[k];
            self.wall_work_j[k] += o.wall_work_j[k];
        }
        self.dissipation_normal_j += o.dissipation_normal_j;
        self.dissipation_friction_j += o.dissipation_friction_j;
        self.impacts += o.impacts;
        self.pair_virial_n_m_s += o.pair_virial_n_m_s;
        self.pair_contacts += o.pair_contacts;
        self.wall_contacts += o.wall_contacts;
    }
}

/// The record of one slab's contacts (its kinematic walls; the inertial lid's contacts
/// are recorded by the caller with the lid's final velocity).
pub(super) fn record_slab(
    slab: &SlabContacts,
    radius: f64,
    velocity: &[DVec3],
    spin: &[DVec3],
) -> StepRecord {
    let mut r = StepRecord::default();
    for c in &slab.pairs {
        record_pair(c, radius, velocity, spin, &mut r);
    }
    for c in &slab.walls {
        record_wall(c, c.w, radius, velocity, spin, &mut r);
    }
    r
}

/// The work of an impulse over the step is taken at the mean of the contact-point
/// velocities before and after (exact for an impulse applied over the step).
fn record_pair(
    c: &PairContact,
    radius: f64,
    velocity: &[DVec3],
    spin: &[DVec3],
    r: &mut StepRecord,
) {
    let (i, j) = (c.i as usize, c.j as usize);
    let u1 = pair_velocity(velocity[i], velocity[j], spin[i], spin[j], c.n, radius);
    let mean = 0.5 * (c.u0 + u1);
    r.dissipation_normal_j -= c.lambda * c.n.dot(mean);
    r.dissipation_friction_j -= c.friction.dot(mean);
    r.pair_virial_n_m_s += c.lambda * c.distance_m;
    r.impacts += (c.impact && c.lambda > 0.0) as u64;
    r.pair_contacts += 1;
}

/// As [`record_pair`] for a wall moving at `w_end` at the end of the step.
pub(super) fn record_wall(
    c: &WallContact,
    w_end: DVec3,
    radius: f64,
    velocity: &[DVec3],
    spin: &[DVec3],
    r: &mut StepRecord,
) {
    let b = c.bead as usize;
    let n = c.wall.normal();
    let u1 = wall_velocity(w_end, velocity[b], spin[b], n, radius);
    let mean = 0.5 * (c.u0 + u1);
    let on_wall = n * c.lambda + c.friction;
    r.dissipation_normal_j -= c.lambda * n.dot(mean);
    r.dissipation_friction_j -= c.friction.dot(mean);
    let slot = c.wall as usize;
    r.wall_impulse_n_s[slot] -= on_wall;
    r.wall_work_j[slot] -= on_wall.dot(0.5 * (c.w + w_end));
    r.wall_contacts += 1;
}

#[cfg(test)]
mod tests {
    use super::super::testing::{material, pair, wall};
    use super::*;
    use crate::geometry::Wall;

    #[test]
    fn the_dissipation_of_an_impact_is_the_kinetic_energy_it_took() {
        let m = material();
        let e = 0.9;
        // Head on at 1 m/s each, leaving at e times that.
        let v0 = [DVec3::new(1.0, 0.0, 0.0), DVec3::new(-1.0, 0.0, 0.0)];
        let v1 = [-e * v0[0], -e * v0[1]];
        let spin = [DVec3::ZERO; 2];
        let mut c = pair(0, 1, DVec3::X);
        c.impact = true;
        c.u0 = v0[1] - v0[0];
        c.lambda = (1.0 + e) * m.mass_kg;
        let mut slab = SlabContacts::default();
        slab.pairs.push(c);
        let r = record_slab(&slab, m.radius_m, &v1, &spin);
        let lost = 0.5 * m.mass_kg * 2.0 * (1.0 - e * e);
        assert!((r.dissipation_normal_j - lost).abs() < 1e-12 * lost);
        assert_eq!((r.impacts, r.pair_contacts), (1, 1));
        assert_eq!(r.pair_virial_n_m_s, c.lambda * c.distance_m);
    }

    #[test]
    fn a_moving_floor_does_the_work_friction_dissipates() {
        // A bead at rest on a floor sliding at 1 m/s is dragged to rolling: the floor's
        // work is the bead's kinetic energy gained plus the friction dissipation.
        let m = material();
        let k = super::super::Kernel::new(&m, &super::super::testing::settings());
        let floor = DVec3::new(1.0, 0.0, 0.0);
        let mut c = wall(0, Wall::Floor);
        c.w = floor;
        c.u0 = floor;
        c.lambda = m.mass_kg * 1e-3;
        let mut v = DVec3::ZERO;
        let mut w = DVec3::ZERO;
        c.friction = -floor * k.mass_t_wall;
        v -= c.friction * k.inv_mass;
        w += Wall::Floor.normal().cross(c.friction) * (-k.radius_over_inertia);
        let slip = wall_velocity(floor, v, w, Wall::Floor.normal(), m.radius_m);
        assert!(slip.length() < 1e-12);
        let mut r = StepRecord::default();
        record_wall(&c, floor, m.radius_m, &[v], &[w], &mut r);
        let gained =
            0.5 * m.mass_kg * v.length_squared() + 0.5 * m.inertia_kg_m2 * w.length_squared();
        let work = r.wall_work_j[Wall::Floor as usize];
        assert!((work - gained - r.dissipation_friction_j).abs() < 1e-12 * work);
        assert!(r.dissipation_friction_j > 0.0);
        // The floor pushes the bead along +x and up (the normal impulse on the bead).
        let impulse = r.wall_impulse_n_s[Wall::Floor as usize];
        assert!(impulse.x > 0.0 && impulse.y > 0.0);
        assert_eq!(r.wall_contacts, 1);
    }
}
