//! `qilc scenario`: list the built-in presets, or print one as TOML.

use qilc::scenario::Scenario;
use qilc::studies::EstimationSpec;

use super::Res;

/// Print the preset `name` as TOML (the estimation study included), or, without a name, the
/// list of presets.
pub(super) fn print_scenario(name: Option<&str>) -> Res<()> {
    let names = format!(
        "{}, estimation, {}",
        Scenario::preset_names().join(", "),
        Scenario::extra_preset_names().join(", ")
    );
    match name {
        None => {
            println!("{names}");
            Ok(())
        }
        Some("estimation") => {
            print!("{}", EstimationSpec::preset().to_toml());
            Ok(())
        }
        Some(n) => {
            let s = Scenario::preset(n).ok_or(format!("no preset `{n}`; presets: {names}"))?;
            print!("{}", s.to_toml());
            Ok(())
        }
    }
}
