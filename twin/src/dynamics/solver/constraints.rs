//! The constraints of one step: what each detected contact must do (its target normal
//! speed, whether it is an impact), the effective masses of the sweeps and the Coulomb
//! limit of friction.

use glam::DVec3;

use crate::dynamics::Material;
use crate::geometry::{DetectInput, PairCandidate, Wall, WallCandidate};
use crate::scene::FrictionLaw;

use super::warm::{rewarm, Warm};
use super::SolverSettings;

#[derive(Debug, Clone, Copy)]
pub(super) struct PairContact {
    pub i: u32,
    pub j: u32,
    /// Index in the slab's neighbour pair list (for warm starting).
    pub pair: u32,
    /// Unit normal from i to j.
    pub n: DVec3,
    /// Centre distance (for the virial).
    pub distance_m: f64,
    /// Required separating normal speed.
    pub target_m_s: f64,
    pub lambda: f64,
    /// Lower bound of `lambda` (the restitution phase holds impacts at (1 + e) times
    /// their compression impulse).
    pub lambda_min: f64,
    /// Accumulated friction impulse on j (on i: the opposite).
    pub friction: DVec3,
    /// Relative contact velocity before the solve.
    pub u0: DVec3,
    /// Restitution, applied to impacts and to contacts compressed as hard as an impact.
    pub restitution: f64,
    pub impact: bool,
    /// A resting contact carried over from the last step (warm-started): it never
    /// rebounds, however hard it is loaded.
    pub resting: bool,
}

#[derive(Debug, Clone, Copy)]
pub(super) struct WallContact {
    pub bead: u32,
    /// The slab whose range holds the bead.
    pub slab: u32,
    pub wall: Wall,
    /// Wall velocity (kinematic walls; for the inertial lid, its velocity at the start).
    pub w: DVec3,
    pub target_m_s: f64,
    pub lambda: f64,
    pub lambda_min: f64,
    /// Accumulated friction impulse on the wall (on the bead: the opposite).
    pub friction: DVec3,
    pub u0: DVec3,
    pub restitution: f64,
    pub impact: bool,
    pub resting: bool,
}

/// The contacts of one slab, and the warm-start memory of its neighbour pairs.
#[derive(Debug, Clone, Default)]
pub(super) struct SlabContacts {
    pub place: SlabPlace,
    /// Per neighbour pair of the slab: the warm-start impulses.
    pub warm: Vec<Warm>,
    /// Pairs whose warm entry was written last step (cleared before the next write).
    pub warm_written: Vec<u32>,
    pub pairs: Vec<PairContact>,
    /// The beads of each pair contact (`pairs[k]`'s i and j), kept apart so that a sweep's
    /// test of which contacts to visit reads 8 bytes a contact, not a whole record: later
    /// sweeps visit a fraction of the contacts. Filled with `pairs` by [`Self::push_pair`].
    pub ends: Vec<[u32; 2]>,
    pub walls: Vec<WallContact>,
    /// Contacts with the inertial lid, gathered into one list for the sequential sweep.
    pub lid: Vec<WallContact>,
}

impl SlabContacts {
    /// This step's contacts of slab `s`, their targets and warm starts.
    pub fn detect(
        &mut self,
        input: &DetectInput,
        s: usize,
        set: &SolverSettings,
        inertial_lid: bool,
        warm_walls: &[[Warm; 4]],
    ) {
        self.pairs.clear();
        self.ends.clear();
        self.walls.clear();
        self.lid.clear();
        let slabs = &input.neighbours.slabs;
        let range = slabs.beads(s);
        self.place = SlabPlace {
            index: s,
            next: (s + 1) % slabs.count,
            beads: (range.start as u32, range.end as u32),
        };
        let (warm, pairs, ends) = (&self.warm, &mut self.pairs, &mut self.ends);
        input.pairs(s, |c| {
            ends.push([c.i, c.j]);
            pairs.push(PairContact::new(&c, set, warm[c.pair as usize]));
        });
        let (walls, lid) = (&mut self.walls, &mut self.lid);
        input.walls(s, |c| {
            let list = if inertial_lid && c.wall == Wall::Lid {
                &mut *lid
            } else {
                &mut *walls
            };
            list.push(WallContact::new(
                &c,
                s as u32,
                set,
                warm_walls[c.bead as usize][c.wall as usize],
            ));
        });
    }
}

/// A slab's number, the next slab's (cyclically), and the slab's bead range: the beads of
/// its contacts lie in the ranges of these two slabs (the slab rule).
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct SlabPlace {
    pub index: usize,
    pub next: usize,
    pub beads: (u32, u32),
}

impl SlabPlace {
    /// The slab whose range holds `bead`, one of this slab's contacts' beads.
    #[inline(always)]
    pub fn slab_of(&self, bead: u32) -> usize {
        if bead >= self.beads.0 && bead < self.beads.1 {
            self.index
        } else {
            self.next
        }
    }
}

#[cfg(test)]
impl SlabContacts {
    /// Adds a pair contact and its ends, as detection does (for the unit tests' slabs).
    pub fn push_pair(&mut self, c: PairContact) {
        self.ends.push([c.i, c.j]);
        self.pairs.push(c);
    }
}

impl PairContact {
    /// Turns this contact into an impact if it has been knocked into touching
    /// ([`knocked_into_contact`]) and the scene asks for chained impacts.
    #[inline(always)]
    pub fn strike_if_knocked(&mut self, un: f64, k: &Kernel) {
        strike_if_knocked(&mut self.target_m_s, &mut self.impact, self.resting, un, k);
    }

    /// Whether this contact's update at normal speed `un` would change nothing
    /// ([`stays_unloaded`]).
    #[inline(always)]
    pub fn stays_unloaded(&self, un: f64) -> bool {
        stays_unloaded(
            self.lambda,
            self.lambda_min,
            self.friction,
            self.target_m_s,
            un,
        )
    }

    /// The constraint of a detected pair; `warm`: last step's impulses of that pair.
    #[inline(always)]
    pub fn new(c: &PairCandidate, set: &SolverSettings, warm: Warm) -> PairContact {
        let (target_m_s, impact) = target(c.gap_m, c.vn_m_s, set);
        let warm = if impact {
            Warm::default()
        } else {
            rewarm(warm, c.n, set.warm_start, set.friction_bead)
        };
        PairContact {
            i: c.i,
            j: c.j,
            pair: c.pair,
            n: c.n,
            distance_m: c.distance_m,
            target_m_s,
            lambda: warm.lambda,
            lambda_min: 0.0,
            friction: warm.friction,
            u0: c.u0,
            restitution: set.restitution_bead,
            impact,
            resting: warm.lambda > 0.0,
        }
    }
}

impl WallContact {
    /// Turns this contact into an impact if it has been knocked into touching
    /// ([`knocked_into_contact`]) and the scene asks for chained impacts.
    #[inline(always)]
    pub fn strike_if_knocked(&mut self, un: f64, k: &Kernel) {
        strike_if_knocked(&mut self.target_m_s, &mut self.impact, self.resting, un, k);
    }

    /// Whether this contact's update at normal speed `un` would change nothing
    /// ([`stays_unloaded`]).
    #[inline(always)]
    pub fn stays_unloaded(&self, un: f64) -> bool {
        stays_unloaded(
            self.lambda,
            self.lambda_min,
            self.friction,
            self.target_m_s,
            un,
        )
    }

    /// The constraint of a detected bead-wall pair of slab `slab`; `warm`: last step's
    /// impulses.
    #[inline(always)]
    pub fn new(c: &WallCandidate, slab: u32, set: &SolverSettings, warm: Warm) -> WallContact {
        let (target_m_s, impact) = target(c.gap_m, c.vn_m_s, set);
        let warm = if impact {
            Warm::default()
        } else {
            rewarm(warm, c.wall.normal(), set.warm_start, set.friction_wall)
        };
        WallContact {
            bead: c.bead,
            slab,
            wall: c.wall,
            w: c.w,
            target_m_s,
            lambda: warm.lambda,
            lambda_min: 0.0,
            friction: warm.friction,
            u0: c.u0,
            restitution: set.restitution_wall,
            impact,
            resting: warm.lambda > 0.0,
        }
    }
}

/// Whether a contact's update at normal speed `un` would change nothing, so that a sweep
/// may pass it by: it carries no impulse (`lambda`, `friction`), none is forced on it
/// (`lambda_min`), and it closes no faster than its target. Its normal impulse would then
/// clamp to zero, and friction with it; every change would be zero, so passing by gives the
/// same numbers bit for bit. Most contacts in reach are of this kind (at 0.5 us on the paper
/// scene about 97 % of them end the step without impulse).
#[inline(always)]
fn stays_unloaded(lambda: f64, lambda_min: f64, friction: DVec3, target_m_s: f64, un: f64) -> bool {
    lambda == 0.0 && lambda_min == 0.0 && friction == DVec3::ZERO && un >= target_m_s
}

/// Whether a contact that was neither an impact nor resting at the start of the step is
/// now closing its whole gap within it, faster than the bounce threshold: another
/// collision of the step has knocked one of its bodies into the other (a chained impact).
/// Its speculative target would let it close the gap and stop there, plastic; as an impact
/// it stops approaching and rebounds in the next restitution round.
#[inline(always)]
pub(super) fn knocked_into_contact(
    target_m_s: f64,
    un: f64,
    impact: bool,
    resting: bool,
    bounce_m_s: f64,
) -> bool {
    !impact && !resting && target_m_s < 0.0 && un < target_m_s && -un > bounce_m_s
}

/// Makes a knocked contact ([`knocked_into_contact`]) an impact, if the scene asks for
/// chained impacts.
#[inline(always)]
fn strike_if_knocked(target_m_s: &mut f64, impact: &mut bool, resting: bool, un: f64, k: &Kernel) {
    if k.chains && knocked_into_contact(*target_m_s, un, *impact, resting, k.bounce_m_s) {
        *target_m_s = 0.0;
        *impact = true;
    }
}

/// Compression-phase target and restitution of a contact, from its approach speed and gap.
/// An impact must stop approaching (and will be given back e times its compression
/// impulse); any other contact may close at most its gap within the step.
#[inline(always)]
pub(super) fn target(gap_m: f64, vn: f64, s: &SolverSettings) -> (f64, bool) {
    let closing = -vn;
    if closing > s.bounce_threshold_m_s && gap_m <= closing * s.step_s {
        (0.0, true)
    } else {
        (-gap_m.max(0.0) / s.step_s, false)
    }
}

/// Per-step constants of the sweeps.
#[derive(Debug, Clone, Copy)]
pub(super) struct Kernel {
    pub inv_mass: f64,
    pub radius: f64,
    /// R / I: spin change per unit tangential impulse and unit arm.
    pub radius_over_inertia: f64,
    /// Effective masses of a pair and of a bead on a kinematic wall, normal and
    /// tangential (spin included).
    pub mass_n_pair: f64,
    pub mass_t_pair: f64,
    pub mass_n_wall: f64,
    pub mass_t_wall: f64,
    pub mu_bead: f64,
    pub mu_wall: f64,
    pub per_axis: bool,
    /// Tangential restitution of rebounding contacts (Walton's beta0).
    pub beta: f64,
    /// Normal impulse equal to an impact at the bounce threshold (pair, wall).
    pub rebound_pair: f64,
    pub rebound_wall: f64,
    /// The solver tolerance (a speed), for the residuals of the record.
    pub tolerance_m_s: f64,
    /// The bounce threshold (a speed).
    pub bounce_m_s: f64,
    /// Contacts knocked into touching within the step become impacts
    /// (`contact.restitution_rounds` above 1).
    pub chains: bool,
}

impl Kernel {
    pub fn new(m: &Material, s: &SolverSettings) -> Self {
        let inv_mass = 1.0 / m.mass_kg;
        let arm2 = m.radius_m * m.radius_m / m.inertia_kg_m2;
        Kernel {
            inv_mass,
            radius: m.radius_m,
            radius_over_inertia: m.radius_m / m.inertia_kg_m2,
            mass_n_pair: 0.5 * m.mass_kg,
            mass_t_pair: 1.0 / (2.0 * inv_mass + 2.0 * arm2),
            mass_n_wall: m.mass_kg,
            mass_t_wall: 1.0 / (inv_mass + arm2),
            mu_bead: s.friction_bead.unwrap_or(0.0),
            mu_wall: s.friction_wall.unwrap_or(0.0),
            per_axis: s.friction_law == FrictionLaw::PerAxis,
            beta: s.tangential_restitution,
            rebound_pair: 0.5 * m.mass_kg * s.bounce_threshold_m_s,
            rebound_wall: m.mass_kg * s.bounce_threshold_m_s,
            tolerance_m_s: s.tolerance_m_s,
            bounce_m_s: s.bounce_threshold_m_s,
            chains: s.restitution_rounds > 1,
        }
    }
}

/// Clamps a friction impulse into the Coulomb limit.
#[inline(always)]
pub(super) fn coulomb(p: DVec3, limit: f64, per_axis: Option<(DVec3, DVec3)>) -> DVec3 {
    match per_axis {
        None => {
            let len2 = p.length_squared();
            if len2 > limit * limit {
                p * (limit / len2.sqrt())
            } else {
                p
            }
        }
        Some((t1, t2)) => {
            let a = p.dot(t1).clamp(-limit, limit);
            let b = p.dot(t2).clamp(-limit, limit);
            t1 * a + t2 * b
        }
    }
}

/// The slip a contact's friction drives toward: none (friction until rolling, the
/// paper's operator), or once the contact has rebounded (the restitution phase set its
/// `lambda_min`) `-beta` times its slip before the solve: Walton's tangential restitution
/// of a sticking impact. The Coulomb limit still caps the impulse, so a sliding impact
/// behaves as before.
#[inline(always)]
pub(super) fn slip_target(u0: DVec3, n: DVec3, lambda_min: f64, beta: f64) -> DVec3 {
    if beta != 0.0 && lambda_min > 0.0 {
        (u0 - n * u0.dot(n)) * -beta
    } else {
        DVec3::ZERO
    }
}

/// Tangential axes of a bead-bead contact for the per-axis law: the flow direction made
/// normal to `n`, and the axis normal to both.
#[inline(always)]
pub(super) fn pair_tangents(n: DVec3) -> (DVec3, DVec3) {
    let seed = if n.x.abs() < 0.9 { DVec3::X } else { DVec3::Z };
    let t1 = (seed - n * seed.dot(n)).normalize();
    (t1, n.cross(t1))
}

#[cfg(test)]
mod tests {
    use super::super::testing::{material, settings};
    use super::*;

    #[test]
    fn an_approach_above_the_threshold_that_closes_within_the_step_is_an_impact() {
        let s = settings();
        let fast = -10.0 * s.bounce_threshold_m_s;
        // Closes its gap within the step: stop approaching.
        assert_eq!(target(0.5 * -fast * s.step_s, fast, &s), (0.0, true));
        // Overlapping and approaching: an impact too.
        assert_eq!(target(-1e-9, fast, &s), (0.0, true));
        // Too far to touch within the step: may close its gap, no more.
        let gap = 2.0 * -fast * s.step_s;
        assert_eq!(target(gap, fast, &s), (-gap / s.step_s, false));
        // Below the threshold: a resting contact, which may close its gap (none if
        // overlapping).
        let slow = -0.5 * s.bounce_threshold_m_s;
        assert_eq!(target(1e-9, slow, &s), (-1e-9 / s.step_s, false));
        assert_eq!(target(-1e-9, slow, &s), (0.0, false));
    }

    #[test]
    fn the_coulomb_limit_clamps_the_vector_or_each_axis() {
        let p = DVec3::new(3.0, 0.0, 4.0);
        assert_eq!(coulomb(p, 10.0, None), p);
        let clamped = coulomb(p, 1.0, None);
        assert!((clamped.length() - 1.0).abs() < 1e-15);
        assert!((clamped.normalize() - p.normalize()).length() < 1e-15);
        // Per axis: each component to the limit, so the vector can reach sqrt(2) times it.
        let per_axis = coulomb(p, 1.0, Some((DVec3::X, DVec3::Z)));
        assert_eq!(per_axis, DVec3::new(1.0, 0.0, 1.0));
        // A component along neither axis (the normal) is dropped.
        assert_eq!(
            coulomb(DVec3::Y, 1.0, Some((DVec3::X, DVec3::Z))),
            DVec3::ZERO
        );
    }

    #[test]
    fn pair_tangents_are_an_orthonormal_frame_with_the_normal() {
        for n in [
            DVec3::X,
            DVec3::Y,
            DVec3::new(0.3, -0.4, 0.8).normalize(),
            DVec3::new(-0.95, 0.1, 0.2).normalize(),
        ] {
            let (t1, t2) = pair_tangents(n);
            for (a, b) in [(t1, n), (t2, n), (t1, t2)] {
                assert!(a.dot(b).abs() < 1e-15);
            }
            assert!((t1.length() - 1.0).abs() < 1e-15 && (t2.length() - 1.0).abs() < 1e-15);
        }
    }

    #[test]
    fn effective_masses_stop_the_relative_motion_in_one_impulse() {
        let m = material();
        let k = Kernel::new(&m, &settings());
        // A normal impulse P on a pair changes the normal relative speed by 2 P / m.
        assert!((k.mass_n_pair * 2.0 * k.inv_mass - 1.0).abs() < 1e-15);
        // A tangential impulse P on a bead on a wall changes the slip by P (1/m + R^2/I).
        let slip_per_impulse = k.inv_mass + m.radius_m * m.radius_m / m.inertia_kg_m2;
        assert!((k.mass_t_wall * slip_per_impulse - 1.0).abs() < 1e-14);
        // For a solid sphere: 2/7 m on a wall, 1/7 m between two beads.
        assert!((k.mass_t_wall / m.mass_kg - 2.0 / 7.0).abs() < 1e-14);
        assert!((k.mass_t_pair / m.mass_kg - 1.0 / 7.0).abs() < 1e-14);
    }

    #[test]
    fn an_impact_starts_cold_and_a_resting_contact_from_last_steps_impulses() {
        let s = settings();
        let c = PairCandidate {
            i: 0,
            j: 1,
            pair: 0,
            n: DVec3::X,
            distance_m: 1e-3,
            gap_m: 0.0,
            u0: DVec3::new(-1.0, 0.0, 0.0),
            vn_m_s: -1.0,
        };
        let warm = Warm {
            lambda: 1e-9,
            friction: DVec3::new(0.0, 1e-10, 0.0),
        };
        let impact = PairContact::new(&c, &s, warm);
        assert!(impact.impact && !impact.resting);
        assert_eq!((impact.lambda, impact.friction), (0.0, DVec3::ZERO));
        let resting = PairContact::new(
            &PairCandidate {
                u0: DVec3::ZERO,
                vn_m_s: 0.0,
                ..c
            },
            &s,
            warm,
        );
        assert!(!resting.impact && resting.resting);
        assert_eq!(
            (resting.lambda, resting.friction),
            (warm.lambda, warm.friction)
        );
    }
}
