//! SVG figures of the studies (plotters' SVG backend: no system fonts or libraries needed).

use std::path::Path;

use plotters::prelude::*;

use crate::error::{Error, Result};
use crate::scenario::ScenarioResult;

/// A named series of `(x, y)` points, optionally with a shaded band `(x, low, high)` around it.
pub struct Series<'a> {
    /// Legend label.
    pub label: &'a str,
    /// Points.
    pub points: Vec<(f64, f64)>,
    /// A band drawn in the series' colour, translucent (e.g. 10–90 % percentiles).
    pub band: Vec<(f64, f64, f64)>,
}

/// One panel of a figure.
pub struct Panel<'a> {
    /// Panel title.
    pub title: String,
    /// X-axis label with unit.
    pub x_label: &'a str,
    /// Y-axis label with unit.
    pub y_label: &'a str,
    /// Logarithmic y axis.
    pub log_y: bool,
    /// The lines.
    pub series: Vec<Series<'a>>,
    /// Dashed horizontal lines (limits), with labels.
    pub hlines: Vec<(&'a str, f64)>,
}

fn io(path: &Path) -> impl Fn(String) -> Error + '_ {
    move |reason| Error::Io {
        path: path.display().to_string(),
        reason,
    }
}

fn bounds(panel: &Panel<'_>) -> (f64, f64, f64, f64) {
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for s in &panel.series {
        let band = s.band.iter().flat_map(|&(x, lo, hi)| [(x, lo), (x, hi)]);
        for (x, y) in s.points.iter().copied().chain(band) {
            if !x.is_finite() || !y.is_finite() || (panel.log_y && y <= 0.0) {
                continue;
            }
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    for &(_, y) in &panel.hlines {
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if !x0.is_finite() {
        return (0.0, 1.0, 0.1, 1.0);
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    if panel.log_y {
        (x0, x1, y0 / 1.5, y1 * 1.5)
    } else {
        let pad = 0.05 * (y1 - y0).max(1e-9);
        (x0, x1, y0 - pad, y1 + pad)
    }
}

/// Draw panels side by side (`columns` per row) into an SVG file.
pub fn draw(path: &Path, title: &str, panels: &[Panel<'_>], columns: usize) -> Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| io(path)(e.to_string()))?;
    }
    let columns = columns.max(1).min(panels.len().max(1));
    let rows = panels.len().div_ceil(columns).max(1);
    let size = (460 * columns as u32, 340 * rows as u32 + 40);
    let root = SVGBackend::new(path, size).into_drawing_area();
    let err = |e: String| io(path)(e);
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let root = root
        .titled(title, ("sans-serif", 20))
        .map_err(|e| err(e.to_string()))?;
    let areas = root.split_evenly((rows, columns));
    // One colour per label across every panel of the figure.
    let mut labels: Vec<&str> = Vec::new();
    for s in panels.iter().flat_map(|p| &p.series) {
        if !labels.contains(&s.label) {
            labels.push(s.label);
        }
    }
    let colour_of = |label: &str| labels.iter().position(|l| *l == label).unwrap_or(0);
    for (panel, area) in panels.iter().zip(areas.iter()) {
        let (x0, x1, y0, y1) = bounds(panel);
        let mut builder = ChartBuilder::on(area);
        builder
            .caption(&panel.title, ("sans-serif", 15))
            .margin(8)
            .x_label_area_size(36)
            .y_label_area_size(64);
        macro_rules! finish {
            ($chart:expr) => {{
                let mut chart = $chart;
                chart
                    .configure_mesh()
                    .x_desc(panel.x_label)
                    .y_desc(panel.y_label)
                    .draw()
                    .map_err(|e| err(e.to_string()))?;
                for s in &panel.series {
                    let color = Palette99::pick(colour_of(s.label)).to_rgba();
                    if !s.band.is_empty() {
                        let ok = |v: f64| v.is_finite() && (!panel.log_y || v > 0.0);
                        let poly: Vec<(f64, f64)> = s
                            .band
                            .iter()
                            .filter(|b| ok(b.2))
                            .map(|b| (b.0, b.2))
                            .chain(s.band.iter().rev().filter(|b| ok(b.1)).map(|b| (b.0, b.1)))
                            .collect();
                        chart
                            .draw_series(std::iter::once(Polygon::new(
                                poly,
                                color.mix(0.2).filled(),
                            )))
                            .map_err(|e| err(e.to_string()))?;
                    }
                    let pts: Vec<(f64, f64)> = s
                        .points
                        .iter()
                        .copied()
                        .filter(|&(_, y)| y.is_finite() && (!panel.log_y || y > 0.0))
                        .collect();
                    if pts.len() < 30 {
                        // Few points (trials, benchmark sizes): mark them, so a single point shows.
                        chart
                            .draw_series(pts.iter().map(|&p| Circle::new(p, 3, color.filled())))
                            .map_err(|e| err(e.to_string()))?;
                    }
                    chart
                        .draw_series(LineSeries::new(pts, color.stroke_width(2)))
                        .map_err(|e| err(e.to_string()))?
                        .label(s.label)
                        .legend(move |(x, y)| {
                            PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
                        });
                }
                for &(label, y) in &panel.hlines {
                    let style = BLACK.mix(0.6).stroke_width(1);
                    chart
                        .draw_series(DashedLineSeries::new(vec![(x0, y), (x1, y)], 6, 4, style))
                        .map_err(|e| err(e.to_string()))?
                        .label(label)
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], style));
                }
                chart
                    .configure_series_labels()
                    .background_style(WHITE.mix(0.85))
                    .border_style(BLACK)
                    .position(SeriesLabelPosition::UpperRight)
                    .draw()
                    .map_err(|e| err(e.to_string()))?;
            }};
        }
        if panel.log_y {
            finish!(
                builder
                    .build_cartesian_2d(x0..x1, (y0..y1).log_scale())
                    .map_err(|e| err(e.to_string()))?
            );
        } else {
            finish!(
                builder
                    .build_cartesian_2d(x0..x1, y0..y1)
                    .map_err(|e| err(e.to_string()))?
            );
        }
    }
    root.present().map_err(|e| err(e.to_string()))
}

fn columns(nq: usize) -> usize {
    nq.clamp(1, 4)
}

/// Error norm per joint vs trial (log scale), one line per run of `members`: `‖e_θ,j‖₂`
/// panels per joint, titled with the joint's name.
pub fn error_norms(
    path: &Path,
    title: &str,
    result: &ScenarioResult,
    members: &[usize],
) -> Result<()> {
    let nq = result.joint_names.len();
    let panels: Vec<Panel<'_>> = (0..nq)
        .map(|j| Panel {
            title: format!("{}: ‖e_θ‖₂ over the trial", result.joint_names[j]),
            x_label: "trial",
            y_label: "‖e_θ‖₂ (rad)",
            log_y: true,
            series: members
                .iter()
                .map(|&i| {
                    let run = &result.runs[i];
                    Series {
                        label: &run.name,
                        points: run
                            .trials
                            .iter()
                            .map(|t| (t.index as f64, t.e_theta[j]))
                            .collect(),
                        band: vec![],
                    }
                })
                .collect(),
            hlines: vec![],
        })
        .collect();
    draw(path, title, &panels, columns(nq))
}

/// Last trial: joint angles vs the reference (one panel per joint) and the angle error over
/// time (one panel per joint), degrees.
pub fn tracking(path: &Path, title: &str, result: &ScenarioResult) -> Result<()> {
    let nq = result.joint_names.len();
    let dt = result.dt;
    let last = result.runs.first().map_or(0, |r| r.trials.len() - 1);
    let mut panels: Vec<Panel<'_>> = Vec::new();
    for j in 0..nq {
        let mut series = vec![Series {
            label: "reference q_d",
            points: result
                .reference
                .iter()
                .enumerate()
                .map(|(t, q)| (t as f64 * dt, q[j].to_degrees()))
                .collect(),
            band: vec![],
        }];
        for run in &result.runs {
            series.push(Series {
                label: &run.name,
                points: std::iter::once((0.0, result.reference[0][j].to_degrees()))
                    .chain(
                        run.last_states
                            .iter()
                            .enumerate()
                            .map(|(t, x)| ((t + 1) as f64 * dt, x[j].to_degrees())),
                    )
                    .collect(),
                band: vec![],
            });
        }
        panels.push(Panel {
            title: format!("{}: angle in trial {last}", result.joint_names[j]),
            x_label: "time (s)",
            y_label: "q (deg)",
            log_y: false,
            series,
            hlines: vec![],
        });
    }
    for j in 0..nq {
        let series = result
            .runs
            .iter()
            .map(|run| Series {
                label: &run.name,
                points: run
                    .last_states
                    .iter()
                    .enumerate()
                    .map(|(t, x)| {
                        (
                            (t + 1) as f64 * dt,
                            (result.reference[t + 1][j] - x[j]).to_degrees(),
                        )
                    })
                    .collect(),
                band: vec![],
            })
            .collect();
        panels.push(Panel {
            title: format!("{}: error e_θ in trial {last}", result.joint_names[j]),
            x_label: "time (s)",
            y_label: "e_θ (deg)",
            log_y: false,
            series,
            hlines: vec![],
        });
    }
    draw(path, title, &panels, columns(nq))
}

/// The parameter estimates θ̂ after each trial, one panel per parameter, against the truth.
pub fn parameters(path: &Path, title: &str, result: &ScenarioResult) -> Result<()> {
    let panels: Vec<Panel<'_>> = result
        .parameter_names
        .iter()
        .enumerate()
        .map(|(k, name)| {
            let series = result
                .runs
                .iter()
                .filter(|r| r.estimator.is_some())
                .map(|r| Series {
                    label: &r.name,
                    points: r
                        .trials
                        .iter()
                        .filter_map(|t| t.theta_hat.as_ref().map(|th| (t.index as f64, th[k])))
                        .collect(),
                    band: vec![],
                })
                .collect();
            Panel {
                title: format!("{name}: estimate after each trial"),
                x_label: "trial",
                y_label: "θ̂",
                log_y: false,
                series,
                hlines: vec![("truth", result.true_parameters[k])],
            }
        })
        .collect();
    draw(path, title, &panels, columns(panels.len()))
}

/// Monte-Carlo error norms: median per trial with the 10–90 % band, one line per run.
pub fn bands(path: &Path, title: &str, bands: &[crate::scenario::Band]) -> Result<()> {
    let series = bands
        .iter()
        .map(|b| Series {
            label: &b.name,
            points: b.trials.iter().map(|t| (t.0 as f64, t.1)).collect(),
            band: b.trials.iter().map(|t| (t.0 as f64, t.2, t.3)).collect(),
        })
        .collect();
    let seeds = bands.first().map_or(0, |b| b.seeds);
    draw(
        path,
        title,
        &[Panel {
            title: format!("median and 10–90 % band over {seeds} noise seeds"),
            x_label: "trial",
            y_label: "Σ_j ‖e_θ,j‖₂ (rad)",
            log_y: true,
            series,
            hlines: vec![],
        }],
        1,
    )
}

/// The estimation study over the first seeded run: the error of each estimate of the angles
/// and velocities against the true state (raw measurement, EKF, UKF; degrees), and the
/// inertia estimates against the truth.
pub fn estimation(path: &Path, study: &crate::studies::EstimationStudy) -> Result<()> {
    let dt = study.preset.dt;
    let truth = study.data.truth.clone().unwrap_or_default();
    let names = ["q1", "q2", "q̇1", "q̇2"];
    let units = ["deg", "deg", "deg/s", "deg/s"];
    let error = |xs: &[nalgebra::SVector<f64, 4>], i: usize| -> Vec<(f64, f64)> {
        xs.iter()
            .zip(&truth)
            .enumerate()
            .map(|(t, (x, tr))| ((t + 1) as f64 * dt, (x[i] - tr[i]).to_degrees()))
            .collect()
    };
    let mut panels = Vec::new();
    for i in 0..4 {
        let mut series = vec![Series {
            label: "measured",
            points: error(&study.data.measured, i),
            band: vec![],
        }];
        for f in &study.filters {
            series.push(Series {
                label: f.filter,
                points: error(&f.states, i),
                band: vec![],
            });
        }
        panels.push(Panel {
            title: format!("{} estimate − true", names[i]),
            x_label: "time (s)",
            y_label: units[i],
            log_y: false,
            series,
            hlines: vec![],
        });
    }
    for j in 0..2 {
        let series = study
            .filters
            .iter()
            .map(|f| Series {
                label: f.filter,
                points: f
                    .theta
                    .iter()
                    .enumerate()
                    .map(|(t, th)| ((t + 1) as f64 * dt, th[j]))
                    .collect(),
                band: vec![],
            })
            .collect();
        panels.push(Panel {
            title: format!(
                "inertia I{} estimate (true {:.4})",
                j + 1,
                study.preset.truth.inertia[j]
            ),
            x_label: "time (s)",
            y_label: "I (kg·m²)",
            log_y: false,
            series,
            hlines: vec![("true", study.preset.truth.inertia[j])],
        });
    }
    draw(
        path,
        "estimation: EKF vs UKF against the true states and inertias",
        &panels,
        2,
    )
}

/// The last trial's applied torque per run against the actuator limit, one panel per joint.
pub fn torques(path: &Path, title: &str, result: &ScenarioResult) -> Result<()> {
    let nq = result.joint_names.len();
    let max = result
        .torque_limit
        .clone()
        .unwrap_or_else(|| vec![f64::INFINITY; nq]);
    let panels: Vec<Panel<'_>> = (0..nq)
        .map(|j| Panel {
            title: format!("{}: applied torque, last trial", result.joint_names[j]),
            x_label: "time (s)",
            y_label: "τ (N·m)",
            log_y: false,
            series: result
                .runs
                .iter()
                .map(|run| Series {
                    label: &run.name,
                    points: run
                        .last_torques
                        .iter()
                        .enumerate()
                        .map(|(t, tau)| (t as f64 * result.dt, tau[j]))
                        .collect(),
                    band: vec![],
                })
                .collect(),
            hlines: if max[j].is_finite() {
                vec![("limit", max[j]), ("−limit", -max[j])]
            } else {
                vec![]
            },
        })
        .collect();
    draw(path, title, &panels, columns(nq))
}

/// The `[task]` frame's error per trial (log scale), one line per run: the largest and the RMS
/// position error (mm, with the 1 mm line) and the largest orientation error (degrees).
pub fn tool_errors(path: &Path, title: &str, result: &ScenarioResult) -> Result<()> {
    type Pick = fn(&crate::task::ToolError) -> f64;
    let panel = |title: &str, y_label: &'static str, pick: Pick, hlines| Panel {
        title: title.to_string(),
        x_label: "trial",
        y_label,
        log_y: true,
        series: result
            .runs
            .iter()
            .map(|run| Series {
                label: &run.name,
                points: run
                    .trials
                    .iter()
                    .filter_map(|t| t.tool.as_ref().map(|e| (t.index as f64, pick(e))))
                    .collect(),
                band: vec![],
            })
            .collect(),
        hlines,
    };
    let panels = [
        panel(
            "largest position error",
            "max ‖p − p_d‖ (mm)",
            |e| e.pos_max_mm,
            vec![("1 mm", 1.0)],
        ),
        panel(
            "RMS position error",
            "RMS ‖p − p_d‖ (mm)",
            |e| e.pos_rms_mm,
            vec![],
        ),
        panel(
            "largest orientation error",
            "max ‖log(R_d Rᵀ)‖ (deg)",
            |e| e.rot_max_deg,
            vec![],
        ),
    ];
    draw(path, title, &panels, 3)
}

/// The eigenvalues of each analysed run's input map `I − L V` in the complex plane against
/// the unit circle (inside it: that direction of the input converges), one panel per run (and
/// per `R` of an R-switching run): the true model's eigenvalues and, with a box, its worst
/// point's. On the matrix-free path only the dominant eigenvalue is known, and drawn.
pub fn spectrum(
    path: &Path,
    title: &str,
    analysis: &crate::scenario::analyze::ScenarioAnalysis,
) -> Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| io(path)(e.to_string()))?;
    }
    let err = |e: String| io(path)(e);
    let n = analysis.runs.len().max(1);
    let columns = n.min(4);
    let rows = n.div_ceil(columns);
    let size = (420 * columns as u32, 360 * rows as u32 + 40);
    let root = SVGBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let root = root
        .titled(title, ("sans-serif", 20))
        .map_err(|e| err(e.to_string()))?;
    let areas = root.split_evenly((rows, columns));
    let circle: Vec<(f64, f64)> = (0..=200)
        .map(|i| {
            let a = i as f64 * std::f64::consts::TAU / 200.0;
            (a.cos(), a.sin())
        })
        .collect();
    for (run, area) in analysis.runs.iter().zip(areas.iter()) {
        let models: Vec<(&str, &[crate::analysis::Complex<f64>], RGBAColor)> =
            std::iter::once(("true model", &run.truth.eigenvalues[..], BLUE.to_rgba()))
                .chain(
                    run.worst
                        .iter()
                        .map(|w| ("box worst", &w.eigenvalues[..], RED.mix(0.8))),
                )
                .collect();
        let reach = models
            .iter()
            .flat_map(|m| m.1.iter())
            .map(|z| z.norm())
            .filter(|v| v.is_finite())
            .fold(1.0f64, f64::max)
            * 1.1;
        // The plot area is about 1.3 times wider than high: keep the circle round.
        let (xr, yr) = (reach * 1.3, reach);
        let caption = format!(
            "{} (R {}): ρ = {:.4}, {}",
            run.run,
            run.r_label(),
            run.truth.analysis.spectral_radius,
            run.verdict()
        );
        let mut chart = ChartBuilder::on(area)
            .caption(caption, ("sans-serif", 14))
            .margin(8)
            .x_label_area_size(32)
            .y_label_area_size(48)
            .build_cartesian_2d(-xr..xr, -yr..yr)
            .map_err(|e| err(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc("Re λ(I − L V)")
            .y_desc("Im λ")
            .draw()
            .map_err(|e| err(e.to_string()))?;
        let style = BLACK.mix(0.6).stroke_width(1);
        chart
            .draw_series(DashedLineSeries::new(circle.clone(), 6, 4, style))
            .map_err(|e| err(e.to_string()))?
            .label("unit circle")
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], style));
        for (label, values, color) in models {
            let size = if values.len() == 1 { 5 } else { 2 };
            chart
                .draw_series(
                    values
                        .iter()
                        .filter(|z| z.re.is_finite() && z.im.is_finite())
                        .map(|z| Circle::new((z.re, z.im), size, color.filled())),
                )
                .map_err(|e| err(e.to_string()))?
                .label(label)
                .legend(move |(x, y)| Circle::new((x + 9, y), 4, color.filled()));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(|e| err(e.to_string()))?;
    }
    root.present().map_err(|e| err(e.to_string()))
}
