//! What the solved contacts of a step did: wall impulses and work, dissipation, impacts,
//! the pair virial.

use glam::DVec3;

use crate::geometry::{pair_velocity, wall_velocity};

use super::constraints::{
    coulomb, pair_tangents, slip_target, Kernel, PairContact, SlabContacts, WallContact,
};

/// How far one contact condition is from holding after the solve, over a step's contacts:
/// each contact's residual is a speed (see [`Residuals`]), summed as its square.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Residual {
    pub max_sq_m2_s2: f64,
    pub sum_sq_m2_s2: f64,
    /// Contacts one more update of which would change an impulse by more than the sweeps'
    /// stopping test allows (the tolerance times a bead's mass): those that keep the sweeps
    /// going.
    pub over_tolerance: u64,
}

impl Residual {
    /// The largest residual.
    pub fn max_m_s(&self) -> f64 {
        self.max_sq_m2_s2.sqrt()
    }

    #[inline(always)]
    fn push_sq(&mut self, r_sq_m2_s2: f64, tolerance_sq_m2_s2: f64) {
        self.max_sq_m2_s2 = self.max_sq_m2_s2.max(r_sq_m2_s2);
        self.sum_sq_m2_s2 += r_sq_m2_s2;
        self.over_tolerance += (r_sq_m2_s2 > tolerance_sq_m2_s2) as u64;
    }

    fn add(&mut self, o: &Residual) {
        self.max_sq_m2_s2 = self.max_sq_m2_s2.max(o.max_sq_m2_s2);
        self.sum_sq_m2_s2 += o.sum_sq_m2_s2;
        self.over_tolerance += o.over_tolerance;
    }
}

/// The contact conditions after the solve, measured at the final velocities. Each residual
/// is the change one more Gauss-Seidel update of that contact alone would make, expressed
/// as the velocity change it would cause (impulse over effective mass): zero exactly when
/// the condition holds.
///
/// - `normal`: the contact approaches faster than its target allows (`u_n < target`), or
///   pushes (impulse above its lower bound) while separating faster than its target;
/// - `cone`: the friction impulse outside the Coulomb cone, `|f| - mu lambda` (per axis
///   under the per-axis law);
/// - `slip`: slip that friction inside the cone would stop, or sliding not opposed by a
///   friction impulse at the cone (the natural residual of the friction law: the distance
///   from `f` to the projection of `f - m_t u_t` onto the cone).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Residuals {
    pub normal: Residual,
    pub cone: Residual,
    pub slip: Residual,
}

/// What the residuals of one kind of contact need: effective masses and their inverses,
/// the friction coefficient (0: no friction), the law, and the squared residuals at which
/// an update changes the normal or friction impulse by the sweeps' stopping tolerance.
#[derive(Clone, Copy)]
struct ContactMasses {
    stop_sq_n_m2_s2: f64,
    stop_sq_t_m2_s2: f64,
    mass_n: f64,
    inv_mass_n: f64,
    mass_t: f64,
    inv_mass_t: f64,
    mu: f64,
    per_axis: bool,
}

impl ContactMasses {
    #[inline(always)]
    fn new(k: &Kernel, mass_n: f64, mass_t: f64, mu: f64) -> Self {
        // The sweeps stop once no impulse changes by more than the tolerance times a bead's
        // mass (`mass_n_wall`).
        let stop_n = k.tolerance_m_s * k.mass_n_wall / mass_n;
        let stop_t = k.tolerance_m_s * k.mass_n_wall / mass_t;
        ContactMasses {
            stop_sq_n_m2_s2: stop_n * stop_n,
            stop_sq_t_m2_s2: stop_t * stop_t,
            mass_n,
            inv_mass_n: 1.0 / mass_n,
            mass_t,
            inv_mass_t: 1.0 / mass_t,
            mu,
            per_axis: k.per_axis,
        }
    }
}

impl Residuals {
    pub(super) fn add(&mut self, o: &Residuals) {
        self.normal.add(&o.normal);
        self.cone.add(&o.cone);
        self.slip.add(&o.slip);
    }

    /// The normal residual of one contact: impulse `lambda >= lambda_min` towards `target`
    /// of the normal speed `un`.
    #[inline(always)]
    fn normal(
        &mut self,
        lambda: f64,
        lambda_min: f64,
        target_m_s: f64,
        un: f64,
        m: &ContactMasses,
    ) {
        let next = (lambda + m.mass_n * (target_m_s - un)).max(lambda_min);
        let r = (next - lambda) * m.inv_mass_n;
        self.normal.push_sq(r * r, m.stop_sq_n_m2_s2);
    }

    /// The friction residuals of one contact: friction `f` against the slip `slip` within
    /// `mu lambda`; `axes`: the tangents of the per-axis law.
    #[inline(always)]
    fn friction(
        &mut self,
        f: DVec3,
        slip: DVec3,
        lambda: f64,
        m: &ContactMasses,
        axes: impl FnOnce() -> (DVec3, DVec3),
    ) {
        let limit = m.mu * lambda;
        if m.per_axis {
            let axes = axes();
            let outside = (f.dot(axes.0).abs() - limit)
                .max(f.dot(axes.1).abs() - limit)
                .max(0.0)
                * m.inv_mass_t;
            self.cone.push_sq(outside * outside, m.stop_sq_t_m2_s2);
            let f_next = coulomb(f - slip * m.mass_t, limit, Some(axes));
            let r_sq = (f_next - f).length_squared() * (m.inv_mass_t * m.inv_mass_t);
            self.slip.push_sq(r_sq, m.stop_sq_t_m2_s2);
            return;
        }
        // Without branches: whether a contact sticks or slides is a coin toss a branch
        // predictor loses, and the roots cost less than the mispredictions.
        let outside = (f.length() - limit).max(0.0) * m.inv_mass_t;
        self.cone.push_sq(outside * outside, m.stop_sq_t_m2_s2);
        let trial = f - slip * m.mass_t;
        // Sticking (the trial inside the cone): one more update would stop the slip; at
        // zero trial the quotient is infinite (or NaN), and `min` keeps 1.
        let f_next = trial * (limit / trial.length()).min(1.0);
        let r_sq = (f_next - f).length_squared() * (m.inv_mass_t * m.inv_mass_t);
        self.slip.push_sq(r_sq, m.stop_sq_t_m2_s2);
    }
}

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
    /// The contact conditions after the solve, on the steps they are measured on (see
    /// [`ContactSolver::record`](super::ContactSolver::record)).
    pub residual: Option<Residuals>,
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
        self.residual = match (self.residual, o.residual) {
            (Some(mut a), Some(b)) => {
                a.add(&b);
                Some(a)
            }
            (a, b) => a.or(b),
        };
    }
}

/// The record of one slab's contacts (its kinematic walls; the inertial lid's contacts
/// are recorded by the caller with the lid's final velocity), with their residuals if
/// `residuals`.
pub(super) fn record_slab(
    slab: &SlabContacts,
    k: &Kernel,
    velocity: &[DVec3],
    spin: &[DVec3],
    residuals: bool,
) -> StepRecord {
    if residuals {
        record_slab_with::<true>(slab, k, velocity, spin)
    } else {
        record_slab_with::<false>(slab, k, velocity, spin)
    }
}

fn record_slab_with<const RESIDUALS: bool>(
    slab: &SlabContacts,
    k: &Kernel,
    velocity: &[DVec3],
    spin: &[DVec3],
) -> StepRecord {
    let mut r = StepRecord::default();
    let mut res = Residuals::default();
    for c in &slab.pairs {
        record_pair::<RESIDUALS>(c, k, velocity, spin, &mut r, &mut res);
    }
    for c in &slab.walls {
        record_wall::<RESIDUALS>(c, c.w, k, k.mass_n_wall, velocity, spin, &mut r, &mut res);
    }
    r.residual = RESIDUALS.then_some(res);
    r
}

/// The work of an impulse over the step is taken at the mean of the contact-point
/// velocities before and after (exact for an impulse applied over the step).
#[inline(always)]
fn record_pair<const RESIDUALS: bool>(
    c: &PairContact,
    k: &Kernel,
    velocity: &[DVec3],
    spin: &[DVec3],
    r: &mut StepRecord,
    res: &mut Residuals,
) {
    let (i, j) = (c.i as usize, c.j as usize);
    let u1 = pair_velocity(velocity[i], velocity[j], spin[i], spin[j], c.n, k.radius);
    let un = u1.dot(c.n);
    if RESIDUALS {
        let m = ContactMasses::new(k, k.mass_n_pair, k.mass_t_pair, k.mu_bead);
        res.normal(c.lambda, c.lambda_min, c.target_m_s, un, &m);
        if k.mu_bead > 0.0 {
            let slip = u1 - c.n * un - slip_target(c.u0, c.n, c.lambda_min, k.beta);
            res.friction(c.friction, slip, c.lambda, &m, || pair_tangents(c.n));
        }
    }
    let mean = 0.5 * (c.u0 + u1);
    r.dissipation_normal_j -= c.lambda * c.n.dot(mean);
    r.dissipation_friction_j -= c.friction.dot(mean);
    r.pair_virial_n_m_s += c.lambda * c.distance_m;
    r.impacts += (c.impact && c.lambda > 0.0) as u64;
    r.pair_contacts += 1;
}

/// As [`record_pair`] for a wall moving at `w_end` at the end of the step (`mass_n`: the
/// effective normal mass of bead and wall).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(super) fn record_wall<const RESIDUALS: bool>(
    c: &WallContact,
    w_end: DVec3,
    k: &Kernel,
    mass_n: f64,
    velocity: &[DVec3],
    spin: &[DVec3],
    r: &mut StepRecord,
    res: &mut Residuals,
) {
    let b = c.bead as usize;
    let n = c.wall.normal();
    let u1 = wall_velocity(w_end, velocity[b], spin[b], n, k.radius);
    let un = u1.dot(n);
    if RESIDUALS {
        let m = ContactMasses::new(k, mass_n, k.mass_t_wall, k.mu_wall);
        res.normal(c.lambda, c.lambda_min, c.target_m_s, un, &m);
        if k.mu_wall > 0.0 {
            let slip = u1 - n * un - slip_target(c.u0, n, c.lambda_min, k.beta);
            res.friction(c.friction, slip, c.lambda, &m, || c.wall.tangents());
        }
    }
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
        slab.push_pair(c);
        let k = super::super::Kernel::new(&m, &super::super::testing::settings());
        let r = record_slab(&slab, &k, &v1, &spin, false);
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
        let mut res = Residuals::default();
        record_wall::<true>(&c, floor, &k, m.mass_kg, &[v], &[w], &mut r, &mut res);
        // The friction that stopped the slip is beyond mu lambda here: the cone residual
        // is the excess, as a speed; the normal condition holds.
        let excess = (c.friction.length() - 0.5 * c.lambda) / k.mass_t_wall;
        assert!((res.cone.max_m_s() - excess).abs() < 1e-12, "{res:?}");
        assert_eq!(res.normal.max_m_s(), 0.0);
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

    #[test]
    fn residuals_vanish_where_the_conditions_hold_and_measure_speeds_where_not() {
        let m = material();
        let k = super::super::Kernel::new(&m, &super::super::testing::settings());
        let spin = [DVec3::ZERO; 2];
        let record = |c: &PairContact, v: &[DVec3; 2]| {
            let mut slab = SlabContacts::default();
            slab.push_pair(*c);
            record_slab(&slab, &k, v, &spin, true).residual.unwrap()
        };
        // A loaded resting contact at its target, no slip: every condition holds.
        let mut c = pair(0, 1, DVec3::X);
        c.lambda = 1e-9;
        let r = record(&c, &[DVec3::ZERO; 2]);
        assert_eq!(r, Residuals::default());
        // Approaching at 1 mm/s: the normal residual is that speed.
        let v = [DVec3::new(1e-3, 0.0, 0.0), DVec3::ZERO];
        let r = record(&c, &v);
        assert!((r.normal.max_m_s() - 1e-3).abs() < 1e-12);
        assert!((r.normal.sum_sq_m2_s2 - 1e-6).abs() < 1e-15);
        assert_eq!(r.normal.over_tolerance, 1);
        // Separating while pushing: the residual is the impulse it should give back, as a
        // speed, at most the separation speed.
        let v = [DVec3::new(-1.0, 0.0, 0.0), DVec3::ZERO];
        let r = record(&c, &v);
        assert!((r.normal.max_m_s() - 1e-9 / k.mass_n_pair).abs() < 1e-12);
        // Separating without impulse is fine.
        c.lambda = 0.0;
        assert_eq!(record(&c, &v).normal.max_m_s(), 0.0);
        // Sticking friction inside the cone with slip left: the slip is the residual.
        c.lambda = 1e-6;
        c.friction = DVec3::new(0.0, 1e-8, 0.0);
        let v = [DVec3::ZERO, DVec3::new(0.0, 2e-3, 0.0)];
        let r = record(&c, &v);
        assert!(
            (r.slip.max_m_s() - 2e-3).abs() < 1e-12,
            "{}",
            r.slip.max_m_s()
        );
        assert_eq!(r.cone.max_m_s(), 0.0);
        // Sliding at the cone against the friction: no residual; the friction outside the
        // cone: its excess as a speed.
        c.friction = DVec3::new(0.0, -0.5e-6, 0.0);
        let r = record(&c, &v);
        assert!(r.slip.max_m_s() < 1e-12 && r.cone.max_m_s() == 0.0);
        c.friction = DVec3::new(0.0, -0.6e-6, 0.0);
        let r = record(&c, &v);
        assert!((r.cone.max_m_s() - 0.1e-6 / k.mass_t_pair).abs() < 1e-9);
        // Under the per-axis law each tangential axis has its own limit: a friction at the
        // limit on both axes is inside, though longer than mu lambda.
        c.friction = DVec3::new(0.0, -0.5e-6, 0.5e-6);
        assert!(record(&c, &v).cone.max_m_s() > 0.0);
        let mut per_axis = super::super::testing::settings();
        per_axis.friction_law = crate::scene::FrictionLaw::PerAxis;
        let k = super::super::Kernel::new(&m, &per_axis);
        let mut slab = SlabContacts::default();
        slab.push_pair(c);
        assert_eq!(
            record_slab(&slab, &k, &v, &spin, true)
                .residual
                .unwrap()
                .cone
                .max_m_s(),
            0.0
        );
    }
}
