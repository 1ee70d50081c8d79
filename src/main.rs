//! The `qilc` command line.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use qilc::studies::{ConstrainedLaw, ConstrainedPreset, ConvergencePreset};

#[derive(Parser)]
#[command(
    name = "qilc",
    version,
    about = "Estimation-based quadratic ILC for robot manipulators"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the built-in studies on the paper's presets and write CSV results.
    Reproduce {
        /// Output directory.
        #[arg(long, default_value = "results")]
        out: PathBuf,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Reproduce { out } => reproduce(&out),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("qilc: {e}");
            ExitCode::FAILURE
        }
    }
}

fn reproduce(out: &std::path::Path) -> Result<(), Box<dyn std::error::Error>> {
    let preset = ConvergencePreset::default();
    let runs = preset.run_both()?;
    let path = out.join("convergence").join("trials.csv");
    qilc::report::write_file(&path, &qilc::report::trials_csv(&runs))?;
    println!("convergence study (paper simulation 2): Σ_j ‖e_θ,j‖₂ in rad");
    println!("{:>5} {:>12} {:>12}", "trial", "original", "improved");
    for k in 0..=preset.trials {
        println!(
            "{:>5} {:>12.5} {:>12.5}",
            k,
            runs[0].trials[k].e_theta_sum(),
            runs[1].trials[k].e_theta_sum()
        );
    }
    let (o, i) = (&runs[0].trials, &runs[1].trials);
    let last = preset.trials;
    println!(
        "improved at trial {last}: {:.2}% of trial 0, {:.3}× the original law's",
        100.0 * i[last].e_theta_sum() / i[0].e_theta_sum(),
        i[last].e_theta_sum() / o[last].e_theta_sum()
    );
    println!("wrote {}", path.display());
    constrained(out)?;
    Ok(())
}

/// The constrained study: unconstrained vs clipped vs QP under actuator and rate limits.
/// Writes `DIR/constrained/{trials,torques}.csv`, prints a table, returns a `report.md` section.
fn constrained(out: &std::path::Path) -> Result<String, Box<dyn std::error::Error>> {
    let study = ConstrainedPreset::default().run_all()?;
    let dir = out.join("constrained");
    qilc::report::write_file(&dir.join("trials.csv"), &study.trials_csv())?;
    qilc::report::write_file(&dir.join("torques.csv"), &study.torques_csv())?;
    let p = &study.preset;
    println!(
        "\nconstrained study: |τ| ≤ {:?} N·m (the plant saturates there), feed-forward rate ≤ {:?} N·m/s",
        p.torque_limit, p.rate_limit
    );
    print!("{}", study.table());
    let (qp, clipped) = (
        study.get(ConstrainedLaw::Qp).ok_or("no qp run")?,
        study.get(ConstrainedLaw::Clipped).ok_or("no clipped run")?,
    );
    println!(
        "qp vs clipped: final Σ‖e_θ‖ {:.4} vs {:.4} rad ({:+.1}%); qp's worst excess over the limits in trials 1..: {:.2e} N·m",
        qp.final_error(),
        clipped.final_error(),
        100.0 * (qp.final_error() / clipped.final_error() - 1.0),
        qp.worst_violation()
    );
    println!("wrote {}", dir.display());
    Ok(study.markdown())
}
