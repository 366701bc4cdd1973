//! From an engine's samples and setpoints to the messages of the channel table, and back.
//! What each component means is the table's (`msgs::channels`); the cell's y-up axes become
//! REP 103's z-up: x -> x, y -> z, z -> -y.
//!
//! **Adding a DAQ channel** touches two places: its row in `msgs::channels::CHANNELS`
//! (rate `Daq`) and its arm in [`daq_message`]. The node publishes, the MCAP logger logs and
//! the README documents every table row by looping over the table
//! (`bridge/tests/channel_table.rs` holds them to it).

use msgs::channels::{
    channel, ChannelId, Rate, CHANNELS, FRAME_ANNULUS, FRAME_CELL, FRAME_FILM_GAUGE, FRAME_FLOOR,
    FRAME_LID,
};
use msgs::types::{
    Clock, FluidPressure, Header, Range, RelativeHumidity, Temperature, Time, Twist, TwistStamped,
    Vector3, Wrench, WrenchStamped,
};
use msgs::AnyMessage;
use twin::{DaqSample, Scene, Setpoint, SetpointKind};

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

const ZERO: Vector3 = Vector3 {
    x: 0.0,
    y: 0.0,
    z: 0.0,
};

fn up(z: f64) -> Vector3 {
    Vector3 { z, ..ZERO }
}

fn stress(stamp: Time, frame: &str, value_pa: f64, sd_pa: f64) -> AnyMessage {
    AnyMessage::FluidPressure(FluidPressure {
        header: Header::new(stamp, frame),
        fluid_pressure: value_pa,
        variance: sd_pa * sd_pa,
    })
}

/// The message channel `id` carries for sample `s`: `Some` for every channel of rate
/// [`Rate::Daq`], `None` for the others. The one function that fills the table from a sample.
pub fn daq_message(id: ChannelId, s: &DaqSample, g: &WireGeometry) -> Option<AnyMessage> {
    let stamp = Time::from_s(s.time_s);
    let message = match id {
        ChannelId::TroughVelocity => AnyMessage::TwistStamped(TwistStamped {
            header: Header::new(stamp, FRAME_CELL),
            twist: Twist {
                linear: Vector3 {
                    x: s.trough_speed_m_s,
                    ..ZERO
                },
                angular: up(s.trough_speed_m_s / g.mean_radius_m),
            },
        }),
        ChannelId::FilmThickness => AnyMessage::Range(Range {
            header: Header::new(stamp, FRAME_FILM_GAUGE),
            radiation_type: 0,
            field_of_view: 0.0,
            min_range: 0.0,
            max_range: g.max_film_m as f32,
            range: s.film_thickness_m as f32,
            variance: 0.0,
        }),
        ChannelId::LidLoadCell => AnyMessage::WrenchStamped(WrenchStamped {
            header: Header::new(stamp, FRAME_ANNULUS),
            wrench: Wrench {
                force: up(s.supporting_load_n),
                torque: up(s.frictional_torque_n_m),
            },
        }),
        ChannelId::BottomNormalStress => stress(
            stamp,
            FRAME_FLOOR,
            s.bottom.normal_pa,
            s.bottom.normal_sd_pa,
        ),
        ChannelId::BottomShearStress => {
            stress(stamp, FRAME_FLOOR, s.bottom.shear_pa, s.bottom.shear_sd_pa)
        }
        ChannelId::LidNormalStress => stress(stamp, FRAME_LID, s.top.normal_pa, s.top.normal_sd_pa),
        ChannelId::LidShearStress => stress(stamp, FRAME_LID, s.top.shear_pa, s.top.shear_sd_pa),
        ChannelId::SectionLidForce => AnyMessage::WrenchStamped(WrenchStamped {
            header: Header::new(stamp, FRAME_CELL),
            wrench: Wrench {
                force: Vector3 {
                    x: s.lid_shear_force_n,
                    y: 0.0,
                    z: s.lid_normal_force_n,
                },
                torque: ZERO,
            },
        }),
        // As a force vector on the floor: the drag resisting the floor's motion points along
        // -x and the compressive load points down.
        ChannelId::SectionBottomForce => AnyMessage::WrenchStamped(WrenchStamped {
            header: Header::new(stamp, FRAME_CELL),
            wrench: Wrench {
                force: Vector3 {
                    x: -s.bottom_shear_force_n,
                    y: 0.0,
                    z: -s.bottom_normal_force_n,
                },
                torque: ZERO,
            },
        }),
        ChannelId::SolidFraction => AnyMessage::RelativeHumidity(RelativeHumidity {
            header: Header::new(stamp, FRAME_CELL),
            relative_humidity: s.solid_fraction,
            variance: 0.0,
        }),
        ChannelId::GranularTemperature => AnyMessage::Temperature(Temperature {
            header: Header::new(stamp, FRAME_CELL),
            temperature: s.granular_temperature_m2_s2,
            variance: 0.0,
        }),
        ChannelId::Clock => AnyMessage::Clock(Clock { clock: stamp }),
        ChannelId::Diagnostics
        | ChannelId::Rosout
        | ChannelId::SpeedSetpoint
        | ChannelId::LoadSetpoint => return None,
    };
    Some(message)
}

/// One DAQ sample as the messages of every DAQ-rate channel, in table order.
#[derive(Debug, Clone, PartialEq)]
pub struct DaqMessages {
    /// The sample's sim time, as its header stamps carry it.
    pub stamp: Time,
    pub messages: Vec<(ChannelId, AnyMessage)>,
}

impl DaqMessages {
    /// The message of channel `id`, if it is a DAQ channel.
    pub fn get(&self, id: ChannelId) -> Option<&AnyMessage> {
        self.messages.iter().find(|(c, _)| *c == id).map(|(_, m)| m)
    }
}

/// Every channel of rate [`Rate::Daq`] for one sample.
pub fn daq_messages(s: &DaqSample, g: &WireGeometry) -> DaqMessages {
    DaqMessages {
        stamp: Time::from_s(s.time_s),
        messages: CHANNELS
            .iter()
            .filter(|c| c.rate == Rate::Daq)
            .map(|c| {
                let m = daq_message(c.id, s, g).expect("every DAQ-rate channel has its message");
                (c.id, m)
            })
            .collect(),
    }
}

/// The channel that carries setpoints of `kind`.
pub fn setpoint_channel(kind: SetpointKind) -> ChannelId {
    match kind {
        SetpointKind::Speed => ChannelId::SpeedSetpoint,
        SetpointKind::Load => ChannelId::LoadSetpoint,
    }
}

/// A setpoint as a controller sends it, taking effect at its stamp: its channel and message.
pub fn setpoint_message(s: &Setpoint) -> (ChannelId, AnyMessage) {
    let id = setpoint_channel(s.kind);
    let header = Header::new(
        Time::from_ns(u64::try_from(s.stamp_ns).unwrap_or(0)),
        channel(id).frame,
    );
    let message = match s.kind {
        SetpointKind::Speed => AnyMessage::TwistStamped(TwistStamped {
            header,
            twist: Twist {
                linear: Vector3 { x: s.value, ..ZERO },
                angular: ZERO,
            },
        }),
        SetpointKind::Load => AnyMessage::FluidPressure(FluidPressure {
            header,
            fluid_pressure: s.value,
            variance: 0.0,
        }),
    };
    (id, message)
}

/// The setpoint a message on channel `id` carries (`None` when `id` is no setpoint channel
/// or the message is not of its type). Components the table calls ignored are ignored.
pub fn setpoint_of(id: ChannelId, m: &AnyMessage) -> Option<Setpoint> {
    let (kind, value, stamp) = match (id, m) {
        (ChannelId::SpeedSetpoint, AnyMessage::TwistStamped(t)) => {
            (SetpointKind::Speed, t.twist.linear.x, t.header.stamp)
        }
        (ChannelId::LoadSetpoint, AnyMessage::FluidPressure(p)) => {
            (SetpointKind::Load, p.fluid_pressure, p.header.stamp)
        }
        _ => return None,
    };
    Some(Setpoint {
        kind,
        value,
        stamp_ns: stamp.as_ns(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use msgs::channels::Direction;

    #[test]
    fn every_daq_channel_gets_a_message_of_its_table_type_and_no_other_does() {
        let g = WireGeometry::from_scene(&Scene::default());
        let s = DaqSample {
            time_s: 0.25,
            ..DaqSample::default()
        };
        for c in CHANNELS {
            match daq_message(c.id, &s, &g) {
                Some(m) => {
                    assert_eq!(c.rate, Rate::Daq, "{}", c.topic);
                    assert_eq!(m.type_name(), c.type_name, "{}", c.topic);
                }
                None => assert_ne!(c.rate, Rate::Daq, "{}", c.topic),
            }
        }
        let all = daq_messages(&s, &g);
        assert_eq!(all.stamp, Time::from_ns(250_000_000));
        assert_eq!(
            all.messages.len(),
            CHANNELS.iter().filter(|c| c.rate == Rate::Daq).count()
        );
    }

    #[test]
    fn setpoints_go_out_and_come_back_on_their_channels() {
        for kind in SetpointKind::ALL {
            let s = Setpoint {
                kind,
                value: 1.25,
                stamp_ns: 3_000_000_001,
            };
            let (id, m) = setpoint_message(&s);
            let row = channel(id);
            assert_eq!(row.direction, Direction::Subscribe);
            assert_eq!(m.type_name(), row.type_name);
            assert_eq!(setpoint_of(id, &m), Some(s));
        }
        let (_, speed) = setpoint_message(&Setpoint {
            kind: SetpointKind::Speed,
            value: 1.0,
            stamp_ns: 0,
        });
        assert_eq!(setpoint_of(ChannelId::LoadSetpoint, &speed), None);
    }
}
