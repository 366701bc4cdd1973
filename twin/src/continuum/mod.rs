//! Kinetic-theory continuum model of the shear cell: steady, fully developed granular
//! Couette flow across the gap (Sawyer & Tichy 2001, section 3 of `shared/physics.md`).
//!
//! # Model
//!
//! The floor (`y = 0`) slides at `U`, the lid (`y = H`) is still. The unknowns are the
//! mean velocity `u(y)`, the solid fraction `v(y)` and the granular temperature `T(y)`.
//!
//! * Momentum: the shear stress `tau = mu(v, T) |du/dy|` and the normal stress
//!   `P = p(v, T)` are the same at every height.
//! * Energy: `d/dy(kappa dT/dy) + tau |du/dy| - gamma = 0` (conduction, shear work,
//!   collisional dissipation).
//! * Constitutive relations: Lun et al. (1984), see [`kinetics`]; g0 selectable
//!   ([`RadialDistribution`]).
//! * Walls: Johnson & Jackson (1987) slip and energy-flux conditions behind the paper's
//!   roughness factors, derived in [`walls`].
//!
//! Every coefficient is `rho sigma^a T^b f(v)`, so `T = P / (rho f2(v))` eliminates the
//! temperature, and in the scaled variables `xi = y / sigma`, `theta = T / (P / rho)`,
//! `S = tau / P` the problem is one second-order equation for `v(xi)`,
//!
//! ```text
//! d/dxi( sqrt(theta) f3 dtheta/dxi ) + S^2 / (sqrt(theta) f1) - theta^(3/2) f5 = 0,
//! ```
//!
//! with one wall condition at each end, and the scaled speed
//! `U / sqrt(P / rho) = s^_bottom + s^_top + integral S / (sqrt(theta) f1) dxi` (slips
//! plus the velocity drop across the bed). The profile depends on `U` and `P` only
//! through that ratio: at a fixed solid fraction the stresses scale exactly as `U^2`
//! (Bagnold).
//!
//! # Posings
//!
//! [`Posing`]: (a) load and gap give the mean solid fraction (the paper's way); (b) gap
//! and inventory give the load; (c) load and inventory give the film thickness.
//!
//! # Solver
//!
//! Finite volumes on a uniform grid of `grid_points` nodes (half cells at the walls, whose
//! fluxes are the wall conditions), in the variable `w = ln(v / (vmax - v))`, which is
//! `-ln(1 - v/vmax)` next to the packing limit (where g0 explodes) and `ln v` in a dilute
//! gas, so that no iterate can leave `0 < v < vmax`. The unknowns `w_i`, `ln S` and, in
//! posing (c), `ln H` are found by damped Newton iteration on the exact Jacobian (a
//! tridiagonal block bordered by one or two dense rows and columns, solved in O(N)). A
//! cold start begins from the uniform bed that balances the global energy budget; if that
//! fails, the solver continues in the scaled speed from an easy state. A warm start
//! ([`ContinuumModel::solve_from`]) begins from a previous state.
//!
//! # Friction
//!
//! Lun et al. is a theory of smooth spheres. With `bead_friction > 0` the bead restitution
//! is replaced in every function by the effective restitution of frictional spheres,
//! `e_eff = e - (3/2) mu exp(-3 mu)` (Chialvo & Sundaresan 2013, the finite-friction form
//! of the effective restitution introduced by Jenkins & Zhang 2002 for slightly frictional
//! spheres). Friction then adds to the collisional dissipation: at a given load the bed
//! is colder, denser and carries more shear stress per unit normal stress.

mod dual;
pub mod engine;
pub mod kinetics;
mod solver;
pub mod walls;

pub use kinetics::RadialDistribution;
pub use walls::Wall;

use serde::{Deserialize, Serialize};

use crate::{Scene, TwinError};
use dual::Dual;
use kinetics::Lun;
use walls::WallConstants;

/// Parameters of the continuum model (material, model choices, numerics), with the
/// paper's cell as defaults. Serde with unknown keys refused, so `--set key=value`
/// overrides work through [`crate::scene::apply_overrides`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ContinuumParams {
    pub bead_diameter_m: f64,
    pub bead_density_kg_m3: f64,
    /// Normal restitution of bead-bead collisions, in (0, 1].
    pub restitution_bead: f64,
    /// Coulomb friction of bead-bead contacts for the effective restitution; 0 is the
    /// smooth-sphere theory of the paper.
    pub bead_friction: f64,
    pub radial_distribution: RadialDistribution,
    /// Maximum (random close) packing `vmax`.
    pub max_solid_fraction: f64,
    /// The sliding floor.
    pub bottom_wall: Wall,
    /// The stationary lid.
    pub top_wall: Wall,
    /// Grid nodes across the gap.
    pub grid_points: u32,
    /// Below this nominal shear rate `U / H` the state is flagged as outside the
    /// collisional regime (the paper's rig left it below about 100 1/s).
    pub collisional_shear_rate_1_s: f64,
}

impl Default for ContinuumParams {
    fn default() -> Self {
        let scene = Scene::default();
        ContinuumParams {
            bead_diameter_m: scene.beads.diameter_m,
            bead_density_kg_m3: scene.beads.density_kg_m3,
            restitution_bead: 0.9,
            bead_friction: 0.0,
            radial_distribution: RadialDistribution::LunSavage,
            max_solid_fraction: 0.65,
            bottom_wall: Wall::default(),
            top_wall: Wall::default(),
            grid_points: 41,
            collisional_shear_rate_1_s: 100.0,
        }
    }
}

/// What is given besides the speed; the rest is found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Posing {
    /// (a) Normal load and gap: find the profiles and the mean solid fraction.
    LoadGap { load_pa: f64, gap_m: f64 },
    /// (b) Gap and mean solid fraction over it: find the load (beside fixed-gap runs).
    GapSolidFraction { gap_m: f64, solid_fraction: f64 },
    /// (c) Load and inventory: find the film thickness (beside load-controlled runs; the
    /// surrogate of the lid). The inventory is given as in a scene: a mean solid fraction
    /// over a nominal gap, i.e. a solid volume per wall area of
    /// `solid_fraction * nominal_gap_m`.
    LoadInventory {
        load_pa: f64,
        solid_fraction: f64,
        nominal_gap_m: f64,
    },
}

impl Posing {
    /// Short name: `load_and_gap`, `gap_and_solid_fraction`, `load_and_inventory`.
    pub fn name(&self) -> &'static str {
        match self {
            Posing::LoadGap { .. } => "load_and_gap",
            Posing::GapSolidFraction { .. } => "gap_and_solid_fraction",
            Posing::LoadInventory { .. } => "load_and_inventory",
        }
    }
}

/// Profiles across the gap, floor first.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Profiles {
    pub y_m: Vec<f64>,
    pub velocity_m_s: Vec<f64>,
    pub solid_fraction: Vec<f64>,
    pub granular_temperature_m2_s2: Vec<f64>,
}

/// A solved steady state.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ContinuumState {
    /// Which [`Posing`] produced it.
    pub posing: &'static str,
    pub speed_m_s: f64,
    pub film_thickness_m: f64,
    /// Normal stress, the same on both walls.
    pub normal_stress_pa: f64,
    /// Shear stress, the same on both walls.
    pub shear_stress_pa: f64,
    /// Mean solid fraction over the film.
    pub mean_solid_fraction: f64,
    /// `U - u(0)`.
    pub slip_bottom_m_s: f64,
    /// `u(H)`.
    pub slip_top_m_s: f64,
    /// `U / H`.
    pub nominal_shear_rate_1_s: f64,
    /// False below `collisional_shear_rate_1_s`: the kinetic theory is then outside the
    /// regime it describes (long-lasting contacts carry the load in the rig).
    pub collisional: bool,
    /// The bead restitution the Lun functions used (see the friction option).
    pub effective_restitution: f64,
    /// Newton iterations of the final solve.
    pub newton_iterations: u32,
    pub profiles: Profiles,
    /// The solver's own variables, for warm starts.
    #[serde(skip)]
    scaled: solver::Scaled,
}

/// A solved state's solver variables, to warm-start a later solve from (kept in the continuum
/// tier's checkpoints, so a restored run solves exactly as the original would have).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WarmStart(solver::Scaled);

impl ContinuumState {
    /// Where a later solve can start from ([`ContinuumModel::solve_from_start`]).
    pub fn warm_start(&self) -> WarmStart {
        WarmStart(self.scaled.clone())
    }
}

/// The continuum model with validated parameters.
#[derive(Debug, Clone)]
pub struct ContinuumModel {
    params: ContinuumParams,
    /// Bead restitution after the friction correction.
    effective_restitution: f64,
    lun: Lun,
    vmax: f64,
    bottom: WallConstants,
    top: WallConstants,
}

/// Lowest gap, in bead diameters, the continuum description is asked to cover.
const MIN_GAP_DIAMETERS: f64 = 2.0;

impl ContinuumModel {
    /// Checks the parameters and prepares the model.
    pub fn new(params: ContinuumParams) -> Result<ContinuumModel, TwinError> {
        let p = &params;
        check(
            "bead_diameter_m",
            p.bead_diameter_m,
            (1e-6..=0.1).contains(&p.bead_diameter_m),
            "allowed range is [1e-6, 0.1] m",
        )?;
        check(
            "bead_density_kg_m3",
            p.bead_density_kg_m3,
            (1.0..=1e5).contains(&p.bead_density_kg_m3),
            "allowed range is [1, 1e5] kg/m^3",
        )?;
        check_unit("restitution_bead", p.restitution_bead)?;
        check(
            "bead_friction",
            p.bead_friction,
            p.bead_friction >= 0.0 && p.bead_friction <= 10.0,
            "allowed range is [0, 10]",
        )?;
        check(
            "max_solid_fraction",
            p.max_solid_fraction,
            p.max_solid_fraction >= 0.3 && p.max_solid_fraction <= 0.7405,
            "allowed range is [0.3, 0.7405] (0.7405: hexagonal close packing)",
        )?;
        for (name, wall) in [("bottom_wall", &p.bottom_wall), ("top_wall", &p.top_wall)] {
            check_unit(&format!("{name}.roughness"), wall.roughness)?;
            check_unit(&format!("{name}.restitution"), wall.restitution)?;
        }
        check(
            "grid_points",
            p.grid_points as f64,
            (9..=4001).contains(&p.grid_points),
            "allowed range is [9, 4001]",
        )?;
        check(
            "collisional_shear_rate_1_s",
            p.collisional_shear_rate_1_s,
            (0.0..=1e9).contains(&p.collisional_shear_rate_1_s),
            "allowed range is [0, 1e9] 1/s",
        )?;
        let e_eff = effective_restitution(p.restitution_bead, p.bead_friction);
        if e_eff <= 0.0 {
            return Err(TwinError::Continuum(format!(
                "restitution_bead = {} with bead_friction = {} gives an effective restitution {e_eff:.3} <= 0",
                p.restitution_bead, p.bead_friction
            )));
        }
        if e_eff == 1.0 && p.bottom_wall.restitution == 1.0 && p.top_wall.restitution == 1.0 {
            return Err(TwinError::Continuum(
                "restitution 1 on beads and on both walls: nothing dissipates the shear work, so there is no steady state; lower restitution_bead, bottom_wall.restitution or top_wall.restitution".into(),
            ));
        }
        Ok(ContinuumModel {
            effective_restitution: e_eff,
            lun: Lun {
                eta: (1.0 + e_eff) / 2.0,
                g0: p.radial_distribution,
            },
            vmax: p.max_solid_fraction,
            bottom: WallConstants::new(&p.bottom_wall, p.max_solid_fraction),
            top: WallConstants::new(&p.top_wall, p.max_solid_fraction),
            params,
        })
    }

    pub fn params(&self) -> &ContinuumParams {
        &self.params
    }

    /// Solves from cold.
    pub fn solve(&self, speed_m_s: f64, posing: Posing) -> Result<ContinuumState, TwinError> {
        let case = self.case(speed_m_s, posing)?;
        let (scaled, iterations) = solver::solve_cold(self, &case)?;
        Ok(self.state(&case, scaled, iterations))
    }

    /// Solves starting from a previous state (any posing, same grid); falls back to a cold
    /// start if the warm one does not converge.
    pub fn solve_from(
        &self,
        speed_m_s: f64,
        posing: Posing,
        previous: &ContinuumState,
    ) -> Result<ContinuumState, TwinError> {
        self.solve_from_start(speed_m_s, posing, &previous.warm_start())
    }

    /// [`ContinuumModel::solve_from`] a kept [`WarmStart`].
    pub fn solve_from_start(
        &self,
        speed_m_s: f64,
        posing: Posing,
        start: &WarmStart,
    ) -> Result<ContinuumState, TwinError> {
        let case = self.case(speed_m_s, posing)?;
        let (scaled, iterations) = solver::solve_warm(self, &case, &start.0)?;
        Ok(self.state(&case, scaled, iterations))
    }

    /// Radial distribution function at contact.
    pub fn radial_distribution(&self, solid_fraction: f64) -> f64 {
        self.params
            .radial_distribution
            .g0(solid_fraction, self.vmax)
    }

    /// Pressure `p = rho T f2(v)`.
    pub fn pressure_pa(&self, solid_fraction: f64, temperature_m2_s2: f64) -> f64 {
        self.params.bead_density_kg_m3 * temperature_m2_s2 * self.coefficients(solid_fraction).f2.re
    }

    /// Shear viscosity `mu = rho sigma sqrt(T) f1(v)`.
    pub fn shear_viscosity_pa_s(&self, solid_fraction: f64, temperature_m2_s2: f64) -> f64 {
        self.rho_sigma_sqrt_t(temperature_m2_s2) * self.coefficients(solid_fraction).f1.re
    }

    /// Conductivity of granular temperature `kappa = rho sigma sqrt(T) f3(v)` (heat flux
    /// `q = -kappa dT/dy`, in W/m^2 when T is in m^2/s^2).
    pub fn conductivity_kg_m_s(&self, solid_fraction: f64, temperature_m2_s2: f64) -> f64 {
        self.rho_sigma_sqrt_t(temperature_m2_s2) * self.coefficients(solid_fraction).f3.re
    }

    /// Collisional dissipation `gamma = rho T^(3/2) f5(v) / sigma`.
    pub fn dissipation_w_m3(&self, solid_fraction: f64, temperature_m2_s2: f64) -> f64 {
        let p = &self.params;
        p.bead_density_kg_m3 * temperature_m2_s2.powf(1.5) * self.coefficients(solid_fraction).f5.re
            / p.bead_diameter_m
    }

    /// Shear stress a wall exerts on the flow for a slip `slip_m_s` (Johnson & Jackson).
    pub fn wall_shear_stress_pa(
        &self,
        top: bool,
        solid_fraction: f64,
        temperature_m2_s2: f64,
        slip_m_s: f64,
    ) -> f64 {
        let k = if top { self.top } else { self.bottom };
        let rho_sqrt_t = self.params.bead_density_kg_m3 * temperature_m2_s2.sqrt();
        k.slip * rho_sqrt_t * solid_fraction * self.radial_distribution(solid_fraction) * slip_m_s
    }

    /// Net flux of fluctuation energy from a wall into the flow: slip work less wall
    /// dissipation (Johnson & Jackson).
    pub fn wall_energy_flux_w_m2(
        &self,
        top: bool,
        solid_fraction: f64,
        temperature_m2_s2: f64,
        slip_m_s: f64,
    ) -> f64 {
        let k = if top { self.top } else { self.bottom };
        let work =
            self.wall_shear_stress_pa(top, solid_fraction, temperature_m2_s2, slip_m_s) * slip_m_s;
        let dissipation = k.dissipation
            * self.params.bead_density_kg_m3
            * solid_fraction
            * self.radial_distribution(solid_fraction)
            * temperature_m2_s2.powf(1.5);
        work - dissipation
    }

    fn rho_sigma_sqrt_t(&self, temperature_m2_s2: f64) -> f64 {
        self.params.bead_density_kg_m3 * self.params.bead_diameter_m * temperature_m2_s2.sqrt()
    }

    fn coefficients(&self, v: f64) -> kinetics::Coefficients {
        self.lun.at(v, self.vmax)
    }

    fn case(&self, speed_m_s: f64, posing: Posing) -> Result<solver::Case, TwinError> {
        let p = &self.params;
        let sigma = p.bead_diameter_m;
        check(
            "speed_m_s",
            speed_m_s,
            speed_m_s > 0.0 && speed_m_s < 1e4,
            "allowed range is (0, 1e4) m/s (the floor slides along +x)",
        )?;
        let load = |load_pa: f64| {
            check(
                "load_pa",
                load_pa,
                load_pa > 0.0 && load_pa < 1e9,
                "allowed range is (0, 1e9) Pa",
            )?;
            Ok::<f64, TwinError>((speed_m_s / (load_pa / p.bead_density_kg_m3).sqrt()).ln())
        };
        let gap = |name: &str, gap_m: f64| {
            check(
                name,
                gap_m,
                gap_m >= MIN_GAP_DIAMETERS * sigma && gap_m <= 1e4 * sigma,
                &format!("must be between {MIN_GAP_DIAMETERS} and 10^4 bead diameters ({sigma} m)"),
            )?;
            Ok::<f64, TwinError>(gap_m / sigma)
        };
        let fraction = |v: f64| {
            check(
                "solid_fraction",
                v,
                v > 0.0 && v < self.vmax,
                &format!("must lie in (0, max_solid_fraction = {}): a denser bed is beyond the maximum packing", self.vmax),
            )
        };
        let target = match posing {
            Posing::LoadGap { load_pa, gap_m } => solver::Target::Speed {
                ln_speed: load(load_pa)?,
                h: gap("gap_m", gap_m)?,
            },
            Posing::GapSolidFraction {
                gap_m,
                solid_fraction,
            } => {
                fraction(solid_fraction)?;
                solver::Target::Mean {
                    ln_mean: solid_fraction.ln(),
                    h: gap("gap_m", gap_m)?,
                }
            }
            Posing::LoadInventory {
                load_pa,
                solid_fraction,
                nominal_gap_m,
            } => {
                fraction(solid_fraction)?;
                let h_nominal = gap("nominal_gap_m", nominal_gap_m)?;
                solver::Target::SpeedInventory {
                    ln_speed: load(load_pa)?,
                    ln_solid_height: (solid_fraction * h_nominal).ln(),
                    min_h: (solid_fraction * h_nominal / self.vmax).max(MIN_GAP_DIAMETERS),
                }
            }
        };
        Ok(solver::Case {
            speed_m_s,
            posing,
            target,
        })
    }

    /// Dimensional state from the scaled solution.
    fn state(
        &self,
        case: &solver::Case,
        scaled: solver::Scaled,
        iterations: u32,
    ) -> ContinuumState {
        let p = &self.params;
        let sigma = p.bead_diameter_m;
        let sums = solver::Sums::of(self, &scaled);
        // The given load, or in posing (b) the load the scaled speed implies.
        let normal_stress_pa = match case.posing {
            Posing::LoadGap { load_pa, .. } | Posing::LoadInventory { load_pa, .. } => load_pa,
            Posing::GapSolidFraction { .. } => {
                p.bead_density_kg_m3 * (case.speed_m_s / sums.speed).powi(2)
            }
        };
        let temperature_scale = normal_stress_pa / p.bead_density_kg_m3;
        let speed_scale = temperature_scale.sqrt();
        let n = scaled.w.len();
        let h = scaled.ln_h.exp();
        let dxi = h / (n - 1) as f64;
        let s = scaled.ln_s.exp();
        let nodes: Vec<_> = scaled.w.iter().map(|&w| self.node(w)).collect();
        let slip_bottom = s * nodes[0].sl.re / self.bottom.slip;
        let slip_top = s * nodes[n - 1].sl.re / self.top.slip;
        let mut velocity = Vec::with_capacity(n);
        let mut u = case.speed_m_s - slip_bottom * speed_scale;
        for i in 0..n {
            if i > 0 {
                u -= speed_scale * s * 0.5 * (nodes[i - 1].q.re + nodes[i].q.re) * dxi;
            }
            velocity.push(u);
        }
        let film_thickness_m = h * sigma;
        let nominal_shear_rate_1_s = case.speed_m_s / film_thickness_m;
        ContinuumState {
            posing: case.posing.name(),
            speed_m_s: case.speed_m_s,
            film_thickness_m,
            normal_stress_pa,
            shear_stress_pa: s * normal_stress_pa,
            mean_solid_fraction: sums.solid_height / h,
            slip_bottom_m_s: slip_bottom * speed_scale,
            slip_top_m_s: slip_top * speed_scale,
            nominal_shear_rate_1_s,
            collisional: nominal_shear_rate_1_s >= p.collisional_shear_rate_1_s,
            effective_restitution: self.effective_restitution,
            newton_iterations: iterations,
            profiles: Profiles {
                y_m: (0..n).map(|i| i as f64 * dxi * sigma).collect(),
                velocity_m_s: velocity,
                solid_fraction: nodes.iter().map(|nd| nd.v.re).collect(),
                granular_temperature_m2_s2: nodes
                    .iter()
                    .map(|nd| nd.th.re * temperature_scale)
                    .collect(),
            },
            scaled,
        }
    }

    /// Everything the grid needs at one node, with derivatives in `w`.
    fn node(&self, w: f64) -> Node {
        let w = Dual::var(w.clamp(-solver::W_CLAMP, solver::W_CLAMP));
        let eps = (w.exp() + 1.0).recip();
        let v = ((-w).exp() + 1.0).recip() * self.vmax;
        let c = self.lun.coefficients(v, eps);
        let th = c.f2.recip();
        let sth = th.sqrt();
        let vg = v * c.g0;
        Node {
            v,
            th,
            a: sth * c.f3,
            q: (sth * c.f1).recip(),
            g: th * sth * c.f5,
            sl: (vg * sth).recip(),
            dd: vg * th * sth,
        }
    }
}

/// Scaled quantities at one node (see the module docs), as duals in `w`.
#[derive(Debug, Clone, Copy)]
struct Node {
    /// Solid fraction.
    v: Dual,
    /// `theta = 1 / f2`.
    th: Dual,
    /// Conduction coefficient `sqrt(theta) f3`.
    a: Dual,
    /// Shear rate per unit `S`: `1 / (sqrt(theta) f1)`.
    q: Dual,
    /// Dissipation `theta^(3/2) f5`.
    g: Dual,
    /// Wall slip per unit `S / K_R`: `1 / (v g0 sqrt(theta))`.
    sl: Dual,
    /// Wall dissipation per unit `K_e`: `v g0 theta^(3/2)`.
    dd: Dual,
}

/// Effective restitution of frictional spheres (Chialvo & Sundaresan 2013); `e` itself
/// without friction.
pub fn effective_restitution(restitution: f64, friction: f64) -> f64 {
    restitution - 1.5 * friction * (-3.0 * friction).exp()
}

fn check(name: &str, value: f64, ok: bool, allowed: &str) -> Result<(), TwinError> {
    if ok && value.is_finite() {
        Ok(())
    } else {
        let value = crate::number(value);
        Err(TwinError::Continuum(format!("{name} = {value}: {allowed}")))
    }
}

fn check_unit(name: &str, value: f64) -> Result<(), TwinError> {
    check(
        name,
        value,
        value > 0.0 && value <= 1.0,
        "allowed range is (0, 1]",
    )
}
