//! The straightened, periodic section of the annulus: its walls, neighbour search in it
//! (the broad phase) and contact detection (the narrow phase).

mod detection;
mod neighbours;
mod walls;

pub use detection::{pair_velocity, wall_velocity, DetectInput, PairCandidate, WallCandidate};
pub use neighbours::{NeighbourList, Slabs};
pub use walls::{Wall, WallMotion};

use glam::DVec3;

use crate::scene::{Boundary, Scene};

/// Box geometry. x is periodic; z is bounded by side walls or periodic; y is bounded by
/// floor and lid, or periodic for the verification box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellGeometry {
    pub length_m: f64,
    pub width_m: f64,
    /// Height of the periodic box (periodic boundary only).
    pub height_m: f64,
    pub periodic_y: bool,
    pub periodic_z: bool,
    /// Radius of the inner side wall (z = 0) of the annulus.
    pub inner_radius_m: f64,
    pub mean_radius_m: f64,
}

impl CellGeometry {
    pub fn from_scene(scene: &Scene) -> Self {
        let c = &scene.cell;
        let periodic = c.boundary == Boundary::Periodic;
        CellGeometry {
            length_m: c.length_m,
            width_m: c.width_m,
            height_m: c.gap_m,
            periodic_y: periodic,
            periodic_z: periodic || !scene.effects.side_walls.is_on(),
            inner_radius_m: c.mean_radius_m - c.width_m / 2.0,
            mean_radius_m: c.mean_radius_m,
        }
    }

    /// Section area of the floor and of the lid.
    pub fn wall_area_m2(&self) -> f64 {
        self.length_m * self.width_m
    }

    /// Minimum-image separation `b - a` across the periodic directions.
    #[inline(always)]
    pub fn separation(&self, a: DVec3, b: DVec3) -> DVec3 {
        // Positions are kept wrapped, so one image shift is enough (and much cheaper
        // than a division and rounding).
        #[inline(always)]
        fn nearest(d: f64, period: f64) -> f64 {
            if d > 0.5 * period {
                d - period
            } else if d < -0.5 * period {
                d + period
            } else {
                d
            }
        }
        let mut d = b - a;
        d.x = nearest(d.x, self.length_m);
        if self.periodic_z {
            d.z = nearest(d.z, self.width_m);
        }
        if self.periodic_y {
            d.y = nearest(d.y, self.height_m);
        }
        d
    }

    /// Wraps a position into the primary box along the periodic directions.
    #[inline(always)]
    pub fn wrap(&self, mut p: DVec3) -> DVec3 {
        // A bead moves far less than a period per step: compare instead of fmod.
        #[inline(always)]
        fn into(v: f64, period: f64) -> f64 {
            if v >= period {
                v - period
            } else if v < 0.0 {
                v + period
            } else {
                v
            }
        }
        p.x = into(p.x, self.length_m);
        if self.periodic_z {
            p.z = into(p.z, self.width_m);
        }
        if self.periodic_y {
            p.y = into(p.y, self.height_m);
        }
        p
    }
}
