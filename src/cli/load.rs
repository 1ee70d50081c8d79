//! Reading a scenario file for a command, with the one file that is not a scenario — the
//! estimation study's (`kind = "estimation"`, paper simulation 1: the filters alone) — named as
//! such instead of failing on its first field.

use std::path::Path;

use qilc::scenario::Scenario;

use super::{Res, read};

/// Whether TOML `text` is the estimation study's file (`kind = "estimation"` at the top).
pub(super) fn is_estimation(text: &str) -> bool {
    match text.parse::<toml::Table>() {
        Ok(t) => t.get("kind").and_then(|k| k.as_str()) == Some("estimation"),
        // Unparsable: let the scenario parser report where.
        Err(_) => text
            .lines()
            .any(|l| l.trim_start().starts_with("kind") && l.contains("\"estimation\"")),
    }
}

/// The refusal of the estimation study by a command that needs learning runs.
pub(super) fn not_for_estimation(what: &str, command: &str) -> Box<dyn std::error::Error> {
    format!(
        "{what} is the estimation study (kind = \"estimation\", paper simulation 1: the EKF and \
         UKF alone, no learning law), which `qilc {command}` cannot take; run it with `qilc run` \
         (or `qilc reproduce`)"
    )
    .into()
}

/// Read the scenario file `path` for `qilc <command>`; errors name the file.
pub(super) fn scenario_file(path: &Path, command: &str) -> Res<Scenario> {
    let text = read(path)?;
    if is_estimation(&text) {
        return Err(not_for_estimation(&path.display().to_string(), command));
    }
    let base = if path == Path::new("-") {
        None
    } else {
        path.parent().map(Path::to_path_buf)
    };
    Scenario::from_toml_in(&text, base).map_err(|e| format!("{}: {e}", path.display()).into())
}
