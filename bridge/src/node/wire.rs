//! From a twin sample to the messages of the channel table (see `msgs::channels` for what
//! each component means; the cell's y-up axes become REP 103's z-up: x -> x, y -> z, z -> -y).

use msgs::channels::{
    channel, ChannelId, FRAME_ANNULUS, FRAME_CELL, FRAME_FILM_GAUGE, FRAME_FLOOR, FRAME_LID,
};
use msgs::types::{
    Clock, FluidPressure, Header, Range, RelativeHumidity, Temperature, Time, Twist, TwistStamped,
    Vector3, Wrench, WrenchStamped,
};
use twin::{DaqSample, Scene};

/// What the mapping needs from the scene.
#[derive(Debug, Clone, Copy)]
pub struct WireGeometry {
    pub mean_radius_m: f64,
    /// The film gauge's upper limit: the lid's travel limit, or the fixed gap.
    pub max_film_m: f64,
}

impl WireGeometry {
    pub fn from_scene(scene: &Scene) -> WireGeometry {
        let max_film_m = scene
            .effects
            .floating_lid
            .as_ref()
            .map_or(scene.cell.gap_m, |lid| lid.max_gap_m);
        WireGeometry {
            mean_radius_m: scene.cell.mean_radius_m,
            max_film_m,
        }
    }
}

/// One DAQ sample as the messages of every DAQ-rate channel.
#[derive(Debug, Clone, PartialEq)]
pub struct DaqMessages {
    pub trough_velocity: TwistStamped,
    pub film_thickness: Range,
    pub lid_load_cell: WrenchStamped,
    pub bottom_normal_stress: FluidPressure,
    pub bottom_shear_stress: FluidPressure,
    pub lid_normal_stress: FluidPressure,
    pub lid_shear_stress: FluidPressure,
    pub section_lid_force: WrenchStamped,
    pub section_bottom_force: WrenchStamped,
    pub solid_fraction: RelativeHumidity,
    pub granular_temperature: Temperature,
    pub clock: Clock,
}

const ZERO: Vector3 = Vector3 {
    x: 0.0,
    y: 0.0,
    z: 0.0,
};

fn up(z: f64) -> Vector3 {
    Vector3 { z, ..ZERO }
}

fn stress(stamp: Time, frame: &str, value_pa: f64, sd_pa: f64) -> FluidPressure {
    FluidPressure {
        header: Header::new(stamp, frame),
        fluid_pressure: value_pa,
        variance: sd_pa * sd_pa,
    }
}

pub fn daq_messages(s: &DaqSample, g: &WireGeometry) -> DaqMessages {
    let stamp = Time::from_s(s.time_s);
    DaqMessages {
        trough_velocity: TwistStamped {
            header: Header::new(stamp, FRAME_CELL),
            twist: Twist {
                linear: Vector3 {
                    x: s.trough_speed_m_s,
                    ..ZERO
                },
                angular: up(s.trough_speed_m_s / g.mean_radius_m),
            },
        },
        film_thickness: Range {
            header: Header::new(stamp, FRAME_FILM_GAUGE),
            radiation_type: 0,
            field_of_view: 0.0,
            min_range: 0.0,
            max_range: g.max_film_m as f32,
            range: s.film_thickness_m as f32,
            variance: 0.0,
        },
        lid_load_cell: WrenchStamped {
            header: Header::new(stamp, FRAME_ANNULUS),
            wrench: Wrench {
                force: up(s.supporting_load_n),
                torque: up(s.frictional_torque_n_m),
            },
        },
        bottom_normal_stress: stress(
            stamp,
            FRAME_FLOOR,
            s.bottom.normal_pa,
            s.bottom.normal_sd_pa,
        ),
        bottom_shear_stress: stress(stamp, FRAME_FLOOR, s.bottom.shear_pa, s.bottom.shear_sd_pa),
        lid_normal_stress: stress(stamp, FRAME_LID, s.top.normal_pa, s.top.normal_sd_pa),
        lid_shear_stress: stress(stamp, FRAME_LID, s.top.shear_pa, s.top.shear_sd_pa),
        section_lid_force: WrenchStamped {
            header: Header::new(stamp, FRAME_CELL),
            wrench: Wrench {
                force: Vector3 {
                    x: s.lid_shear_force_n,
                    y: 0.0,
                    z: s.lid_normal_force_n,
                },
                torque: ZERO,
            },
        },
        // As a force vector on the floor: the drag resisting the floor's motion points along
        // -x and the compressive load points down.
        section_bottom_force: WrenchStamped {
            header: Header::new(stamp, FRAME_CELL),
            wrench: Wrench {
                force: Vector3 {
                    x: -s.bottom_shear_force_n,
                    y: 0.0,
                    z: -s.bottom_normal_force_n,
                },
                torque: ZERO,
            },
        },
        solid_fraction: RelativeHumidity {
            header: Header::new(stamp, FRAME_CELL),
            relative_humidity: s.solid_fraction,
            variance: 0.0,
        },
        granular_temperature: Temperature {
            header: Header::new(stamp, FRAME_CELL),
            temperature: s.granular_temperature_m2_s2,
            variance: 0.0,
        },
        clock: Clock { clock: stamp },
    }
}

/// A speed setpoint as a controller sends it: taking effect at `stamp`.
pub fn speed_setpoint(stamp: Time, speed_m_s: f64) -> TwistStamped {
    TwistStamped {
        header: Header::new(stamp, channel(ChannelId::SpeedSetpoint).frame),
        twist: Twist {
            linear: Vector3 {
                x: speed_m_s,
                ..ZERO
            },
            angular: ZERO,
        },
    }
}

/// A load setpoint as a controller sends it: taking effect at `stamp`.
pub fn load_setpoint(stamp: Time, load_pa: f64) -> FluidPressure {
    FluidPressure {
        header: Header::new(stamp, channel(ChannelId::LoadSetpoint).frame),
        fluid_pressure: load_pa,
        variance: 0.0,
    }
}
