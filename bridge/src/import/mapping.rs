//! The column mapping of `sheartwin import` (`--map`, default `recordings/columns.toml`): which
//! CSV column holds which quantity, in which unit, and the geometry that turns section forces
//! into stresses and the trough speed into an angular speed.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::BridgeError;

/// The built-in mapping: the layout of the shared traces.
pub const DEFAULT_MAPPING_TOML: &str = include_str!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../recordings/columns.toml"
));

/// What a column measures, which fixes the units it may be given in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dimension {
    Time,
    Length,
    Speed,
    Stress,
    Force,
    Torque,
}

impl Dimension {
    fn name(self) -> &'static str {
        match self {
            Dimension::Time => "a time",
            Dimension::Length => "a length",
            Dimension::Speed => "a speed",
            Dimension::Stress => "a stress",
            Dimension::Force => "a force",
            Dimension::Torque => "a torque",
        }
    }
}

/// A unit the importer converts exactly: SI times a power of ten.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Unit {
    /// The canonical spelling, as the resolved mapping writes it.
    pub name: &'static str,
    /// Other accepted spellings. Case matters (mN is not MN), so the usual variants are listed.
    aliases: &'static [&'static str],
    /// The column-name ending that implies this unit.
    suffix: &'static str,
    pub dimension: Dimension,
    /// SI value = value x 10^power_of_ten.
    pub power_of_ten: i32,
}

const fn unit(
    name: &'static str,
    aliases: &'static [&'static str],
    suffix: &'static str,
    dimension: Dimension,
    power_of_ten: i32,
) -> Unit {
    Unit {
        name,
        aliases,
        suffix,
        dimension,
        power_of_ten,
    }
}

pub const UNITS: &[Unit] = &[
    unit("s", &[], "_s", Dimension::Time, 0),
    unit("ms", &[], "_ms", Dimension::Time, -3),
    unit("us", &["µs", "μs"], "_us", Dimension::Time, -6),
    unit("m", &[], "_m", Dimension::Length, 0),
    unit("mm", &[], "_mm", Dimension::Length, -3),
    unit("um", &["µm", "μm"], "_um", Dimension::Length, -6),
    unit("m/s", &[], "_m_s", Dimension::Speed, 0),
    unit("mm/s", &[], "_mm_s", Dimension::Speed, -3),
    unit("Pa", &["pa"], "_pa", Dimension::Stress, 0),
    unit("kPa", &["kpa"], "_kpa", Dimension::Stress, 3),
    unit("N", &[], "_n", Dimension::Force, 0),
    unit("kN", &[], "_kn", Dimension::Force, 3),
    unit("mN", &[], "_mn", Dimension::Force, -3),
    unit(
        "N*m",
        &["N m", "N.m", "N·m", "Nm"],
        "_n_m",
        Dimension::Torque,
        0,
    ),
    unit(
        "mN*m",
        &["mN m", "mN.m", "mN·m", "mNm"],
        "_mn_m",
        Dimension::Torque,
        -3,
    ),
];

/// The unit a declared name stands for.
fn declared_unit(name: &str) -> Option<Unit> {
    let name = name.trim();
    UNITS
        .iter()
        .copied()
        .find(|u| u.name == name || u.aliases.contains(&name))
}

/// The unit a column name's ending implies (the longest matching suffix: `_m_s` over `_s`;
/// compared in lower case, as the suffixes are written).
fn suffix_unit(column: &str) -> Option<Unit> {
    let lower = column.to_ascii_lowercase();
    UNITS
        .iter()
        .copied()
        .filter(|u| lower.len() > u.suffix.len() && lower.ends_with(u.suffix))
        .max_by_key(|u| u.suffix.len())
}

/// Every quantity the importer knows, in the order of the mapping file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Quantity {
    Time,
    TroughSpeed,
    LoadSetpoint,
    FilmThickness,
    LidNormalForce,
    LidShearForce,
    BottomNormalForce,
    BottomShearForce,
    FrictionalTorque,
    SupportingLoad,
}

impl Quantity {
    /// Its key under `[columns]`.
    pub fn key(self) -> &'static str {
        match self {
            Quantity::Time => "time",
            Quantity::TroughSpeed => "trough_speed",
            Quantity::LoadSetpoint => "load_setpoint",
            Quantity::FilmThickness => "film_thickness",
            Quantity::LidNormalForce => "lid_normal_force",
            Quantity::LidShearForce => "lid_shear_force",
            Quantity::BottomNormalForce => "bottom_normal_force",
            Quantity::BottomShearForce => "bottom_shear_force",
            Quantity::FrictionalTorque => "frictional_torque",
            Quantity::SupportingLoad => "supporting_load",
        }
    }

    pub fn dimension(self) -> Dimension {
        match self {
            Quantity::Time => Dimension::Time,
            Quantity::TroughSpeed => Dimension::Speed,
            Quantity::LoadSetpoint => Dimension::Stress,
            Quantity::FilmThickness => Dimension::Length,
            Quantity::LidNormalForce
            | Quantity::LidShearForce
            | Quantity::BottomNormalForce
            | Quantity::BottomShearForce
            | Quantity::SupportingLoad => Dimension::Force,
            Quantity::FrictionalTorque => Dimension::Torque,
        }
    }
}

/// Quantities that make one wrench message: both mapped or neither (a missing component
/// would otherwise have to be invented).
const WRENCH_PAIRS: [(Quantity, Quantity); 3] = [
    (Quantity::LidNormalForce, Quantity::LidShearForce),
    (Quantity::BottomNormalForce, Quantity::BottomShearForce),
    (Quantity::FrictionalTorque, Quantity::SupportingLoad),
];

/// One entry under `[columns]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ColumnSpec {
    pub column: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub unit: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Columns {
    pub time: ColumnSpec,
    pub trough_speed: ColumnSpec,
    pub load_setpoint: ColumnSpec,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub film_thickness: Option<ColumnSpec>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lid_normal_force: Option<ColumnSpec>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lid_shear_force: Option<ColumnSpec>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bottom_normal_force: Option<ColumnSpec>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bottom_shear_force: Option<ColumnSpec>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frictional_torque: Option<ColumnSpec>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub supporting_load: Option<ColumnSpec>,
}

impl Columns {
    fn entries_mut(&mut self) -> Vec<(Quantity, Option<&mut ColumnSpec>)> {
        vec![
            (Quantity::Time, Some(&mut self.time)),
            (Quantity::TroughSpeed, Some(&mut self.trough_speed)),
            (Quantity::LoadSetpoint, Some(&mut self.load_setpoint)),
            (Quantity::FilmThickness, self.film_thickness.as_mut()),
            (Quantity::LidNormalForce, self.lid_normal_force.as_mut()),
            (Quantity::LidShearForce, self.lid_shear_force.as_mut()),
            (
                Quantity::BottomNormalForce,
                self.bottom_normal_force.as_mut(),
            ),
            (Quantity::BottomShearForce, self.bottom_shear_force.as_mut()),
            (Quantity::FrictionalTorque, self.frictional_torque.as_mut()),
            (Quantity::SupportingLoad, self.supporting_load.as_mut()),
        ]
    }
}

fn default_cell() -> twin::scene::Cell {
    twin::scene::Cell::default()
}

/// The section and radius the derived channels use (defaults: the twin's cell).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Geometry {
    #[serde(default = "default_section_length_m")]
    pub section_length_m: f64,
    #[serde(default = "default_section_width_m")]
    pub section_width_m: f64,
    #[serde(default = "default_mean_radius_m")]
    pub mean_radius_m: f64,
    #[serde(default = "default_film_gauge_max_m")]
    pub film_gauge_max_m: f64,
}

fn default_section_length_m() -> f64 {
    default_cell().length_m
}
fn default_section_width_m() -> f64 {
    default_cell().width_m
}
fn default_mean_radius_m() -> f64 {
    default_cell().mean_radius_m
}
fn default_film_gauge_max_m() -> f64 {
    twin::scene::FloatingLid::default().max_gap_m
}

impl Default for Geometry {
    fn default() -> Self {
        Geometry {
            section_length_m: default_section_length_m(),
            section_width_m: default_section_width_m(),
            mean_radius_m: default_mean_radius_m(),
            film_gauge_max_m: default_film_gauge_max_m(),
        }
    }
}

impl Geometry {
    pub fn section_area_m2(&self) -> f64 {
        self.section_length_m * self.section_width_m
    }
}

/// The mapping file as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct MappingFile {
    #[serde(default)]
    ignore: Vec<String>,
    #[serde(default)]
    geometry: Geometry,
    columns: Columns,
}

/// A mapped quantity: its CSV column and the unit its values are in.
#[derive(Debug, Clone, PartialEq)]
pub struct MappedColumn {
    pub quantity: Quantity,
    pub column: String,
    pub unit: Unit,
}

/// A checked mapping, every unit resolved.
#[derive(Debug, Clone, PartialEq)]
pub struct Mapping {
    pub columns: Vec<MappedColumn>,
    pub ignore: Vec<String>,
    pub geometry: Geometry,
    /// The mapping as TOML with every unit and geometry value written out (it reads back to
    /// the same mapping).
    pub resolved_toml: String,
}

impl Mapping {
    /// The mapping in `text`; `source` names it in errors (the `--map` file, or "built-in").
    pub fn parse(text: &str, source: &Path) -> Result<Mapping, BridgeError> {
        let bad = |reason: String| BridgeError::File {
            path: source.to_path_buf(),
            reason,
        };
        let mut file: MappingFile =
            toml::from_str(text).map_err(|e| bad(format!("not a column mapping: {e}")))?;
        let g = file.geometry;
        for (key, value) in [
            ("section_length_m", g.section_length_m),
            ("section_width_m", g.section_width_m),
            ("mean_radius_m", g.mean_radius_m),
            ("film_gauge_max_m", g.film_gauge_max_m),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(bad(format!(
                    "geometry.{key} = {value} must be a positive length in m"
                )));
            }
        }
        let mut columns: Vec<MappedColumn> = Vec::new();
        for (quantity, spec) in file.columns.entries_mut() {
            let Some(spec) = spec else { continue };
            let key = quantity.key();
            spec.column = spec.column.trim().to_string();
            if spec.column.is_empty() {
                return Err(bad(format!("columns.{key}: empty column name")));
            }
            if let Some(other) = columns.iter().find(|c| c.column == spec.column) {
                return Err(bad(format!(
                    "column `{}` is mapped twice (columns.{} and columns.{key})",
                    spec.column,
                    other.quantity.key()
                )));
            }
            if file.ignore.contains(&spec.column) {
                return Err(bad(format!(
                    "column `{}` is both mapped (columns.{key}) and listed in `ignore`",
                    spec.column
                )));
            }
            let unit = resolve_unit(quantity, &spec.column, spec.unit.as_deref())
                .map_err(|reason| bad(format!("columns.{key}: {reason}")))?;
            spec.unit = Some(unit.name.to_string());
            columns.push(MappedColumn {
                quantity,
                column: spec.column.clone(),
                unit,
            });
        }
        for (a, b) in WRENCH_PAIRS {
            let mapped = |q: Quantity| columns.iter().any(|c| c.quantity == q);
            if mapped(a) != mapped(b) {
                return Err(bad(format!(
                    "columns.{} and columns.{} make one message: map both or neither",
                    a.key(),
                    b.key()
                )));
            }
        }
        let resolved_toml = toml::to_string(&file).expect("a mapping serialises to TOML");
        Ok(Mapping {
            columns,
            ignore: file.ignore,
            geometry: file.geometry,
            resolved_toml,
        })
    }

    /// The `--map` file, or the built-in mapping.
    pub fn load(path: Option<&Path>) -> Result<Mapping, BridgeError> {
        match path {
            Some(path) => {
                let text = std::fs::read_to_string(path).map_err(|e| BridgeError::io(path, e))?;
                Mapping::parse(&text, path)
            }
            None => Mapping::parse(
                DEFAULT_MAPPING_TOML,
                Path::new("built-in mapping (recordings/columns.toml)"),
            ),
        }
    }

    pub fn get(&self, quantity: Quantity) -> Option<&MappedColumn> {
        self.columns.iter().find(|c| c.quantity == quantity)
    }
}

/// The declared unit if any, else the one the column name's suffix implies; a declared unit
/// that contradicts the suffix, or one of the wrong dimension, is an error.
fn resolve_unit(quantity: Quantity, column: &str, declared: Option<&str>) -> Result<Unit, String> {
    let from_suffix = suffix_unit(column);
    let unit = match declared {
        Some(name) => {
            let known: Vec<&str> = UNITS.iter().map(|u| u.name).collect();
            let unit = declared_unit(name).ok_or_else(|| {
                format!(
                    "unknown unit `{name}` for column `{column}` (known: {})",
                    known.join(", ")
                )
            })?;
            if let Some(s) = from_suffix.filter(|s| *s != unit) {
                return Err(format!(
                    "declared unit `{name}` contradicts column `{column}`, whose suffix `{}` says {}",
                    s.suffix, s.name
                ));
            }
            unit
        }
        None => from_suffix.ok_or_else(|| {
            format!(
                "column `{column}` has no unit suffix (such as _m, _m_s, _pa, _n, _n_m, _s): declare its `unit`"
            )
        })?,
    };
    if unit.dimension != quantity.dimension() {
        return Err(format!(
            "column `{column}` is in {}, {}, but {} is {}",
            unit.name,
            unit.dimension.name(),
            quantity.key(),
            quantity.dimension().name()
        ));
    }
    Ok(unit)
}

/// The SI value of a cell in `unit`. The power of ten is applied to the decimal text before
/// parsing, so `4.06173` mm reads as exactly the same f64 as `0.00406173` m.
pub fn parse_si(text: &str, unit: Unit) -> Result<f64, String> {
    let text = text.trim();
    if text.is_empty() {
        return Err("empty cell".to_string());
    }
    let value: f64 = text
        .parse()
        .map_err(|_| format!("`{text}` is not a number"))?;
    if !value.is_finite() {
        return Err(format!("`{text}` is not a finite number"));
    }
    if unit.power_of_ten == 0 {
        return Ok(value);
    }
    let (mantissa, exponent) = match text.find(['e', 'E']) {
        Some(i) => (&text[..i], &text[i + 1..]),
        None => (text, "0"),
    };
    let exponent: i32 = exponent
        .parse()
        .map_err(|_| format!("`{text}` is not a number"))?;
    let scaled = format!("{mantissa}e{}", exponent + unit.power_of_ten);
    scaled
        .parse()
        .map_err(|_| format!("`{text}` is not a number"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_named(name: &str) -> Unit {
        declared_unit(name).unwrap()
    }

    #[test]
    fn suffixes_pick_the_longest_match() {
        let s = |c: &str| suffix_unit(c).map(|u| u.name);
        assert_eq!(s("trough_speed_m_s"), Some("m/s"));
        assert_eq!(s("speed_mm_s"), Some("mm/s"));
        assert_eq!(s("time_s"), Some("s"));
        assert_eq!(s("time_ms"), Some("ms"));
        assert_eq!(s("frictional_torque_n_m"), Some("N*m"));
        assert_eq!(s("torque_mn_m"), Some("mN*m"));
        assert_eq!(s("film_thickness_m"), Some("m"));
        assert_eq!(s("load_kpa"), Some("kPa"));
        assert_eq!(s("load_setpoint_pa"), Some("Pa"));
        assert_eq!(s("film"), None);
        assert_eq!(s("_m"), None);
    }

    #[test]
    fn scaling_is_exact_in_decimal() {
        let mm = unit_named("mm");
        assert_eq!(parse_si("4.06173", mm), Ok("0.00406173".parse().unwrap()));
        assert_eq!(parse_si("4.06173e-1", mm), Ok(4.06173e-4));
        assert_eq!(parse_si(" 2.5 ", unit_named("kPa")), Ok(2500.0));
        assert_eq!(parse_si("350.2", unit_named("mN")), Ok(0.3502));
        assert!(parse_si("nan", mm).unwrap_err().contains("finite"));
        assert!(parse_si("inf", unit_named("m"))
            .unwrap_err()
            .contains("finite"));
        assert!(parse_si("1,5", mm).unwrap_err().contains("not a number"));
        assert!(parse_si("", mm).unwrap_err().contains("empty"));
    }

    #[test]
    fn the_default_mapping_resolves_and_round_trips() {
        let m = Mapping::load(None).unwrap();
        assert_eq!(m.columns.len(), 10);
        assert_eq!(m.geometry, Geometry::default());
        let again = Mapping::parse(&m.resolved_toml, Path::new("resolved")).unwrap();
        assert_eq!(again, m);
    }

    #[test]
    fn bad_units_are_refused() {
        let q = Quantity::FilmThickness;
        assert!(resolve_unit(q, "film_thickness_m", Some("mm"))
            .unwrap_err()
            .contains("contradicts"));
        assert!(resolve_unit(q, "film", Some("furlong"))
            .unwrap_err()
            .contains("unknown unit"));
        assert!(resolve_unit(q, "film", None)
            .unwrap_err()
            .contains("no unit suffix"));
        assert!(resolve_unit(q, "film_kpa", None)
            .unwrap_err()
            .contains("a length"));
        assert_eq!(resolve_unit(q, "film", Some("µm")).unwrap().name, "um");
        assert_eq!(
            resolve_unit(Quantity::FrictionalTorque, "torque", Some("N m"))
                .unwrap()
                .name,
            "N*m"
        );
    }
}
