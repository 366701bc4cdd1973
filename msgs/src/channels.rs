//! The channel table: every topic and service of the node, as data. The node creates its
//! publishers, subscriptions and services from it, the MCAP logger names its channels from
//! it, and the book's ROS 2 page (`docs/src/ros2.md`) holds [`markdown_table`] rendered from it
//! (a test holds them equal).
//!
//! Axes and frames. The twin's cell uses x = flow, y = up, z = across the channel toward the
//! outer wall. On the wire everything is REP 103 (z up): x -> x, y -> z, z -> -y. So in
//! `sheartwin_cell` +x is the trough's direction of motion, +y points across the channel
//! toward the inner wall (toward the annulus axis) and +z is up; the trough's rotation about
//! the annulus axis is then positive about +z.

use crate::types::RosMessage;
use crate::types::{
    Clock, DiagnosticArray, FluidPressure, Log, Range, RelativeHumidity, Temperature, TwistStamped,
    WrenchStamped,
};

/// The section of the annulus (the simulated box), REP 103: origin on the floor at the inner
/// side wall, at the start of the periodic length; +x flow, +y toward the inner wall, +z up.
pub const FRAME_CELL: &str = "sheartwin_cell";
/// The whole annulus: origin on the annulus axis at floor height, +z up. Only z components
/// are meaningful (the lid's net horizontal force and tilting moments vanish by symmetry).
pub const FRAME_ANNULUS: &str = "sheartwin_annulus";
/// The floor's surface (bottom wall stress sensor), axes as `sheartwin_cell`.
pub const FRAME_FLOOR: &str = "sheartwin_floor";
/// The lid's lower surface (top wall stress sensor), moves with the lid, axes as
/// `sheartwin_cell`.
pub const FRAME_LID: &str = "sheartwin_lid";
/// The film-thickness gauge on the floor; its +x axis points up, because
/// `sensor_msgs/Range` measures along +x of its frame.
pub const FRAME_FILM_GAUGE: &str = "sheartwin_film_gauge";

/// Which way a topic flows, seen from the node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    Publish,
    Subscribe,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reliability {
    Reliable,
    BestEffort,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Durability {
    Volatile,
    TransientLocal,
}

/// The QoS of a topic (history is always keep-last `depth`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    pub reliability: Reliability,
    pub durability: Durability,
    pub depth: usize,
}

impl Qos {
    /// Samples: reliable so that stock rclpy subscriptions (reliable by default) match;
    /// keep-last so that a slow subscriber makes the node drop its oldest samples, never wait.
    pub const DATA: Qos = Qos {
        reliability: Reliability::Reliable,
        durability: Durability::Volatile,
        depth: 100,
    };
    /// `/clock`: only the latest value matters. Reliable still matches rclpy's best-effort
    /// time-source subscription.
    pub const CLOCK: Qos = Qos {
        reliability: Reliability::Reliable,
        durability: Durability::Volatile,
        depth: 1,
    };
    /// Setpoints: none may be lost, so a deep reliable queue.
    pub const SETPOINT: Qos = Qos {
        reliability: Reliability::Reliable,
        durability: Durability::Volatile,
        depth: 1000,
    };
    pub const DIAGNOSTICS: Qos = Qos {
        reliability: Reliability::Reliable,
        durability: Durability::Volatile,
        depth: 10,
    };
    /// What ros2-client's `/rosout` writer offers (with a 10 s lifespan).
    pub const ROSOUT: Qos = Qos {
        reliability: Reliability::Reliable,
        durability: Durability::TransientLocal,
        depth: 1,
    };

    fn describe(&self) -> String {
        let r = match self.reliability {
            Reliability::Reliable => "reliable",
            Reliability::BestEffort => "best effort",
        };
        let d = match self.durability {
            Durability::Volatile => "volatile",
            Durability::TransientLocal => "transient local",
        };
        format!("{r}, {d}, keep last {}", self.depth)
    }
}

/// How often a topic carries a message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rate {
    /// Once per data-acquisition period of sim time (`measure.sample_s`, default 1 ms).
    Daq,
    /// At this rate of wall-clock time.
    WallHz(f64),
    /// When something happens.
    Event,
}

/// Every channel, by name, so that code never matches on topic strings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ChannelId {
    TroughVelocity,
    FilmThickness,
    LidLoadCell,
    BottomNormalStress,
    BottomShearStress,
    LidNormalStress,
    LidShearStress,
    SectionLidForce,
    SectionBottomForce,
    SolidFraction,
    GranularTemperature,
    Clock,
    Diagnostics,
    Rosout,
    SpeedSetpoint,
    LoadSetpoint,
}

/// One row of the channel table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Channel {
    pub id: ChannelId,
    /// Relative to the node's namespace, or absolute when it starts with `/`.
    pub topic: &'static str,
    pub type_name: &'static str,
    pub direction: Direction,
    pub units: &'static str,
    pub frame: &'static str,
    pub rate: Rate,
    pub qos: Qos,
    /// What the message holds, component by component, sign included.
    pub meaning: &'static str,
    /// The apparatus channel (data-acquisition system of the rig) it mirrors.
    pub mirrors: &'static str,
}

impl Channel {
    /// The absolute topic name under a namespace such as `/sheartwin`.
    pub fn resolve(&self, namespace: &str) -> String {
        if self.topic.starts_with('/') {
            self.topic.to_string()
        } else {
            format!("{}/{}", namespace.trim_end_matches('/'), self.topic)
        }
    }
}

const fn data(
    id: ChannelId,
    topic: &'static str,
    type_name: &'static str,
    units: &'static str,
    frame: &'static str,
    meaning: &'static str,
    mirrors: &'static str,
) -> Channel {
    Channel {
        id,
        topic,
        type_name,
        direction: Direction::Publish,
        units,
        frame,
        rate: Rate::Daq,
        qos: Qos::DATA,
        meaning,
        mirrors,
    }
}

/// The node's default namespace.
pub const DEFAULT_NAMESPACE: &str = "/sheartwin";
/// The node's name.
pub const NODE_NAME: &str = "sheartwin";

/// Every topic of the node. Each DAQ sample is the average over its period; the header stamp
/// is the sim time at the end of the period.
pub const CHANNELS: &[Channel] = &[
    data(
        ChannelId::TroughVelocity,
        "trough/velocity",
        TwistStamped::TYPE_NAME,
        "m/s, rad/s",
        FRAME_CELL,
        "`twist.linear.x`: sliding speed U of floor and side walls along +x; `twist.angular.z`: the trough's angular speed U / mean radius about the annulus axis (+z); other components 0",
        "trough velocity",
    ),
    data(
        ChannelId::FilmThickness,
        "film/thickness",
        Range::TYPE_NAME,
        "m",
        FRAME_FILM_GAUGE,
        "`range`: lid height above the floor (float32); `min_range` 0, `max_range` the lid's travel limit; `radiation_type`, `field_of_view`, `variance` 0 (unused)",
        "film thickness",
    ),
    data(
        ChannelId::LidLoadCell,
        "lid/load_cell",
        WrenchStamped::TYPE_NAME,
        "N, N m",
        FRAME_ANNULUS,
        "the beads' load on the whole annular lid: `wrench.force.z` supporting (normal) load, up positive; `wrench.torque.z` frictional torque about the annulus axis, positive along the trough's rotation; other components 0",
        "supporting load, frictional torque",
    ),
    data(
        ChannelId::BottomNormalStress,
        "bottom/normal_stress",
        FluidPressure::TYPE_NAME,
        "Pa, Pa^2",
        FRAME_FLOOR,
        "`fluid_pressure`: normal stress of the beads on the floor, compressive positive; `variance`: square of the spread between averaging blocks",
        "(derived) normal stress",
    ),
    data(
        ChannelId::BottomShearStress,
        "bottom/shear_stress",
        FluidPressure::TYPE_NAME,
        "Pa, Pa^2",
        FRAME_FLOOR,
        "`fluid_pressure`: shear stress of the beads on the floor, positive when resisting the floor's motion (force on the floor along -x); `variance` as above",
        "(derived) shear stress",
    ),
    data(
        ChannelId::LidNormalStress,
        "lid/normal_stress",
        FluidPressure::TYPE_NAME,
        "Pa, Pa^2",
        FRAME_LID,
        "`fluid_pressure`: normal stress of the beads on the lid, compressive positive; `variance` as above",
        "(derived) normal stress",
    ),
    data(
        ChannelId::LidShearStress,
        "lid/shear_stress",
        FluidPressure::TYPE_NAME,
        "Pa, Pa^2",
        FRAME_LID,
        "`fluid_pressure`: shear stress of the beads on the lid, positive along +x (dragging the lid with the trough); `variance` as above",
        "(derived) shear stress",
    ),
    data(
        ChannelId::SectionLidForce,
        "section/lid_force",
        WrenchStamped::TYPE_NAME,
        "N",
        FRAME_CELL,
        "force of the beads on the lid over the simulated section: `wrench.force.x` shear (+x with the trough), `wrench.force.z` normal (up); torque 0 (not measured)",
        "traces: lid_normal_force_n, lid_shear_force_n",
    ),
    data(
        ChannelId::SectionBottomForce,
        "section/bottom_force",
        WrenchStamped::TYPE_NAME,
        "N",
        FRAME_CELL,
        "force of the beads on the floor over the simulated section, as a vector: `wrench.force.x` = -(bottom shear force), `wrench.force.z` = -(bottom normal force); torque 0 (not measured)",
        "traces: bottom_normal_force_n, bottom_shear_force_n",
    ),
    data(
        ChannelId::SolidFraction,
        "bulk/solid_fraction",
        RelativeHumidity::TYPE_NAME,
        "1",
        FRAME_CELL,
        "`relative_humidity`: bulk solid fraction of the bed between floor and lid, a fraction in [0, 1]; `variance` 0 (unknown)",
        "(derived) solid fraction",
    ),
    data(
        ChannelId::GranularTemperature,
        "bulk/granular_temperature",
        Temperature::TYPE_NAME,
        "m^2/s^2",
        FRAME_CELL,
        "`temperature`: granular temperature (one third of the mean square fluctuation velocity) of the bed, in m^2/s^2, not degrees Celsius; `variance` 0 (unknown)",
        "none (model state)",
    ),
    Channel {
        id: ChannelId::Clock,
        topic: "/clock",
        type_name: Clock::TYPE_NAME,
        direction: Direction::Publish,
        units: "s",
        frame: "",
        rate: Rate::Daq,
        qos: Qos::CLOCK,
        meaning: "`clock`: the twin's sim time at the end of each DAQ period (nodes with `use_sim_time` follow it)",
        mirrors: "time base",
    },
    Channel {
        id: ChannelId::Diagnostics,
        topic: "/diagnostics",
        type_name: DiagnosticArray::TYPE_NAME,
        direction: Direction::Publish,
        units: "",
        frame: "",
        rate: Rate::WallHz(1.0),
        qos: Qos::DIAGNOSTICS,
        meaning: "one status `sheartwin: simulation` (hardware_id = node name): real-time factor, particle-steps/s, sim time, setpoints received, received late (after their stamp) and refused with the last reason, dropped samples, stability warnings, behind real time, the tier with its measured real-time factor and stated error, and for the particle tier the solver's convergence over the last second (`solver.*` keys, as in the [MCAP record](mcap.md#layout)) (level WARN while any warning, a new refusal, or behind real time)",
        mirrors: "none (health)",
    },
    Channel {
        id: ChannelId::Rosout,
        topic: "/rosout",
        type_name: Log::TYPE_NAME,
        direction: Direction::Publish,
        units: "",
        frame: "",
        rate: Rate::Event,
        qos: Qos::ROSOUT,
        meaning: "the node's log: start, refused setpoints, pause/resume/reset, stability warnings",
        mirrors: "none (log)",
    },
    Channel {
        id: ChannelId::SpeedSetpoint,
        topic: "setpoint/speed",
        type_name: TwistStamped::TYPE_NAME,
        direction: Direction::Subscribe,
        units: "m/s",
        frame: FRAME_CELL,
        rate: Rate::Event,
        qos: Qos::SETPOINT,
        meaning: "`twist.linear.x`: trough speed to set, in [0, 10] m/s (other components ignored); `header.stamp`: sim time at which it takes effect (zero or past: the next step)",
        mirrors: "trough speed controller",
    },
    Channel {
        id: ChannelId::LoadSetpoint,
        topic: "setpoint/load",
        type_name: FluidPressure::TYPE_NAME,
        direction: Direction::Subscribe,
        units: "Pa",
        frame: FRAME_LID,
        rate: Rate::Event,
        qos: Qos::SETPOINT,
        meaning: "`fluid_pressure`: normal stress the lid is to hold under load control, in [1, 100000] Pa (`variance` ignored); `header.stamp` as for speed",
        mirrors: "normal load controller",
    },
];

/// The channel with this id.
pub fn channel(id: ChannelId) -> &'static Channel {
    CHANNELS
        .iter()
        .find(|c| c.id == id)
        .expect("every ChannelId has a row in CHANNELS")
}

/// A service of the node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Service {
    /// Relative to the node's namespace.
    pub name: &'static str,
    pub type_name: &'static str,
    pub meaning: &'static str,
}

/// The node's services.
pub const SERVICES: &[Service] = &[
    Service {
        name: "pause",
        type_name: "std_srvs/srv/Trigger",
        meaning: "stop stepping (publishing stops, setpoints still queue); `success` false if already paused",
    },
    Service {
        name: "resume",
        type_name: "std_srvs/srv/Trigger",
        meaning: "go on stepping; `success` false if not paused",
    },
    Service {
        name: "reset",
        type_name: "std_srvs/srv/Trigger",
        meaning: "back to the scene's initial state (sim time 0, scene setpoints, queued setpoints dropped); keeps the paused state",
    },
];

fn rate_text(rate: Rate) -> String {
    match rate {
        Rate::Daq => "every DAQ period (default 1 kHz sim)".to_string(),
        Rate::WallHz(hz) => format!("{hz} Hz wall"),
        Rate::Event => "on event".to_string(),
    }
}

/// The channel and service tables of the book's ROS 2 page, as markdown.
pub fn markdown_table() -> String {
    let mut out = String::from(
        "| topic | dir | type | units | frame | rate | QoS | meaning | mirrors |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for c in CHANNELS {
        let dir = match c.direction {
            Direction::Publish => "out",
            Direction::Subscribe => "in",
        };
        let frame = if c.frame.is_empty() { "-" } else { c.frame };
        let units = if c.units.is_empty() { "-" } else { c.units };
        out.push_str(&format!(
            "| `{}` | {dir} | `{}` | {units} | {frame} | {} | {} | {} | {} |\n",
            c.topic,
            c.type_name,
            rate_text(c.rate),
            c.qos.describe(),
            c.meaning,
            c.mirrors
        ));
    }
    out.push_str("\n| service | type | meaning |\n|---|---|---|\n");
    for s in SERVICES {
        out.push_str(&format!(
            "| `{}` | `{}` | {} |\n",
            s.name, s.type_name, s.meaning
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::schema;

    #[test]
    fn every_channel_type_is_defined_and_ids_are_unique() {
        for (i, c) in CHANNELS.iter().enumerate() {
            schema::msg_text(c.type_name).unwrap();
            assert!(CHANNELS[i + 1..]
                .iter()
                .all(|o| o.id != c.id && o.topic != c.topic));
        }
        for s in SERVICES {
            schema::srv_text(s.type_name).unwrap();
        }
    }

    #[test]
    fn topics_resolve_under_the_namespace() {
        assert_eq!(
            channel(ChannelId::LidLoadCell).resolve("/sheartwin"),
            "/sheartwin/lid/load_cell"
        );
        assert_eq!(channel(ChannelId::Clock).resolve("/sheartwin"), "/clock");
    }

    #[test]
    fn the_book_holds_exactly_the_table() {
        let page = include_str!("../../docs/src/ros2.md");
        assert!(
            page.contains(&markdown_table()),
            "docs/src/ros2.md's channel table differs from msgs::channels::markdown_table(); paste this:\n{}",
            markdown_table()
        );
    }
}
