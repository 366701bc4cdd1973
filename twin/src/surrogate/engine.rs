//! The surrogate as an [`Engine`]: one period is one averaging block.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use super::calibration::{Calibration, Channel, Control, ErrorBasis, CHANNELS};
use super::response::{Response, Targets};
use crate::blocks::{self, BlockEngine, Blocks, Run};
use crate::engine::{Checkpoint, Cost, Engine, Identity, Payload, Summary};
use crate::measure::{BlockReading, DaqSample};
use crate::scene::{Scene, MAX_SIM_TIME_S};
use crate::setpoint::{Envelope, SetpointKind};
use crate::{StabilityWarning, TwinError};

/// The generator stream of the surrogate's noise (the packing uses stream 0 of the seed).
const NOISE_STREAM: u64 = 0x5375_7272;

/// The surrogate's checkpoint: setpoints, response, noise and the generator's position.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SurrogateCheckpoint {
    /// The calibration it ran on, by name and scene hash; only the same restores it.
    pub calibration: String,
    pub scene_hash: String,
    pub speed_m_s: f64,
    pub load_pa: f64,
    pub response: Response,
    /// Each channel's noise in units of its standard deviation, by [`Channel::index`].
    pub noise: Vec<f64>,
    pub seed: u64,
    /// Words the generator has produced.
    pub rng_words: u64,
    pub periods: u64,
    /// The blocks of the DAQ period under way.
    pub sample_blocks: Vec<BlockReading>,
}

/// The per-block noise of every channel at the current operating point.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Noise {
    sd: [f64; CHANNELS],
    /// AR(1) coefficient per block, and the innovation's weight `sqrt(1 - phi^2)`.
    phi: [f64; CHANNELS],
    kick: [f64; CHANNELS],
}

impl Noise {
    fn at(calibration: &Calibration, speed_m_s: f64, load_pa: f64) -> Noise {
        let mut n = Noise {
            sd: [0.0; CHANNELS],
            phi: [0.0; CHANNELS],
            kick: [1.0; CHANNELS],
        };
        for c in &calibration.channels {
            let k = c.channel.index();
            let p = calibration
                .predict(c.channel, speed_m_s, load_pa)
                .expect("calibrated");
            // An AR(1) series has tau_int = (1 + phi) / (2 (1 - phi)) blocks.
            let tau_blocks = (p.correlation_time_s / calibration.block_s).max(0.5);
            let phi = (2.0 * tau_blocks - 1.0) / (2.0 * tau_blocks + 1.0);
            n.sd[k] = p.sd;
            n.phi[k] = phi;
            n.kick[k] = (1.0 - phi * phi).sqrt();
        }
        n
    }
}

/// The `surrogate` tier.
pub struct Surrogate {
    scene: Scene,
    calibration: Calibration,
    blocks: Blocks,
    /// Channels it publishes (calibrated, and the side walls only if the scene has them).
    channels: Vec<Channel>,
    gap_m: f64,
    targets: Targets,
    noise: Noise,
    rng: ChaCha8Rng,
    state: SurrogateCheckpoint,
    origin: SurrogateCheckpoint,
}

impl Surrogate {
    pub const TIER: &'static str = "surrogate";

    /// The surrogate of `scene` from `calibration` (refused if it was made for another
    /// scene), steady at the scene's setpoints (refused outside the calibrated envelope).
    pub fn new(scene: &Scene, calibration: &Calibration) -> Result<Surrogate, TwinError> {
        scene.validate()?;
        calibration.fits(scene)?;
        let gap_m = match calibration.control {
            Control::FixedGap { gap_m } => gap_m,
            Control::LoadControl => scene.cell.gap_m,
        };
        let (speed, load) = (scene.drive.speed_m_s, scene.drive.load_pa);
        let targets = Targets::at(calibration, speed, load);
        let mut rng = ChaCha8Rng::seed_from_u64(scene.seed);
        rng.set_stream(NOISE_STREAM);
        // Start in the stationary state: noise drawn from its own distribution.
        let noise: Vec<f64> = (0..CHANNELS).map(|_| rng.sample(StandardNormal)).collect();
        let state = SurrogateCheckpoint {
            calibration: calibration.name.clone(),
            scene_hash: calibration.provenance.scene_hash.clone(),
            speed_m_s: speed,
            load_pa: load,
            response: Response::steady(&targets, gap_m),
            noise,
            seed: scene.seed,
            rng_words: 0,
            periods: 0,
            sample_blocks: Vec::new(),
        };
        let mut surrogate = Surrogate {
            scene: scene.clone(),
            channels: Calibration::required_channels(scene),
            blocks: Blocks::new(scene, calibration.block_s),
            gap_m,
            noise: Noise::at(calibration, speed, load),
            targets,
            rng,
            state: state.clone(),
            origin: state,
            calibration: calibration.clone(),
        };
        surrogate.check(SetpointKind::Speed, speed)?;
        surrogate.check(SetpointKind::Load, load)?;
        surrogate.state.rng_words = word_position(&surrogate.rng);
        let start = surrogate.state.clone();
        surrogate.start_from(start);
        Ok(surrogate)
    }

    fn start_from(&mut self, state: SurrogateCheckpoint) {
        self.targets = Targets::at(&self.calibration, state.speed_m_s, state.load_pa);
        self.noise = Noise::at(&self.calibration, state.speed_m_s, state.load_pa);
        self.rng = ChaCha8Rng::seed_from_u64(state.seed);
        self.rng.set_stream(NOISE_STREAM);
        self.rng.set_word_pos(state.rng_words as u128);
        self.blocks.restart(state.periods);
        self.origin = state.clone();
        self.state = state;
    }
}

impl BlockEngine for Surrogate {
    fn advance_block(&mut self) -> Option<DaqSample> {
        let means = self.state.response.advance(&self.targets);
        let mut value = [0.0; CHANNELS];
        for &c in &self.channels {
            let k = c.index();
            let x = &mut self.state.noise[k];
            let kick: f64 = self.rng.sample(StandardNormal);
            *x = self.noise.phi[k] * *x + self.noise.kick[k] * kick;
            value[k] = means[k] + self.noise.sd[k] * *x;
        }
        let film = match self.calibration.control {
            Control::LoadControl => value[Channel::FilmThickness.index()],
            Control::FixedGap { .. } => self.gap_m,
        };
        let mut stress_pa = [[0.0; 2]; 4];
        for &c in &self.channels {
            if let Some((wall, k)) = c.stress() {
                stress_pa[wall][k] = value[c.index()];
            }
        }
        let block = BlockReading {
            stress_pa,
            film_thickness_m: film,
            speed_m_s: self.state.speed_m_s,
            load_pa: self.state.load_pa,
            solid_fraction: self.blocks.geometry.solid_fraction(film),
            temperature_m2_s2: value[Channel::GranularTemperature.index()],
        };
        self.state.periods += 1;
        self.blocks
            .close(self.state.periods, block, &mut self.state.sample_blocks)
    }

    fn blocks_mut(&mut self) -> &mut Blocks {
        &mut self.blocks
    }
}

/// The generator's position in words (a run would need 1e19 words to pass u64).
fn word_position(rng: &ChaCha8Rng) -> u64 {
    u64::try_from(rng.get_word_pos()).expect("fewer than 2^64 words drawn")
}

impl Engine for Surrogate {
    fn identity(&self) -> Identity {
        Identity {
            tier: Self::TIER,
            engine: Self::TIER,
            scene: self.scene.name.clone(),
        }
    }

    fn metadata(&self) -> Vec<(&'static str, String)> {
        let c = &self.calibration;
        let p = &c.provenance;
        let mut meta = vec![
            ("period_s", self.blocks.block_s.to_string()),
            ("calibration", c.name.clone()),
            ("calibration_scene_hash", p.scene_hash.clone()),
            ("calibration_physics_hash", p.physics_hash.clone()),
            ("calibration_runs", p.runs.len().to_string()),
            ("calibration_cpu_budget_s", p.cpu_budget_s.to_string()),
        ];
        for channel in &self.channels {
            let e = &c.channel(*channel).expect("required").stated_error;
            let basis = match e.basis {
                ErrorBasis::HeldOut => "held-out runs",
                ErrorBasis::FitPoints => "fitted runs, none held out",
            };
            meta.push((
                channel.stated_error_key(),
                format!("{:.2} % ({} {basis})", 100.0 * e.relative, e.points),
            ));
        }
        meta
    }

    fn period_s(&self) -> f64 {
        self.blocks.block_s
    }

    fn periods(&self) -> u64 {
        self.state.periods
    }

    fn envelope(&self, kind: SetpointKind) -> Option<Envelope> {
        self.calibration.envelope(kind)
    }

    fn apply_checked(&mut self, kind: SetpointKind, value: f64) -> Result<(), TwinError> {
        match kind {
            SetpointKind::Speed => self.state.speed_m_s = value,
            SetpointKind::Load => self.state.load_pa = value,
        }
        let (speed, load) = (self.state.speed_m_s, self.state.load_pa);
        self.targets = Targets::at(&self.calibration, speed, load);
        self.noise = Noise::at(&self.calibration, speed, load);
        Ok(())
    }

    fn step(&mut self) -> Option<DaqSample> {
        blocks::step(self)
    }

    fn advance_to(&mut self, time_s: f64) -> Vec<DaqSample> {
        blocks::advance_to(self, time_s)
    }

    fn within(&mut self, body: &mut (dyn FnMut(&mut dyn Engine) + Send)) {
        body(self)
    }

    fn warnings(&self) -> Vec<StabilityWarning> {
        Vec::new()
    }

    fn cost(&self) -> Cost {
        self.blocks.cost(self.state.periods)
    }

    fn summary(&self) -> Summary {
        let run = Run {
            tier: Self::TIER,
            periods: self.state.periods,
            speed_m_s: self.state.speed_m_s,
            load_pa: self.state.load_pa,
            solves: None,
        };
        self.blocks.summary(&self.scene, run, Vec::new())
    }

    fn checkpoint(&self) -> Checkpoint {
        let mut state = self.state.clone();
        state.rng_words = word_position(&self.rng);
        Checkpoint {
            tier: Self::TIER.to_string(),
            scene: self.scene.name.clone(),
            time_s: self.time_s(),
            payload: Payload::Surrogate(Box::new(state)),
        }
    }

    fn restore(&mut self, checkpoint: &Checkpoint) -> Result<(), TwinError> {
        let state = match &checkpoint.payload {
            Payload::Surrogate(state) if checkpoint.tier == Self::TIER => state,
            _ => {
                return Err(TwinError::CheckpointTier {
                    found: checkpoint.tier.clone(),
                    engine: Self::TIER.to_string(),
                })
            }
        };
        let c = &self.calibration;
        if state.calibration != c.name || state.scene_hash != c.provenance.scene_hash {
            return Err(TwinError::State(format!(
                "the surrogate checkpoint was made on calibration `{}`, this engine runs `{}`",
                state.calibration, c.name
            )));
        }
        self.check(SetpointKind::Speed, state.speed_m_s)?;
        self.check(SetpointKind::Load, state.load_pa)?;
        let values = [state.response.film_m]
            .into_iter()
            .chain(state.response.level.iter().copied())
            .chain(state.noise.iter().copied());
        let time_s = state.periods as f64 * self.blocks.block_s;
        if state.response.level.len() != CHANNELS
            || state.noise.len() != CHANNELS
            || !values.into_iter().all(f64::is_finite)
            || time_s > MAX_SIM_TIME_S
        {
            return Err(TwinError::State(format!(
                "the surrogate checkpoint must hold {CHANNELS} finite levels and noises and a sim time within 1e8 s"
            )));
        }
        self.blocks.check_sample(&state.sample_blocks)?;
        self.start_from((**state).clone());
        Ok(())
    }

    fn reset(&mut self) -> Result<(), TwinError> {
        let origin = self.origin.clone();
        self.start_from(origin);
        Ok(())
    }
}
