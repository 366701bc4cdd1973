//! The contact solver: the paper's collision operators as velocity constraints, solved by
//! accumulated-impulse Gauss-Seidel sweeps.
//!
//! **Scheme.** Each step, every candidate pair (and bead-wall pair) within reach of contact
//! ([`crate::geometry::DetectInput`]) becomes a constraint on the normal component of the
//! relative velocity of the contact points, `u_n`, and on the slip `u_t`
//! ([`constraints`]):
//!
//! - an *impact* (approach speed above the bounce threshold, touching within this step)
//!   must leave with `u_n >= e * approach speed`: the paper's restitution rule;
//! - any other touching or nearly touching pair must not close more than its gap within the
//!   step (`u_n >= -gap / dt`; speculative contact, so fast beads never tunnel);
//! - friction is an impulse against the slip, limited by `mu` times the accumulated normal
//!   impulse, and never larger than the impulse that brings the slip to zero: exactly the
//!   paper's "friction until rolling, the time to kill slip clipped to the step". The
//!   isotropic law limits the slip-vector impulse; the per-axis law each tangential axis.
//!
//! With one contact, one sweep gives the paper's binary and wall operators exactly. With
//! many simultaneous contacts (a dense bed), sweeps repeat until no impulse changes by more
//! than the tolerance (in velocity), or `solver_iterations` is reached ([`sweeps`]).
//! Impulses are accumulated and clamped (normal >= 0, friction inside the Coulomb cone), so
//! a contact that was pushed too hard in an early sweep gives impulse back later. Impacts
//! are then given back `e` times their compression impulse ([`restitution`]); resting
//! contacts start from last step's impulses ([`warm`]). With `restitution_rounds` above 1,
//! a contact that another collision of the step knocks into touching becomes an impact
//! too, and each further round gives back `e` times what the last round's sweeps pressed
//! into any contact, so chains of collisions within one step bounce instead of ending
//! plastic.
//!
//! **Order and parallelism.** Contacts are grouped by slab (see
//! [`crate::geometry::Slabs`]); even slabs are swept in parallel, then odd slabs, then the
//! contacts with the inertial lid (one shared body) in sequence ([`bodies`] states the rule
//! that makes this race-free and where it is checked). On more than one thread the whole
//! solve is one parallel region whose threads share out the slabs of each parity by index
//! and meet at a barrier between passes ([`passes`]). The order never depends on the
//! thread count, so results are bit-identical for any number of threads.
//!
//! **Overlap.** Remaining overlaps (from multi-contact sweeps that did not fully converge)
//! are removed by moving positions only ([`projection`]), so the correction does no work
//! and the energy ledger stays exact. What the contacts did is summed in [`record`].

mod bodies;
mod constraints;
mod passes;
mod projection;
mod record;
mod restitution;
mod sweeps;
mod warm;

pub use projection::OverlapStats;
pub use record::{Residual, Residuals, StepRecord};

use std::time::Instant;

use glam::DVec3;
use rayon::prelude::*;

use crate::geometry::{CellGeometry, DetectInput, NeighbourList};
use crate::scene::FrictionLaw;

use super::{Lid, Material};
use bodies::BodyPtr;
use constraints::{Kernel, SlabContacts, WallContact};
use passes::Passes;
use sweeps::Epochs;
use warm::Warm;

/// Solver settings for one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolverSettings {
    pub step_s: f64,
    pub restitution_bead: f64,
    pub restitution_wall: f64,
    /// Friction coefficients; `None` means the effect is absent (no friction work at all).
    pub friction_bead: Option<f64>,
    pub friction_wall: Option<f64>,
    pub friction_law: FrictionLaw,
    /// Walton's beta0: a rebounding contact's friction drives its slip to -beta0 times the
    /// slip before the solve (0: stops the slip, the paper's operator).
    pub tangential_restitution: f64,
    /// Approach speed below which a contact rests (the scene's fraction of its speed scale).
    pub bounce_threshold_m_s: f64,
    pub iterations: u32,
    /// Sweeps stop once no contact's relative velocity changed by more than this.
    pub tolerance_m_s: f64,
    /// Pairs closer than this (beyond what they close in one step) become contacts.
    pub margin_m: f64,
    /// Overlap left uncorrected by the projection.
    pub slop_m: f64,
    /// Fraction of last step's impulse a persisting resting contact starts from.
    pub warm_start: f64,
    /// Restitution rounds per step (`contact.restitution_rounds`).
    pub restitution_rounds: u32,
}

impl SolverSettings {
    /// Spin is integrated only when some friction acts.
    pub fn spin(&self) -> bool {
        self.friction_bead.is_some() || self.friction_wall.is_some()
    }
}

/// Below this many contacts a pass runs in the calling thread (same numbers, less
/// overhead than waking the pool).
const PARALLEL_MIN_CONTACTS: usize = 2000;

/// The contact constraints of the current step and their solver.
#[derive(Debug, Default)]
pub struct ContactSolver {
    slabs: Vec<SlabContacts>,
    lid: Vec<WallContact>,
    /// Beads the contacts were detected for: the solve and the projection must be given
    /// exactly these (their indices are dereferenced unchecked).
    beads: usize,
    /// Active-set bookkeeping: a contact is revisited only while one of its bodies
    /// changed in the previous sweep or earlier in this one.
    stamps: Vec<u64>,
    /// Per slab: the last sweep that changed a bead of its range.
    slab_stamps: Vec<u64>,
    epochs: Epochs,
    /// Per bead and wall: warm-start impulses of resting wall contacts.
    warm_walls: Vec<[Warm; 4]>,
    warm_walls_written: Vec<(u32, crate::geometry::Wall)>,
    /// The neighbour-list build the warm-start data belongs to (beads are re-sorted and
    /// pairs re-listed at a rebuild, which resets it).
    warm_build: u64,
    /// Team or calling thread, by measured cost (same numbers either way).
    chooser: passes::Chooser,
}

impl ContactSolver {
    /// Finds this step's contacts and sets their targets.
    pub fn detect(&mut self, input: &DetectInput, settings: &SolverSettings, lid: Option<&Lid>) {
        let neighbours: &NeighbourList = input.neighbours;
        let slabs = &neighbours.slabs;
        self.slabs.resize_with(slabs.count, SlabContacts::default);
        self.beads = input.position.len();
        if self.warm_build != neighbours.rebuilds || self.warm_walls.len() != self.beads {
            self.warm_build = neighbours.rebuilds;
            self.warm_walls.clear();
            self.warm_walls.resize(self.beads, [Warm::default(); 4]);
            self.warm_walls_written.clear();
            for (slab, pairs) in self.slabs.iter_mut().zip(&neighbours.pairs) {
                slab.warm.clear();
                slab.warm.resize(pairs.len(), Warm::default());
                slab.warm_written.clear();
            }
        }
        let inertial_lid = lid.is_some_and(Lid::is_inertial);
        let parallel = self.parallel();
        let warm_walls = &self.warm_walls;
        let one = |(s, out): (usize, &mut SlabContacts)| {
            out.detect(input, s, settings, inertial_lid, warm_walls)
        };
        if parallel {
            self.slabs.par_iter_mut().enumerate().for_each(one);
        } else {
            self.slabs.iter_mut().enumerate().for_each(one);
        }
        self.lid.clear();
        for out in &self.slabs {
            self.lid.extend_from_slice(&out.lid);
        }
    }

    /// Solves the step's contacts in two phases (Poisson's restitution hypothesis):
    /// compression sweeps bring every impact to rest, then each impact is given back
    /// `e` times its compression impulse and held at least there while further sweeps
    /// stop any contact from approaching. For one contact this is exactly the paper's
    /// operator; for simultaneous contacts it does not create energy, as restitution
    /// targets on the velocities can. Returns (sweeps, converged).
    ///
    /// With more than one thread in the current pool and enough contacts, the whole solve
    /// runs as one parallel region ([`passes::Team`]), unless the calling thread has
    /// lately been cheaper ([`passes::Chooser`]: on a machine busier than its cores);
    /// otherwise on the calling thread.
    pub fn solve(
        &mut self,
        material: &Material,
        settings: &SolverSettings,
        velocity: &mut [DVec3],
        spin: &mut [DVec3],
        lid: &mut Option<Lid>,
    ) -> (u32, bool) {
        let kernel = Kernel::new(material, settings);
        self.stamps.resize(velocity.len(), 0);
        self.slab_stamps.resize(self.slabs.len().max(1), 0);
        let bodies = BodyPtr::for_solve(
            velocity,
            spin,
            &mut self.stamps,
            &mut self.slab_stamps,
            self.beads,
        );
        let spin_on = settings.spin();
        let threads = rayon::current_num_threads();
        let may_team = threads > 1 && self.parallel();
        let way = if may_team {
            self.chooser.next()
        } else {
            passes::Way::Serial
        };
        let started = Instant::now();
        let (result, epochs) = if way == passes::Way::Team {
            let team = passes::Team::new(threads, &mut self.slabs, &mut self.lid, lid);
            let start = self.epochs;
            let mut by_member = rayon::broadcast(|ctx| {
                let mut epochs = start;
                let mut member = team.member(ctx.index());
                let result =
                    solve_phases(&mut member, &mut epochs, &kernel, settings, bodies, spin_on);
                (result, epochs)
            });
            // Every member took the same decisions; member 0 ran the lid's contacts, so
            // its lid stamp is the one to keep.
            debug_assert!(by_member.iter().all(|m| m.0 == by_member[0].0));
            by_member.swap_remove(0)
        } else {
            let mut passes = passes::Serial {
                slabs: &mut self.slabs,
                lid_contacts: &mut self.lid,
                lid,
            };
            let mut epochs = self.epochs;
            let result = solve_phases(&mut passes, &mut epochs, &kernel, settings, bodies, spin_on);
            (result, epochs)
        };
        if may_team {
            let seconds = started.elapsed().as_secs_f64();
            self.chooser.took(way, self.contact_count(), seconds);
        }
        self.epochs = epochs;
        self.remember();
        result
    }

    /// Sums what the solved contacts did (impulses, work, dissipation), slab by slab in a
    /// fixed order, and if `residuals` how far their conditions are from holding (a few
    /// square roots per contact: about three times the rest of this pass, so the caller
    /// measures them on some steps only); `lid`: as the solve left it.
    pub fn record(
        &self,
        material: &Material,
        settings: &SolverSettings,
        velocity: &[DVec3],
        spin: &[DVec3],
        lid: Option<&Lid>,
        residuals: bool,
    ) -> StepRecord {
        let k = Kernel::new(material, settings);
        let one = |slab: &SlabContacts| record::record_slab(slab, &k, velocity, spin, residuals);
        let per_slab: Vec<StepRecord> = if self.parallel() {
            self.slabs.par_iter().map(one).collect()
        } else {
            self.slabs.iter().map(one).collect()
        };
        let mut total = StepRecord::default();
        for r in &per_slab {
            total.add(r);
        }
        let w_end = DVec3::new(0.0, lid.map_or(0.0, |l| l.velocity_m_s), 0.0);
        let mass_n_lid = 1.0 / (k.inv_mass + 1.0 / lid.map_or(f64::INFINITY, Lid::mass_kg));
        let mut lid_residuals = Residuals::default();
        for c in &self.lid {
            let (v, s, t, r) = (velocity, spin, &mut total, &mut lid_residuals);
            if residuals {
                record::record_wall::<true>(c, w_end, &k, mass_n_lid, v, s, t, r);
            } else {
                record::record_wall::<false>(c, w_end, &k, mass_n_lid, v, s, t, r);
            }
        }
        if residuals {
            let mut r = total.residual.unwrap_or_default();
            r.add(&lid_residuals);
            total.residual = Some(r);
        }
        total
    }

    /// Removes overlaps beyond the slop by moving positions (after the drift).
    pub fn project(
        &self,
        geometry: &CellGeometry,
        material: &Material,
        settings: &SolverSettings,
        position: &mut [DVec3],
        lid: &mut Option<Lid>,
    ) -> OverlapStats {
        let bodies = BodyPtr::for_projection(position, self.beads);
        let lid_height = lid.as_ref().map_or(f64::INFINITY, |l| l.height_m);
        let count = self.slabs.len();
        bodies::check_parity_rule(count);
        let parallel = self.parallel();
        let mut stats = OverlapStats::default();
        for parity in 0..2usize.min(count) {
            let one = |slab: &SlabContacts| {
                projection::project_slab(slab, geometry, material, settings, bodies, lid_height)
            };
            let per_slab: Vec<OverlapStats> = if parallel {
                self.slabs
                    .par_iter()
                    .enumerate()
                    .filter(|(s, _)| s % 2 == parity)
                    .map(|(_, slab)| one(slab))
                    .collect()
            } else {
                self.slabs
                    .iter()
                    .enumerate()
                    .filter(|(s, _)| s % 2 == parity)
                    .map(|(_, slab)| one(slab))
                    .collect()
            };
            for s in &per_slab {
                stats.add(s);
            }
        }
        if let Some(lid) = lid.as_mut().filter(|l| l.is_inertial()) {
            stats.add(&projection::project_lid(
                &self.lid, material, settings, bodies, lid,
            ));
        }
        stats
    }

    /// Whether a pass over last step's (or this step's) contacts is worth the pool.
    fn parallel(&self) -> bool {
        self.contact_count() >= PARALLEL_MIN_CONTACTS
    }

    pub fn contact_count(&self) -> usize {
        self.lid.len()
            + self
                .slabs
                .iter()
                .map(|s| s.pairs.len() + s.walls.len())
                .sum::<usize>()
    }
}

/// The phases of one solve (warm start, compression, restitution) as passes over the
/// slabs; the same sequence on the calling thread or on every member of a team.
fn solve_phases(
    passes: &mut impl Passes,
    epochs: &mut Epochs,
    kernel: &Kernel,
    settings: &SolverSettings,
    bodies: BodyPtr,
    spin_on: bool,
) -> (u32, bool) {
    if settings.warm_start > 0.0 {
        passes.by_parity(
            |slab| warm::warm_slab(slab, kernel, bodies, spin_on),
            |contacts, lid| warm::warm_lid(contacts, kernel, bodies, lid, spin_on),
        );
    }
    let (mut sweeps_done, mut ok) =
        sweeps::sweeps(passes, epochs, kernel, settings, bodies, spin_on, true);
    for round in 0..settings.restitution_rounds {
        let epoch = epochs.epoch;
        let lid_stamp = &mut epochs.lid_stamp;
        let rebound = passes.by_parity(
            |slab| restitution::restitute_slab(slab, kernel, bodies, epoch, round),
            |contacts, lid| {
                restitution::restitute_lid(contacts, kernel, bodies, lid, epoch, lid_stamp, round)
            },
        );
        if rebound.1 == 0.0 {
            break;
        }
        // Only contacts near a rebound need more sweeps.
        let (more, converged) =
            sweeps::sweeps(passes, epochs, kernel, settings, bodies, spin_on, false);
        sweeps_done += more;
        ok &= converged;
    }
    (sweeps_done, ok)
}

/// Small fixtures for the solver's unit tests.
#[cfg(test)]
mod testing {
    use glam::DVec3;

    use super::bodies::BodyPtr;
    use super::constraints::{PairContact, WallContact};
    use super::SolverSettings;
    use crate::dynamics::Material;
    use crate::geometry::Wall;
    use crate::scene::FrictionLaw;

    /// A 1 mm glass bead.
    pub fn material() -> Material {
        let radius_m: f64 = 0.5e-3;
        let mass_kg = 2550.0 * 4.0 / 3.0 * std::f64::consts::PI * radius_m.powi(3);
        Material {
            radius_m,
            mass_kg,
            inertia_kg_m2: 0.4 * mass_kg * radius_m * radius_m,
        }
    }

    /// The scene defaults at a 1 m/s speed scale and a 1 us step.
    pub fn settings() -> SolverSettings {
        SolverSettings {
            step_s: 1e-6,
            restitution_bead: 0.9,
            restitution_wall: 0.8,
            friction_bead: Some(0.5),
            friction_wall: Some(0.5),
            friction_law: FrictionLaw::Isotropic,
            tangential_restitution: 0.0,
            bounce_threshold_m_s: 5e-4,
            iterations: 8,
            tolerance_m_s: 5e-5,
            margin_m: 1e-6,
            slop_m: 1e-7,
            warm_start: 1.0,
            restitution_rounds: 1,
        }
    }

    /// Bead state owned by a test, lent to the passes as a [`BodyPtr`].
    pub struct Bodies {
        pub velocity: Vec<DVec3>,
        pub spin: Vec<DVec3>,
        pub position: Vec<DVec3>,
        pub stamp: Vec<u64>,
        /// One slab (the unit tests' slabs are slab 0 of one).
        pub slab_stamp: Vec<u64>,
    }

    impl Bodies {
        pub fn at_rest(n: usize) -> Bodies {
            Bodies {
                velocity: vec![DVec3::ZERO; n],
                spin: vec![DVec3::ZERO; n],
                position: vec![DVec3::ZERO; n],
                stamp: vec![0; n],
                slab_stamp: vec![0; 1],
            }
        }

        pub fn ptr(&mut self) -> BodyPtr {
            let n = self.velocity.len();
            let mut p = BodyPtr::for_solve(
                &mut self.velocity,
                &mut self.spin,
                &mut self.stamp,
                &mut self.slab_stamp,
                n,
            );
            p.position = self.position.as_mut_ptr();
            p
        }
    }

    /// A resting pair contact, no impulse yet.
    pub fn pair(i: u32, j: u32, n: DVec3) -> PairContact {
        PairContact {
            i,
            j,
            pair: 0,
            n,
            distance_m: 1e-3,
            target_m_s: 0.0,
            lambda: 0.0,
            lambda_min: 0.0,
            friction: DVec3::ZERO,
            u0: DVec3::ZERO,
            restitution: 0.9,
            impact: false,
            resting: false,
        }
    }

    /// A resting contact with a wall at rest, no impulse yet.
    pub fn wall(bead: u32, wall: Wall) -> WallContact {
        WallContact {
            bead,
            slab: 0,
            wall,
            w: DVec3::ZERO,
            target_m_s: 0.0,
            lambda: 0.0,
            lambda_min: 0.0,
            friction: DVec3::ZERO,
            u0: DVec3::ZERO,
            restitution: 0.8,
            impact: false,
            resting: false,
        }
    }
}

#[cfg(test)]
mod tests {
    use glam::DVec3;

    use super::testing::{material, pair, settings, Bodies};
    use super::*;

    /// Bead 0 strikes bead 1 (touching) at 1 m/s along x; bead 2 rests 0.7 um beyond bead 1,
    /// so that bead 1 reaches it only after its rebound, within the same 1 us step.
    /// Frictionless, e = 1; returns the velocities after the solve.
    fn chain(rounds: u32) -> Vec<DVec3> {
        let m = material();
        let mut s = settings();
        s.friction_bead = None;
        s.friction_wall = None;
        s.restitution_rounds = rounds;
        let k = Kernel::new(&m, &s);
        let mut bodies = Bodies::at_rest(3);
        bodies.velocity[0] = DVec3::X;
        let mut slab = SlabContacts::default();
        let mut strike = pair(0, 1, DVec3::X);
        strike.impact = true;
        strike.restitution = 1.0;
        let mut beyond = pair(1, 2, DVec3::X);
        beyond.target_m_s = -0.7e-6 / s.step_s;
        beyond.restitution = 1.0;
        slab.push_pair(strike);
        slab.push_pair(beyond);
        let mut slabs = [slab];
        let mut no_lid = None;
        let mut passes = passes::Serial {
            slabs: &mut slabs,
            lid_contacts: &mut [],
            lid: &mut no_lid,
        };
        let mut epochs = Epochs::default();
        solve_phases(&mut passes, &mut epochs, &k, &s, bodies.ptr(), false);
        bodies.velocity
    }

    fn kinetic(v: &[DVec3]) -> f64 {
        v.iter().map(|v| v.length_squared()).sum()
    }

    #[test]
    fn a_chain_of_elastic_impacts_within_a_step_bounces_with_more_than_one_round() {
        // One round: bead 1 may close its 0.7 um gap (0.7 m/s) and stops there, so its
        // second collision is plastic: a quarter of the energy is lost at e = 1.
        let one = chain(1);
        assert!((one[0].x - 0.0).abs() < 1e-12);
        assert!((one[1].x - 0.85).abs() < 1e-12 && (one[2].x - 0.15).abs() < 1e-12);
        assert!(kinetic(&one) < 0.75);
        // Two rounds: the knocked contact is an impact and rebounds; the momentum passes
        // down the chain as in two collisions in sequence, and the energy is kept.
        let two = chain(2);
        assert!(
            two[0].length() < 1e-12 && two[1].length() < 1e-12,
            "{two:?}"
        );
        assert!((two[2].x - 1.0).abs() < 1e-12, "{two:?}");
        assert!((kinetic(&two) - 1.0).abs() < 1e-12);
        for v in [&one, &two] {
            let momentum: DVec3 = v.iter().sum();
            assert!((momentum - DVec3::X).length() < 1e-12);
        }
    }
}
