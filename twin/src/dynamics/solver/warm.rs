//! Warm starting: a resting contact that persists from one step to the next starts from
//! the impulses it ended the last step with (a loaded bed needs the same impulses step
//! after step), scaled by `contact.warm_start`.

use glam::DVec3;

use crate::dynamics::Lid;

use super::bodies::BodyPtr;
use super::constraints::{coulomb, Kernel, SlabContacts, WallContact};
use super::ContactSolver;

/// Impulses a resting contact ended the last step with: its next step starts from them.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(super) struct Warm {
    pub lambda: f64,
    pub friction: DVec3,
}

/// Last step's impulses scaled for a new start: friction turned into the current
/// tangent plane and kept inside the Coulomb limit.
#[inline(always)]
pub(super) fn rewarm(w: Warm, n: DVec3, factor: f64, mu: Option<f64>) -> Warm {
    if w.lambda <= 0.0 || factor <= 0.0 {
        return Warm::default();
    }
    let lambda = w.lambda * factor;
    let friction = match mu {
        Some(mu) => coulomb(
            (w.friction - n * w.friction.dot(n)) * factor,
            mu * lambda,
            None,
        ),
        None => DVec3::ZERO,
    };
    Warm { lambda, friction }
}

/// Applies the warm-start impulses of a slab's contacts to their beads.
pub(super) fn warm_slab(
    slab: &mut SlabContacts,
    k: &Kernel,
    bodies: BodyPtr,
    spin_on: bool,
) -> (f64, f64) {
    for c in slab.pairs.iter().filter(|c| c.lambda > 0.0) {
        // SAFETY: slab rule (`bodies`): beads i != j of this slab's pairs are touched by
        // no other thread during this parity pass, and both are below the detected count.
        let (vi, vj) = unsafe {
            (
                &mut *bodies.velocity.add(c.i as usize),
                &mut *bodies.velocity.add(c.j as usize),
            )
        };
        let p = c.n * c.lambda + c.friction;
        *vj += p * k.inv_mass;
        *vi -= p * k.inv_mass;
        if spin_on {
            // SAFETY: as above, for the spins.
            let (wi, wj) = unsafe {
                (
                    &mut *bodies.spin.add(c.i as usize),
                    &mut *bodies.spin.add(c.j as usize),
                )
            };
            let dw = c.n.cross(c.friction) * (-k.radius_over_inertia);
            *wi += dw;
            *wj += dw;
        }
    }
    for c in slab.walls.iter().filter(|c| c.lambda > 0.0) {
        warm_wall(c, k, bodies, spin_on);
    }
    (0.0, 0.0)
}

#[inline(always)]
fn warm_wall(c: &WallContact, k: &Kernel, bodies: BodyPtr, spin_on: bool) {
    let n = c.wall.normal();
    // SAFETY: slab rule (`bodies`): a wall contact's bead lies in its own slab's range,
    // which no other thread touches during this pass (lid contacts run alone).
    let v = unsafe { &mut *bodies.velocity.add(c.bead as usize) };
    *v -= (n * c.lambda + c.friction) * k.inv_mass;
    if spin_on {
        // SAFETY: as above, for the spin.
        let w = unsafe { &mut *bodies.spin.add(c.bead as usize) };
        *w += n.cross(c.friction) * (-k.radius_over_inertia);
    }
}

pub(super) fn warm_lid(
    contacts: &mut [WallContact],
    k: &Kernel,
    bodies: BodyPtr,
    lid: &mut Lid,
    spin_on: bool,
) -> (f64, f64) {
    for c in contacts.iter().filter(|c| c.lambda > 0.0) {
        warm_wall(c, k, bodies, spin_on);
        lid.velocity_m_s += c.lambda / lid.mass_kg();
    }
    (0.0, 0.0)
}

impl ContactSolver {
    /// Keeps the final impulses of this step's resting contacts for the next step.
    pub(super) fn remember(&mut self) {
        for slab in &mut self.slabs {
            for &k in &slab.warm_written {
                slab.warm[k as usize] = Warm::default();
            }
            slab.warm_written.clear();
            for c in slab.pairs.iter().filter(|c| !c.impact && c.lambda > 0.0) {
                slab.warm[c.pair as usize] = Warm {
                    lambda: c.lambda,
                    friction: c.friction,
                };
                slab.warm_written.push(c.pair);
            }
        }
        for &(b, wall) in &self.warm_walls_written {
            self.warm_walls[b as usize][wall as usize] = Warm::default();
        }
        self.warm_walls_written.clear();
        let walls = self.slabs.iter().flat_map(|s| &s.walls).chain(&self.lid);
        for c in walls.filter(|c| !c.impact && c.lambda > 0.0) {
            self.warm_walls[c.bead as usize][c.wall as usize] = Warm {
                lambda: c.lambda,
                friction: c.friction,
            };
            self.warm_walls_written.push((c.bead, c.wall));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::testing::{material, settings, Bodies};
    use super::super::Kernel;
    use super::*;
    use crate::geometry::Wall;

    #[test]
    fn rewarm_scales_turns_into_the_tangent_plane_and_clamps() {
        let w = Warm {
            lambda: 2.0,
            friction: DVec3::new(3.0, 4.0, 0.0),
        };
        let r = rewarm(w, DVec3::Y, 0.5, Some(10.0));
        assert_eq!(r.lambda, 1.0);
        // The normal (y) part is dropped, the rest scaled.
        assert_eq!(r.friction, DVec3::new(1.5, 0.0, 0.0));
        // Inside the cone of the scaled normal impulse.
        let r = rewarm(w, DVec3::Y, 0.5, Some(1.0));
        assert!((r.friction.length() - 1.0).abs() < 1e-15);
        // Frictionless: no friction impulse; switched off or unloaded: nothing at all.
        assert_eq!(rewarm(w, DVec3::Y, 0.5, None).friction, DVec3::ZERO);
        assert_eq!(rewarm(w, DVec3::Y, 0.0, Some(1.0)), Warm::default());
        let unloaded = Warm { lambda: 0.0, ..w };
        assert_eq!(rewarm(unloaded, DVec3::Y, 1.0, Some(1.0)), Warm::default());
    }

    #[test]
    fn warm_impulses_act_equal_and_opposite() {
        let m = material();
        let k = Kernel::new(&m, &settings());
        let mut bodies = Bodies::at_rest(2);
        let mut slab = SlabContacts::default();
        let mut pair = super::super::testing::pair(0, 1, DVec3::X);
        pair.lambda = 1e-8;
        pair.friction = DVec3::new(0.0, 2e-9, 0.0);
        slab.push_pair(pair);
        warm_slab(&mut slab, &k, bodies.ptr(), true);
        let momentum = bodies.velocity[0] + bodies.velocity[1];
        assert!(momentum.length() < 1e-20);
        assert!((bodies.velocity[1].x - 1e-8 * k.inv_mass).abs() < 1e-15);
        // Friction along +y on j at the contact (+x of i) spins both beads the same way.
        assert!(bodies.spin[0].z < 0.0 && bodies.spin[0] == bodies.spin[1]);
        // A bead resting on the floor is pushed up by its warm normal impulse.
        let mut bodies = Bodies::at_rest(1);
        let mut slab = SlabContacts::default();
        let mut c = super::super::testing::wall(0, Wall::Floor);
        c.lambda = 1e-8;
        slab.walls.push(c);
        warm_slab(&mut slab, &k, bodies.ptr(), true);
        assert!(bodies.velocity[0].y > 0.0);
    }
}
