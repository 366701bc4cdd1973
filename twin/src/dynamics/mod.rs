//! Bodies (beads and lid), body forces, the contact solver and the initial packing.

pub mod forces;
pub mod packing;
pub mod solver;

use glam::DVec3;
use serde::{Deserialize, Serialize};

use crate::scene::Scene;

/// Properties shared by every bead (the beads are monodisperse).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Material {
    pub radius_m: f64,
    pub mass_kg: f64,
    /// Moment of inertia of a solid sphere, 2/5 m R^2.
    pub inertia_kg_m2: f64,
}

impl Material {
    pub fn from_scene(scene: &Scene) -> Self {
        let radius_m = scene.beads.diameter_m / 2.0;
        let mass_kg = scene.bead_mass_kg();
        Material {
            radius_m,
            mass_kg,
            inertia_kg_m2: 0.4 * mass_kg * radius_m * radius_m,
        }
    }

    pub fn diameter_m(&self) -> f64 {
        2.0 * self.radius_m
    }
}

/// The beads, as parallel arrays. Beads are re-sorted for locality at every neighbour
/// rebuild; `id` keeps each bead's identity for checkpoints.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Beads {
    pub position_m: Vec<DVec3>,
    pub velocity_m_s: Vec<DVec3>,
    pub spin_rad_s: Vec<DVec3>,
    pub id: Vec<u32>,
}

impl Beads {
    pub fn len(&self) -> usize {
        self.position_m.len()
    }

    pub fn is_empty(&self) -> bool {
        self.position_m.is_empty()
    }

    /// Reorders every array by `order` (new index k holds old bead `order[k]`).
    pub fn permute(&mut self, order: &[u32]) {
        fn apply<T: Copy>(v: &mut Vec<T>, order: &[u32]) {
            let permuted: Vec<T> = order.iter().map(|&i| v[i as usize]).collect();
            *v = permuted;
        }
        apply(&mut self.position_m, order);
        apply(&mut self.velocity_m_s, order);
        apply(&mut self.spin_rad_s, order);
        apply(&mut self.id, order);
    }

    /// The same beads in id order (a canonical form for checkpoints and comparisons).
    pub fn by_id(&self) -> Beads {
        let mut order: Vec<u32> = (0..self.len() as u32).collect();
        order.sort_by_key(|&k| self.id[k as usize]);
        let mut sorted = self.clone();
        sorted.permute(&order);
        sorted
    }

    /// Whether every position, velocity and spin is finite.
    pub fn is_finite(&self) -> bool {
        self.position_m
            .iter()
            .chain(&self.velocity_m_s)
            .chain(&self.spin_rad_s)
            .all(|v| v.is_finite())
    }

    /// Translational plus rotational kinetic energy.
    pub fn kinetic_energy_j(&self, material: &Material) -> f64 {
        let translational: f64 = self.velocity_m_s.iter().map(|v| v.length_squared()).sum();
        let rotational: f64 = self.spin_rad_s.iter().map(|w| w.length_squared()).sum();
        0.5 * material.mass_kg * translational + 0.5 * material.inertia_kg_m2 * rotational
    }

    pub fn momentum_kg_m_s(&self, material: &Material) -> DVec3 {
        self.velocity_m_s.iter().copied().sum::<DVec3>() * material.mass_kg
    }
}

/// How the top wall moves.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum LidDynamics {
    /// Fixed gap: the lid never moves.
    Fixed,
    /// A fixed gap being closed to its height at a set speed (the initial compression of
    /// a bed too dense to pack directly); becomes `Fixed` on arrival.
    Closing {
        target_height_m: f64,
        speed_m_s: f64,
    },
    /// A rigid body of this mass moving along y, in the contact solve.
    Inertial { mass_kg: f64 },
    /// A massless wall whose speed follows the relative force error.
    Servo {
        gain_m_s: f64,
        max_speed_m_s: f64,
        filter_s: f64,
    },
}

/// The top wall's state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Lid {
    pub height_m: f64,
    pub velocity_m_s: f64,
    pub dynamics: LidDynamics,
    /// Servo: low-pass filtered force of the beads on the lid (section).
    pub filtered_force_n: f64,
    pub max_height_m: f64,
}

impl Lid {
    pub fn is_inertial(&self) -> bool {
        matches!(self.dynamics, LidDynamics::Inertial { .. })
    }

    pub fn mass_kg(&self) -> f64 {
        match self.dynamics {
            LidDynamics::Inertial { mass_kg } => mass_kg,
            _ => f64::INFINITY,
        }
    }
}
