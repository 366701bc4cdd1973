//! What the engines without particles (the surrogate, the continuum tier) share: they advance
//! one averaging block (`measure.block_s`) per period, a DAQ sample is the mean of its blocks
//! as in the particle twin, their statistics are a bounded [`ChannelRecord`], and a block costs
//! less than reading the clock twice, so a run of blocks is timed as a whole.

use std::time::Instant;

use crate::engine::{Cost, Engine, ModelSummary, Summary};
use crate::measure::{BlockReading, ChannelRecord, DaqSample, MeterGeometry};
use crate::pipeline::unmeasured;
use crate::{Scene, TwinError};

/// The DAQ, statistics and cost of an engine that advances in blocks.
#[derive(Debug, Clone)]
pub(crate) struct Blocks {
    pub geometry: MeterGeometry,
    pub block_s: f64,
    blocks_per_sample: usize,
    warmup_blocks: u64,
    record: ChannelRecord,
    /// Blocks after this period are recorded (the warm-up is over).
    record_from: u64,
    /// The period statistics and cost start from (built, restored or reset).
    start: u64,
    wall_time_s: f64,
}

impl Blocks {
    pub fn new(scene: &Scene, block_s: f64) -> Blocks {
        let geometry = MeterGeometry::of(scene, scene.bead_count());
        Blocks {
            geometry,
            block_s,
            blocks_per_sample: (scene.measure.sample_s / block_s).round() as usize,
            warmup_blocks: (scene.measure.warmup_s / block_s).round() as u64,
            record: ChannelRecord::new(geometry),
            record_from: 0,
            start: 0,
            wall_time_s: 0.0,
        }
    }

    /// Statistics and cost start again at `periods` (after the scene's warm-up).
    pub fn restart(&mut self, periods: u64) {
        self.record = ChannelRecord::new(self.geometry);
        self.record_from = periods + self.warmup_blocks;
        self.start = periods;
        self.wall_time_s = 0.0;
    }

    /// Wall time spent outside the blocks (a continuum solve).
    pub fn add_wall_time(&mut self, seconds: f64) {
        self.wall_time_s += seconds;
    }

    /// The block that ended period `periods` joins the record and the DAQ period under way
    /// (`sample`); returns the sample when that period is complete.
    pub fn close(
        &mut self,
        periods: u64,
        block: BlockReading,
        sample: &mut Vec<BlockReading>,
    ) -> Option<DaqSample> {
        if periods > self.record_from {
            self.record.push(&block);
        }
        sample.push(block);
        (sample.len() == self.blocks_per_sample).then(|| {
            let daq = self.geometry.sample(periods as f64 * self.block_s, sample);
            sample.clear();
            daq
        })
    }

    /// A checkpoint's DAQ period under way must be shorter than a period.
    pub fn check_sample(&self, sample: &[BlockReading]) -> Result<(), TwinError> {
        if sample.len() < self.blocks_per_sample {
            Ok(())
        } else {
            Err(TwinError::State(format!(
                "the checkpoint holds {} blocks of a DAQ period of {}",
                sample.len(),
                self.blocks_per_sample
            )))
        }
    }

    pub fn cost(&self, periods: u64) -> Cost {
        Cost {
            sim_time_s: (periods - self.start) as f64 * self.block_s,
            wall_time_s: self.wall_time_s,
            particle_steps: None,
        }
    }

    /// The run's summary; `warnings` are the engine's own, the "no measurement" one added.
    pub fn summary(&self, scene: &Scene, run: Run, mut warnings: Vec<String>) -> Summary {
        let cost = self.cost(run.periods);
        let time_s = run.periods as f64 * self.block_s;
        warnings.extend(unmeasured(scene, time_s, self.record.blocks() as usize));
        Summary::Model(Box::new(ModelSummary {
            tier: run.tier,
            periods: run.periods - self.start,
            sim_time_s: time_s,
            wall_time_s: self.wall_time_s,
            real_time_factor: cost.real_time_factor(),
            trough_speed_m_s: run.speed_m_s,
            load_setpoint_pa: run.load_pa,
            channels: self.record.summary(),
            solves: run.solves,
            warnings,
        }))
    }
}

/// What a summary says of the engine besides its statistics.
pub(crate) struct Run {
    pub tier: &'static str,
    pub periods: u64,
    pub speed_m_s: f64,
    pub load_pa: f64,
    pub solves: Option<u64>,
}

/// An engine that advances in [`Blocks`].
pub(crate) trait BlockEngine: Engine {
    /// One block, untimed.
    fn advance_block(&mut self) -> Option<DaqSample>;

    fn blocks_mut(&mut self) -> &mut Blocks;
}

/// [`Engine::step`] of a block engine: one block, timed.
pub(crate) fn step(engine: &mut impl BlockEngine) -> Option<DaqSample> {
    let started = Instant::now();
    let sample = engine.advance_block();
    engine
        .blocks_mut()
        .add_wall_time(started.elapsed().as_secs_f64());
    sample
}

/// [`Engine::advance_to`] of a block engine, timed as a whole.
pub(crate) fn advance_to(engine: &mut impl BlockEngine, time_s: f64) -> Vec<DaqSample> {
    let started = Instant::now();
    let target = (time_s / engine.period_s()).round() as u64;
    let mut samples = Vec::new();
    while engine.periods() < target {
        samples.extend(engine.advance_block());
    }
    engine
        .blocks_mut()
        .add_wall_time(started.elapsed().as_secs_f64());
    samples
}
