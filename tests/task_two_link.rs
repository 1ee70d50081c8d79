//! Task space on the planar 2-link arm (l1 = l2 = 1 m), against hand computations from its
//! closed-form kinematics: the tool at the end of link 2 is at
//! `x = cos q1 + cos(q1 + q2)`, `z = sin q1 + sin(q1 + q2)` (`y = 0`) in `world`, turned by
//! `q1 + q2` about `−y`; its Jacobian has the columns `[−s1 − s12, c1 + c12]`, `[−s12, c12]`
//! in `(x, z)`. Checked: the tool's error columns of a scenario's `trials.csv` (mm, degrees)
//! against that formula evaluated on the run's own states, and a Cartesian reference whose
//! joint path puts the tool on the waypoints at their times with the path's velocity between
//! them, and the refusal of a waypoint beyond the arm's 2 m reach with its residual.

use qilc::Error;
use qilc::error::{CartesianAt, CartesianProblem};
use qilc::scenario::Scenario;

/// The shipped 2-link URDF with a `tool` frame lumped into link 2 at its end (1 m out).
fn urdf() -> String {
    include_str!("../robots/two_link.urdf").replace(
        "</robot>",
        r#"<link name="tool"/><joint name="tool_joint" type="fixed"><parent link="link2"/>
           <child link="tool"/><origin xyz="1 0 0" rpy="0 0 0"/></joint></robot>"#,
    )
}

/// The tool's `(x, z)` by the closed form.
fn tool_xz(q: [f64; 2]) -> [f64; 2] {
    let (a, b) = (q[0], q[0] + q[1]);
    [a.cos() + b.cos(), a.sin() + b.sin()]
}

/// `J_v` in `(x, z)` times `q̇`, by the closed form.
fn tool_velocity(q: [f64; 2], qd: [f64; 2]) -> [f64; 2] {
    let (a, b) = (q[0], q[0] + q[1]);
    [
        -(a.sin() + b.sin()) * qd[0] - b.sin() * qd[1],
        (a.cos() + b.cos()) * qd[0] + b.cos() * qd[1],
    ]
}

/// A scenario directory with the URDF beside the TOML; the loaded scenario.
fn scenario(tag: &str, body: &str) -> (std::path::PathBuf, Result<Scenario, Error>) {
    let dir = std::env::temp_dir().join(format!("qilc-task-2link-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("arm.urdf"), urdf()).unwrap();
    let text = format!(
        r#"name = "two-link-task"
description = "planar arm, tool at the end of link 2"

[robot]
urdf = "arm.urdf"
root = "world"
tip = "link2"
parameters = "link_masses"
masses = [1.0, 1.0]

[nominal]
masses = [1.3, 0.8]

[servo]
kp = [50.0, 50.0]
kd = [10.0, 10.0]

{body}

[[run]]
name = "improved"
law = "improved"
q = [1000.0, 1000.0]
w = [200.0, 200.0]
r = [1.0, 1.0]
"#
    );
    std::fs::write(dir.join("s.toml"), text).unwrap();
    let s = Scenario::from_file(&dir.join("s.toml"));
    (dir, s)
}

#[test]
fn the_tools_error_in_mm_matches_the_hand_computation() {
    let (dir, s) = scenario(
        "score",
        r#"[grid]
dt = 0.01
samples = 200

[reference]
kind = "cosine_swing"
amplitude = [0.5, 0.4]

[learning]
trials = 2
first_input = "gravity_compensation"

[task]
frame = "tool""#,
    );
    let s = s.unwrap();
    let reference = s.reference_for::<2>().unwrap();
    let result = s.run(|_, _| {}).unwrap();
    let run = &result.runs[0];
    // The last trial's states against the reference, through the closed form.
    let (mut sq, mut pmax, mut rmax) = (0.0, 0.0f64, 0.0f64);
    for (t, x) in run.last_states.iter().enumerate() {
        let qd = reference.q(t + 1);
        let (got, want) = (tool_xz([x[0], x[1]]), tool_xz([qd[0], qd[1]]));
        let dp = (got[0] - want[0]).hypot(got[1] - want[1]);
        let dr = ((x[0] + x[1]) - (qd[0] + qd[1])).abs();
        sq += dp * dp;
        pmax = pmax.max(dp);
        rmax = rmax.max(dr);
    }
    let n = run.last_states.len() as f64;
    let hand = [(sq / n).sqrt() * 1e3, pmax * 1e3, rmax.to_degrees()];
    // The same numbers as trials.csv writes them (the last row, the last three columns).
    let csv = qilc::report::trials_csv(&result);
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let last: Vec<&str> = csv.lines().last().unwrap().split(',').collect();
    let column = |name: &str| -> f64 {
        let i = header.iter().position(|h| *h == name).unwrap();
        last[i].parse().unwrap()
    };
    let csv_values = [
        column("tool_pos_rms_mm"),
        column("tool_pos_max_mm"),
        column("tool_rot_max_deg"),
    ];
    println!(
        "trial 0 {:?}; last trial: csv {csv_values:?}, by hand {hand:?}",
        run.trials[0].tool
    );
    for (c, h) in csv_values.iter().zip(&hand) {
        assert!((c - h).abs() < 1e-8 * (1.0 + h.abs()), "{c} vs {h}");
    }
    // Something to measure: the wrong masses leave an error of millimetres at trial 0, and
    // learning lowers it.
    let first = run.trials[0].tool.unwrap();
    assert!(first.pos_max_mm > 1.0, "{first:?}");
    assert!(hand[1] < first.pos_max_mm);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A Cartesian reference of the tool through three points of the arm's plane (the orientation
/// left free: two joints control `x` and `z` only).
fn cartesian(tag: &str, points: &[[f64; 2]]) -> (std::path::PathBuf, Result<Scenario, Error>) {
    let poses: String = points
        .iter()
        .map(|p| {
            format!(
                "[[reference.poses]]\nposition = [{:?}, 0.0, {:?}]\nrpy = [0.0, 0.0, 0.0]\n\n",
                p[0], p[1]
            )
        })
        .collect();
    let durations = vec!["0.6"; points.len() - 1].join(", ");
    scenario(
        tag,
        &format!(
            r#"[grid]
dt = 0.002
samples = 700

[learning]
trials = 1
first_input = "gravity_compensation"

[reference]
kind = "cartesian_waypoints"
frame = "tool"
durations = [{durations}]
home = [0.3, 1.0]
orientation = "free"

{poses}"#
        ),
    )
}

#[test]
fn cartesian_waypoints_put_the_tool_on_them_by_the_closed_form() {
    let start = tool_xz([0.3, 1.0]);
    let points = [start, [1.2, 0.9], [0.5, 1.4]];
    let (dir, s) = cartesian("path", &points);
    let s = s.unwrap();
    let path = s.joint_path_for::<2>().unwrap();
    let r = &path.reference;
    // The waypoints at their times (samples 0, 300, 600) and held after the end.
    let mut worst = 0.0f64;
    for (k, sample) in [(0, 0), (1, 300), (2, 600), (2, 700)] {
        let q = r.q(sample);
        let got = tool_xz([q[0], q[1]]);
        let d = (got[0] - points[k][0]).hypot(got[1] - points[k][1]);
        worst = worst.max(d);
        let v = tool_velocity([q[0], q[1]], [r.qd(sample)[0], r.qd(sample)[1]]);
        assert!(v[0].hypot(v[1]) < 1e-6, "at rest at waypoint {k}: {v:?}");
    }
    println!("waypoints missed by at most {worst:e} m");
    assert!(worst < 1e-10, "{worst:e}");
    // Half way through segment 1 (t = 0.9 s): on the straight line, half way (σ(½) = ½), at
    // the speed σ̇(½)·|Δp| = (15/8)/T·|Δp| of the minimum-jerk profile.
    let q = r.q(450);
    let got = tool_xz([q[0], q[1]]);
    let mid = [
        0.5 * (points[1][0] + points[2][0]),
        0.5 * (points[1][1] + points[2][1]),
    ];
    assert!((got[0] - mid[0]).hypot(got[1] - mid[1]) < 1e-10);
    let v = tool_velocity([q[0], q[1]], [r.qd(450)[0], r.qd(450)[1]]);
    let k = 15.0 / 8.0 / 0.6;
    let want = [
        k * (points[2][0] - points[1][0]),
        k * (points[2][1] - points[1][1]),
    ];
    let dv = (v[0] - want[0]).hypot(v[1] - want[1]);
    println!("mid-segment velocity {v:?} vs {want:?}: {dv:e} m/s");
    // Fourth-order differences at dt = 2 ms inside a segment: O(dt⁴) ≈ 1e-9 m/s.
    assert!(dv < 1e-6, "{dv:e}");
    assert_eq!(path.mask, qilc::model::serial::TaskMask::position());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_waypoint_beyond_the_reach_is_refused_with_its_distance() {
    // 2.5 m from the shoulder, on the x axis: the arm stretched out reaches 2 m, so no joint
    // position comes closer than 0.5 m. The search ends short of the stretched arm (where
    // the gradient of the distance vanishes with the elbow angle q2: the residual there is
    // 0.5 m + 2(1 − cos(q2/2)) m), at 502.1 mm.
    let (dir, s) = cartesian("far", &[tool_xz([0.3, 1.0]), [1.2, 0.9], [2.5, 0.0]]);
    let err = match s {
        Ok(s) => s.joint_path_for::<2>().unwrap_err(),
        Err(e) => e,
    };
    println!("{err}");
    match &err {
        Error::CartesianReference {
            at: CartesianAt::Waypoint { index, time },
            problem: CartesianProblem::Unreachable { residual_mm, .. },
        } => {
            assert_eq!(*index, 2);
            assert!((time - 1.2).abs() < 1e-12, "{time}");
            assert!((500.0..510.0).contains(residual_mm), "{residual_mm}");
        }
        other => panic!("{other:?}"),
    }
    assert!(err.to_string().contains("poses[2]"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
