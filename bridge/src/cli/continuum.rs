//! `sheartwin continuum`: one solve of the kinetic-theory continuum model.

use std::path::PathBuf;

use clap::Args;
use twin::continuum::{ContinuumModel, ContinuumParams, ContinuumState, Posing};
use twin::scene::apply_overrides;
use twin::Scene;

use bridge::scene_file::parse_overrides;
use bridge::BridgeError;

#[derive(Args)]
pub struct ContinuumArgs {
    /// Sliding speed of the floor, m/s.
    #[arg(long, value_name = "M_S", allow_hyphen_values = true)]
    pub speed: f64,
    #[command(flatten)]
    pub posing: PosingArgs,
    /// Override a model parameter, e.g. --set restitution_bead=0.8,
    /// --set top_wall.roughness=0.2, --set radial_distribution=sinclair_jackson
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Write the state (stresses, film thickness, slips, profiles) as JSON here.
    #[arg(long, value_name = "OUT")]
    pub json: Option<PathBuf>,
}

/// Exactly two of load, gap and solid fraction (or the load alone, with the nominal gap).
#[derive(Args, Clone)]
pub struct PosingArgs {
    /// Normal load on the lid, Pa.
    #[arg(long, value_name = "PA", allow_hyphen_values = true)]
    pub load: Option<f64>,
    /// Gap (film thickness), m.
    #[arg(long, value_name = "M", allow_hyphen_values = true)]
    pub gap: Option<f64>,
    /// Mean solid fraction: over the gap with --gap; with --load, the bead inventory as a
    /// mean solid fraction over the nominal 4 mm gap (as in a scene), and the film
    /// thickness is found.
    #[arg(long, value_name = "V", allow_hyphen_values = true)]
    pub solid_fraction: Option<f64>,
}

impl PosingArgs {
    /// The posing: load + gap (a), gap + solid fraction (b), load + solid fraction (c);
    /// the load alone is (a) at the nominal gap.
    pub fn posing(&self) -> Result<Posing, BridgeError> {
        let nominal_gap_m = Scene::default().cell.gap_m;
        match (self.load, self.gap, self.solid_fraction) {
            (Some(load_pa), Some(gap_m), None) => Ok(Posing::LoadGap { load_pa, gap_m }),
            (Some(load_pa), None, None) => Ok(Posing::LoadGap {
                load_pa,
                gap_m: nominal_gap_m,
            }),
            (None, Some(gap_m), Some(solid_fraction)) => Ok(Posing::GapSolidFraction { gap_m, solid_fraction }),
            (Some(load_pa), None, Some(solid_fraction)) => Ok(Posing::LoadInventory {
                load_pa,
                solid_fraction,
                nominal_gap_m,
            }),
            _ => Err(BridgeError::Usage(
                "give exactly two of --load, --gap, --solid-fraction (load + gap: find the solid fraction; gap + solid fraction: find the load; load + solid fraction: find the film thickness), or --load alone for the 4 mm gap".into(),
            )),
        }
    }
}

/// The model with `--set` overrides applied.
pub fn model(sets: &[String]) -> Result<ContinuumModel, BridgeError> {
    let params = apply_overrides(&ContinuumParams::default(), &parse_overrides(sets)?)?;
    Ok(ContinuumModel::new(params)?)
}

pub fn run(args: ContinuumArgs) -> Result<(), BridgeError> {
    let model = model(&args.sets)?;
    let state = model.solve(args.speed, args.posing.posing()?)?;
    print!("{}", summary(&state));
    if let Some(path) = &args.json {
        let mut value = serde_json::to_value(&state).expect("a state serialises");
        value["params"] = serde_json::to_value(model.params()).expect("parameters serialise");
        let text = serde_json::to_string_pretty(&value).expect("a JSON value serialises");
        std::fs::write(path, text + "\n").map_err(|e| BridgeError::io(path, e))?;
    }
    Ok(())
}

fn summary(s: &ContinuumState) -> String {
    let regime = if s.collisional {
        "collisional regime"
    } else {
        "below the collisional regime: contacts, not collisions, carry the load in the rig"
    };
    format!(
        "continuum ({}): U = {:.3} m/s\n  \
         film thickness  {:.4} mm\n  \
         normal stress   {:.1} Pa\n  \
         shear stress    {:.1} Pa (ratio {:.3})\n  \
         solid fraction  {:.4} mean, {:.4} to {:.4}\n  \
         slip            {:.3} m/s at the floor, {:.3} m/s at the lid\n  \
         shear rate U/H  {:.0} 1/s ({regime})\n",
        s.posing,
        s.speed_m_s,
        s.film_thickness_m * 1e3,
        s.normal_stress_pa,
        s.shear_stress_pa,
        s.shear_stress_pa / s.normal_stress_pa,
        s.mean_solid_fraction,
        s.profiles
            .solid_fraction
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min),
        s.profiles
            .solid_fraction
            .iter()
            .copied()
            .fold(0.0, f64::max),
        s.slip_bottom_m_s,
        s.slip_top_m_s,
        s.nominal_shear_rate_1_s,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn posing(
        load: Option<f64>,
        gap: Option<f64>,
        solid_fraction: Option<f64>,
    ) -> Result<Posing, BridgeError> {
        PosingArgs {
            load,
            gap,
            solid_fraction,
        }
        .posing()
    }

    #[test]
    fn exactly_two_of_three_select_the_posing() {
        assert!(
            matches!(posing(Some(5e3), None, None), Ok(Posing::LoadGap { gap_m, .. }) if gap_m == 4e-3)
        );
        assert!(matches!(
            posing(Some(5e3), Some(5e-3), None),
            Ok(Posing::LoadGap { .. })
        ));
        assert!(matches!(
            posing(None, Some(5e-3), Some(0.5)),
            Ok(Posing::GapSolidFraction { .. })
        ));
        assert!(matches!(
            posing(Some(5e3), None, Some(0.5)),
            Ok(Posing::LoadInventory { .. })
        ));
        for bad in [
            posing(None, None, None),
            posing(None, Some(4e-3), None),
            posing(None, None, Some(0.5)),
            posing(Some(5e3), Some(4e-3), Some(0.5)),
        ] {
            assert!(matches!(bad, Err(BridgeError::Usage(_))));
        }
    }

    #[test]
    fn overrides_reach_the_model_and_unknown_keys_fail() {
        let m = model(&["restitution_bead=0.8".into()]).unwrap();
        assert_eq!(m.params().restitution_bead, 0.8);
        assert!(model(&["restitution=0.8".into()]).is_err());
        assert!(model(&["restitution_bead=1.5".into()]).is_err());
    }
}
