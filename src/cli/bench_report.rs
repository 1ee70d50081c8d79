//! `qilc bench-report`: criterion's measurements as the benchmark table (printed, or spliced
//! into a README) and the scaling figure.

use std::path::Path;

use qilc::hardware::write_atomically;

use super::{Res, read};

/// Read criterion's output under `criterion`, write the scaling figure of the `update` group
/// to `figure`, and print the table or splice it into `readme`.
pub(super) fn bench_report(criterion: &Path, figure: &Path, readme: Option<&Path>) -> Res<()> {
    use qilc::bench_report as br;
    let m = br::read(criterion)?;
    if m.is_empty() {
        return Err(format!(
            "no measurements under {} (run `cargo bench` first)",
            criterion.display()
        )
        .into());
    }
    let table = br::markdown(&m);
    if m.iter().any(|x| x.group == "update") {
        br::scaling_figure(&m, "update", figure)?;
    }
    match readme {
        Some(path) => {
            let text = br::splice(&read(path)?, &table)?;
            write_atomically(path, &text)?;
            println!("updated {}", path.display());
        }
        None => print!("{table}"),
    }
    Ok(())
}
