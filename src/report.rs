//! Result files: CSV tables of per-trial records.

use std::fmt::Write as _;
use std::path::Path;

use crate::experiment::Run;

/// The per-trial CSV of one or more runs, with header
/// `law,trial,e_theta_j1..,e_v_j1..,du_norm,peak_torque,update_ms`.
///
/// ```
/// use qilc::prelude::*;
/// use qilc::studies::ConvergencePreset;
/// let preset = ConvergencePreset { samples: 50, trials: 1, ..Default::default() };
/// let csv = qilc::report::trials_csv(&[preset.run(Law::Improved)?]);
/// assert!(csv.starts_with("law,trial,e_theta_j1,e_theta_j2,e_v_j1,e_v_j2,du_norm"));
/// assert_eq!(csv.lines().count(), 3);
/// # Ok::<(), qilc::Error>(())
/// ```
pub fn trials_csv<const NQ: usize, const NX: usize>(runs: &[Run<NQ, NX>]) -> String {
    let mut out = String::from("law,trial");
    for name in ["e_theta", "e_v"] {
        for j in 1..=NQ {
            let _ = write!(out, ",{name}_j{j}");
        }
    }
    out.push_str(",du_norm,peak_torque,update_ms\n");
    for run in runs {
        for rec in &run.trials {
            let _ = write!(out, "{},{}", run.law.name(), rec.index);
            for v in rec.e_theta.iter().chain(rec.e_v.iter()) {
                let _ = write!(out, ",{v:.9e}");
            }
            let _ = writeln!(
                out,
                ",{:.9e},{:.9e},{:.3}",
                rec.du_norm,
                rec.peak_torque,
                rec.update_time.as_secs_f64() * 1e3
            );
        }
    }
    out
}

/// Write `contents` to `path`, creating parent directories.
pub fn write_file(path: &Path, contents: &str) -> std::io::Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::write(path, contents)
}
