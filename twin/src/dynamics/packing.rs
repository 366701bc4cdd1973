//! The initial bed: disordered, without overlaps, at the target solid fraction.
//!
//! Method: growing radii with overlap projection. Bead centres are placed uniformly at
//! random (a seeded generator), which is disordered by construction; all radii start
//! small and grow step by step; after each growth step, Gauss-Seidel projection sweeps
//! push overlapping pairs (and beads in the walls) apart until the overlaps are small;
//! at the final radius the sweeps go on until no overlap is left. Random insertion alone
//! stalls near a solid fraction of 0.38; growing radii reach 0.6 and more, and the
//! packing never passes through a lattice.

use glam::DVec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::geometry::{CellGeometry, NeighbourList};
use crate::TwinError;

/// Final overlap tolerance, as a fraction of the diameter.
pub const FINAL_OVERLAP: f64 = 1e-6;

/// Packs `count` beads of diameter `diameter_m` into the box of `geometry` with the floor
/// at y = 0 and a lid at `height_m` (or a periodic height). Returns centres sorted in no
/// particular order.
pub fn pack(
    geometry: &CellGeometry,
    count: usize,
    diameter_m: f64,
    height_m: f64,
    seed: u64,
) -> Result<Vec<DVec3>, TwinError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let radius = 0.5 * diameter_m;
    let (y0, y1) = if geometry.periodic_y {
        (0.0, height_m)
    } else {
        (radius, height_m - radius)
    };
    let (z0, z1) = if geometry.periodic_z {
        (0.0, geometry.width_m)
    } else {
        (radius, geometry.width_m - radius)
    };
    let mut positions: Vec<DVec3> = (0..count)
        .map(|_| {
            DVec3::new(
                rng.random_range(0.0..geometry.length_m),
                rng.random_range(y0..y1),
                rng.random_range(z0..z1),
            )
        })
        .collect();
    let box_volume = geometry.length_m * geometry.width_m * height_m;
    let fraction = count as f64 * std::f64::consts::PI / 6.0 * diameter_m.powi(3) / box_volume;
    // Start where overlaps are rare, then grow.
    let mut scale = (0.2 / fraction).cbrt().min(1.0);
    let mut growth: f64 = 1.02;
    let skin = 0.2 * diameter_m;
    let walls = Walls {
        height_m,
        periodic_y: geometry.periodic_y,
        periodic_z: geometry.periodic_z,
        width_m: geometry.width_m,
    };
    let mut list = NeighbourList::new(geometry, diameter_m, skin);
    let mut total_sweeps = 0usize;
    loop {
        let r = radius * scale;
        let tolerance = if scale < 1.0 { 1e-3 } else { FINAL_OVERLAP } * 2.0 * r;
        let budget = if scale < 1.0 { 200 } else { 20_000 };
        let mut worst = f64::INFINITY;
        for _ in 0..budget {
            if list.needs_rebuild(geometry, &positions, &[], 1.0, 0.0) {
                let order = list.sort_order(geometry, &positions);
                positions = order.iter().map(|&i| positions[i as usize]).collect();
                list.rebuild(geometry, &positions);
            }
            worst = sweep(geometry, &walls, &list, &mut positions, r);
            total_sweeps += 1;
            if worst <= tolerance {
                break;
            }
        }
        if scale >= 1.0 {
            if worst <= tolerance {
                return Ok(positions);
            }
            return Err(TwinError::Packing(format!(
                "{count} beads of {diameter_m:e} m do not fit without overlap in a {:.4e} m gap \
                 (solid fraction {fraction:.3}); largest overlap left {:.2e} D after {total_sweeps} sweeps",
                height_m,
                worst / diameter_m
            )));
        }
        if worst > tolerance {
            growth = 1.0 + (growth - 1.0) * 0.5;
            if growth < 1.0 + 1e-5 {
                return Err(TwinError::Packing(format!(
                    "growing radii stalled at {:.4} of the final size (solid fraction {:.3} of {fraction:.3})",
                    scale,
                    fraction * scale.powi(3)
                )));
            }
        }
        scale = (scale * growth).min(1.0);
    }
}

struct Walls {
    height_m: f64,
    width_m: f64,
    periodic_y: bool,
    periodic_z: bool,
}

/// One projection sweep at radius `r`; returns the largest overlap found.
fn sweep(
    geometry: &CellGeometry,
    walls: &Walls,
    list: &NeighbourList,
    p: &mut [DVec3],
    r: f64,
) -> f64 {
    let diameter = 2.0 * r;
    let mut worst = 0.0f64;
    for slab in &list.pairs {
        for &(i, j) in slab {
            let (i, j) = (i as usize, j as usize);
            let d = geometry.separation(p[i], p[j]);
            let distance = d.length();
            let overlap = diameter - distance;
            if overlap > 0.0 {
                worst = worst.max(overlap);
                // A little over-relaxation speeds up the sweeps in dense beds.
                let shift = d * (0.51 * overlap / distance.max(1e-12 * diameter));
                p[j] += shift;
                p[i] -= shift;
            }
        }
    }
    for q in p.iter_mut() {
        *q = geometry.wrap(*q);
        if !walls.periodic_y {
            worst = worst.max(r - q.y).max(q.y + r - walls.height_m);
            q.y = q.y.clamp(r, walls.height_m - r);
        }
        if !walls.periodic_z {
            worst = worst.max(r - q.z).max(q.z + r - walls.width_m);
            q.z = q.z.clamp(r, walls.width_m - r);
        }
    }
    worst
}

/// Initial velocities: each component normal with standard deviation `sd_m_s`.
pub fn velocities(count: usize, sd_m_s: f64, seed: u64) -> Vec<DVec3> {
    // A stream separate from the positions' so that changing one does not change the other.
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x005e_ed0f_7e10_c17e);
    if sd_m_s == 0.0 {
        return vec![DVec3::ZERO; count];
    }
    let normal = Normal::new(0.0, sd_m_s).expect("finite standard deviation");
    (0..count)
        .map(|_| {
            DVec3::new(
                normal.sample(&mut rng),
                normal.sample(&mut rng),
                normal.sample(&mut rng),
            )
        })
        .collect()
}
