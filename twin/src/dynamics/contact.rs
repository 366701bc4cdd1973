//! The contact solver: the paper's collision operators as velocity constraints, solved by
//! accumulated-impulse Gauss-Seidel sweeps.
//!
//! **Scheme.** Each step, every candidate pair (and bead-wall pair) within reach of contact
//! becomes a constraint on the normal component of the relative velocity of the contact
//! points, `u_n`, and on the slip `u_t`:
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
//! than the tolerance (in velocity), or `solver_iterations` is reached. Impulses
//! are accumulated and clamped (normal >= 0, friction inside the Coulomb cone), so a
//! contact that was pushed too hard in an early sweep gives impulse back later.
//!
//! **Order and parallelism.** Contacts are grouped by slab (see
//! [`crate::geometry::Slabs`]); even slabs are swept in parallel, then odd slabs, then the
//! contacts with the inertial lid (one shared body) in sequence. The order never depends on
//! the thread count, so results are bit-identical for any number of threads.
//!
//! **Overlap.** Remaining overlaps (from multi-contact sweeps that did not fully converge)
//! are removed by moving positions only (projection), so the correction does no work and
//! the energy ledger stays exact.

use glam::DVec3;
use rayon::prelude::*;

use crate::geometry::{CellGeometry, NeighbourList};
use crate::scene::FrictionLaw;

use super::{Lid, Material};

/// The four walls of the cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Wall {
    Floor = 0,
    Lid = 1,
    Inner = 2,
    Outer = 3,
}

impl Wall {
    /// Unit normal from the bead into the wall.
    #[inline(always)]
    fn normal(self) -> DVec3 {
        match self {
            Wall::Floor => DVec3::NEG_Y,
            Wall::Lid => DVec3::Y,
            Wall::Inner => DVec3::NEG_Z,
            Wall::Outer => DVec3::Z,
        }
    }

    /// Tangential axes of the paper's per-axis friction law.
    #[inline(always)]
    fn tangents(self) -> (DVec3, DVec3) {
        match self {
            Wall::Floor | Wall::Lid => (DVec3::X, DVec3::Z),
            Wall::Inner | Wall::Outer => (DVec3::X, DVec3::Y),
        }
    }
}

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
}

impl SolverSettings {
    /// Spin is integrated only when some friction acts.
    pub fn spin(&self) -> bool {
        self.friction_bead.is_some() || self.friction_wall.is_some()
    }
}

/// Velocities of the walls during a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WallMotion {
    pub floor_speed_m_s: f64,
    /// `Some((inner radius, mean radius))`: floor speed grows linearly with radius.
    pub radial_gradient: Option<(f64, f64)>,
    pub inner_speed_m_s: f64,
    pub outer_speed_m_s: f64,
    pub side_walls: bool,
}

impl WallMotion {
    #[inline(always)]
    fn velocity(&self, wall: Wall, z_m: f64, lid_velocity_m_s: f64) -> DVec3 {
        match wall {
            Wall::Floor => {
                let u = match self.radial_gradient {
                    Some((r_inner, r_mean)) => self.floor_speed_m_s * (r_inner + z_m) / r_mean,
                    None => self.floor_speed_m_s,
                };
                DVec3::new(u, 0.0, 0.0)
            }
            Wall::Lid => DVec3::new(0.0, lid_velocity_m_s, 0.0),
            Wall::Inner => DVec3::new(self.inner_speed_m_s, 0.0, 0.0),
            Wall::Outer => DVec3::new(self.outer_speed_m_s, 0.0, 0.0),
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct PairContact {
    i: u32,
    j: u32,
    /// Index in the slab's neighbour pair list (for warm starting).
    pair: u32,
    /// Unit normal from i to j.
    n: DVec3,
    /// Centre distance (for the virial).
    distance_m: f64,
    /// Required separating normal speed.
    target_m_s: f64,
    lambda: f64,
    /// Lower bound of `lambda` (the restitution phase holds impacts at (1 + e) times
    /// their compression impulse).
    lambda_min: f64,
    /// Accumulated friction impulse on j (on i: the opposite).
    friction: DVec3,
    /// Relative contact velocity before the solve.
    u0: DVec3,
    /// Restitution, applied to impacts and to contacts compressed as hard as an impact.
    restitution: f64,
    impact: bool,
    /// A resting contact carried over from the last step (warm-started): it never
    /// rebounds, however hard it is loaded.
    resting: bool,
}

#[derive(Debug, Clone, Copy)]
struct WallContact {
    bead: u32,
    wall: Wall,
    /// Wall velocity (kinematic walls; for the inertial lid, its velocity at the start).
    w: DVec3,
    target_m_s: f64,
    lambda: f64,
    lambda_min: f64,
    /// Accumulated friction impulse on the wall (on the bead: the opposite).
    friction: DVec3,
    u0: DVec3,
    restitution: f64,
    impact: bool,
    resting: bool,
}

/// Impulses a resting contact ended the last step with: its next step starts from them.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Warm {
    lambda: f64,
    friction: DVec3,
}

#[derive(Debug, Clone, Default)]
struct SlabContacts {
    /// Per neighbour pair of the slab: the warm-start impulses.
    warm: Vec<Warm>,
    /// Pairs whose warm entry was written last step (cleared before the next write).
    warm_written: Vec<u32>,
    pairs: Vec<PairContact>,
    walls: Vec<WallContact>,
    /// Contacts with the inertial lid, gathered into one list for the sequential sweep.
    lid: Vec<WallContact>,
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
    /// Sweeps used, and whether the tolerance was met.
    pub sweeps: u32,
    pub converged: bool,
}

impl StepRecord {
    fn add(&mut self, o: &StepRecord) {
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
    fn add(&mut self, o: &OverlapStats) {
        self.max_m = self.max_m.max(o.max_m);
        self.sum_m += o.sum_m;
        self.count += o.count;
        self.contacts += o.contacts;
    }
}

/// Below this many contacts a pass runs in the calling thread (same numbers, less
/// overhead than waking the pool).
const PARALLEL_MIN_CONTACTS: usize = 2000;

/// Raw access to bead velocities for the parallel sweeps.
///
/// Safety: the slab partition guarantees that contacts of two slabs swept at the same time
/// never share a bead (see [`crate::geometry::Slabs`]); the lid's contacts are swept alone.
#[derive(Clone, Copy)]
struct BodyPtr {
    velocity: *mut DVec3,
    spin: *mut DVec3,
    position: *mut DVec3,
    /// Per bead: the last sweep (epoch) in which a contact changed its velocity.
    stamp: *mut u64,
}

unsafe impl Send for BodyPtr {}
unsafe impl Sync for BodyPtr {}

/// Per-step constants of the sweeps.
#[derive(Clone, Copy)]
struct Kernel {
    inv_mass: f64,
    radius: f64,
    /// R / I: spin change per unit tangential impulse and unit arm.
    radius_over_inertia: f64,
    mass_n_pair: f64,
    mass_t_pair: f64,
    mass_n_wall: f64,
    mass_t_wall: f64,
    mu_bead: f64,
    mu_wall: f64,
    per_axis: bool,
    /// Normal impulse equal to an impact at the bounce threshold (pair, wall).
    rebound_pair: f64,
    rebound_wall: f64,
}

impl Kernel {
    fn new(m: &Material, s: &SolverSettings) -> Self {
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
            rebound_pair: 0.5 * m.mass_kg * s.bounce_threshold_m_s,
            rebound_wall: m.mass_kg * s.bounce_threshold_m_s,
        }
    }
}

/// Clamps a friction impulse into the Coulomb limit.
#[inline(always)]
fn coulomb(p: DVec3, limit: f64, per_axis: Option<(DVec3, DVec3)>) -> DVec3 {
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

/// Tangential axes of a bead-bead contact for the per-axis law: the flow direction made
/// normal to `n`, and the axis normal to both.
#[inline(always)]
fn pair_tangents(n: DVec3) -> (DVec3, DVec3) {
    let seed = if n.x.abs() < 0.9 { DVec3::X } else { DVec3::Z };
    let t1 = (seed - n * seed.dot(n)).normalize();
    (t1, n.cross(t1))
}

/// The contact constraints of the current step and their solver.
#[derive(Debug, Default)]
pub struct ContactSolver {
    slabs: Vec<SlabContacts>,
    lid: Vec<WallContact>,
    /// Active-set bookkeeping: a contact is revisited only while one of its bodies
    /// changed in the previous sweep or earlier in this one.
    stamps: Vec<u64>,
    lid_stamp: u64,
    epoch: u64,
    /// Per bead and wall: warm-start impulses of resting wall contacts.
    warm_walls: Vec<[Warm; 4]>,
    warm_walls_written: Vec<(u32, Wall)>,
    /// The neighbour-list build the warm-start data belongs to (beads are re-sorted and
    /// pairs re-listed at a rebuild, which resets it).
    warm_build: u64,
}

/// Which contacts a sweep visits.
#[derive(Clone, Copy)]
struct Sweep {
    epoch: u64,
    /// The first sweep of a phase visits every contact.
    all: bool,
    /// An impulse change above this marks its bodies as changed.
    threshold: f64,
}

impl Sweep {
    #[inline(always)]
    fn visits(&self, stamp: u64) -> bool {
        self.all || stamp + 1 >= self.epoch
    }
}

/// Read-only inputs of contact detection.
pub struct DetectInput<'a> {
    pub geometry: &'a CellGeometry,
    pub neighbours: &'a NeighbourList,
    pub material: &'a Material,
    pub settings: &'a SolverSettings,
    pub motion: &'a WallMotion,
    pub lid: Option<&'a Lid>,
    pub position: &'a [DVec3],
    pub velocity: &'a [DVec3],
    pub spin: &'a [DVec3],
    /// Fastest bead speed this step: bounds how far any gap can close in one step.
    pub max_speed_m_s: f64,
}

impl ContactSolver {
    /// Finds this step's contacts and sets their targets.
    pub fn detect(&mut self, input: &DetectInput) {
        let slabs = &input.neighbours.slabs;
        self.slabs.resize_with(slabs.count, SlabContacts::default);
        if self.warm_build != input.neighbours.rebuilds
            || self.warm_walls.len() != input.position.len()
        {
            self.warm_build = input.neighbours.rebuilds;
            self.warm_walls.clear();
            self.warm_walls
                .resize(input.position.len(), [Warm::default(); 4]);
            self.warm_walls_written.clear();
            for (slab, pairs) in self.slabs.iter_mut().zip(&input.neighbours.pairs) {
                slab.warm.clear();
                slab.warm.resize(pairs.len(), Warm::default());
                slab.warm_written.clear();
            }
        }
        let warm_walls = &self.warm_walls;
        if self.parallel() {
            self.slabs
                .par_iter_mut()
                .enumerate()
                .for_each(|(s, out)| detect_slab(input, s, warm_walls, out));
        } else {
            for (s, out) in self.slabs.iter_mut().enumerate() {
                detect_slab(input, s, warm_walls, out);
            }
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
        let bodies = BodyPtr {
            velocity: velocity.as_mut_ptr(),
            spin: spin.as_mut_ptr(),
            position: std::ptr::null_mut(),
            stamp: self.stamps.as_mut_ptr(),
        };
        let spin_on = settings.spin();
        if settings.warm_start > 0.0 {
            let parallel = self.parallel();
            self.by_parity(
                lid,
                parallel,
                |slab| warm_slab(slab, &kernel, bodies, spin_on),
                |contacts, lid| warm_lid(contacts, &kernel, bodies, lid, spin_on),
            );
        }
        let result = self.solve_phases(&kernel, settings, bodies, lid, spin_on);
        self.remember();
        result
    }

    fn solve_phases(
        &mut self,
        kernel: &Kernel,
        settings: &SolverSettings,
        bodies: BodyPtr,
        lid: &mut Option<Lid>,
        spin_on: bool,
    ) -> (u32, bool) {
        let kernel = *kernel;
        let (compression, ok) = self.sweeps(&kernel, settings, bodies, lid, spin_on, true);
        let parallel = self.parallel();
        let epoch = self.epoch;
        let mut lid_stamp = self.lid_stamp;
        let rebound = self.by_parity(
            lid,
            parallel,
            |slab| restitute_slab(slab, &kernel, bodies, epoch),
            |contacts, lid| restitute_lid(contacts, &kernel, bodies, lid, epoch, &mut lid_stamp),
        );
        self.lid_stamp = lid_stamp;
        if rebound.1 == 0.0 {
            return (compression, ok);
        }
        // Only contacts near a rebound need more sweeps.
        let (restitution, ok2) = self.sweeps(&kernel, settings, bodies, lid, spin_on, false);
        (compression + restitution, ok && ok2)
    }

    /// Keeps the final impulses of this step's resting contacts for the next step.
    fn remember(&mut self) {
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

    /// Gauss-Seidel sweeps until no impulse changes by more than the tolerance (a
    /// velocity) times a bead's mass, or out of sweeps.
    fn sweeps(
        &mut self,
        kernel: &Kernel,
        settings: &SolverSettings,
        bodies: BodyPtr,
        lid: &mut Option<Lid>,
        spin_on: bool,
        visit_all_first: bool,
    ) -> (u32, bool) {
        let threshold = settings.tolerance_m_s * kernel.mass_n_wall;
        let mut visits = self.contact_count() as f64;
        for sweep in 1..=settings.iterations {
            self.epoch += 1;
            let pass = Sweep {
                epoch: self.epoch,
                all: sweep == 1 && visit_all_first,
                threshold,
            };
            let mut lid_stamp = self.lid_stamp;
            let (change, visited) = self.by_parity(
                lid,
                visits >= PARALLEL_MIN_CONTACTS as f64,
                |slab| {
                    if spin_on {
                        sweep_slab::<true>(slab, kernel, bodies, pass)
                    } else {
                        sweep_slab::<false>(slab, kernel, bodies, pass)
                    }
                },
                |contacts, lid| {
                    sweep_lid(contacts, kernel, bodies, lid, spin_on, pass, &mut lid_stamp)
                },
            );
            self.lid_stamp = lid_stamp;
            visits = visited;
            if change <= threshold {
                return (sweep, true);
            }
        }
        (settings.iterations, false)
    }

    /// Runs `per_slab` on the even slabs in parallel, then on the odd slabs, then
    /// `on_lid` on the inertial lid's contacts; returns the largest (change, impulse).
    /// Each call returns (largest impulse change, contacts it acted on). Slabs of one
    /// parity share no bead, so running them in parallel or one after the other gives the
    /// same numbers; small amounts of work run in the calling thread, where waking the
    /// pool would cost more than it saves.
    fn by_parity(
        &mut self,
        lid: &mut Option<Lid>,
        parallel: bool,
        per_slab: impl Fn(&mut SlabContacts) -> (f64, f64) + Sync,
        on_lid: impl FnOnce(&mut [WallContact], &mut Lid) -> (f64, f64),
    ) -> (f64, f64) {
        let join = |a: (f64, f64), b: (f64, f64)| (a.0.max(b.0), a.1 + b.1);
        let mut total = (0.0, 0.0);
        for parity in 0..2usize.min(self.slabs.len()) {
            let part = if parallel {
                self.slabs
                    .par_iter_mut()
                    .enumerate()
                    .filter(|(s, _)| s % 2 == parity)
                    .map(|(_, slab)| per_slab(slab))
                    .reduce(|| (0.0, 0.0), join)
            } else {
                self.slabs
                    .iter_mut()
                    .enumerate()
                    .filter(|(s, _)| s % 2 == parity)
                    .map(|(_, slab)| per_slab(slab))
                    .fold((0.0, 0.0), join)
            };
            total = join(total, part);
        }
        if let Some(lid) = lid.as_mut().filter(|l| l.is_inertial()) {
            total = join(total, on_lid(&mut self.lid, lid));
        }
        total
    }

    /// Sums what the solved contacts did (impulses, work, dissipation), slab by slab in a
    /// fixed order.
    pub fn record(
        &self,
        material: &Material,
        velocity: &[DVec3],
        spin: &[DVec3],
        lid_velocity_end_m_s: f64,
    ) -> StepRecord {
        let radius = material.radius_m;
        let one = |slab: &SlabContacts| {
            let mut r = StepRecord::default();
            for c in &slab.pairs {
                record_pair(c, radius, velocity, spin, &mut r);
            }
            for c in &slab.walls {
                record_wall(c, c.w, radius, velocity, spin, &mut r);
            }
            r
        };
        let per_slab: Vec<StepRecord> = if self.parallel() {
            self.slabs.par_iter().map(one).collect()
        } else {
            self.slabs.iter().map(one).collect()
        };
        let mut total = StepRecord::default();
        for r in &per_slab {
            total.add(r);
        }
        for c in &self.lid {
            let w_end = DVec3::new(0.0, lid_velocity_end_m_s, 0.0);
            record_wall(c, w_end, radius, velocity, spin, &mut total);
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
        let bodies = BodyPtr {
            velocity: std::ptr::null_mut(),
            spin: std::ptr::null_mut(),
            position: position.as_mut_ptr(),
            stamp: std::ptr::null_mut(),
        };
        let lid_height = lid.as_ref().map_or(f64::INFINITY, |l| l.height_m);
        let count = self.slabs.len();
        let parallel = self.parallel();
        let mut stats = OverlapStats::default();
        for parity in 0..2usize.min(count) {
            let one = |slab: &SlabContacts| {
                project_slab(slab, geometry, material, settings, bodies, lid_height)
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
            stats.add(&project_lid(&self.lid, material, settings, bodies, lid));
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

#[inline(always)]
fn pair_velocity(vi: DVec3, vj: DVec3, wi: DVec3, wj: DVec3, n: DVec3, radius: f64) -> DVec3 {
    vj - vi - (wi + wj).cross(n) * radius
}

#[inline(always)]
fn wall_velocity(w: DVec3, v: DVec3, spin: DVec3, n: DVec3, radius: f64) -> DVec3 {
    w - v - spin.cross(n) * radius
}

/// Compression-phase target and restitution of a contact, from its approach speed and gap.
/// An impact must stop approaching (and will be given back e times its compression
/// impulse); any other contact may close at most its gap within the step.
#[inline(always)]
fn target(gap_m: f64, vn: f64, s: &SolverSettings) -> (f64, bool) {
    let closing = -vn;
    if closing > s.bounce_threshold_m_s && gap_m <= closing * s.step_s {
        (0.0, true)
    } else {
        (-gap_m.max(0.0) / s.step_s, false)
    }
}

/// Last step's impulses scaled for a new start: friction turned into the current
/// tangent plane and kept inside the Coulomb limit.
#[inline(always)]
fn rewarm(w: Warm, n: DVec3, factor: f64, mu: Option<f64>) -> Warm {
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

fn detect_slab(input: &DetectInput, s: usize, warm_walls: &[[Warm; 4]], out: &mut SlabContacts) {
    let set = input.settings;
    let radius = input.material.radius_m;
    let diameter = 2.0 * radius;
    let spin_on = set.spin();
    out.pairs.clear();
    out.walls.clear();
    out.lid.clear();
    let inertial_lid = input.lid.is_some_and(Lid::is_inertial);
    // No gap wider than this can close within the step (the normal closing speed of a
    // pair is at most twice the fastest bead's speed), so farther pairs are skipped
    // before any square root.
    let lid_speed = input.lid.map_or(0.0, |l| l.velocity_m_s.abs());
    let reach = (2.0 * input.max_speed_m_s + lid_speed) * set.step_s + set.margin_m;
    let reach2 = (diameter + reach).powi(2);
    for (pair, &(i, j)) in input.neighbours.pairs[s].iter().enumerate() {
        let (iu, ju) = (i as usize, j as usize);
        let d = input
            .geometry
            .separation(input.position[iu], input.position[ju]);
        let d2 = d.length_squared();
        if d2 >= reach2 {
            continue;
        }
        let distance = d2.sqrt();
        let gap = distance - diameter;
        let n = d / distance;
        let u0 = if spin_on {
            pair_velocity(
                input.velocity[iu],
                input.velocity[ju],
                input.spin[iu],
                input.spin[ju],
                n,
                radius,
            )
        } else {
            input.velocity[ju] - input.velocity[iu]
        };
        let vn = u0.dot(n);
        if gap >= (-vn).max(0.0) * set.step_s + set.margin_m {
            continue;
        }
        let (target_m_s, impact) = target(gap, vn, set);
        let warm = if impact {
            Warm::default()
        } else {
            rewarm(out.warm[pair], n, set.warm_start, set.friction_bead)
        };
        out.pairs.push(PairContact {
            i,
            j,
            pair: pair as u32,
            n,
            distance_m: distance,
            target_m_s,
            lambda: warm.lambda,
            lambda_min: 0.0,
            friction: warm.friction,
            u0,
            restitution: set.restitution_bead,
            impact,
            resting: warm.lambda > 0.0,
        });
    }
    if input.geometry.periodic_y && input.geometry.periodic_z {
        return;
    }
    let lid_height = input.lid.map(|l| l.height_m);
    let lid_velocity = input.lid.map_or(0.0, |l| l.velocity_m_s);
    let motion = input.motion;
    for b in input.neighbours.slabs.beads(s) {
        let p = input.position[b];
        let mut consider = |wall: Wall, gap: f64| {
            if gap >= reach {
                return;
            }
            let n = wall.normal();
            let w = motion.velocity(wall, p.z, lid_velocity);
            let u0 = if spin_on {
                wall_velocity(w, input.velocity[b], input.spin[b], n, radius)
            } else {
                w - input.velocity[b]
            };
            let vn = u0.dot(n);
            if gap >= (-vn).max(0.0) * set.step_s + set.margin_m {
                return;
            }
            let (target_m_s, impact) = target(gap, vn, set);
            let list = if inertial_lid && wall == Wall::Lid {
                &mut out.lid
            } else {
                &mut out.walls
            };
            let warm = if impact {
                Warm::default()
            } else {
                rewarm(
                    warm_walls[b][wall as usize],
                    n,
                    set.warm_start,
                    set.friction_wall,
                )
            };
            list.push(WallContact {
                bead: b as u32,
                wall,
                w,
                target_m_s,
                lambda: warm.lambda,
                lambda_min: 0.0,
                friction: warm.friction,
                u0,
                restitution: set.restitution_wall,
                impact,
                resting: warm.lambda > 0.0,
            });
        };
        if !input.geometry.periodic_y {
            consider(Wall::Floor, p.y - radius);
            if let Some(h) = lid_height {
                consider(Wall::Lid, h - p.y - radius);
            }
        }
        if motion.side_walls {
            consider(Wall::Inner, p.z - radius);
            consider(Wall::Outer, input.geometry.width_m - p.z - radius);
        }
    }
}

/// One sweep over a slab's contacts; returns (largest impulse change, contacts visited).
fn sweep_slab<const SPIN: bool>(
    slab: &mut SlabContacts,
    k: &Kernel,
    bodies: BodyPtr,
    pass: Sweep,
) -> (f64, f64) {
    let mut change = 0.0f64;
    let mut visits = 0.0f64;
    for c in &mut slab.pairs {
        // SAFETY: see `BodyPtr`; i != j and no other thread touches these beads now.
        let (si, sj) = unsafe {
            (
                &mut *bodies.stamp.add(c.i as usize),
                &mut *bodies.stamp.add(c.j as usize),
            )
        };
        if !pass.visits((*si).max(*sj)) {
            continue;
        }
        let (vi, vj, wi, wj) = unsafe {
            (
                &mut *bodies.velocity.add(c.i as usize),
                &mut *bodies.velocity.add(c.j as usize),
                &mut *bodies.spin.add(c.i as usize),
                &mut *bodies.spin.add(c.j as usize),
            )
        };
        let n = c.n;
        let u = if SPIN {
            pair_velocity(*vi, *vj, *wi, *wj, n, k.radius)
        } else {
            *vj - *vi
        };
        let un = u.dot(n);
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
            let slip = u - n * un;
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
        }
        change = change.max(step_change);
        visits += 1.0;
    }
    for c in &mut slab.walls {
        let stamp = unsafe { &mut *bodies.stamp.add(c.bead as usize) };
        if !pass.visits(*stamp) {
            continue;
        }
        let (v, w) = unsafe {
            (
                &mut *bodies.velocity.add(c.bead as usize),
                &mut *bodies.spin.add(c.bead as usize),
            )
        };
        let (dc, _) = sweep_wall::<SPIN>(c, k, v, w, c.w, k.mass_n_wall);
        if dc > pass.threshold {
            *stamp = pass.epoch;
        }
        change = change.max(dc);
        visits += 1.0;
    }
    (change, visits)
}

/// One Gauss-Seidel update of a bead-wall contact; returns (|impulse change|, lambda) and
/// the normal impulse change through `c`.
#[inline(always)]
fn sweep_wall<const SPIN: bool>(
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
    let new_lambda = (c.lambda + mass_n * (c.target_m_s - un)).max(c.lambda_min);
    let dl = new_lambda - c.lambda;
    c.lambda = new_lambda;
    *v -= n * (dl * k.inv_mass);
    let mut change = dl.abs();
    if SPIN && k.mu_wall > 0.0 {
        let slip = u - n * un; // unchanged by the normal impulse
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

fn sweep_lid(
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
        let stamp = unsafe { &mut *bodies.stamp.add(c.bead as usize) };
        if !pass.visits((*stamp).max(*lid_stamp)) {
            continue;
        }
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
        }
        change = change.max(dc);
        visits += 1.0;
    }
    (change, visits)
}

/// Applies the warm-start impulses of a slab's contacts to their beads.
fn warm_slab(slab: &mut SlabContacts, k: &Kernel, bodies: BodyPtr, spin_on: bool) -> (f64, f64) {
    for c in slab.pairs.iter().filter(|c| c.lambda > 0.0) {
        // SAFETY: see `BodyPtr`.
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
    let v = unsafe { &mut *bodies.velocity.add(c.bead as usize) };
    *v -= (n * c.lambda + c.friction) * k.inv_mass;
    if spin_on {
        let w = unsafe { &mut *bodies.spin.add(c.bead as usize) };
        *w += n.cross(c.friction) * (-k.radius_over_inertia);
    }
}

fn warm_lid(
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

/// Gives every impact of a slab back `e` times its compression impulse, and holds it
/// there; returns (0, rebounds). A contact that was not approaching at the
/// start but was compressed as hard as an impact (a bead knocked into its neighbour by a
/// third one within the step) rebounds too; gently loaded resting contacts do not.
fn restitute_slab(slab: &mut SlabContacts, k: &Kernel, bodies: BodyPtr, epoch: u64) -> (f64, f64) {
    let mut rebounds = 0.0f64;
    let pair_rebounds = |c: &&mut PairContact| {
        c.lambda > 0.0 && (c.impact || (!c.resting && c.lambda > k.rebound_pair))
    };
    let wall_rebounds = |c: &&mut WallContact| {
        c.lambda > 0.0 && (c.impact || (!c.resting && c.lambda > k.rebound_wall))
    };
    for c in slab.pairs.iter_mut().filter(pair_rebounds) {
        let dl = c.restitution * c.lambda;
        c.lambda += dl;
        c.lambda_min = c.lambda;
        // SAFETY: see `BodyPtr`.
        let (vi, vj) = unsafe {
            (
                &mut *bodies.velocity.add(c.i as usize),
                &mut *bodies.velocity.add(c.j as usize),
            )
        };
        let dp = c.n * (dl * k.inv_mass);
        *vj += dp;
        *vi -= dp;
        unsafe {
            *bodies.stamp.add(c.i as usize) = epoch;
            *bodies.stamp.add(c.j as usize) = epoch;
        }
        rebounds += 1.0;
    }
    for c in slab.walls.iter_mut().filter(wall_rebounds) {
        let dl = c.restitution * c.lambda;
        c.lambda += dl;
        c.lambda_min = c.lambda;
        let v = unsafe { &mut *bodies.velocity.add(c.bead as usize) };
        *v -= c.wall.normal() * (dl * k.inv_mass);
        unsafe { *bodies.stamp.add(c.bead as usize) = epoch };
        rebounds += 1.0;
    }
    (0.0, rebounds)
}

fn restitute_lid(
    contacts: &mut [WallContact],
    k: &Kernel,
    bodies: BodyPtr,
    lid: &mut Lid,
    epoch: u64,
    lid_stamp: &mut u64,
) -> (f64, f64) {
    let inv_lid_mass = 1.0 / lid.mass_kg();
    let mut rebounds = 0.0f64;
    let threshold = k.rebound_wall;
    for c in contacts
        .iter_mut()
        .filter(|c| c.lambda > 0.0 && (c.impact || (!c.resting && c.lambda > threshold)))
    {
        let dl = c.restitution * c.lambda;
        c.lambda += dl;
        c.lambda_min = c.lambda;
        let v = unsafe { &mut *bodies.velocity.add(c.bead as usize) };
        v.y -= dl * k.inv_mass;
        lid.velocity_m_s += dl * inv_lid_mass;
        unsafe { *bodies.stamp.add(c.bead as usize) = epoch };
        *lid_stamp = epoch;
        rebounds += 1.0;
    }
    (0.0, rebounds)
}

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

fn record_wall(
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

fn project_slab(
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
        // SAFETY: see `BodyPtr`.
        let (pi, pj) = unsafe {
            (
                &mut *bodies.position.add(c.i as usize),
                &mut *bodies.position.add(c.j as usize),
            )
        };
        let d = geometry.separation(*pi, *pj);
        let distance = d.length();
        let overlap = diameter - distance;
        stats.contacts += 1;
        if overlap > 0.0 {
            stats.count += 1;
            stats.sum_m += overlap;
            stats.max_m = stats.max_m.max(overlap);
            if overlap > slop {
                let shift = d * (0.5 * (overlap - slop) / distance);
                // Wrapped again: a checkpoint taken after this step must lie in the box.
                *pj = geometry.wrap(*pj + shift);
                *pi = geometry.wrap(*pi - shift);
            }
        }
    }
    for c in &slab.walls {
        let p = unsafe { &mut *bodies.position.add(c.bead as usize) };
        let (coordinate, limit, sign) = match c.wall {
            Wall::Floor => (&mut p.y, radius, 1.0),
            Wall::Lid => (&mut p.y, lid_height_m - radius, -1.0),
            Wall::Inner => (&mut p.z, radius, 1.0),
            Wall::Outer => (&mut p.z, geometry.width_m - radius, -1.0),
        };
        let overlap = sign * (limit - *coordinate);
        stats.contacts += 1;
        if overlap > 0.0 {
            stats.count += 1;
            stats.sum_m += overlap;
            stats.max_m = stats.max_m.max(overlap);
            if overlap > slop {
                *coordinate += sign * (overlap - slop);
            }
        }
    }
    stats
}

/// Projection against the inertial lid: the overlap is shared by bead and lid in inverse
/// proportion to their masses.
fn project_lid(
    contacts: &[WallContact],
    material: &Material,
    settings: &SolverSettings,
    bodies: BodyPtr,
    lid: &mut Lid,
) -> OverlapStats {
    let share_lid = material.mass_kg / (material.mass_kg + lid.mass_kg());
    let mut stats = OverlapStats::default();
    for c in contacts {
        let p = unsafe { &mut *bodies.position.add(c.bead as usize) };
        let overlap = p.y + material.radius_m - lid.height_m;
        stats.contacts += 1;
        if overlap > 0.0 {
            stats.count += 1;
            stats.sum_m += overlap;
            stats.max_m = stats.max_m.max(overlap);
            if overlap > settings.slop_m {
                let excess = overlap - settings.slop_m;
                lid.height_m += excess * share_lid;
                p.y -= excess * (1.0 - share_lid);
            }
        }
    }
    stats
}
