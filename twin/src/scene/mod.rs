//! Scenes: everything one run needs, as a TOML file with the paper's cell as defaults.
//!
//! Every field has a default equal to the reference cell (Sawyer & Tichy 2001), so an empty
//! file is the paper's rig under load control. Unknown keys are errors. [`Scene::validate`]
//! checks every range and names the field, the value and what is allowed.
//!
//! Physical effects live in `[effects]`, one named section each. A section set to `false`
//! removes that effect (and its cost) from the step; `true` switches it on with defaults.

mod effect;
mod overrides;

pub use effect::Effect;
pub use overrides::{apply_overrides, Override};

use serde::{Deserialize, Serialize};

use crate::{number, TwinError};

/// A whole run: cell, beads, contact model, drive, lid, time step, measurement, effects.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scene {
    /// Human-readable name, used in file names and logs.
    pub name: String,
    /// Seed of the random generator (initial packing and velocities).
    pub seed: u64,
    pub cell: Cell,
    pub beads: Beads,
    pub contact: Contact,
    pub drive: Drive,
    pub time: Time,
    pub measure: Measure,
    pub init: Init,
    pub effects: Effects,
}

/// Geometry of the periodic section of the annulus. Axes: x = flow (periodic), y = up,
/// z = across the channel from the inner side wall (z = 0) to the outer one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Cell {
    /// `walls`: floor, lid and (optionally) side walls; `periodic`: a box periodic in all
    /// three directions (for verification against kinetic theory).
    pub boundary: Boundary,
    /// Nominal film thickness (the lid's height above the floor at the start, and the
    /// fixed gap when the lid does not float). For a periodic box: its height.
    pub gap_m: f64,
    /// Channel width between the side walls.
    pub width_m: f64,
    /// Periodic length of the section along the flow.
    pub length_m: f64,
    /// Mean radius of the annulus (curvature force, torque arm, radial speed gradient).
    pub mean_radius_m: f64,
    /// Mean circumferential path of the annulus: scales section forces to the whole lid.
    pub annulus_path_m: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Boundary {
    Walls,
    Periodic,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Beads {
    pub diameter_m: f64,
    pub density_kg_m3: f64,
    /// Mean solid fraction of the bead inventory over the nominal cell (length x width x
    /// gap). Used when `count` is 0.
    pub solid_fraction: f64,
    /// Explicit bead count; 0 means "derive from `solid_fraction`".
    pub count: u32,
}

/// Collision model: restitution, friction law and the contact solver.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Contact {
    /// Normal restitution of bead-bead collisions.
    pub restitution_bead: f64,
    /// Normal restitution of bead-wall collisions.
    pub restitution_wall: f64,
    /// `isotropic`: friction up to mu*Fn against the slip vector (physically sound);
    /// `per_axis`: the paper's per-axis form, up to mu*Fn on each tangential axis.
    pub friction_law: FrictionLaw,
    /// Tangential restitution of a sticking impact (Walton's beta0, 0 to 1): friction
    /// drives the contact point's slip to -beta0 times its slip before the impact, within
    /// the Coulomb limit. 0 is the paper's operator (friction until rolling); a soft
    /// Hertz-Mindlin contact gives back part of the slip through its tangential spring
    /// (beta near +0.2 in LIGGGHTS at E = 1e7 Pa, `benches/liggghts/checks/oblique.in`).
    pub tangential_restitution: f64,
    /// Approach speeds below this fraction of the flow's speed scale
    /// ([`Scene::speed_scale_m_s`]) are resting contacts (no bounce): the standard
    /// regularisation of inelastic collapse in rigid-body solvers. 5e-4 is the former
    /// 1e-3 m/s at the paper's 2 m/s.
    pub bounce_threshold: f64,
    /// Gauss-Seidel sweeps over the contacts per step (upper bound).
    pub solver_iterations: u32,
    /// Sweeps stop early once no contact's relative velocity changed by more than this
    /// fraction of the speed scale in a sweep. 5e-5 is the former 1e-4 m/s at 2 m/s.
    pub solver_tolerance: f64,
    /// Overlap below which no position correction is made, as a fraction of D.
    pub overlap_slop: f64,
    /// Verlet skin, as a fraction of D.
    pub skin: f64,
    /// Fraction of last step's impulses a persisting resting contact starts from (warm
    /// start: a loaded bed needs the same impulses step after step); 0 switches it off.
    pub warm_start: f64,
    /// Restitution rounds per step (1 to 16). 1 (the paper's operator, and the default): every
    /// impact, and every contact pressed as hard as an impact in the compression sweeps, is
    /// given back e times its compression impulse once; a contact that another collision of
    /// the step knocks into touching closes its gap and stops there, plastic, even at
    /// e = 1. More: such a knocked contact is an impact (it stops approaching), and each
    /// further round gives back e times the impulse the last round's sweeps pressed into
    /// any contact, so a chain of collisions inside one step bounces instead of ending
    /// plastic (an elastic gas then keeps its energy; see the physics page).
    pub restitution_rounds: u32,
    /// Scenes written before the thresholds were relative gave them in m/s. Read by
    /// [`Scene::from_toml`] as that speed at the scene's own speed scale (its
    /// `drive.speed_m_s`), so such a scene runs as before at its own speed; never written.
    #[serde(default, skip_serializing)]
    #[doc(hidden)]
    pub bounce_threshold_m_s: Option<f64>,
    #[serde(default, skip_serializing)]
    #[doc(hidden)]
    pub solver_tolerance_m_s: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FrictionLaw {
    Isotropic,
    PerAxis,
}

/// The setpoints: what the rig's controller commands.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Drive {
    /// Sliding speed of the floor (and moving side walls) along +x.
    pub speed_m_s: f64,
    /// Normal stress the beads carry under load control (the lid's weight is part of it,
    /// not added to it). Ignored with a fixed gap.
    pub load_pa: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Time {
    /// Fixed time step (the paper used 0.5 us).
    pub step_s: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Measure {
    /// Averaging block (the paper's 0.05 ms window); a whole number of steps.
    pub block_s: f64,
    /// Data-acquisition sample period; a whole number of steps and of blocks.
    pub sample_s: f64,
    /// Sim time discarded at the start of a run before statistics are gathered.
    pub warmup_s: f64,
    /// Bins across the gap for the profiles.
    pub profile_bins: u32,
}

/// How the initial bed is made (growing radii; see `dynamics::packing`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Init {
    /// Under load control the bed is packed in a taller gap at this solid fraction and the
    /// lid settles it; with a fixed gap the bed is packed at its own inventory.
    pub packing_fraction: f64,
    /// Standard deviation of each initial velocity component.
    pub speed_sd_m_s: f64,
    /// Speed at which the lid closes a fixed gap too dense to pack directly.
    pub compression_speed_m_s: f64,
}

/// The physical effects, each a stage of the step present only when named here.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Effects {
    pub gravity: Effect<Gravity>,
    /// Curvature force u^2/r toward the outer wall (needs side walls).
    pub centripetal: Effect<Centripetal>,
    /// Floor and side-wall speed growing linearly with radius (needs side walls).
    pub radial_speed_gradient: Effect<RadialSpeedGradient>,
    /// Bead-bead Coulomb friction and the bead spin it drives. Without it (and without
    /// wall friction) beads are frictionless and spin is not integrated at all.
    pub bead_friction: Effect<Friction>,
    pub wall_friction: Effect<Friction>,
    /// Side walls at z = 0 and z = width; without them the channel is periodic in z.
    pub side_walls: Effect<SideWalls>,
    /// A lid floating under the load setpoint; without it the gap is fixed.
    pub floating_lid: Effect<FloatingLid>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Gravity {
    pub acceleration_m_s2: f64,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Centripetal {}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RadialSpeedGradient {}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Friction {
    /// Coulomb coefficient. The paper gives none; 0.5 is typical of glass on glass and
    /// glass on steel and is what the virtual-apparatus traces use.
    pub coefficient: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SideWalls {
    /// Side walls slide with the floor (the rig's trough); `false` holds them still.
    pub moving: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FloatingLid {
    /// `inertial`: a rigid lid of finite mass in the contact solve (the apparatus);
    /// `servo`: a massless lid whose speed follows the relative force error (the
    /// virtual-apparatus traces).
    pub mode: LidMode,
    /// Mass per unit area of the inertial lid (39.25 kg/m^2: a 5 mm steel plate).
    pub areal_density_kg_m2: f64,
    /// Servo: lid speed per unit relative force error.
    pub servo_gain_m_s: f64,
    /// Servo: speed limit of the lid.
    pub servo_max_speed_m_s: f64,
    /// Servo: time constant of the low-pass filter on the measured lid force (impulses
    /// of rigid beads arrive in single steps).
    pub servo_filter_s: f64,
    /// The lid may not rise above this height; reaching it is reported as lift-off.
    pub max_gap_m: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LidMode {
    Inertial,
    Servo,
}

impl Default for Scene {
    fn default() -> Self {
        Scene {
            name: "paper".into(),
            seed: 1,
            cell: Cell::default(),
            beads: Beads::default(),
            contact: Contact::default(),
            drive: Drive::default(),
            time: Time::default(),
            measure: Measure::default(),
            init: Init::default(),
            effects: Effects::default(),
        }
    }
}

impl Default for Cell {
    fn default() -> Self {
        Cell {
            boundary: Boundary::Walls,
            gap_m: 4.0e-3,
            width_m: 19.0e-3,
            length_m: 30.0e-3,
            mean_radius_m: 76.2e-3,
            annulus_path_m: 0.479,
        }
    }
}

impl Default for Beads {
    fn default() -> Self {
        Beads {
            diameter_m: 0.787e-3,
            density_kg_m3: 2550.0,
            solid_fraction: 0.595,
            count: 0,
        }
    }
}

impl Default for Contact {
    fn default() -> Self {
        Contact {
            restitution_bead: 0.9,
            restitution_wall: 0.9,
            friction_law: FrictionLaw::Isotropic,
            tangential_restitution: 0.0,
            bounce_threshold: 5.0e-4,
            solver_iterations: 8,
            solver_tolerance: 5.0e-5,
            overlap_slop: 1.0e-4,
            skin: 0.1,
            warm_start: 1.0,
            restitution_rounds: 1,
            bounce_threshold_m_s: None,
            solver_tolerance_m_s: None,
        }
    }
}

impl Default for Drive {
    fn default() -> Self {
        Drive {
            speed_m_s: 2.0,
            load_pa: 5000.0,
        }
    }
}

impl Default for Time {
    fn default() -> Self {
        Time { step_s: 0.5e-6 }
    }
}

impl Default for Measure {
    fn default() -> Self {
        Measure {
            block_s: 5.0e-5,
            sample_s: 1.0e-3,
            warmup_s: 0.0,
            profile_bins: 24,
        }
    }
}

impl Default for Init {
    fn default() -> Self {
        Init {
            packing_fraction: 0.50,
            speed_sd_m_s: 0.05,
            compression_speed_m_s: 0.2,
        }
    }
}

impl Default for Effects {
    fn default() -> Self {
        Effects {
            gravity: Effect::On(Gravity::default()),
            centripetal: Effect::On(Centripetal {}),
            radial_speed_gradient: Effect::Off,
            bead_friction: Effect::On(Friction::default()),
            wall_friction: Effect::On(Friction::default()),
            side_walls: Effect::On(SideWalls::default()),
            floating_lid: Effect::On(FloatingLid::default()),
        }
    }
}

impl Default for Gravity {
    fn default() -> Self {
        Gravity {
            acceleration_m_s2: 9.81,
        }
    }
}

impl Default for Friction {
    fn default() -> Self {
        Friction { coefficient: 0.5 }
    }
}

impl Default for SideWalls {
    fn default() -> Self {
        SideWalls { moving: true }
    }
}

impl Default for FloatingLid {
    fn default() -> Self {
        FloatingLid {
            mode: LidMode::Inertial,
            areal_density_kg_m2: 39.25,
            servo_gain_m_s: 3.0,
            servo_max_speed_m_s: 0.1,
            servo_filter_s: 5.0e-5,
            max_gap_m: 16.0e-3,
        }
    }
}

/// Allowed setpoint ranges (documented in the README; the ROS 2 node refuses the rest).
pub const SPEED_RANGE_M_S: (f64, f64) = (0.0, 10.0);
pub const LOAD_RANGE_PA: (f64, f64) = (1.0, 100.0e3);
/// Longest sim time the twin runs to or restores a checkpoint at (about three years): ROS 2
/// stamps carry whole seconds in an i32 and the logs nanoseconds in an i64, far beyond it.
pub const MAX_SIM_TIME_S: f64 = 1.0e8;

/// The most beads a scene may hold, given as `beads.count` or made by its solid fraction.
pub const MAX_BEADS: f64 = 5.0e6;

/// The most cells a scene's neighbour grid may have ([`Scene::grid_cells_bound`]): the grid
/// holds one list head per cell (4 bytes), allocated before the first step. Four times what
/// [`MAX_BEADS`] beads fill at random close packing; the paper's cell needs about 10^4.
pub const MAX_GRID_CELLS: f64 = 2.0e7;

impl Scene {
    /// Parses a scene from TOML text (unknown keys are errors) and validates it. The
    /// former absolute solver thresholds (`contact.bounce_threshold_m_s`,
    /// `contact.solver_tolerance_m_s`) are read as fractions of the speed scale at the
    /// scene's own trough speed.
    pub fn from_toml(text: &str) -> Result<Scene, TwinError> {
        let mut scene: Scene =
            toml::from_str(text).map_err(|e| TwinError::SceneParse(e.to_string()))?;
        scene.read_absolute_thresholds()?;
        scene.validate()?;
        Ok(scene)
    }

    /// The flow's speed scale at trough speed `speed_m_s`; the contact solver's thresholds
    /// are fractions of it, so the solver carries no speed scale of its own. The largest
    /// of: the trough speed; the initial agitation `init.speed_sd_m_s` (the only speed of a
    /// periodic box); `sqrt(g D)` with gravity on (a bed settling with the trough at rest);
    /// the servo lid's speed limit. Gravity off, it is proportional to the speeds of the
    /// scene, so twice every speed (with half the step) is the same run twice as fast.
    pub fn speed_scale_m_s(&self, speed_m_s: f64) -> f64 {
        let gravity = match &self.effects.gravity {
            Effect::On(g) => (g.acceleration_m_s2 * self.beads.diameter_m).sqrt(),
            Effect::Off => 0.0,
        };
        let servo = match &self.effects.floating_lid {
            Effect::On(f) if f.mode == LidMode::Servo => f.servo_max_speed_m_s,
            _ => 0.0,
        };
        speed_m_s
            .abs()
            .max(self.init.speed_sd_m_s)
            .max(gravity)
            .max(servo)
    }

    /// Turns the former absolute thresholds into fractions of the speed scale at the
    /// scene's own trough speed.
    fn read_absolute_thresholds(&mut self) -> Result<(), TwinError> {
        let scale = self.speed_scale_m_s(self.drive.speed_m_s);
        let c = &mut self.contact;
        for (old, new, slot) in [
            (
                "contact.bounce_threshold_m_s",
                "contact.bounce_threshold",
                c.bounce_threshold_m_s
                    .take()
                    .map(|v| (v, &mut c.bounce_threshold)),
            ),
            (
                "contact.solver_tolerance_m_s",
                "contact.solver_tolerance",
                c.solver_tolerance_m_s
                    .take()
                    .map(|v| (v, &mut c.solver_tolerance)),
            ),
        ] {
            let Some((value_m_s, fraction)) = slot else {
                continue;
            };
            if scale <= 0.0 {
                return Err(field(
                    old,
                    value_m_s,
                    format!(
                        "an absolute threshold needs a speed scale to be read as {new}, and this scene has none (no trough speed, agitation, gravity or servo lid): give {new}, a fraction of the speed scale"
                    ),
                ));
            }
            *fraction = value_m_s / scale;
        }
        Ok(())
    }

    /// The fully resolved scene as TOML (every default written out).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a scene always serialises")
    }

    /// Hash (16 hex digits of SHA-256) of the resolved scene without what a surrogate
    /// calibration spans or does not depend on: the name, the seed, the drive setpoints
    /// (the calibrated envelope spans them), the initial bed (`init`: calibration runs start
    /// from prepared beds) and the DAQ sample period, warm-up and profile bins (a sample is a
    /// mean of blocks, and the averaging block `measure.block_s` is kept). Two scenes with the
    /// same hash have the same steady states, fluctuations and transients.
    pub fn calibration_hash(&self) -> String {
        use sha2::{Digest, Sha256};
        let mut physics = self.clone();
        physics.name = String::new();
        physics.seed = 0;
        physics.drive = Drive::default();
        physics.init = Init::default();
        physics.measure = Measure {
            block_s: self.measure.block_s,
            ..Measure::default()
        };
        let mut text = physics.to_toml();
        // Added after calibrations were made: at its default (0, the paper's operator) it
        // is left out, so the scenes that do not use it keep their hashes.
        if physics.contact.tangential_restitution == 0.0 {
            text = text.replacen("\ntangential_restitution = 0.0\n", "\n", 1);
        }
        if physics.contact.restitution_rounds == 1 {
            text = text.replacen("\nrestitution_rounds = 1\n", "\n", 1);
        }
        Sha256::digest(text.as_bytes())[..8]
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect()
    }

    /// Applies `--set` overrides and validates the result.
    pub fn with_overrides(&self, overrides: &[Override]) -> Result<Scene, TwinError> {
        let scene = apply_overrides(self, overrides)?;
        scene.validate()?;
        Ok(scene)
    }

    /// Bead count: explicit, or the inventory at `solid_fraction` of the nominal cell.
    pub fn bead_count(&self) -> usize {
        if self.beads.count > 0 {
            return self.beads.count as usize;
        }
        let cell_volume = self.cell.length_m * self.cell.width_m * self.cell.gap_m;
        (self.beads.solid_fraction * cell_volume / self.bead_volume_m3()).round() as usize
    }

    /// An upper bound on the neighbour grid's cells: the box the beads may fill (the cell up
    /// to the lid's travel limit) in bead diameters cubed, the grid's cells being at least a
    /// diameter wide.
    pub fn grid_cells_bound(&self) -> f64 {
        let c = &self.cell;
        let height_m = match &self.effects.floating_lid {
            Effect::On(lid) => lid.max_gap_m.max(c.gap_m),
            Effect::Off => c.gap_m,
        };
        let d = self.beads.diameter_m;
        (c.length_m / d) * (c.width_m / d) * (height_m / d)
    }

    pub fn bead_volume_m3(&self) -> f64 {
        std::f64::consts::PI / 6.0 * self.beads.diameter_m.powi(3)
    }

    pub fn bead_mass_kg(&self) -> f64 {
        self.bead_volume_m3() * self.beads.density_kg_m3
    }

    /// Whole steps in a duration, or `None` if it is not a whole multiple of the step.
    pub fn steps_in(&self, duration_s: f64) -> Option<u64> {
        let n = (duration_s / self.time.step_s).round();
        let exact = (n * self.time.step_s - duration_s).abs() <= 1e-9 * duration_s.max(1e-30);
        (n >= 1.0 && exact).then_some(n as u64)
    }

    /// Checks every range and every combination; names the field, value and allowed range.
    pub fn validate(&self) -> Result<(), TwinError> {
        let c = &self.cell;
        let d = self.beads.diameter_m;
        // Fields that others' bounds depend on come first, so that an error names the
        // field that is out of its own range.
        positive("beads.diameter_m", d, 1e-6, 0.1)?;
        positive("cell.mean_radius_m", c.mean_radius_m, 1e-4, 100.0)?;
        positive("cell.gap_m", c.gap_m, 2.0 * d, 1.0)?;
        positive("cell.width_m", c.width_m, 2.0 * d, 1.0)?;
        if c.width_m >= 2.0 * c.mean_radius_m {
            return Err(field(
                "cell.width_m",
                c.width_m,
                format!(
                    "must be below 2 x cell.mean_radius_m = {} m (the channel lies between the inner and outer radius of the annulus)",
                    number(2.0 * c.mean_radius_m)
                ),
            ));
        }
        positive("cell.length_m", c.length_m, 4.0 * d * 1.1, 10.0)?;
        positive("cell.annulus_path_m", c.annulus_path_m, c.length_m, 1000.0)?;
        positive("beads.density_kg_m3", self.beads.density_kg_m3, 1.0, 1e5)?;
        if self.beads.count == 0 {
            range(
                "beads.solid_fraction",
                self.beads.solid_fraction,
                0.001,
                0.64,
            )?;
        } else {
            range("beads.count", self.beads.count as f64, 1.0, MAX_BEADS)?;
        }
        range(
            "contact.restitution_bead",
            self.contact.restitution_bead,
            0.0,
            1.0,
        )?;
        range(
            "contact.restitution_wall",
            self.contact.restitution_wall,
            0.0,
            1.0,
        )?;
        for (old, new, value) in [
            (
                "contact.bounce_threshold_m_s",
                "contact.bounce_threshold",
                self.contact.bounce_threshold_m_s,
            ),
            (
                "contact.solver_tolerance_m_s",
                "contact.solver_tolerance",
                self.contact.solver_tolerance_m_s,
            ),
        ] {
            if let Some(v) = value {
                return Err(field(
                    old,
                    v,
                    format!("is read only from a scene file (Scene::from_toml); give {new}, a fraction of the speed scale"),
                ));
            }
        }
        range(
            "contact.bounce_threshold",
            self.contact.bounce_threshold,
            0.0,
            0.5,
        )?;
        range(
            "contact.solver_iterations",
            self.contact.solver_iterations as f64,
            1.0,
            1000.0,
        )?;
        range(
            "contact.solver_tolerance",
            self.contact.solver_tolerance,
            0.0,
            5.0,
        )?;
        range("contact.overlap_slop", self.contact.overlap_slop, 0.0, 0.05)?;
        range("contact.skin", self.contact.skin, 0.01, 1.0)?;
        range("contact.warm_start", self.contact.warm_start, 0.0, 1.0)?;
        range(
            "contact.restitution_rounds",
            self.contact.restitution_rounds as f64,
            1.0,
            16.0,
        )?;
        range(
            "contact.tangential_restitution",
            self.contact.tangential_restitution,
            0.0,
            1.0,
        )?;
        range(
            "drive.speed_m_s",
            self.drive.speed_m_s,
            SPEED_RANGE_M_S.0,
            SPEED_RANGE_M_S.1,
        )?;
        range(
            "drive.load_pa",
            self.drive.load_pa,
            LOAD_RANGE_PA.0,
            LOAD_RANGE_PA.1,
        )?;
        positive("time.step_s", self.time.step_s, 1e-9, 1e-4)?;
        let max_step = 0.02 * d / SPEED_RANGE_M_S.1.max(self.drive.speed_m_s);
        if self.time.step_s > max_step * 50.0 {
            return Err(field(
                "time.step_s",
                self.time.step_s,
                format!(
                    "must be at most {:.3e} s (a bead at the top speed moves 1 D in 50 steps)",
                    max_step * 50.0
                ),
            ));
        }
        let steps_per_block = self.whole_steps("measure.block_s", self.measure.block_s)?;
        let steps_per_sample = self.whole_steps("measure.sample_s", self.measure.sample_s)?;
        if steps_per_sample % steps_per_block != 0 {
            return Err(field(
                "measure.sample_s",
                self.measure.sample_s,
                format!(
                    "must be a whole multiple of measure.block_s = {}",
                    self.measure.block_s
                ),
            ));
        }
        range("measure.warmup_s", self.measure.warmup_s, 0.0, 1e6)?;
        range(
            "measure.profile_bins",
            self.measure.profile_bins as f64,
            1.0,
            1000.0,
        )?;
        range(
            "init.packing_fraction",
            self.init.packing_fraction,
            0.01,
            0.6,
        )?;
        range("init.speed_sd_m_s", self.init.speed_sd_m_s, 0.0, 100.0)?;
        positive(
            "init.compression_speed_m_s",
            self.init.compression_speed_m_s,
            1e-4,
            10.0,
        )?;
        self.validate_effects()?;
        self.validate_inventory()
    }

    fn validate_effects(&self) -> Result<(), TwinError> {
        let e = &self.effects;
        if let Effect::On(g) = &e.gravity {
            range(
                "effects.gravity.acceleration_m_s2",
                g.acceleration_m_s2,
                0.0,
                1000.0,
            )?;
        }
        if let Effect::On(f) = &e.bead_friction {
            range(
                "effects.bead_friction.coefficient",
                f.coefficient,
                0.0,
                10.0,
            )?;
        }
        if let Effect::On(f) = &e.wall_friction {
            range(
                "effects.wall_friction.coefficient",
                f.coefficient,
                0.0,
                10.0,
            )?;
        }
        if let Effect::On(lid) = &e.floating_lid {
            positive(
                "effects.floating_lid.areal_density_kg_m2",
                lid.areal_density_kg_m2,
                1e-6,
                1e6,
            )?;
            positive(
                "effects.floating_lid.servo_gain_m_s",
                lid.servo_gain_m_s,
                1e-9,
                1e3,
            )?;
            positive(
                "effects.floating_lid.servo_max_speed_m_s",
                lid.servo_max_speed_m_s,
                1e-9,
                1e2,
            )?;
            range(
                "effects.floating_lid.servo_filter_s",
                lid.servo_filter_s,
                0.0,
                1.0,
            )?;
            if lid.max_gap_m <= self.cell.gap_m {
                return Err(field(
                    "effects.floating_lid.max_gap_m",
                    lid.max_gap_m,
                    format!("must exceed cell.gap_m = {}", self.cell.gap_m),
                ));
            }
        }
        let no_side_walls = !e.side_walls.is_on();
        if no_side_walls && e.centripetal.is_on() {
            return Err(TwinError::SceneConflict(
                "effects.centripetal needs side walls: the curvature force pushes beads toward the outer wall, which a channel periodic in z does not have; set effects.centripetal=false or effects.side_walls=true".into(),
            ));
        }
        if no_side_walls && e.radial_speed_gradient.is_on() {
            return Err(TwinError::SceneConflict(
                "effects.radial_speed_gradient needs side walls (it is a floor speed varying across z between them)"
                    .into(),
            ));
        }
        if self.cell.boundary == Boundary::Periodic
            && (e.side_walls.is_on() || e.floating_lid.is_on())
        {
            return Err(TwinError::SceneConflict(
                "cell.boundary = \"periodic\" has no walls: set effects.side_walls=false and effects.floating_lid=false".into(),
            ));
        }
        if self.cell.boundary == Boundary::Periodic && e.wall_friction.is_on() {
            return Err(TwinError::SceneConflict(
                "cell.boundary = \"periodic\" has no walls: set effects.wall_friction=false".into(),
            ));
        }
        Ok(())
    }

    fn validate_inventory(&self) -> Result<(), TwinError> {
        // Both bounds come before anything is allocated: a hostile scene (a 10 m cell of
        // micron beads) would otherwise abort the engine's build on an allocation of
        // terabytes.
        let cells = self.grid_cells_bound();
        if cells > MAX_GRID_CELLS {
            return Err(field(
                "beads.diameter_m",
                self.beads.diameter_m,
                format!(
                    "makes the cell {} bead diameters cubed (cell.length_m x cell.width_m x height up to the lid's max_gap_m, over beads.diameter_m^3); at most {} (the neighbour grid's cells)",
                    number(cells),
                    number(MAX_GRID_CELLS)
                ),
            ));
        }
        let n = self.bead_count();
        if n as f64 > MAX_BEADS {
            return Err(field(
                "beads.solid_fraction",
                self.beads.solid_fraction,
                format!(
                    "gives {n} beads in this cell; at most {}",
                    number(MAX_BEADS)
                ),
            ));
        }
        if n == 0 {
            return Err(field(
                "beads.solid_fraction",
                self.beads.solid_fraction,
                "gives no beads in this cell".into(),
            ));
        }
        let fraction = n as f64 * self.bead_volume_m3()
            / (self.cell.length_m * self.cell.width_m * self.cell.gap_m);
        if fraction > 0.64 {
            return Err(field(
                "beads.count",
                n as f64,
                format!("fills {fraction:.3} of the nominal cell; at most 0.64 (random close packing) is allowed"),
            ));
        }
        Ok(())
    }

    fn whole_steps(&self, name: &str, duration_s: f64) -> Result<u64, TwinError> {
        positive(name, duration_s, self.time.step_s, 1e6)?;
        self.steps_in(duration_s).ok_or_else(|| {
            field(
                name,
                duration_s,
                format!(
                    "must be a whole multiple of time.step_s = {:e} s",
                    self.time.step_s
                ),
            )
        })
    }
}

fn field(name: &str, value: f64, allowed: String) -> TwinError {
    TwinError::SceneField {
        field: name.to_string(),
        value: number(value),
        allowed,
    }
}

/// `min <= value <= max` and finite.
fn range(name: &str, value: f64, min: f64, max: f64) -> Result<(), TwinError> {
    within(
        name,
        value,
        (min, max),
        format!("allowed range is [{}, {}]", number(min), number(max)),
    )
}

/// Like [`range`], for physical sizes whose bounds read better in exponent form.
fn positive(name: &str, value: f64, min: f64, max: f64) -> Result<(), TwinError> {
    within(
        name,
        value,
        (min, max),
        format!("allowed range is [{min:e}, {max:e}]"),
    )
}

fn within(
    name: &str,
    value: f64,
    (min, max): (f64, f64),
    allowed: String,
) -> Result<(), TwinError> {
    if value.is_finite() && value >= min && value <= max {
        Ok(())
    } else if !value.is_finite() {
        Err(field(
            name,
            value,
            format!("not a finite number; {allowed}"),
        ))
    } else {
        Err(field(name, value, allowed))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(sets: &[&str]) -> Vec<Override> {
        sets.iter().map(|t| t.parse().unwrap()).collect()
    }

    #[test]
    fn default_scene_is_the_paper_cell() {
        let s = Scene::default();
        s.validate().unwrap();
        assert_eq!(s.bead_count(), 5315);
    }

    #[test]
    fn empty_file_is_the_default_and_round_trips() {
        let s = Scene::from_toml("").unwrap();
        assert_eq!(s, Scene::default());
        assert_eq!(Scene::from_toml(&s.to_toml()).unwrap(), s);
    }

    #[test]
    fn the_calibration_hash_ignores_setpoints_and_bookkeeping_only() {
        let base = Scene::default();
        let hash = base.calibration_hash();
        assert_eq!(hash.len(), 16);
        let same = base
            .with_overrides(&parse(&[
                "name=other",
                "seed=7",
                "drive.speed_m_s=1.4",
                "drive.load_pa=2500",
                "init.packing_fraction=0.45",
                "measure.sample_s=2e-3",
                "measure.warmup_s=0.01",
            ]))
            .unwrap();
        assert_eq!(same.calibration_hash(), hash);
        for change in [
            "time.step_s=1e-6",
            "measure.block_s=1e-4",
            "beads.solid_fraction=0.58",
            "effects.gravity=false",
            "contact.restitution_bead=0.8",
            "contact.tangential_restitution=0.2",
        ] {
            let other = base.with_overrides(&parse(&[change])).unwrap();
            assert_ne!(other.calibration_hash(), hash, "{change}");
        }
    }

    #[test]
    fn former_absolute_thresholds_are_read_at_the_scenes_own_speed() {
        // 1 m/s trough: 1e-3 m/s reads as 1e-3 of the speed scale, and is not written back.
        let s = Scene::from_toml(
            "[drive]\nspeed_m_s = 1.0\n[contact]\nbounce_threshold_m_s = 1e-3\nsolver_tolerance_m_s = 2e-4\n",
        )
        .unwrap();
        assert_eq!(s.contact.bounce_threshold, 1e-3);
        assert_eq!(s.contact.solver_tolerance, 2e-4);
        assert_eq!(s.contact.bounce_threshold_m_s, None);
        let text = s.to_toml();
        assert!(!text.contains("threshold_m_s"), "{text}");
        assert_eq!(Scene::from_toml(&text).unwrap(), s);
        // The old defaults at the paper's 2 m/s are the new defaults.
        let old = Scene::from_toml(
            "[contact]\nbounce_threshold_m_s = 1e-3\nsolver_tolerance_m_s = 1e-4\n",
        )
        .unwrap();
        assert_eq!(old, Scene::default());
        // No speed scale at all: an absolute value cannot be read.
        let none = "[cell]\nboundary = \"periodic\"\n[drive]\nspeed_m_s = 0.0\n[init]\nspeed_sd_m_s = 0.0\n\
            [effects]\ngravity = false\ncentripetal = false\nside_walls = false\nfloating_lid = false\n\
            [contact]\nbounce_threshold_m_s = 1e-3\n";
        let e = Scene::from_toml(none).unwrap_err().to_string();
        assert!(e.contains("contact.bounce_threshold,"), "{e}");
        // Set on a scene in memory, the old field is refused, naming the new one.
        let mut s = Scene::default();
        s.contact.solver_tolerance_m_s = Some(1e-4);
        let e = s.validate().unwrap_err().to_string();
        assert!(e.contains("contact.solver_tolerance,"), "{e}");
    }

    #[test]
    fn the_speed_scale_is_the_largest_speed_of_the_scene() {
        let s = Scene::default();
        assert_eq!(s.speed_scale_m_s(2.0), 2.0);
        // The trough at rest: the free-fall speed over a diameter.
        assert_eq!(s.speed_scale_m_s(0.0), (9.81f64 * 0.787e-3).sqrt());
        let calm = s
            .with_overrides(&parse(&["effects.gravity=false", "init.speed_sd_m_s=0.01"]))
            .unwrap();
        assert_eq!(calm.speed_scale_m_s(0.0), 0.01);
    }

    #[test]
    fn unknown_keys_are_errors() {
        let e = Scene::from_toml("[cell]\ngap_mm = 4\n").unwrap_err();
        assert!(e.to_string().contains("gap_mm"), "{e}");
    }

    #[test]
    fn bad_value_names_field_value_and_range() {
        let e = Scene::from_toml("[contact]\nrestitution_bead = 1.5\n").unwrap_err();
        let text = e.to_string();
        assert!(
            text.contains("contact.restitution_bead")
                && text.contains("1.5")
                && text.contains("[0, 1]"),
            "{text}"
        );
    }

    #[test]
    fn block_must_be_whole_steps() {
        let e = Scene::from_toml("[measure]\nblock_s = 5.1e-5\n").unwrap_err();
        assert!(e.to_string().contains("measure.block_s"), "{e}");
    }

    #[test]
    fn overrides_switch_effects_and_set_fields() {
        let s = Scene::default();
        let sets: Vec<Override> = [
            "effects.gravity=false",
            "drive.speed_m_s=2.8",
            "cell.gap_m=4e-3",
        ]
        .iter()
        .map(|t| t.parse().unwrap())
        .collect();
        let s2 = s.with_overrides(&sets).unwrap();
        assert_eq!(s2.effects.gravity, Effect::Off);
        assert_eq!(s2.drive.speed_m_s, 2.8);
        let on: Override = "effects.gravity=true".parse().unwrap();
        assert_eq!(
            s2.with_overrides(&[on]).unwrap().effects.gravity,
            Effect::On(Gravity::default())
        );
        let bad: Override = "drive.speed=2".parse().unwrap();
        assert!(s
            .with_overrides(&[bad])
            .unwrap_err()
            .to_string()
            .contains("unknown key `speed`"));
    }

    #[test]
    fn centripetal_without_side_walls_is_a_conflict() {
        let e = Scene::from_toml("[effects]\nside_walls = false\n").unwrap_err();
        assert!(matches!(e, TwinError::SceneConflict(_)), "{e}");
    }
}
