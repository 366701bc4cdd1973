//! Measurements: the apparatus's channels and more, from the collision impulses of each
//! step (Eq. 24 of the paper), block-averaged, sampled at the data-acquisition rate, and
//! summarised with autocorrelation-aware errors.
//!
//! Sign conventions: normal stresses are compressive positive (beads pushing on the wall).
//! Bottom (and side-wall) shear is the drag of the beads resisting the wall's motion,
//! positive; lid shear is the force of the beads on the lid along +x, positive.

mod profiles;
mod record;
mod stats;

pub use profiles::{ProfileReport, Profiles};
pub use record::{ChannelRecord, ChannelSummary};
pub use stats::BlockStats;

use glam::DVec3;
use serde::{Deserialize, Serialize};

use crate::dynamics::solver::StepRecord;
use crate::geometry::CellGeometry;
use crate::geometry::Wall;
use crate::scene::Scene;

/// Normal and shear stress on one wall over one sample period: the mean of its blocks and
/// their standard deviation.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct WallReading {
    pub normal_pa: f64,
    pub shear_pa: f64,
    pub normal_sd_pa: f64,
    pub shear_sd_pa: f64,
}

/// One data-acquisition sample: averages over one sample period.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct DaqSample {
    /// Sim time at the end of the period.
    pub time_s: f64,
    pub trough_speed_m_s: f64,
    pub load_setpoint_pa: f64,
    pub film_thickness_m: f64,
    pub bottom: WallReading,
    pub top: WallReading,
    /// Side walls (absent when the channel is periodic across z).
    pub inner: Option<WallReading>,
    pub outer: Option<WallReading>,
    /// Section forces (the 30 mm x 19 mm section), as the traces carry them.
    pub lid_normal_force_n: f64,
    pub lid_shear_force_n: f64,
    pub bottom_normal_force_n: f64,
    pub bottom_shear_force_n: f64,
    /// Scaled to the whole annular lid.
    pub supporting_load_n: f64,
    pub frictional_torque_n_m: f64,
    pub solid_fraction: f64,
    pub granular_temperature_m2_s2: f64,
}

/// Geometry the meter needs to turn impulses into stresses and forces.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeterGeometry {
    pub length_m: f64,
    pub width_m: f64,
    pub mean_radius_m: f64,
    pub annulus_path_m: f64,
    pub side_walls: bool,
    pub bead_volume_m3: f64,
    pub bead_count: usize,
}

impl MeterGeometry {
    /// The geometry of `scene`'s cell holding `bead_count` beads.
    pub fn of(scene: &Scene, bead_count: usize) -> MeterGeometry {
        let geometry = CellGeometry::from_scene(scene);
        MeterGeometry {
            length_m: geometry.length_m,
            width_m: geometry.width_m,
            mean_radius_m: geometry.mean_radius_m,
            annulus_path_m: scene.cell.annulus_path_m,
            side_walls: !geometry.periodic_z,
            bead_volume_m3: scene.bead_volume_m3(),
            bead_count,
        }
    }

    /// Mean solid fraction of the beads in a film of `film_thickness_m`.
    pub fn solid_fraction(&self, film_thickness_m: f64) -> f64 {
        self.bead_count as f64 * self.bead_volume_m3
            / (self.length_m * self.width_m * film_thickness_m)
    }

    /// The data-acquisition sample of a period's blocks, ending at `time_s`: means over the
    /// blocks, the spread of the wall stresses across them, section forces, and the load and
    /// torque scaled to the whole annular lid. Every engine's samples are made here.
    pub fn sample(&self, time_s: f64, blocks: &[BlockReading]) -> DaqSample {
        let n = blocks.len() as f64;
        let mean = |f: &dyn Fn(&BlockReading) -> f64| {
            let first = f(&blocks[0]);
            if blocks.iter().all(|b| f(b) == first) {
                first // a setting held over the whole sample is reported exactly
            } else {
                blocks.iter().map(f).sum::<f64>() / n
            }
        };
        let sd = |f: &dyn Fn(&BlockReading) -> f64| {
            let m = mean(f);
            if blocks.len() < 2 {
                return 0.0;
            }
            (blocks.iter().map(|b| (f(b) - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
        };
        let reading = |w: usize| WallReading {
            normal_pa: mean(&|b| b.stress_pa[w][0]),
            shear_pa: mean(&|b| b.stress_pa[w][1]),
            normal_sd_pa: sd(&|b| b.stress_pa[w][0]),
            shear_sd_pa: sd(&|b| b.stress_pa[w][1]),
        };
        let bottom = reading(0);
        let top = reading(1);
        let section = self.length_m * self.width_m;
        let whole_lid = self.annulus_path_m * self.width_m;
        DaqSample {
            time_s,
            trough_speed_m_s: mean(&|b| b.speed_m_s),
            load_setpoint_pa: mean(&|b| b.load_pa),
            film_thickness_m: mean(&|b| b.film_thickness_m),
            bottom,
            top,
            inner: self.side_walls.then(|| reading(2)),
            outer: self.side_walls.then(|| reading(3)),
            lid_normal_force_n: top.normal_pa * section,
            lid_shear_force_n: top.shear_pa * section,
            bottom_normal_force_n: bottom.normal_pa * section,
            bottom_shear_force_n: bottom.shear_pa * section,
            supporting_load_n: top.normal_pa * whole_lid,
            frictional_torque_n_m: top.shear_pa * whole_lid * self.mean_radius_m,
            solid_fraction: mean(&|b| b.solid_fraction),
            granular_temperature_m2_s2: mean(&|b| b.temperature_m2_s2),
        }
    }
}

/// Per-block means of every channel: what a data-acquisition sample averages.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct BlockReading {
    /// `[wall][0 = normal, 1 = shear]`, walls in the order floor, lid, inner, outer.
    pub stress_pa: [[f64; 2]; 4],
    pub film_thickness_m: f64,
    pub speed_m_s: f64,
    pub load_pa: f64,
    pub solid_fraction: f64,
    pub temperature_m2_s2: f64,
}

/// The mean of a setting (speed, load) over a block, exact while it is held constant.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Setting {
    sum: f64,
    count: u64,
    first: f64,
    constant: bool,
}

impl Setting {
    fn add(&mut self, value: f64) {
        if self.count == 0 {
            self.first = value;
            self.constant = true;
        } else if value != self.first {
            self.constant = false;
        }
        self.sum += value;
        self.count += 1;
    }

    fn mean(&self) -> f64 {
        if self.constant {
            self.first
        } else {
            self.sum / self.count.max(1) as f64
        }
    }
}

/// Accumulates the step records into blocks and samples.
#[derive(Debug, Clone)]
pub struct Meter {
    geometry: MeterGeometry,
    step_s: f64,
    steps_per_block: u64,
    blocks_per_sample: usize,
    warmup_steps: u64,
    // Current block.
    impulse: [DVec3; 4],
    side_area_time: f64,
    film_sum: f64,
    speed: Setting,
    load: Setting,
    steps_in_block: u64,
    // Current sample.
    sample_blocks: Vec<BlockReading>,
    /// Every channel's blocks after warm-up, in bounded memory (a run may go on for hours).
    pub record: ChannelRecord,
    pub profiles: Profiles,
    /// After warm-up: steps, bead-bead impacts, and the pair virial (sum of normal
    /// impulse times centre distance).
    pub measured_steps: u64,
    pub impacts: u64,
    pub pair_virial_n_m_s: f64,
}

/// The instantaneous state the meter reads each step.
pub struct MeterInput<'a> {
    pub step: u64,
    pub record: &'a StepRecord,
    pub film_thickness_m: f64,
    pub speed_m_s: f64,
    pub load_pa: f64,
    pub position_m: &'a [DVec3],
    pub velocity_m_s: &'a [DVec3],
    pub radius_m: f64,
}

impl Meter {
    pub fn new(
        geometry: MeterGeometry,
        step_s: f64,
        steps_per_block: u64,
        blocks_per_sample: usize,
        warmup_steps: u64,
        profile_bins: usize,
    ) -> Self {
        Meter {
            geometry,
            step_s,
            steps_per_block,
            blocks_per_sample,
            warmup_steps,
            impulse: [DVec3::ZERO; 4],
            side_area_time: 0.0,
            film_sum: 0.0,
            speed: Setting::default(),
            load: Setting::default(),
            steps_in_block: 0,
            sample_blocks: Vec::with_capacity(blocks_per_sample),
            record: ChannelRecord::new(geometry),
            profiles: Profiles::new(profile_bins),
            measured_steps: 0,
            impacts: 0,
            pair_virial_n_m_s: 0.0,
        }
    }

    /// Adds one step; returns a sample when a data-acquisition period completes.
    pub fn record(&mut self, input: &MeterInput) -> Option<DaqSample> {
        if input.step > self.warmup_steps {
            self.measured_steps += 1;
            self.impacts += input.record.impacts;
            self.pair_virial_n_m_s += input.record.pair_virial_n_m_s;
        }
        for k in 0..4 {
            self.impulse[k] += input.record.wall_impulse_n_s[k];
        }
        self.side_area_time += self.geometry.length_m * input.film_thickness_m * self.step_s;
        self.film_sum += input.film_thickness_m;
        self.speed.add(input.speed_m_s);
        self.load.add(input.load_pa);
        self.steps_in_block += 1;
        if self.steps_in_block < self.steps_per_block {
            return None;
        }
        let block = self.close_block(input);
        self.sample_blocks.push(block);
        if self.sample_blocks.len() < self.blocks_per_sample {
            return None;
        }
        let sample = self.close_sample(input.step as f64 * self.step_s);
        self.sample_blocks.clear();
        Some(sample)
    }

    fn close_block(&mut self, input: &MeterInput) -> BlockReading {
        let g = &self.geometry;
        let steps = self.steps_in_block as f64;
        let duration = steps * self.step_s;
        let floor_area_time = g.length_m * g.width_m * duration;
        let i = &self.impulse;
        let mut stress = [[0.0; 2]; 4];
        stress[Wall::Floor as usize] = [i[0].y / floor_area_time, i[0].x / floor_area_time];
        stress[Wall::Lid as usize] = [-i[1].y / floor_area_time, -i[1].x / floor_area_time];
        if g.side_walls {
            let a = self.side_area_time;
            stress[Wall::Inner as usize] = [i[2].z / a, i[2].x / a];
            stress[Wall::Outer as usize] = [-i[3].z / a, i[3].x / a];
        }
        let film = self.film_sum / steps;
        let snapshot = self.profiles.snapshot(
            input.position_m,
            input.velocity_m_s,
            input.radius_m,
            film,
            g.length_m * g.width_m,
        );
        let block = BlockReading {
            stress_pa: stress,
            film_thickness_m: film,
            speed_m_s: self.speed.mean(),
            load_pa: self.load.mean(),
            solid_fraction: g.solid_fraction(film),
            temperature_m2_s2: snapshot.temperature_m2_s2,
        };
        if input.step > self.warmup_steps {
            self.profiles.accumulate(&snapshot);
            self.record.push(&block);
        }
        self.impulse = [DVec3::ZERO; 4];
        self.side_area_time = 0.0;
        self.film_sum = 0.0;
        self.speed = Setting::default();
        self.load = Setting::default();
        self.steps_in_block = 0;
        block
    }

    fn close_sample(&self, time_s: f64) -> DaqSample {
        self.geometry.sample(time_s, &self.sample_blocks)
    }
}
