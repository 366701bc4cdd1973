//! The cell's four walls: their normals, tangent axes and velocities.

use glam::DVec3;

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
    /// Every wall, in slot order (`Wall as usize`).
    pub const ALL: [Wall; 4] = [Wall::Floor, Wall::Lid, Wall::Inner, Wall::Outer];

    /// Unit normal from the bead into the wall.
    #[inline(always)]
    pub fn normal(self) -> DVec3 {
        match self {
            Wall::Floor => DVec3::NEG_Y,
            Wall::Lid => DVec3::Y,
            Wall::Inner => DVec3::NEG_Z,
            Wall::Outer => DVec3::Z,
        }
    }

    /// Tangential axes of the paper's per-axis friction law.
    #[inline(always)]
    pub fn tangents(self) -> (DVec3, DVec3) {
        match self {
            Wall::Floor | Wall::Lid => (DVec3::X, DVec3::Z),
            Wall::Inner | Wall::Outer => (DVec3::X, DVec3::Y),
        }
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
    /// Velocity of `wall` at the bead's `z` (the floor's grows with radius under the
    /// radial gradient); the lid moves along y only.
    #[inline(always)]
    pub fn velocity(&self, wall: Wall, z_m: f64, lid_velocity_m_s: f64) -> DVec3 {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tangents_are_orthonormal_to_the_normal() {
        for wall in Wall::ALL {
            let n = wall.normal();
            let (t1, t2) = wall.tangents();
            assert_eq!(n.length(), 1.0);
            for t in [t1, t2] {
                assert_eq!(t.length(), 1.0);
                assert_eq!(t.dot(n), 0.0, "{wall:?}");
            }
            assert_eq!(t1.dot(t2), 0.0);
        }
    }

    #[test]
    fn slots_follow_the_declaration_order() {
        for (k, wall) in Wall::ALL.iter().enumerate() {
            assert_eq!(*wall as usize, k);
        }
    }

    #[test]
    fn the_floor_speed_grows_with_radius_under_the_gradient() {
        let mut motion = WallMotion {
            floor_speed_m_s: 2.0,
            radial_gradient: None,
            inner_speed_m_s: 1.5,
            outer_speed_m_s: 2.5,
            side_walls: true,
        };
        assert_eq!(
            motion.velocity(Wall::Floor, 0.01, 0.0),
            DVec3::new(2.0, 0.0, 0.0)
        );
        motion.radial_gradient = Some((0.07, 0.08));
        // At the mean radius the floor moves at the drive speed, at the inner wall slower.
        assert_eq!(motion.velocity(Wall::Floor, 0.01, 0.0).x, 2.0);
        assert!((motion.velocity(Wall::Floor, 0.0, 0.0).x - 1.75).abs() < 1e-15);
        assert_eq!(
            motion.velocity(Wall::Inner, 0.0, 0.0),
            DVec3::new(1.5, 0.0, 0.0)
        );
        assert_eq!(
            motion.velocity(Wall::Outer, 0.0, 0.0),
            DVec3::new(2.5, 0.0, 0.0)
        );
        assert_eq!(
            motion.velocity(Wall::Lid, 0.0, -0.3),
            DVec3::new(0.0, -0.3, 0.0)
        );
    }
}
