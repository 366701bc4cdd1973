//! Gauss-Seidel sweeps with accumulated, clamped impulses, and the active set that keeps
//! later sweeps cheap: a contact is visited only while one of its beads changed in the last
//! sweep or earlier in this one, and a slab none of whose contacts' beads did is passed by
//! whole (its stamp, the latest of its beads', says so).

use glam::DVec3;

use crate::dynamics::Lid;
use crate::geometry::pair_velocity;
use crate::geometry::wall_velocity;

use super::bodies::BodyPtr;
use super::constraints::{coulomb, pair_tangents, slip_target, Kernel, SlabContacts, WallContact};
use super::passes::Passes;
use super::SolverSettings;

/// Which contacts a sweep visits.
#[derive(Clone, Copy)]
pub(super) struct Sweep {
    pub epoch: u64,
    /// The first sweep of a phase visits every contact.
    pub all: bool,
    /// An impulse change above this marks its bodies as changed.
    pub threshold: f64,
}

impl Sweep {
    /// Whether a contact whose bodies last changed in sweep `stamp` is visited: in the
    /// first sweep of a phase, or if they changed in the last sweep or this one.
    #[inline(always)]
    pub fn visits(&self, stamp: u64) -> bool {
        self.all || stamp + 1 >= self.epoch
    }
}

/// Sweep counters carried from step to step: the sweep number (`epoch`) of the active set
/// and the last sweep that changed the inertial lid.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(super) struct Epochs {
    pub epoch: u64,
    pub lid_stamp: u64,
}

/// Gauss-Seidel sweeps until no impulse changes by more than the tolerance (a velocity)
/// times a bead's mass, or out of sweeps; returns (sweeps, converged).
pub(super) fn sweeps(
    passes: &mut impl Passes,
    epochs: &mut Epochs,
    kernel: &Kernel,
    settings: &SolverSettings,
    bodies: BodyPtr,
    spin_on: bool,
    visit_all_first: bool,
) -> (u32, bool) {
    let threshold = settings.tolerance_m_s * kernel.mass_n_wall;
    for sweep in 1..=settings.iterations {
        epochs.epoch += 1;
        let pass = Sweep {
            epoch: epochs.epoch,
            all: sweep == 1 && visit_all_first,
            threshold,
        };
        let lid_stamp = &mut epochs.lid_stamp;
        let (change, _) = passes.by_parity(
            |slab| {
                if spin_on {
                    sweep_slab::<true>(slab, kernel, bodies, pass)
                } else {
                    sweep_slab::<false>(slab, kernel, bodies, pass)
                }
            },
            |contacts, lid| sweep_lid(contacts, kernel, bodies, lid, spin_on, pass, lid_stamp),
        );
        if change <= threshold {
            return (sweep, true);
        }
    }
    (settings.iterations, false)
}

/// One sweep over a slab's contacts; returns (largest impulse change, contacts visited).
pub(super) fn sweep_slab<const SPIN: bool>(
    slab: &mut SlabContacts,
    k: &Kernel,
    bodies: BodyPtr,
    pass: Sweep,
) -> (f64, f64) {
    let mut change = 0.0f64;
    let mut visits = 0.0f64;
    assert_eq!(
        slab.ends.len(),
        slab.pairs.len(),
        "pair contacts and their ends"
    );
    let place = slab.place;
    // Raw pointers, not references: with one slab, this slab is also the next.
    let (own, next) = (
        bodies.slab_stamp.wrapping_add(place.index),
        bodies.slab_stamp.wrapping_add(place.next),
    );
    // No bead of the two ranges changed lately, so no contact would be visited (most
    // slabs in the later sweeps of a converging solve): the same numbers, bit for bit.
    // SAFETY: slab rule (`bodies`): the entries of this slab and the next are written in
    // this parity pass by this slab's pass only; both are below the slab count.
    if !pass.visits(unsafe { (*own).max(*next) }) {
        return (change, visits);
    }
    for (index, &[i, j]) in slab.ends.iter().enumerate() {
        // SAFETY: slab rule (`bodies`): i != j, both below the detected bead count, and no
        // other thread touches this slab's beads during this parity pass.
        let (si, sj) = unsafe {
            (
                &mut *bodies.stamp.add(i as usize),
                &mut *bodies.stamp.add(j as usize),
            )
        };
        if !pass.visits((*si).max(*sj)) {
            continue;
        }
        let c = &mut slab.pairs[index];
        // SAFETY: as above, for velocities and spins.
        let (vi, vj, wi, wj) = unsafe {
            (
                &mut *bodies.velocity.add(i as usize),
                &mut *bodies.velocity.add(j as usize),
                &mut *bodies.spin.add(i as usize),
                &mut *bodies.spin.add(j as usize),
            )
        };
        let n = c.n;
        let u = if SPIN {
            pair_velocity(*vi, *vj, *wi, *wj, n, k.radius)
        } else {
            *vj - *vi
        };
        let un = u.dot(n);
        if c.stays_unloaded(un) {
            visits += 1.0;
            continue;
        }
        c.strike_if_knocked(un, k);
        let new_lambda = (c.lambda + k.mass_n_pair * (c.target_m_s - un)).max(c.lambda_min);
        let dl = new_lambda - c.lambda;
        c.lambda = new_lambda;
        let dp = n * (dl * k.inv_mass);
        *vj += dp;
        *vi -= dp;
        let mut step_change = dl.abs();
        if SPIN && k.mu_bead > 0.0 {
            // A normal impulse changes only the normal relative velocity (no spin for a
            // central force), so the slip is the one measured before it.
            let slip = u - n * un - slip_target(c.u0, n, c.lambda_min, k.beta);
            let axes = k.per_axis.then(|| pair_tangents(n));
            let new_f = coulomb(
                c.friction - slip * k.mass_t_pair,
                k.mu_bead * c.lambda,
                axes,
            );
            let df = new_f - c.friction;
            c.friction = new_f;
            *vj += df * k.inv_mass;
            *vi -= df * k.inv_mass;
            let dw = n.cross(df) * (-k.radius_over_inertia);
            *wi += dw;
            *wj += dw;
            step_change = step_change.max(df.abs().max_element());
        }
        if step_change > pass.threshold {
            *si = pass.epoch;
            *sj = pass.epoch;
            for bead in [i, j] {
                let slab_stamp = if place.slab_of(bead) == place.index {
                    own
                } else {
                    next
                };
                // SAFETY: as for the test above.
                unsafe { *slab_stamp = pass.epoch };
            }
        }
        change = change.max(step_change);
        visits += 1.0;
    }
    for c in &mut slab.walls {
        // SAFETY: slab rule (`bodies`): the bead lies in this slab's own range, which no
        // other thread touches during this parity pass.
        let stamp = unsafe { &mut *bodies.stamp.add(c.bead as usize) };
        if !pass.visits(*stamp) {
            continue;
        }
        // SAFETY: as above, for velocity and spin.
        let (v, w) = unsafe {
            (
                &mut *bodies.velocity.add(c.bead as usize),
                &mut *bodies.spin.add(c.bead as usize),
            )
        };
        let (dc, _) = sweep_wall::<SPIN>(c, k, v, w, c.w, k.mass_n_wall);
        if dc > pass.threshold {
            *stamp = pass.epoch;
            // SAFETY: as for the test above.
            unsafe { *own = pass.epoch };
        }
        change = change.max(dc);
        visits += 1.0;
    }
    (change, visits)
}

/// One Gauss-Seidel update of a bead-wall contact; returns (|impulse change|, lambda) and
/// the normal impulse change through `c`.
#[inline(always)]
pub(super) fn sweep_wall<const SPIN: bool>(
    c: &mut WallContact,
    k: &Kernel,
    v: &mut DVec3,
    w: &mut DVec3,
    wall_velocity_m_s: DVec3,
    mass_n: f64,
) -> (f64, f64) {
    let n = c.wall.normal();
    let u = if SPIN {
        wall_velocity(wall_velocity_m_s, *v, *w, n, k.radius)
    } else {
        wall_velocity_m_s - *v
    };
    let un = u.dot(n);
    if c.stays_unloaded(un) {
        return (0.0, c.lambda);
    }
    c.strike_if_knocked(un, k);
    let new_lambda = (c.lambda + mass_n * (c.target_m_s - un)).max(c.lambda_min);
    let dl = new_lambda - c.lambda;
    c.lambda = new_lambda;
    *v -= n * (dl * k.inv_mass);
    let mut change = dl.abs();
    if SPIN && k.mu_wall > 0.0 {
        // The slip is unchanged by the normal impulse.
        let slip = u - n * un - slip_target(c.u0, n, c.lambda_min, k.beta);
        let axes = k.per_axis.then(|| c.wall.tangents());
        let new_f = coulomb(
            c.friction - slip * k.mass_t_wall,
            k.mu_wall * c.lambda,
            axes,
        );
        let df = new_f - c.friction;
        c.friction = new_f;
        *v -= df * k.inv_mass;
        *w += n.cross(df) * (-k.radius_over_inertia);
        change = change.max(df.abs().max_element());
    }
    (change, c.lambda)
}

/// One sweep over the inertial lid's contacts, in order (they share the lid), on one
/// thread.
pub(super) fn sweep_lid(
    contacts: &mut [WallContact],
    k: &Kernel,
    bodies: BodyPtr,
    lid: &mut Lid,
    spin_on: bool,
    pass: Sweep,
    lid_stamp: &mut u64,
) -> (f64, f64) {
    let inv_lid_mass = 1.0 / lid.mass_kg();
    let mass_n = 1.0 / (k.inv_mass + inv_lid_mass);
    let mut change = 0.0f64;
    let mut visits = 0.0f64;
    for c in contacts {
        // SAFETY: the lid pass runs alone, after both parity passes have joined, so no
        // other thread holds any bead; the bead is below the detected count.
        let stamp = unsafe { &mut *bodies.stamp.add(c.bead as usize) };
        if !pass.visits((*stamp).max(*lid_stamp)) {
            continue;
        }
        // SAFETY: as above, for velocity and spin.
        let (v, w) = unsafe {
            (
                &mut *bodies.velocity.add(c.bead as usize),
                &mut *bodies.spin.add(c.bead as usize),
            )
        };
        let before = c.lambda;
        let lid_v = DVec3::new(0.0, lid.velocity_m_s, 0.0);
        let (dc, _) = if spin_on {
            sweep_wall::<true>(c, k, v, w, lid_v, mass_n)
        } else {
            sweep_wall::<false>(c, k, v, w, lid_v, mass_n)
        };
        // The normal impulse on the lid pushes it up (+y); friction acts along x and z,
        // where the lid is held by its drive.
        lid.velocity_m_s += (c.lambda - before) * inv_lid_mass;
        if dc > pass.threshold {
            *stamp = pass.epoch;
            *lid_stamp = pass.epoch;
            // SAFETY: as above (the lid pass runs alone); the slab is below the count.
            unsafe { *bodies.slab_stamp.add(c.slab as usize) = pass.epoch };
        }
        change = change.max(dc);
        visits += 1.0;
    }
    (change, visits)
}

#[cfg(test)]
mod tests {
    use super::super::constraints::PairContact;
    use super::super::testing::{material, pair, settings, wall, Bodies};
    use super::*;
    use crate::dynamics::LidDynamics;
    use crate::geometry::Wall;

    fn first_sweep() -> Sweep {
        Sweep {
            epoch: 1,
            all: true,
            threshold: 0.0,
        }
    }

    #[test]
    fn one_sweep_stops_a_head_on_approach_and_conserves_momentum() {
        let m = material();
        let k = Kernel::new(&m, &settings());
        let mut bodies = Bodies::at_rest(2);
        bodies.velocity[0] = DVec3::new(1.0, 0.2, 0.0);
        bodies.velocity[1] = DVec3::new(-1.0, 0.0, 0.0);
        let before = bodies.velocity[0] + bodies.velocity[1];
        let mut slab = SlabContacts::default();
        slab.push_pair(pair(0, 1, DVec3::X));
        let (change, visits) = sweep_slab::<true>(&mut slab, &k, bodies.ptr(), first_sweep());
        assert_eq!(visits, 1.0);
        let c = slab.pairs[0];
        // The compression impulse: the reduced mass times the approach speed.
        assert!((c.lambda - 0.5 * m.mass_kg * 2.0).abs() < 1e-15);
        assert!(change >= c.lambda);
        let u = pair_velocity(
            bodies.velocity[0],
            bodies.velocity[1],
            bodies.spin[0],
            bodies.spin[1],
            DVec3::X,
            m.radius_m,
        );
        assert!(u.x.abs() < 1e-12, "still approaching at {}", u.x);
        // The slip is killed (mu lambda is ample), and momentum is conserved.
        assert!(u.length() < 1e-12, "slip left {u}");
        let after = bodies.velocity[0] + bodies.velocity[1];
        assert!((after - before).length() < 1e-12);
        // Both bodies were marked as changed in this sweep.
        assert_eq!(bodies.stamp, vec![1, 1]);
    }

    #[test]
    fn friction_on_a_wall_stops_at_the_coulomb_limit() {
        let m = material();
        let mut s = settings();
        s.friction_wall = Some(0.1);
        let k = Kernel::new(&m, &s);
        // A bead landing on the floor at 1 m/s while sliding at 5 m/s: friction at its
        // limit mu lambda cannot stop the slip.
        let mut c = wall(0, Wall::Floor);
        let mut v = DVec3::new(5.0, -1.0, 0.0);
        let mut w = DVec3::ZERO;
        let (_, lambda) = sweep_wall::<true>(&mut c, &k, &mut v, &mut w, DVec3::ZERO, m.mass_kg);
        assert!((lambda - m.mass_kg).abs() < 1e-15);
        assert!((c.friction.length() - 0.1 * lambda).abs() < 1e-15);
        assert_eq!(v.y, 0.0);
        assert!((v.x - (5.0 - 0.1)).abs() < 1e-12);
        // Slowly sliding instead: friction brings the contact point to rest (rolling).
        let mut c = wall(0, Wall::Floor);
        let mut v = DVec3::new(0.05, -1.0, 0.0);
        let mut w = DVec3::ZERO;
        sweep_wall::<true>(&mut c, &k, &mut v, &mut w, DVec3::ZERO, m.mass_kg);
        let slip = wall_velocity(DVec3::ZERO, v, w, Wall::Floor.normal(), m.radius_m);
        assert!(slip.length() < 1e-12, "slip {slip}");
        assert!(c.friction.length() < 0.1 * c.lambda);
    }

    #[test]
    fn an_impulse_that_would_pull_is_given_back() {
        // A contact loaded in an earlier sweep whose bead now separates: lambda returns
        // to zero, not below.
        let m = material();
        let k = Kernel::new(&m, &settings());
        let mut c = wall(0, Wall::Floor);
        c.lambda = 0.1 * m.mass_kg;
        let mut v = DVec3::new(0.0, 1.0, 0.0);
        let mut w = DVec3::ZERO;
        sweep_wall::<false>(&mut c, &k, &mut v, &mut w, DVec3::ZERO, m.mass_kg);
        assert_eq!(c.lambda, 0.0);
        assert!((v.y - 0.9).abs() < 1e-12);
    }

    #[test]
    fn an_unloaded_contact_closing_slower_than_its_target_is_passed_by() {
        let m = material();
        let k = Kernel::new(&m, &settings());
        // A gap that may close at 1 m/s within the step; the beads close at 0.5 m/s.
        let mut open = pair(0, 1, DVec3::X);
        open.target_m_s = -1.0;
        assert!(open.stays_unloaded(-0.5));
        assert!(
            !open.stays_unloaded(-1.5),
            "closing faster than its gap allows"
        );
        // A contact that carries or is forced to carry an impulse is always updated.
        let loaded = PairContact {
            lambda: 1e-9,
            ..open
        };
        let forced = PairContact {
            lambda_min: 1e-9,
            ..open
        };
        let rubbing = PairContact {
            friction: DVec3::new(0.0, 1e-9, 0.0),
            ..open
        };
        assert!([loaded, forced, rubbing]
            .iter()
            .all(|c| !c.stays_unloaded(-0.5)));

        let mut bodies = Bodies::at_rest(2);
        bodies.velocity[0] = DVec3::new(0.25, 0.1, 0.0);
        bodies.velocity[1] = DVec3::new(-0.25, 0.0, 0.0);
        bodies.spin[0] = DVec3::new(0.0, 0.0, 30.0);
        let (velocity, spin) = (bodies.velocity.clone(), bodies.spin.clone());
        let mut slab = SlabContacts::default();
        slab.push_pair(open);
        let (change, visits) = sweep_slab::<true>(&mut slab, &k, bodies.ptr(), first_sweep());
        // Visited, and nothing changed: no impulse, no velocity, no mark.
        assert_eq!((change, visits), (0.0, 1.0));
        assert_eq!(slab.pairs[0].lambda, 0.0);
        assert_eq!(slab.pairs[0].friction, DVec3::ZERO);
        assert_eq!((bodies.velocity, bodies.spin), (velocity, spin));
        assert_eq!(bodies.stamp, vec![0, 0]);

        // The same for a wall: a bead 1 m/s from a floor it may reach at 2 m/s.
        let mut c = wall(0, Wall::Floor);
        c.target_m_s = -2.0;
        let (mut v, mut w) = (DVec3::new(1.0, -1.0, 0.0), DVec3::new(0.0, 0.0, 5.0));
        assert_eq!(
            sweep_wall::<true>(&mut c, &k, &mut v, &mut w, DVec3::ZERO, m.mass_kg),
            (0.0, 0.0)
        );
        assert_eq!(
            (v, w),
            (DVec3::new(1.0, -1.0, 0.0), DVec3::new(0.0, 0.0, 5.0))
        );
    }

    #[test]
    fn the_active_set_skips_contacts_whose_bodies_did_not_change() {
        let m = material();
        let k = Kernel::new(&m, &settings());
        let mut bodies = Bodies::at_rest(4);
        bodies.stamp = vec![5, 5, 1, 1];
        // The slab's stamp is the largest of its beads'.
        bodies.slab_stamp = vec![5];
        let mut slab = SlabContacts::default();
        slab.push_pair(pair(0, 1, DVec3::X));
        slab.push_pair(pair(2, 3, DVec3::X));
        let pass = Sweep {
            epoch: 6,
            all: false,
            threshold: 1.0,
        };
        assert!(pass.visits(5) && pass.visits(6) && !pass.visits(4));
        let (_, visits) = sweep_slab::<false>(&mut slab, &k, bodies.ptr(), pass);
        assert_eq!(visits, 1.0);
    }

    #[test]
    fn a_sweep_passes_by_a_slab_none_of_whose_beads_changed_lately_and_stamps_the_ones_it_changes()
    {
        let m = material();
        let k = Kernel::new(&m, &settings());
        let mut bodies = Bodies::at_rest(2);
        bodies.velocity[0] = DVec3::new(1.0, 0.0, 0.0);
        let mut slab = SlabContacts::default();
        slab.place.beads = (0, 1);
        slab.place.next = 1;
        slab.push_pair(pair(0, 1, DVec3::X));
        bodies.stamp = vec![1, 1];
        bodies.slab_stamp = vec![1, 1];
        let pass = |epoch| Sweep {
            epoch,
            all: false,
            threshold: 0.0,
        };
        // Sweep 3 visits what changed in sweep 2 or 3: nothing here, so the slab is passed
        // by, its approaching contact untouched.
        assert_eq!(
            sweep_slab::<false>(&mut slab, &k, bodies.ptr(), pass(3)),
            (0.0, 0.0)
        );
        assert_eq!(bodies.velocity[0], DVec3::new(1.0, 0.0, 0.0));
        // Once bead 1 (in the next slab's range) changed in sweep 2, sweep 3 visits the
        // contact, and stamps both beads' slabs.
        (bodies.stamp[1], bodies.slab_stamp[1]) = (2, 2);
        let (change, visits) = sweep_slab::<false>(&mut slab, &k, bodies.ptr(), pass(3));
        assert!(change > 0.0 && visits == 1.0);
        assert_eq!(bodies.velocity[0], bodies.velocity[1]);
        assert_eq!(
            (bodies.stamp.clone(), bodies.slab_stamp.clone()),
            (vec![3, 3], vec![3, 3])
        );
    }

    #[test]
    fn the_inertial_lid_takes_the_beads_momentum() {
        let m = material();
        let k = Kernel::new(&m, &settings());
        let mut bodies = Bodies::at_rest(1);
        bodies.velocity[0] = DVec3::new(0.0, 1.0, 0.0);
        let lid_mass = 3.0 * m.mass_kg;
        let mut lid = Lid {
            height_m: 1e-2,
            velocity_m_s: 0.0,
            dynamics: LidDynamics::Inertial { mass_kg: lid_mass },
            filtered_force_n: 0.0,
            max_height_m: 1e-1,
        };
        let mut contacts = vec![wall(0, Wall::Lid)];
        let mut lid_stamp = 0;
        let (_, visits) = sweep_lid(
            &mut contacts,
            &k,
            bodies.ptr(),
            &mut lid,
            false,
            first_sweep(),
            &mut lid_stamp,
        );
        assert_eq!(visits, 1.0);
        // Perfectly inelastic (compression only): both move together, momentum kept.
        assert!((bodies.velocity[0].y - lid.velocity_m_s).abs() < 1e-12);
        let momentum = m.mass_kg * bodies.velocity[0].y + lid_mass * lid.velocity_m_s;
        assert!((momentum - m.mass_kg).abs() < 1e-15 * m.mass_kg.max(1.0));
        assert_eq!(lid_stamp, 1);
    }
}
