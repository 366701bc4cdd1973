//! A calibration: what the surrogate knows of a scene, fitted from particle runs, with its
//! provenance and its stated error. Serde, to be kept as a file in the repository.

use serde::{Deserialize, Serialize};

use crate::measure::DaqSample;
use crate::scene::{Effect, Scene};
use crate::setpoint::{Envelope, SetpointKind};
use crate::TwinError;

/// The channels the surrogate models; the others follow from them (solid fraction from the
/// film, section forces, supporting load and torque from the stresses). Named as the particle
/// twin's summary names them (`simulate --json`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum Channel {
    #[serde(rename = "film_thickness_m")]
    FilmThickness,
    #[serde(rename = "normal_stress_pa.bottom")]
    BottomNormal,
    #[serde(rename = "shear_stress_pa.bottom")]
    BottomShear,
    #[serde(rename = "normal_stress_pa.top")]
    TopNormal,
    #[serde(rename = "shear_stress_pa.top")]
    TopShear,
    #[serde(rename = "normal_stress_pa.inner")]
    InnerNormal,
    #[serde(rename = "shear_stress_pa.inner")]
    InnerShear,
    #[serde(rename = "normal_stress_pa.outer")]
    OuterNormal,
    #[serde(rename = "shear_stress_pa.outer")]
    OuterShear,
    #[serde(rename = "granular_temperature_m2_s2")]
    GranularTemperature,
}

/// How many [`Channel`]s there are.
pub const CHANNELS: usize = 10;

/// What a channel is made dimensionless with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Quantity {
    Film,
    Stress,
    Temperature,
}

impl Channel {
    pub const ALL: [Channel; CHANNELS] = [
        Channel::FilmThickness,
        Channel::BottomNormal,
        Channel::BottomShear,
        Channel::TopNormal,
        Channel::TopShear,
        Channel::InnerNormal,
        Channel::InnerShear,
        Channel::OuterNormal,
        Channel::OuterShear,
        Channel::GranularTemperature,
    ];

    /// Its path in the particle twin's summary (`shear_stress_pa.top`).
    pub fn path(self) -> &'static str {
        match self {
            Channel::FilmThickness => "film_thickness_m",
            Channel::BottomNormal => "normal_stress_pa.bottom",
            Channel::BottomShear => "shear_stress_pa.bottom",
            Channel::TopNormal => "normal_stress_pa.top",
            Channel::TopShear => "shear_stress_pa.top",
            Channel::InnerNormal => "normal_stress_pa.inner",
            Channel::InnerShear => "shear_stress_pa.inner",
            Channel::OuterNormal => "normal_stress_pa.outer",
            Channel::OuterShear => "shear_stress_pa.outer",
            Channel::GranularTemperature => "granular_temperature_m2_s2",
        }
    }

    /// The metadata key of its stated error.
    pub fn stated_error_key(self) -> &'static str {
        match self {
            Channel::FilmThickness => "stated_error.film_thickness_m",
            Channel::BottomNormal => "stated_error.normal_stress_pa.bottom",
            Channel::BottomShear => "stated_error.shear_stress_pa.bottom",
            Channel::TopNormal => "stated_error.normal_stress_pa.top",
            Channel::TopShear => "stated_error.shear_stress_pa.top",
            Channel::InnerNormal => "stated_error.normal_stress_pa.inner",
            Channel::InnerShear => "stated_error.shear_stress_pa.inner",
            Channel::OuterNormal => "stated_error.normal_stress_pa.outer",
            Channel::OuterShear => "stated_error.shear_stress_pa.outer",
            Channel::GranularTemperature => "stated_error.granular_temperature_m2_s2",
        }
    }

    /// Position in [`Channel::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// The wall stress it is, as `(wall, 0 = normal | 1 = shear)` in the order floor, lid,
    /// inner, outer.
    pub(crate) fn stress(self) -> Option<(usize, usize)> {
        match self {
            Channel::BottomNormal => Some((0, 0)),
            Channel::BottomShear => Some((0, 1)),
            Channel::TopNormal => Some((1, 0)),
            Channel::TopShear => Some((1, 1)),
            Channel::InnerNormal => Some((2, 0)),
            Channel::InnerShear => Some((2, 1)),
            Channel::OuterNormal => Some((3, 0)),
            Channel::OuterShear => Some((3, 1)),
            Channel::FilmThickness | Channel::GranularTemperature => None,
        }
    }

    pub(crate) fn quantity(self) -> Quantity {
        match self {
            Channel::FilmThickness => Quantity::Film,
            Channel::GranularTemperature => Quantity::Temperature,
            _ => Quantity::Stress,
        }
    }

    /// A side-wall channel (absent when the channel is periodic across z).
    pub fn is_side_wall(self) -> bool {
        matches!(self.stress(), Some((wall, _)) if wall >= 2)
    }

    /// Its value in a DAQ sample (`None`: a side wall the scene does not have).
    pub fn of_sample(self, s: &DaqSample) -> Option<f64> {
        let wall = |w: usize| match w {
            0 => Some(s.bottom),
            1 => Some(s.top),
            2 => s.inner,
            _ => s.outer,
        };
        match self.stress() {
            Some((w, k)) => wall(w).map(|r| if k == 0 { r.normal_pa } else { r.shear_pa }),
            None if self == Channel::FilmThickness => Some(s.film_thickness_m),
            None => Some(s.granular_temperature_m2_s2),
        }
    }
}

/// How the lid is held in the calibrated scene.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Control {
    /// The lid floats under the load setpoint: the envelope spans speed x load.
    LoadControl,
    /// A fixed gap: the envelope spans the speed (the load setpoint is ignored, as by the
    /// particle twin).
    FixedGap { gap_m: f64 },
}

impl Control {
    pub fn of_scene(scene: &Scene) -> Control {
        match scene.effects.floating_lid {
            Effect::On(_) => Control::LoadControl,
            Effect::Off => Control::FixedGap {
                gap_m: scene.cell.gap_m,
            },
        }
    }
}

/// The scales the laws are written in.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Similarity {
    pub bead_diameter_m: f64,
    pub bead_density_kg_m3: f64,
    /// 0 without gravity.
    pub gravity_m_s2: f64,
    /// The laws are polynomials in `x - x_ref` (the centre of the fitted runs).
    pub x_ref: f64,
}

/// A fitted law: `sum_k coefficients[k] (x - x_ref)^k + gravity G`.
///
/// Under load control `x = ln(U / sqrt(P / rho))`, the scaled speed: rigid spheres have no
/// time scale of their own, so without gravity every dimensionless channel depends on `U` and
/// `P` through it alone (the inertial number `I = (U / H) D / sqrt(P / rho)` is it times
/// `D / H`, and shear / P = mu(I) is such a law). `G = rho g D / P` carries what gravity adds
/// (the bed's weight on the floor). With a fixed gap `x = ln(U / (1 m/s))` and `G = 0`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Law {
    pub coefficients: Vec<f64>,
    #[serde(default)]
    pub gravity: f64,
}

impl Law {
    pub fn eval(&self, dx: f64, g: f64) -> f64 {
        self.coefficients
            .iter()
            .rev()
            .fold(0.0, |acc, c| acc * dx + c)
            + self.gravity * g
    }
}

/// How well a channel's steady law fits its runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChannelFit {
    /// Runs fitted.
    pub points: usize,
    /// Parameters of the law.
    pub parameters: usize,
    /// Sum of squared residuals in units of their standard errors, per degree of freedom
    /// (`None`: as many parameters as runs, so the law passes through every run).
    pub chi2_per_dof: Option<f64>,
    /// Largest residual in units of its run's standard error.
    pub max_abs_z: f64,
    /// Largest residual relative to its run's mean.
    pub max_relative_residual: f64,
}

/// Where a stated error comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ErrorBasis {
    /// Runs held out of the fit.
    HeldOut,
    /// The fitted runs themselves (no run was held out: optimistic).
    FitPoints,
}

/// The error the surrogate states for a channel's steady mean: the largest deviation of the
/// law from the particle runs it is judged against.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatedError {
    /// Largest |law - run mean| / |run mean|.
    pub relative: f64,
    /// Largest |law - run mean|, in the channel's unit.
    pub absolute: f64,
    pub basis: ErrorBasis,
    pub points: usize,
}

/// One channel's calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChannelCalibration {
    pub channel: Channel,
    /// Steady mean over its scale: film / D, stress / P, temperature / (P / rho) under load
    /// control; stress / (rho U^2), temperature / U^2 with a fixed gap.
    pub mean: Law,
    /// `ln(block sd / scale)`; `None`: the runs showed no fluctuation.
    pub sd: Option<Law>,
    /// `ln(tau_int U / D)`, `tau_int` the integrated autocorrelation time of the block
    /// series; `None`: uncorrelated blocks.
    pub correlation: Option<Law>,
    /// First-order lag of the channel behind its target after a step, s.
    #[serde(default)]
    pub lag_s: f64,
    /// Excess of the target per unit of the film's relative dilation still to come:
    /// target = steady x (1 + overshoot x (H* - H) / H*).
    #[serde(default)]
    pub overshoot: f64,
    pub fit: ChannelFit,
    pub stated_error: StatedError,
}

/// The film's step response under load control (first-order, toward the steady film).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Transient {
    /// Time constant while the film grows (the bed dilates), s; `None`: not calibrated, the
    /// film follows at once.
    pub dilation_time_s: Option<f64>,
    /// Time constant while the film shrinks (the bed compacts), s.
    pub compaction_time_s: Option<f64>,
}

/// The calibrated envelope of the operating point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CalibratedEnvelope {
    pub speed_m_s: [f64; 2],
    /// `None` with a fixed gap.
    pub load_pa: Option<[f64; 2]>,
}

/// Where a calibration comes from.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Provenance {
    /// The scene's name.
    pub scene: String,
    /// [`Scene::calibration_hash`] of the scene the runs were made in.
    pub scene_hash: String,
    /// Hash of the physics code (`twin/src`) the runs were made with.
    pub physics_hash: String,
    /// Version (`git describe`) of the build.
    pub version: String,
    /// The steady runs fitted, by label.
    pub runs: Vec<String>,
    /// The steady runs held out to judge the fit.
    pub held_out: Vec<String>,
    /// The step runs (ensembles) the transients were fitted from.
    pub step_runs: Vec<String>,
    /// CPU time the runs cost, core-seconds.
    pub cpu_budget_s: f64,
    /// The command that made it.
    pub made_by: String,
}

/// A surrogate calibration of one scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    pub name: String,
    pub provenance: Provenance,
    pub control: Control,
    pub similarity: Similarity,
    /// The averaging block of the runs (the surrogate's period; fluctuations are per block).
    pub block_s: f64,
    pub envelope: CalibratedEnvelope,
    pub transient: Transient,
    pub channels: Vec<ChannelCalibration>,
}

/// A channel's steady statistics at an operating point, as the calibration predicts them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction {
    pub mean: f64,
    /// Standard deviation across blocks.
    pub sd: f64,
    /// Integrated autocorrelation time of the block series, s.
    pub correlation_time_s: f64,
}

impl Calibration {
    pub fn channel(&self, channel: Channel) -> Option<&ChannelCalibration> {
        self.channels.iter().find(|c| c.channel == channel)
    }

    /// The similarity variable `x` of an operating point (see [`Law`]).
    pub fn variable(&self, speed_m_s: f64, load_pa: f64) -> f64 {
        match self.control {
            Control::LoadControl => {
                (speed_m_s / (load_pa / self.similarity.bead_density_kg_m3).sqrt()).ln()
            }
            Control::FixedGap { .. } => speed_m_s.ln(),
        }
    }

    /// The gravity number `G = rho g D / P` (0 with a fixed gap).
    pub fn gravity_number(&self, load_pa: f64) -> f64 {
        let s = &self.similarity;
        match self.control {
            Control::LoadControl => {
                s.bead_density_kg_m3 * s.gravity_m_s2 * s.bead_diameter_m / load_pa
            }
            Control::FixedGap { .. } => 0.0,
        }
    }

    /// What a channel's value is divided by to make it dimensionless.
    pub(crate) fn scale(&self, quantity: Quantity, speed_m_s: f64, load_pa: f64) -> f64 {
        let s = &self.similarity;
        match (self.control, quantity) {
            (_, Quantity::Film) => s.bead_diameter_m,
            (Control::LoadControl, Quantity::Stress) => load_pa,
            (Control::LoadControl, Quantity::Temperature) => load_pa / s.bead_density_kg_m3,
            (Control::FixedGap { .. }, Quantity::Stress) => {
                s.bead_density_kg_m3 * speed_m_s * speed_m_s
            }
            (Control::FixedGap { .. }, Quantity::Temperature) => speed_m_s * speed_m_s,
        }
    }

    /// The steady statistics of `channel` at an operating point.
    pub fn predict(&self, channel: Channel, speed_m_s: f64, load_pa: f64) -> Option<Prediction> {
        let c = self.channel(channel)?;
        let dx = self.variable(speed_m_s, load_pa) - self.similarity.x_ref;
        let g = self.gravity_number(load_pa);
        let scale = self.scale(channel.quantity(), speed_m_s, load_pa);
        let time_scale = self.similarity.bead_diameter_m / speed_m_s;
        Some(Prediction {
            mean: scale * c.mean.eval(dx, g),
            sd: c.sd.as_ref().map_or(0.0, |l| scale * l.eval(dx, 0.0).exp()),
            correlation_time_s: c
                .correlation
                .as_ref()
                .map_or(0.0, |l| time_scale * l.eval(dx, 0.0).exp()),
        })
    }

    /// The range the surrogate narrows a setpoint to, named for refusals.
    pub fn envelope(&self, kind: SetpointKind) -> Option<Envelope> {
        let [min, max] = match kind {
            SetpointKind::Speed => self.envelope.speed_m_s,
            SetpointKind::Load => self.envelope.load_pa?,
        };
        Some(Envelope {
            min,
            max,
            name: format!(
                "the calibrated envelope of the surrogate tier (calibration `{}`)",
                self.name
            ),
        })
    }

    /// The channels a scene needs: film under load control, floor and lid stresses, the
    /// side walls when it has them, granular temperature.
    pub fn required_channels(scene: &Scene) -> Vec<Channel> {
        let side = scene.effects.side_walls.is_on();
        let load = scene.effects.floating_lid.is_on();
        Channel::ALL
            .into_iter()
            .filter(|c| (load || *c != Channel::FilmThickness) && (side || !c.is_side_wall()))
            .collect()
    }

    /// Whether this calibration was made for `scene` (same [`Scene::calibration_hash`], lid
    /// control, averaging block and channels) and is whole (finite laws, a proper envelope).
    pub fn fits(&self, scene: &Scene) -> Result<(), TwinError> {
        let bad = |reason: String| {
            Err(TwinError::Calibration(format!(
                "calibration `{}`: {reason}",
                self.name
            )))
        };
        let hash = scene.calibration_hash();
        if self.provenance.scene_hash != hash {
            return bad(format!(
                "made for scene `{}` (calibration hash {}), not for scene `{}` (calibration hash {hash}); calibrate this scene or run another tier",
                self.provenance.scene, self.provenance.scene_hash, scene.name
            ));
        }
        if self.control != Control::of_scene(scene) {
            return bad(format!(
                "made with {:?}, the scene has {:?}",
                self.control,
                Control::of_scene(scene)
            ));
        }
        if self.block_s != scene.measure.block_s {
            return bad(format!(
                "made with averaging blocks of {} s, the scene's are {} s (measure.block_s)",
                self.block_s, scene.measure.block_s
            ));
        }
        for channel in Calibration::required_channels(scene) {
            if self.channel(channel).is_none() {
                return bad(format!("has no law for {}", channel.path()));
            }
        }
        self.validate()
    }

    /// Finite laws and time constants, positive scales, a proper envelope, unique channels.
    pub fn validate(&self) -> Result<(), TwinError> {
        let bad = |reason: String| {
            Err(TwinError::Calibration(format!(
                "calibration `{}`: {reason}",
                self.name
            )))
        };
        let s = &self.similarity;
        let positive = [s.bead_diameter_m, s.bead_density_kg_m3, self.block_s];
        let scales_ok = positive.iter().all(|x| x.is_finite() && *x > 0.0)
            && s.gravity_m_s2.is_finite()
            && s.gravity_m_s2 >= 0.0
            && s.x_ref.is_finite();
        if !scales_ok {
            return bad("bead diameter, density and block must be positive, gravity >= 0".into());
        }
        let proper = |[lo, hi]: [f64; 2], common: (f64, f64)| {
            lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi && hi <= common.1
        };
        let e = &self.envelope;
        let load_ok = match (self.control, e.load_pa) {
            (Control::LoadControl, Some(l)) => proper(l, SetpointKind::Load.range()),
            (Control::FixedGap { .. }, None) => true,
            _ => false,
        };
        if !proper(e.speed_m_s, SetpointKind::Speed.range()) || !load_ok {
            return bad(format!("envelope {e:?} is not a range inside the common setpoint ranges (a load range under load control only)"));
        }
        let t = &self.transient;
        for tau in [t.dilation_time_s, t.compaction_time_s]
            .into_iter()
            .flatten()
        {
            if !(tau.is_finite() && tau >= 0.0) {
                return bad(format!("film time constant {tau} s is not >= 0"));
            }
        }
        for (k, c) in self.channels.iter().enumerate() {
            if self.channels[..k].iter().any(|o| o.channel == c.channel) {
                return bad(format!("{} is calibrated twice", c.channel.path()));
            }
            let laws = [Some(&c.mean), c.sd.as_ref(), c.correlation.as_ref()];
            let finite = laws.into_iter().flatten().all(|l| {
                !l.coefficients.is_empty()
                    && l.coefficients
                        .iter()
                        .chain([&l.gravity])
                        .all(|x| x.is_finite())
            });
            let whole = finite && c.lag_s.is_finite() && c.lag_s >= 0.0 && c.overshoot.is_finite();
            if !whole {
                return bad(format!(
                    "{}: a law without finite coefficients, or a lag that is not >= 0",
                    c.channel.path()
                ));
            }
        }
        Ok(())
    }
}
