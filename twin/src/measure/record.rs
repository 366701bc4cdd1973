//! The statistics of a run, in bounded memory: every tier's, the particle twin's too.
//!
//! A run may go on for hours at a block every 50 us, so it cannot keep every block (the
//! particle twin once did: 96 bytes a block, 1.9 MB a second of sim time). It keeps at most
//! [`MAX_ENTRIES`] entries per channel; when they are full, neighbouring entries are averaged
//! in pairs, so an entry is then the mean of 2, 4, ... consecutive blocks. The error of the
//! mean is [`BlockStats`] of those entries (coarser blocks give the same error of the mean
//! once they are longer than the correlation time); the spread across blocks is kept exactly,
//! block by block. Until the first merge the statistics are exactly [`BlockStats`] of the
//! blocks.

use serde::Serialize;

use super::{BlockReading, BlockStats, MeterGeometry};
use crate::pipeline::WallSummary;

/// Entries kept per channel before neighbouring ones are merged (about 0.8 s of blocks at
/// 50 us before the first merge; 2.9 MB for all channels).
pub const MAX_ENTRIES: usize = 1 << 15;

/// Channels recorded: eight wall stresses (floor, lid, inner, outer; normal then shear),
/// film thickness, solid fraction, granular temperature.
const CHANNELS: usize = 11;
const FILM: usize = 8;
const SOLID_FRACTION: usize = 9;
const TEMPERATURE: usize = 10;

/// The statistics of every channel, under the keys of the particle twin's `RunSummary`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ChannelSummary {
    pub normal_stress_pa: WallSummary,
    pub shear_stress_pa: WallSummary,
    pub film_thickness_m: BlockStats,
    /// Supporting load on the whole annular lid.
    pub load_n: BlockStats,
    /// Frictional torque on the whole annular lid.
    pub torque_n_m: BlockStats,
    pub solid_fraction: BlockStats,
    pub granular_temperature_m2_s2: BlockStats,
}

/// Running sums of deviations from the first value and of their squares (shifted sums:
/// no cancellation for a channel far from 0, no division per block).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Spread {
    count: u64,
    shift: f64,
    sum: f64,
    sum2: f64,
}

impl Spread {
    fn add(&mut self, x: f64) {
        if self.count == 0 {
            self.shift = x;
        }
        self.count += 1;
        let d = x - self.shift;
        self.sum += d;
        self.sum2 += d * d;
    }

    fn sd(&self) -> f64 {
        if self.count < 2 {
            return 0.0;
        }
        let n = self.count as f64;
        ((self.sum2 - self.sum * self.sum / n).max(0.0) / (n - 1.0)).sqrt()
    }
}

/// Every channel's blocks since the start of the measurement, coarsened as they accumulate.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelRecord {
    geometry: MeterGeometry,
    entries: Vec<[f64; CHANNELS]>,
    /// Blocks per entry: 1, 2, 4, ...
    weight: u64,
    pending: [f64; CHANNELS],
    pending_blocks: u64,
    spread: [Spread; CHANNELS],
}

impl ChannelRecord {
    pub fn new(geometry: MeterGeometry) -> ChannelRecord {
        ChannelRecord {
            geometry,
            entries: Vec::new(),
            weight: 1,
            pending: [0.0; CHANNELS],
            pending_blocks: 0,
            spread: [Spread::default(); CHANNELS],
        }
    }

    /// Blocks recorded.
    pub fn blocks(&self) -> u64 {
        self.spread[0].count
    }

    pub fn push(&mut self, block: &BlockReading) {
        let mut values = [0.0; CHANNELS];
        for (w, pair) in block.stress_pa.iter().enumerate() {
            values[2 * w] = pair[0];
            values[2 * w + 1] = pair[1];
        }
        values[FILM] = block.film_thickness_m;
        values[SOLID_FRACTION] = block.solid_fraction;
        values[TEMPERATURE] = block.temperature_m2_s2;
        for (s, v) in self.spread.iter_mut().zip(values) {
            s.add(v);
        }
        if self.weight == 1 {
            self.entries.push(values);
        } else {
            for (p, v) in self.pending.iter_mut().zip(values) {
                *p += v;
            }
            self.pending_blocks += 1;
            if self.pending_blocks == self.weight {
                let n = self.weight as f64;
                self.entries.push(self.pending.map(|p| p / n));
                self.pending = [0.0; CHANNELS];
                self.pending_blocks = 0;
            }
        }
        if self.entries.len() == MAX_ENTRIES {
            self.entries = self
                .entries
                .chunks_exact(2)
                .map(|pair| std::array::from_fn(|k| 0.5 * (pair[0][k] + pair[1][k])))
                .collect();
            self.weight *= 2;
        }
    }

    /// Statistics of channel `k`.
    fn stats(&self, k: usize) -> BlockStats {
        let series: Vec<f64> = self.entries.iter().map(|e| e[k]).collect();
        let of_entries = BlockStats::of(&series);
        if self.weight == 1 || of_entries.is_empty() {
            return of_entries;
        }
        let blocks = self.blocks();
        let sd = self.spread[k].sd();
        let effective_blocks = if of_entries.sem > 0.0 {
            (sd / of_entries.sem).powi(2).clamp(1.0, blocks as f64)
        } else {
            blocks as f64
        };
        BlockStats {
            mean: of_entries.mean,
            sd,
            sem: of_entries.sem,
            blocks: blocks as usize,
            effective_blocks,
        }
    }

    pub fn summary(&self) -> ChannelSummary {
        let side = self.geometry.side_walls;
        let wall = |k: usize| WallSummary {
            bottom: self.stats(k),
            top: self.stats(2 + k),
            inner: side.then(|| self.stats(4 + k)),
            outer: side.then(|| self.stats(6 + k)),
        };
        let whole_lid = self.geometry.annulus_path_m * self.geometry.width_m;
        let scaled = |k: usize, factor: f64| {
            if self.weight == 1 {
                // Exactly the statistics of the scaled blocks, as promised until the first
                // merge (scaling the statistics would round differently).
                let v: Vec<f64> = self.entries.iter().map(|e| e[k] * factor).collect();
                return BlockStats::of(&v);
            }
            let s = self.stats(k);
            BlockStats {
                mean: s.mean * factor,
                sd: s.sd * factor,
                sem: s.sem * factor,
                ..s
            }
        };
        ChannelSummary {
            normal_stress_pa: wall(0),
            shear_stress_pa: wall(1),
            film_thickness_m: self.stats(FILM),
            load_n: scaled(2, whole_lid),
            torque_n_m: scaled(3, whole_lid * self.geometry.mean_radius_m),
            solid_fraction: self.stats(SOLID_FRACTION),
            granular_temperature_m2_s2: self.stats(TEMPERATURE),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Scene;

    fn block(x: f64) -> BlockReading {
        BlockReading {
            stress_pa: [[x, 2.0 * x], [x, 0.5], [0.0; 2], [0.0; 2]],
            film_thickness_m: 4e-3,
            solid_fraction: 0.6,
            temperature_m2_s2: x * x,
            ..BlockReading::default()
        }
    }

    #[test]
    fn before_the_first_merge_it_is_block_stats_of_the_blocks() {
        let mut record = ChannelRecord::new(MeterGeometry::of(&Scene::default(), 5315));
        let xs: Vec<f64> = (0..500).map(|i| ((i * 37) % 11) as f64).collect();
        for &x in &xs {
            record.push(&block(x));
        }
        let s = record.summary();
        assert_eq!(s.normal_stress_pa.bottom, BlockStats::of(&xs));
        assert_eq!(s.film_thickness_m.mean, 4e-3, "a held value is exact");
        assert_eq!(s.shear_stress_pa.top.sd, 0.0);
        let lid = 0.479 * 19e-3;
        assert!((s.load_n.mean - BlockStats::of(&xs).mean * lid).abs() < 1e-12);
        // The scaled channels too: exactly the statistics of the scaled blocks.
        let load: Vec<f64> = xs
            .iter()
            .map(|x| x * record.geometry.annulus_path_m * record.geometry.width_m)
            .collect();
        assert_eq!(s.load_n, BlockStats::of(&load));
    }

    #[test]
    fn coarsened_it_keeps_the_mean_the_block_spread_and_a_bounded_size() {
        let mut record = ChannelRecord::new(MeterGeometry::of(&Scene::default(), 5315));
        // An uncorrelated sequence (a multiplicative congruential generator), 5 x the cap.
        let mut state = 12345u64;
        let mut xs = Vec::new();
        for _ in 0..5 * MAX_ENTRIES {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            xs.push((state >> 11) as f64 / (1u64 << 53) as f64);
        }
        for &x in &xs {
            record.push(&block(x));
        }
        assert!(record.entries.len() <= MAX_ENTRIES && record.weight == 8);
        let exact = BlockStats::of(&xs);
        let s = record.summary().normal_stress_pa.bottom;
        assert_eq!(s.blocks, xs.len());
        assert!((s.mean - exact.mean).abs() < 1e-12, "{s:?} {exact:?}");
        assert!((s.sd - exact.sd).abs() < 1e-9 * exact.sd);
        // Uncorrelated blocks: the error of the mean is sd / sqrt(n) either way.
        assert!((s.sem / exact.sem - 1.0).abs() < 0.1, "{s:?} {exact:?}");
        assert_eq!(record.summary().film_thickness_m.mean, 4e-3);
    }
}
