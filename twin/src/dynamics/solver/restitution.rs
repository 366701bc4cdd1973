//! The restitution phase (Poisson's hypothesis): after the compression sweeps every impact
//! is given back `e` times its compression impulse and held at least there. Later rounds
//! (chained impacts) give back `e` times what the sweeps since pressed beyond that hold.

use crate::dynamics::Lid;

use super::bodies::BodyPtr;
use super::constraints::{Kernel, PairContact, SlabContacts, WallContact};

/// Whether a contact rebounds: an impact, or a contact that was not approaching at the
/// start but was compressed as hard as an impact at the bounce threshold (a bead knocked
/// into its neighbour by a third one within the step); never a warm-started resting one.
#[inline(always)]
fn rebounds(lambda: f64, impact: bool, resting: bool, threshold: f64) -> bool {
    lambda > 0.0 && (impact || (!resting && lambda > threshold))
}

/// Whether a contact rebounds in restitution round `round`: in the first, as
/// [`rebounds`]; in a later one, a contact (not resting) pressed beyond its held impulse by
/// more than an impact at the bounce threshold: a new collision within the step.
#[inline(always)]
fn rebounds_in(
    round: u32,
    lambda: f64,
    lambda_min: f64,
    impact: bool,
    resting: bool,
    threshold: f64,
) -> bool {
    if round == 0 {
        rebounds(lambda, impact, resting, threshold)
    } else {
        !resting && lambda - lambda_min > threshold
    }
}

/// Gives a rebounding contact back `e` times what it was pressed beyond its hold (its whole
/// compression impulse in the first round) and holds it there; returns that impulse.
#[inline(always)]
fn give_back(lambda: &mut f64, lambda_min: &mut f64, restitution: f64) -> f64 {
    let dl = restitution * (*lambda - *lambda_min);
    *lambda += dl;
    *lambda_min = *lambda;
    dl
}

/// Gives every rebounding contact of a slab back `e` times its compression impulse (in a
/// later round: the impulse beyond its hold), and holds it there; returns (0, rebounds).
pub(super) fn restitute_slab(
    slab: &mut SlabContacts,
    k: &Kernel,
    bodies: BodyPtr,
    epoch: u64,
    round: u32,
) -> (f64, f64) {
    let mut count = 0.0f64;
    let place = slab.place;
    let pair_rebounds = |c: &&mut PairContact| {
        rebounds_in(
            round,
            c.lambda,
            c.lambda_min,
            c.impact,
            c.resting,
            k.rebound_pair,
        )
    };
    let wall_rebounds = |c: &&mut WallContact| {
        rebounds_in(
            round,
            c.lambda,
            c.lambda_min,
            c.impact,
            c.resting,
            k.rebound_wall,
        )
    };
    for c in slab.pairs.iter_mut().filter(pair_rebounds) {
        let dl = give_back(&mut c.lambda, &mut c.lambda_min, c.restitution);
        // SAFETY: slab rule (`bodies`): i != j, both below the detected bead count, and no
        // other thread touches this slab's beads during this parity pass.
        let (vi, vj) = unsafe {
            (
                &mut *bodies.velocity.add(c.i as usize),
                &mut *bodies.velocity.add(c.j as usize),
            )
        };
        let dp = c.n * (dl * k.inv_mass);
        *vj += dp;
        *vi -= dp;
        // SAFETY: as above, for the stamps; the slab stamps of this slab and the next are
        // written in this pass by this slab only.
        unsafe {
            *bodies.stamp.add(c.i as usize) = epoch;
            *bodies.stamp.add(c.j as usize) = epoch;
            *bodies.slab_stamp.add(place.slab_of(c.i)) = epoch;
            *bodies.slab_stamp.add(place.slab_of(c.j)) = epoch;
        }
        count += 1.0;
    }
    for c in slab.walls.iter_mut().filter(wall_rebounds) {
        let dl = give_back(&mut c.lambda, &mut c.lambda_min, c.restitution);
        // SAFETY: slab rule (`bodies`): the bead lies in this slab's own range.
        let v = unsafe { &mut *bodies.velocity.add(c.bead as usize) };
        *v -= c.wall.normal() * (dl * k.inv_mass);
        // SAFETY: as above, for its stamp and its slab's.
        unsafe {
            *bodies.stamp.add(c.bead as usize) = epoch;
            *bodies.slab_stamp.add(place.index) = epoch;
        }
        count += 1.0;
    }
    (0.0, count)
}

/// The same for the inertial lid's contacts (the lid takes the reaction).
pub(super) fn restitute_lid(
    contacts: &mut [WallContact],
    k: &Kernel,
    bodies: BodyPtr,
    lid: &mut Lid,
    epoch: u64,
    lid_stamp: &mut u64,
    round: u32,
) -> (f64, f64) {
    let inv_lid_mass = 1.0 / lid.mass_kg();
    let mut count = 0.0f64;
    let threshold = k.rebound_wall;
    for c in contacts.iter_mut().filter(|c| {
        rebounds_in(
            round,
            c.lambda,
            c.lambda_min,
            c.impact,
            c.resting,
            threshold,
        )
    }) {
        let dl = give_back(&mut c.lambda, &mut c.lambda_min, c.restitution);
        // SAFETY: the lid pass runs alone, after both parity passes have joined; the bead
        // is below the detected count.
        let v = unsafe { &mut *bodies.velocity.add(c.bead as usize) };
        v.y -= dl * k.inv_mass;
        lid.velocity_m_s += dl * inv_lid_mass;
        // SAFETY: as above, for its stamp and its slab's.
        unsafe {
            *bodies.stamp.add(c.bead as usize) = epoch;
            *bodies.slab_stamp.add(c.slab as usize) = epoch;
        }
        *lid_stamp = epoch;
        count += 1.0;
    }
    (0.0, count)
}

#[cfg(test)]
mod tests {
    use glam::DVec3;

    use super::super::sweeps::{sweep_slab, Sweep};
    use super::super::testing::{material, pair, settings, wall, Bodies};
    use super::*;
    use crate::geometry::Wall;

    #[test]
    fn a_binary_impact_leaves_at_e_times_its_approach_speed() {
        let m = material();
        let k = Kernel::new(&m, &settings());
        let mut bodies = Bodies::at_rest(2);
        bodies.velocity[0] = DVec3::new(0.5, 0.0, 0.0);
        bodies.velocity[1] = DVec3::new(-0.5, 0.0, 0.0);
        let mut slab = SlabContacts::default();
        let mut c = pair(0, 1, DVec3::X);
        c.impact = true;
        slab.push_pair(c);
        let pass = Sweep {
            epoch: 1,
            all: true,
            threshold: 0.0,
        };
        sweep_slab::<false>(&mut slab, &k, bodies.ptr(), pass);
        let (_, count) = restitute_slab(&mut slab, &k, bodies.ptr(), 2, 0);
        assert_eq!(count, 1.0);
        let separating = (bodies.velocity[1] - bodies.velocity[0]).x;
        assert!((separating - 0.9).abs() < 1e-12, "{separating}");
        // Held there: the lower bound is the whole impulse.
        assert_eq!(slab.pairs[0].lambda_min, slab.pairs[0].lambda);
        assert_eq!(bodies.stamp, vec![2, 2]);
    }

    /// A bead landing on the floor at 45 degrees without spin, solved as the solver does:
    /// compression sweep, restitution, one more sweep; returns the contact point's slip
    /// before and after, and the normal speed after.
    fn oblique_landing(beta: f64, mu: f64) -> (DVec3, DVec3, f64) {
        let m = material();
        let mut s = settings();
        s.tangential_restitution = beta;
        s.friction_wall = Some(mu);
        let k = Kernel::new(&m, &s);
        let mut bodies = Bodies::at_rest(1);
        bodies.velocity[0] = DVec3::new(1.0, -1.0, 0.0);
        let slip = |b: &Bodies| {
            let u = crate::geometry::wall_velocity(
                DVec3::ZERO,
                b.velocity[0],
                b.spin[0],
                Wall::Floor.normal(),
                m.radius_m,
            );
            let un = u.dot(Wall::Floor.normal());
            (u - Wall::Floor.normal() * un, un)
        };
        let mut c = wall(0, Wall::Floor);
        c.impact = true;
        c.restitution = 0.9;
        c.u0 = DVec3::new(-1.0, 1.0, 0.0);
        let mut slab = SlabContacts::default();
        slab.walls.push(c);
        let (before, _) = slip(&bodies);
        let pass = |epoch| Sweep {
            epoch,
            all: true,
            threshold: 0.0,
        };
        sweep_slab::<true>(&mut slab, &k, bodies.ptr(), pass(1));
        restitute_slab(&mut slab, &k, bodies.ptr(), 2, 0);
        sweep_slab::<true>(&mut slab, &k, bodies.ptr(), pass(3));
        let (after, normal) = slip(&bodies);
        (before, after, normal)
    }

    #[test]
    fn a_sticking_impact_gives_back_beta_times_its_slip_and_a_sliding_one_is_capped() {
        // beta 0, the paper's operator: the slip is stopped.
        let (before, after, normal) = oblique_landing(0.0, 0.5);
        assert!((before - DVec3::new(-1.0, 0.0, 0.0)).length() < 1e-15);
        assert!(after.length() < 1e-12, "{after}");
        assert!((normal - 0.9).abs() < 1e-12);
        // Sticking (mu (1 + e) = 0.95 against (1 + beta) 2/7 of the slip impulse): the
        // slip reverses to -beta times what it was; the normal rebound is unchanged.
        let (_, after, normal) = oblique_landing(0.3, 0.5);
        assert!((after - before * -0.3).length() < 1e-12, "{after}");
        assert!((normal - 0.9).abs() < 1e-12);
        // Sliding (mu = 0.1): the friction impulse is mu (1 + e) times the normal one,
        // whatever beta asks for.
        for beta in [0.0, 0.3] {
            let (_, after, _) = oblique_landing(beta, 0.1);
            let slip_change = 0.1 * 1.9 * 3.5; // mu (1 + e) v_n / (2/7)
            assert!((after.x - (-1.0 + slip_change)).abs() < 1e-12, "{after}");
        }
    }

    #[test]
    fn only_impacts_and_hard_pushed_fresh_contacts_rebound() {
        let t = 1.0;
        assert!(rebounds(0.5, true, false, t));
        assert!(rebounds(2.0, false, false, t));
        assert!(!rebounds(0.5, false, false, t));
        // Warm-started resting contacts never do, however loaded.
        assert!(!rebounds(2.0, false, true, t));
        assert!(!rebounds(0.0, true, false, t));
    }

    #[test]
    fn a_wall_impact_rebounds_off_the_inertial_lid_with_momentum_kept() {
        let m = material();
        let k = Kernel::new(&m, &settings());
        let mut bodies = Bodies::at_rest(1);
        let lid_mass = 10.0 * m.mass_kg;
        let mut lid = Lid {
            height_m: 1e-2,
            velocity_m_s: 0.0,
            dynamics: crate::dynamics::LidDynamics::Inertial { mass_kg: lid_mass },
            filtered_force_n: 0.0,
            max_height_m: 1e-1,
        };
        let mut c = wall(0, Wall::Lid);
        c.impact = true;
        c.lambda = 0.2 * m.mass_kg;
        let mut contacts = vec![c];
        let mut lid_stamp = 0;
        let (_, count) = restitute_lid(
            &mut contacts,
            &k,
            bodies.ptr(),
            &mut lid,
            3,
            &mut lid_stamp,
            0,
        );
        assert_eq!(count, 1.0);
        let dl = 0.8 * 0.2 * m.mass_kg;
        assert!((bodies.velocity[0].y + dl / m.mass_kg).abs() < 1e-12);
        let momentum = m.mass_kg * bodies.velocity[0].y + lid_mass * lid.velocity_m_s;
        assert!(momentum.abs() < 1e-20);
        assert_eq!((lid_stamp, bodies.stamp[0]), (3, 3));
    }
}
