//! Choosing a fidelity tier: `--tier NAME|auto`, the committed tier table
//! (`scenes/tiers.toml`) and the committed surrogate calibrations (`scenes/calibrations/`).
//!
//! `auto` takes the most accurate tier that holds real time on this machine: the reference
//! first, then the other tiers in the order of their largest stated error for the scene
//! (tiers with no stated error last), the first whose measured real-time factor is at least
//! the table's `headroom`. The table's figures are measurements (the commands that give them
//! are in the table and on the docs' tiers page); a scene the table does not list (by name
//! and [`Scene::calibration_hash`]) has no measured figures, so only the model tiers, whose
//! cost does not depend on the scene, can be chosen for it.

use std::collections::BTreeMap;
use std::path::PathBuf;

use clap::{Args, ValueEnum};
use serde::Deserialize;
use twin::continuum::engine::ContinuumTier;
use twin::engine;
use twin::scene::Override;
use twin::surrogate::Calibration;
use twin::{Checkpoint, Engine, Scene, Tier};

use crate::BridgeError;

/// The committed tier table.
pub const TIER_TABLE_TOML: &str =
    include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/../scenes/tiers.toml"));

/// The committed calibrations, by file name under `scenes/calibrations/`.
pub const CALIBRATIONS: &[(&str, &str)] = &[
    (
        "small.json",
        include_str!(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../scenes/calibrations/small.json"
        )),
    ),
    (
        "paper.json",
        include_str!(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../scenes/calibrations/paper.json"
        )),
    ),
];

/// `--tier` on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum TierName {
    /// The particle simulation at the scene's own settings.
    Reference,
    /// The particle simulation under the table's overrides for the scene.
    Live,
    /// The reduced model of the scene's calibration.
    Surrogate,
    /// The kinetic-theory model, solved quasi-steadily.
    Continuum,
    /// The most accurate tier that holds real time, from the tier table.
    Auto,
}

impl TierName {
    pub fn name(self) -> &'static str {
        match self {
            TierName::Reference => "reference",
            TierName::Live => "live",
            TierName::Surrogate => "surrogate",
            TierName::Continuum => "continuum",
            TierName::Auto => "auto",
        }
    }
}

/// `--tier` and `--calibration`.
#[derive(Args, Debug, Clone, Default)]
pub struct TierArgs {
    /// Fidelity tier (`run`: auto by default; every other command: reference).
    #[arg(long, value_enum)]
    pub tier: Option<TierName>,
    /// The surrogate's calibration file (default: the committed calibration the tier table
    /// names for the scene).
    #[arg(long, value_name = "FILE.json")]
    pub calibration: Option<PathBuf>,
}

/// The tier table: what each tier costs on the machine it was measured on, and its error.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TierTable {
    /// The machine the figures were measured on.
    pub machine: String,
    /// When, at which commit, with which commands.
    pub measured: String,
    /// A tier holds real time when its measured real-time factor is at least this.
    pub headroom: f64,
    /// The model tiers' real-time factor (their cost does not depend on the scene).
    pub model_real_time_factor: BTreeMap<String, f64>,
    #[serde(default, rename = "scene")]
    pub scenes: Vec<SceneTiers>,
}

/// One scene's row of the table.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneTiers {
    pub name: String,
    /// [`Scene::calibration_hash`] of the scene the figures were measured on.
    pub hash: String,
    #[serde(default, rename = "tier")]
    pub tiers: Vec<TierEntry>,
}

/// One tier of one scene.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TierEntry {
    pub name: String,
    /// Measured on the table's machine at the scene's setpoints (a model tier: the table's
    /// `model_real_time_factor` when not given).
    #[serde(default)]
    pub real_time_factor: Option<f64>,
    /// `live`: the scene overrides that make it.
    #[serde(default)]
    pub overrides: Vec<String>,
    /// `surrogate`: the calibration file under `scenes/calibrations/`.
    #[serde(default)]
    pub calibration: Option<String>,
    /// Largest relative error of the channel's steady mean against the reference, by
    /// channel path (`shear_stress_pa.top`).
    #[serde(default)]
    pub stated_error: BTreeMap<String, f64>,
    /// How the stated error was measured.
    #[serde(default)]
    pub error_basis: String,
}

impl TierTable {
    /// The committed table.
    pub fn committed() -> Result<TierTable, BridgeError> {
        toml::from_str(TIER_TABLE_TOML).map_err(|e| BridgeError::File {
            path: PathBuf::from("scenes/tiers.toml"),
            reason: e.to_string(),
        })
    }

    /// The row of `scene`: same name and same calibration hash.
    pub fn row(&self, scene: &Scene) -> Option<&SceneTiers> {
        let hash = scene.calibration_hash();
        self.scenes
            .iter()
            .find(|r| r.name == scene.name && r.hash == hash)
    }

    fn entry(&self, scene: &Scene, tier: &str) -> Option<&TierEntry> {
        self.row(scene)?.tiers.iter().find(|t| t.name == tier)
    }

    /// The measured real-time factor of `tier` on `scene` (`None`: not measured).
    pub fn real_time_factor(&self, scene: &Scene, tier: &str) -> Option<f64> {
        self.entry(scene, tier)
            .and_then(|e| e.real_time_factor)
            .or_else(|| self.model_real_time_factor.get(tier).copied())
    }
}

/// The tier a run uses and why.
#[derive(Debug, Clone)]
pub struct TierChoice {
    pub tier: Tier,
    /// `auto` when chosen from the table, else the tier named.
    pub asked: TierName,
    /// The measured real-time factor on the table's machine (`None`: not measured).
    pub real_time_factor: Option<f64>,
    /// Stated error by channel (relative), and its basis.
    pub stated_error: BTreeMap<String, f64>,
    pub error_basis: String,
    /// The most accurate tier that would hold real time, when this one does not.
    pub keeps_up: Option<(String, f64)>,
}

impl TierChoice {
    pub fn name(&self) -> &'static str {
        self.tier.name()
    }

    /// Whether its measured real-time factor has the table's headroom.
    fn holds(&self, table: &TierTable) -> bool {
        self.real_time_factor.is_some_and(|r| r >= table.headroom)
    }

    /// One line for the start line and the summary.
    pub fn describe(&self) -> String {
        let rtf = self
            .real_time_factor
            .map_or("not measured".to_string(), |r| {
                format!(
                    "{} x real time on the tier table's machine",
                    twin::number(r)
                )
            });
        let error = if self.name() == "reference" {
            "the reference: no systematic error stated".to_string()
        } else if self.stated_error.is_empty() {
            "no stated error".to_string()
        } else {
            let worst = self
                .stated_error
                .iter()
                .max_by(|a, b| a.1.total_cmp(b.1))
                .expect("not empty");
            format!(
                "stated error up to {:.1} % ({}) against the reference",
                worst.1 * 100.0,
                worst.0
            )
        };
        let how = match self.asked {
            TierName::Auto => "chosen by auto, the most accurate that holds real time",
            _ => "as asked",
        };
        format!("tier {} ({how}; {rtf}; {error})", self.name())
    }

    /// The stated error as one `channel=relative` list, for logs and diagnostics.
    pub fn stated_error_text(&self) -> String {
        self.stated_error
            .iter()
            .map(|(k, v)| format!("{k}={}", twin::number(*v)))
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// Keys and values for the MCAP metadata and `/diagnostics`.
    pub fn metadata(&self) -> Vec<(String, String)> {
        let mut out = vec![
            ("tier".to_string(), self.name().to_string()),
            ("tier_asked".to_string(), self.asked.name().to_string()),
            (
                "tier_real_time_factor".to_string(),
                self.real_time_factor
                    .map_or("not measured".to_string(), twin::number),
            ),
            ("tier_stated_error".to_string(), self.stated_error_text()),
        ];
        if !self.error_basis.is_empty() {
            out.push(("tier_error_basis".to_string(), self.error_basis.clone()));
        }
        out
    }
}

impl TierArgs {
    /// The engine of `scene` on `--tier` (or `default` when not given), from `checkpoint`
    /// when given, and what was chosen.
    pub fn engine(
        &self,
        scene: &Scene,
        default: TierName,
        checkpoint: Option<&Checkpoint>,
    ) -> Result<(Box<dyn Engine>, TierChoice), BridgeError> {
        let table = TierTable::committed()?;
        let asked = self.tier.unwrap_or(default);
        let (engine, mut choice) = match asked {
            TierName::Auto => self.auto(scene, &table, checkpoint)?,
            named => self.build(scene, &table, named, checkpoint)?,
        };
        choice.asked = asked;
        if !choice.holds(&table) {
            // From the table alone: naming the tier that would keep up builds nothing.
            choice.keeps_up = self.auto_order(scene, &table).into_iter().find_map(|name| {
                table
                    .real_time_factor(scene, name.name())
                    .filter(|r| *r >= table.headroom)
                    .map(|r| (name.name().to_string(), r))
            });
        }
        Ok((engine, choice))
    }

    /// The order auto tries the tiers in: the reference first; then from the smallest
    /// largest-channel stated error (the most accurate) up, unstated last.
    fn auto_order(&self, scene: &Scene, table: &TierTable) -> Vec<TierName> {
        let mut order: Vec<(TierName, Option<f64>)> =
            [TierName::Live, TierName::Surrogate, TierName::Continuum]
                .into_iter()
                .map(|t| (t, self.stated_error(scene, table, t).worst()))
                .collect();
        order.sort_by(|a, b| match (a.1, b.1) {
            (Some(x), Some(y)) => x.total_cmp(&y),
            (Some(_), None) => std::cmp::Ordering::Less,
            (None, Some(_)) => std::cmp::Ordering::Greater,
            (None, None) => std::cmp::Ordering::Equal,
        });
        std::iter::once(TierName::Reference)
            .chain(order.into_iter().map(|o| o.0))
            .collect()
    }

    fn auto(
        &self,
        scene: &Scene,
        table: &TierTable,
        checkpoint: Option<&Checkpoint>,
    ) -> Result<(Box<dyn Engine>, TierChoice), BridgeError> {
        let mut tried = Vec::new();
        for name in self.auto_order(scene, table) {
            let rtf = table.real_time_factor(scene, name.name());
            if !rtf.is_some_and(|r| r >= table.headroom) {
                tried.push(format!(
                    "{}: {}",
                    name.name(),
                    rtf.map_or("not measured for this scene".into(), |r| format!(
                        "{} x real time",
                        twin::number(r)
                    ))
                ));
                continue;
            }
            match self.build(scene, table, name, checkpoint) {
                Ok(built) => return Ok(built),
                Err(e) => tried.push(format!("{}: {e}", name.name())),
            }
        }
        Err(BridgeError::Usage(format!(
            "--tier auto: no tier holds real time (at least {} x) for scene `{}`: {}",
            twin::number(table.headroom),
            scene.name,
            tried.join("; ")
        )))
    }

    fn build(
        &self,
        scene: &Scene,
        table: &TierTable,
        name: TierName,
        checkpoint: Option<&Checkpoint>,
    ) -> Result<(Box<dyn Engine>, TierChoice), BridgeError> {
        let tier = match name {
            TierName::Reference => Tier::Reference,
            TierName::Live => {
                let entry = table.entry(scene, "live").ok_or_else(|| {
                    BridgeError::Usage(format!(
                        "--tier live: the tier table (scenes/tiers.toml) has no live setting for \
                         scene `{}` (calibration hash {}); scenes with one: {}",
                        scene.name,
                        scene.calibration_hash(),
                        listed(table, "live")
                    ))
                })?;
                let overrides = entry
                    .overrides
                    .iter()
                    .map(|s| s.parse::<Override>())
                    .collect::<Result<Vec<_>, _>>()?;
                Tier::Live(overrides)
            }
            TierName::Surrogate => Tier::Surrogate(Box::new(self.calibration(scene, table)?)),
            TierName::Continuum => Tier::Continuum(Box::new(ContinuumTier::for_scene(scene))),
            TierName::Auto => unreachable!("auto resolves to a named tier"),
        };
        let engine = engine::build(scene, &tier, checkpoint)?;
        let stated = self.stated_error(scene, table, name);
        let choice = TierChoice {
            real_time_factor: table.real_time_factor(scene, name.name()),
            tier,
            asked: name,
            stated_error: stated.by_channel,
            error_basis: stated.basis,
            keeps_up: None,
        };
        Ok((engine, choice))
    }

    /// The table's stated error of `name` on `scene`; for the surrogate, its calibration's.
    fn stated_error(&self, scene: &Scene, table: &TierTable, name: TierName) -> StatedErrors {
        if name == TierName::Surrogate {
            return match self.calibration(scene, table) {
                Ok(c) => StatedErrors {
                    by_channel: c
                        .channels
                        .iter()
                        .map(|ch| (ch.channel.path().to_string(), ch.stated_error.relative))
                        .collect(),
                    basis: format!(
                        "the calibration `{}`: largest deviation of its laws from the particle \
                         runs held out of the fit",
                        c.name
                    ),
                },
                Err(_) => StatedErrors::default(),
            };
        }
        table
            .entry(scene, name.name())
            .map(|e| StatedErrors {
                by_channel: e.stated_error.clone(),
                basis: e.error_basis.clone(),
            })
            .unwrap_or_default()
    }

    /// `--calibration`, else the committed calibration the table names for the scene.
    fn calibration(&self, scene: &Scene, table: &TierTable) -> Result<Calibration, BridgeError> {
        let (origin, text) = match &self.calibration {
            Some(path) => (
                path.display().to_string(),
                std::fs::read_to_string(path).map_err(|e| BridgeError::io(path, e))?,
            ),
            None => {
                let file = table
                    .entry(scene, "surrogate")
                    .and_then(|e| e.calibration.clone())
                    .ok_or_else(|| {
                        BridgeError::Usage(format!(
                            "--tier surrogate: no committed calibration for scene `{}` \
                             (calibration hash {}); scenes with one: {}; make one with \
                             `sheartwin calibrate` and pass it with --calibration",
                            scene.name,
                            scene.calibration_hash(),
                            listed(table, "surrogate")
                        ))
                    })?;
                let text = CALIBRATIONS
                    .iter()
                    .find(|(name, _)| *name == file)
                    .map(|(_, text)| text.to_string())
                    .ok_or_else(|| {
                        BridgeError::Usage(format!(
                            "the tier table names calibration {file}, which is not built in"
                        ))
                    })?;
                (format!("scenes/calibrations/{file}"), text)
            }
        };
        let calibration: Calibration =
            serde_json::from_str(&text).map_err(|e| BridgeError::File {
                path: PathBuf::from(&origin),
                reason: format!("not a surrogate calibration: {e}"),
            })?;
        calibration.validate()?;
        Ok(calibration)
    }
}

/// Stated errors by channel path, and how they were measured.
#[derive(Debug, Clone, Default)]
struct StatedErrors {
    by_channel: BTreeMap<String, f64>,
    basis: String,
}

impl StatedErrors {
    fn worst(&self) -> Option<f64> {
        self.by_channel.values().copied().reduce(f64::max)
    }
}

fn listed(table: &TierTable, tier: &str) -> String {
    let names: Vec<String> = table
        .scenes
        .iter()
        .filter(|r| r.tiers.iter().any(|t| t.name == tier))
        .map(|r| format!("`{}` (hash {})", r.name, r.hash))
        .collect();
    if names.is_empty() {
        "none".into()
    } else {
        names.join(", ")
    }
}
