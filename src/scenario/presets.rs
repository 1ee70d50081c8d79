//! The built-in scenarios behind `qilc reproduce` and `qilc scenario NAME`: the paper's
//! simulations 2–4 on the 2-link arm (docs/design.md#the-papers-simulations), the constrained study, and robot-scale
//! studies on the Franka Panda and the UR5 from their URDFs.

use std::f64::consts::PI;

use super::Scenario;
use super::spec::*;
use crate::model::TwoLinkArm;

impl RunSpec {
    /// A Q-ILC run with per-joint weights `q`, `w`, `r` on `nq` joints, Riccati, no estimator.
    pub fn new(name: &str, group: &str, law: Law, nq: usize, q: f64, w: f64, r: f64) -> Self {
        Self {
            name: name.into(),
            group: group.into(),
            law: law.into(),
            q: vec![q; nq],
            w: vec![w; nq],
            r: vec![r; nq],
            schedule: ScheduleSpec::Constant,
            solver: SolverSpec::Riccati,
            clip_feedforward: None,
            constraints: None,
            estimator: None,
            delay: DelayModel::Modelled,
            pd_type: None,
            gradient: None,
            inversion: None,
            q_filter: None,
            windows: Vec::new(),
            task_weights: None,
            signal: SignalSpec::Torque,
            reference_limits: None,
            supervisor: None,
        }
    }
}

impl Scenario {
    /// Names of the built-in presets.
    pub fn preset_names() -> &'static [&'static str] {
        &[
            "convergence",
            "weights",
            "constrained",
            "robustness",
            "robustness-mc",
            "panda-payload",
            "ur5-swing",
            "panda-pick-place",
            "laws",
            "laws-ur5",
        ]
    }

    /// Built-in presets that `qilc reproduce` does not run (`qilc scenario NAME` prints them,
    /// `qilc run` takes the file): real arm dynamics (motor terms, actuator delay).
    pub fn extra_preset_names() -> &'static [&'static str] {
        &["panda-motor", "panda-delay"]
    }

    /// A built-in preset by name (of [`preset_names`](Self::preset_names) or
    /// [`extra_preset_names`](Self::extra_preset_names)).
    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "panda-motor" => Some(super::real_arm::panda_motor()),
            "panda-delay" => Some(super::real_arm::panda_delay()),
            "laws-ur5" => Some(laws_ur5()),
            "convergence" => Some(convergence()),
            "weights" => Some(weights()),
            "constrained" => Some(constrained()),
            "robustness" => Some(robustness()),
            "robustness-mc" => Some(robustness_mc()),
            "panda-payload" => Some(panda_payload()),
            "ur5-swing" => Some(ur5_swing()),
            "panda-pick-place" => Some(panda_pick_place()),
            "laws" => Some(laws()),
            _ => None,
        }
    }
}

fn paper_robot(a: TwoLinkArm) -> RobotSpec {
    RobotSpec {
        m: Some(a.m),
        l1: Some(a.l1),
        lc: Some(a.lc),
        inertia: Some(a.inertia),
        g: Some(a.g),
        ..RobotSpec::default()
    }
}

/// The shared setting of the paper's simulations 2–4 (docs/design.md#the-papers-simulations): the arm, `dt = 0.01 s`,
/// `N = 200`, the cosine swing `a = [1.0, 0.8]` rad, PD `Kp = 50`, `Kd = 10`, gravity
/// compensation first, nominal inertias `[0.1, 1.0]`, 15 trials.
fn paper_setting(name: &str, description: &str, runs: Vec<RunSpec>) -> Scenario {
    Scenario {
        name: name.into(),
        description: description.into(),
        robot: paper_robot(TwoLinkArm::paper()),
        nominal: NominalSpec {
            inertia: Some([0.1, 1.0]),
            ..NominalSpec::default()
        },
        grid: GridSpec {
            dt: 0.01,
            samples: 200,
        },
        reference: ReferenceSpec::CosineSwing {
            amplitude: vec![1.0, 0.8],
            home: None,
        },
        servo: ServoSpec {
            kp: vec![50.0; 2],
            kd: vec![10.0; 2],
            torque_limit: None,
            torque_rate_limit: None,
            delay_samples: 0,
        },
        plant: PlantSpec::default(),
        monte_carlo: None,
        learning: LearningSpec {
            trials: 15,
            first_input: FirstInputSpec::GravityCompensation,
            linearize_along: LinearizeAlong::Measured,
            keep_diverged: false,
        },
        runs,
        analysis: None,
        task: None,
        base_dir: None,
        measurement: None,
        robot_cache: Default::default(),
    }
}

/// Paper simulation 2: original vs improved Q-ILC without noise (`Q = 1000`, `W = 200`,
/// `R = 1`).
fn convergence() -> Scenario {
    paper_setting(
        "convergence",
        "Paper simulation 2: original vs improved Q-ILC, no noise, nominal inertias [0.1, 1.0]",
        vec![
            RunSpec::new("original", "", Law::Original, 2, 1000.0, 200.0, 1.0),
            RunSpec::new("improved", "", Law::Improved, 2, 1000.0, 200.0, 1.0),
        ],
    )
}

/// Paper simulation 3, the weight studies, with the paper's weights scaled to our `G`: the
/// paper's `Q = I, W = 0.2 I` become `Q = 100, W = 20` (the ratios to `R` are what matter; at
/// this scale `R = 1` learns slowly, as the paper's case 1 does). Groups: R switching (`R = 1`
/// constant vs the paper's rule `R := 0.01` once Σ‖e_θ‖ < 1 rad), `R ∈ {0.1, 0.5, 1}`, and
/// `Q ∈ {10, 50, 100}` (the paper's `{0.1, 0.5, 1}`) with R switching; and robustness: the
/// ten times heavier `Q = 1000, W = 200` with `R = 1`, `R = 0.1`, and R switching, where the
/// 12×-wrong model makes light R unstable (diverging runs end with their records).
fn weights() -> Scenario {
    let switch = ScheduleSpec::SwitchR {
        threshold: 1.0,
        r_after: 0.01,
    };
    let improved = |name: &str, group: &str, q: f64, r: f64, schedule| RunSpec {
        schedule,
        ..RunSpec::new(name, group, Law::Improved, 2, q, 20.0, r)
    };
    let heavy = |name: &str, r: f64, schedule| RunSpec {
        w: vec![200.0; 2],
        ..improved(name, "robust", 1000.0, r, schedule)
    };
    let mut s = paper_setting(
        "weights",
        "Paper simulation 3: R switching, the influence of R, the influence of Q (improved Q-ILC)",
        vec![
            improved(
                "r1-constant",
                "switching",
                100.0,
                1.0,
                ScheduleSpec::Constant,
            ),
            improved("r1-switched", "switching", 100.0, 1.0, switch),
            improved("r0.1", "r", 100.0, 0.1, ScheduleSpec::Constant),
            improved("r0.5", "r", 100.0, 0.5, ScheduleSpec::Constant),
            improved("r1", "r", 100.0, 1.0, ScheduleSpec::Constant),
            improved("q10", "q", 10.0, 1.0, switch),
            improved("q50", "q", 50.0, 1.0, switch),
            improved("q100", "q", 100.0, 1.0, switch),
            heavy("q1000-r1", 1.0, ScheduleSpec::Constant),
            heavy("q1000-r0.1", 0.1, ScheduleSpec::Constant),
            heavy("q1000-r1-switched", 1.0, switch),
        ],
    );
    s.learning.keep_diverged = true;
    s
}

/// The constrained study (docs/design.md#learning-laws-and-solvers): the convergence motion on motors that saturate at
/// `|τ| ≤ [33, 9.5] N·m` (the motion needs ≈ [36.1, 10.3]) with drives that accept a
/// feed-forward rate of 100 N·m/s (the motion needs ≈ 75), learned by the unconstrained law,
/// the same law with its next feed-forward clipped to the torque box, and the QP with the
/// applied-torque box 0.05 N·m inside the motors' limit and the rate limit. Limits clipping
/// cannot see — the servo's share of the applied torque, and the rate — and a light `R = 0.1`,
/// so the difference is real. Nominal inertias `[0.1, 0.1]` (20 % off): the applied-torque
/// prediction trusts the model, and with `[0.1, 1.0]` the QP's real command exceeds the limit
/// by up to 1 N·m.
fn constrained() -> Scenario {
    let improved = |name: &str| RunSpec::new(name, "", Law::Improved, 2, 1000.0, 200.0, 0.1);
    let mut s = paper_setting(
        "constrained",
        "Torque and rate limits: unconstrained vs clipped feed-forward vs the constrained QP",
        vec![
            improved("unconstrained"),
            RunSpec {
                clip_feedforward: Some(vec![33.0, 9.5]),
                ..improved("clipped")
            },
            RunSpec {
                solver: SolverSpec::Qp,
                constraints: Some(ConstraintSpec {
                    applied_torque: Some(vec![32.95, 9.45]),
                    torque_rate: Some(vec![100.0, 100.0]),
                    tolerance: Some(1e-8),
                    ..ConstraintSpec::default()
                }),
                ..improved("qp")
            },
        ],
    );
    s.nominal.inertia = Some([0.1, 0.1]);
    s.servo.torque_limit = Some(vec![33.0, 9.5]);
    s.servo.torque_rate_limit = Some(vec![100.0, 100.0]);
    s
}

/// Paper simulation 4: measurement noise σ = [1°, 1°, 4°/s, 4°/s] (the servo acts on the noisy
/// measurements) and nominal inertias [0.1, 1.0]; the improved law with R switching
/// (`R := 0.01` below 0.1 rad), fed the UKF's estimates (log-inertias, prior σ 1, state process
/// σ 1e-3, "repeatable" output: smoothed states minus the response to the servo's reaction to
/// sensor noise) and linearized with θ̂ — against the same law fed the raw measurements.
/// Seed 7, 15 trials.
fn robustness() -> Scenario {
    let deg = PI / 180.0;
    let switch = ScheduleSpec::SwitchR {
        threshold: 0.1,
        r_after: 0.01,
    };
    let law = |name: &str| RunSpec {
        schedule: switch,
        ..RunSpec::new(name, "", Law::Improved, 2, 1000.0, 200.0, 1.0)
    };
    let mut s = paper_setting(
        "robustness",
        "Paper simulation 4: improved Q-ILC + UKF vs raw measurements, noise and wrong inertias",
        vec![
            law("raw"),
            RunSpec {
                estimator: Some(EstimatorSpec {
                    filter: FilterSpec::Ukf,
                    output: Output::Repeatable,
                    measurement_std: None,
                    state_process_std: vec![1e-3; 4],
                    parameter_process_std: vec![1e-3; 2],
                    prior_std: vec![1.0, 1.0],
                    bounds: None,
                    check: None,
                }),
                ..law("ukf")
            },
        ],
    );
    s.plant = PlantSpec {
        noise_sigma: Some(vec![deg, deg, 4.0 * deg, 4.0 * deg]),
        seed: 7,
    };
    s
}

/// The robustness study over 20 noise seeds (7..26) in parallel: median and 10–90 % band of
/// the error norm per trial, UKF-fed vs raw.
fn robustness_mc() -> Scenario {
    let mut s = robustness();
    s.name = "robustness-mc".into();
    s.description = "Paper simulation 4 over 20 noise seeds: median and 10–90 % band".into();
    s.monte_carlo = Some(MonteCarloSpec { seeds: 20 });
    s
}

/// The Panda's home pose (rad).
pub const PANDA_HOME: [f64; 7] = [
    0.0,
    -PI / 4.0,
    0.0,
    -3.0 * PI / 4.0,
    0.0,
    PI / 2.0,
    PI / 4.0,
];

/// A Franka Panda at 1 kHz doing a 4 s pick-and-place-like motion (minimum-jerk segments home →
/// pick → place → home, stopping at each), carrying a 1.5 kg payload whose centre of mass is
/// 5 cm off the flange, while the model believes 0.3 kg at the flange; PD gains of the Panda
/// example; sensors with σ = 0.01° and 0.1°/s. Runs: improved Q-ILC on the raw measurements
/// (`raw`); fed by the UKF estimating the payload (θ = [m, m c], log mass; `ukf`); the same
/// with the QP keeping the applied torque inside the URDF's effort limits, the predicted
/// states inside its position and velocity limits, and the feed-forward rate below
/// 1000 N·m/s (libfranka's documented torque-rate limit; `ukf-qp`).
fn panda_payload() -> Scenario {
    let deg = PI / 180.0;
    let home = PANDA_HOME.to_vec();
    // Poses where the vendor-like gains keep the sampled loop well inside its stability bound
    // (dt·λ_max(M⁻¹Kd) ≤ 1.2 along the path; a wrist closer to its singular pose needs lower
    // wrist gains).
    let pick = vec![0.4, -0.5, 0.0, -2.4, 0.0, 1.9, 1.2];
    let place = vec![-0.4, -0.5, 0.0, -2.4, 0.0, 1.9, 0.3];
    let law = |name: &str| RunSpec::new(name, "", Law::Improved, 7, 1e6, 1e3, 1.0);
    let ukf = EstimatorSpec {
        filter: FilterSpec::Ukf,
        output: Output::Smoothed,
        measurement_std: None,
        state_process_std: vec![1e-5; 14],
        parameter_process_std: vec![1e-5; 4],
        prior_std: vec![1.0, 0.1, 0.1, 0.1],
        bounds: None,
        check: None,
    };
    Scenario {
        name: "panda-payload".into(),
        description: "Franka Panda, 1 kHz pick-and-place with a 1.5 kg payload believed 0.3 kg: raw vs UKF-fed vs UKF + QP with the URDF's limits".into(),
        robot: RobotSpec {
            robot: Some("panda".into()),
            parameters: Some(ParameterKind::Payload.into()),
            payload: Some(PayloadSpec {
                mass: 1.5,
                com: [0.05, 0.0, 0.0],
                inertia: None,
            }),
            ..RobotSpec::default()
        },
        nominal: NominalSpec {
            payload: Some(PayloadSpec {
                mass: 0.3,
                com: [0.0, 0.0, 0.0],
                inertia: None,
            }),
            ..NominalSpec::default()
        },
        grid: GridSpec {
            dt: 0.001,
            samples: 4000,
        },
        reference: ReferenceSpec::Waypoints {
            points: vec![home.clone(), pick, place, home],
            durations: vec![1.3, 1.4, 1.3],
        },
        servo: ServoSpec {
            kp: vec![600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0],
            kd: vec![50.0, 50.0, 50.0, 50.0, 30.0, 25.0, 5.0],
            torque_limit: None,
            torque_rate_limit: Some(vec![1000.0; 7]),
            delay_samples: 0,
        },
        plant: PlantSpec {
            noise_sigma: Some(
                [vec![0.01 * deg; 7], vec![0.1 * deg; 7]].concat(),
            ),
            seed: 3,
        },
        monte_carlo: None,
        learning: LearningSpec {
            trials: 15,
            first_input: FirstInputSpec::GravityCompensation,
            linearize_along: LinearizeAlong::Measured,
            keep_diverged: false,
        },
        runs: vec![
            law("raw"),
            RunSpec {
                estimator: Some(ukf.clone()),
                ..law("ukf")
            },
            RunSpec {
                estimator: Some(ukf),
                solver: SolverSpec::Qp,
                constraints: Some(ConstraintSpec {
                    from_urdf: true,
                    torque_rate: Some(vec![1000.0; 7]),
                    ..ConstraintSpec::default()
                }),
                ..law("ukf-qp")
            },
        ],
        analysis: None,
        task: None,
        base_dir: None,
        measurement: None,
        robot_cache: Default::default(),
    }
}

/// A UR5 at 500 Hz swinging its shoulder and elbow under gravity (3 s cosine swing about a
/// raised pose), with a 2 kg tool believed 1 kg: the original vs the improved law, `Q = 1e6`,
/// `W = 3e5` (the improved law only), `R = 0.1`.
fn ur5_swing() -> Scenario {
    let law = |name: &str, l| RunSpec::new(name, "", l, 6, 1e6, 3e5, 0.1);
    Scenario {
        name: "ur5-swing".into(),
        description: "UR5, 500 Hz shoulder-and-elbow swing under gravity, 2 kg tool believed 1 kg: original vs improved Q-ILC".into(),
        robot: RobotSpec {
            robot: Some("ur5".into()),
            parameters: Some(ParameterKind::Payload.into()),
            payload: Some(PayloadSpec {
                mass: 2.0,
                com: [0.0, 0.0, 0.05],
                inertia: None,
            }),
            ..RobotSpec::default()
        },
        nominal: NominalSpec {
            payload: Some(PayloadSpec {
                mass: 1.0,
                com: [0.0, 0.0, 0.05],
                inertia: None,
            }),
            ..NominalSpec::default()
        },
        grid: GridSpec {
            dt: 0.002,
            samples: 1500,
        },
        reference: ReferenceSpec::CosineSwing {
            amplitude: vec![0.0, 0.8, -1.0, 0.0, 0.0, 0.0],
            home: Some(vec![0.0, -PI / 2.0, PI / 2.0, -PI / 2.0, -PI / 2.0, 0.0]),
        },
        servo: ServoSpec {
            kp: vec![3000.0, 3000.0, 1500.0, 300.0, 300.0, 100.0],
            kd: vec![150.0, 150.0, 80.0, 20.0, 20.0, 5.0],
            torque_limit: None,
            torque_rate_limit: None,
            delay_samples: 0,
        },
        plant: PlantSpec::default(),
        monte_carlo: None,
        learning: LearningSpec {
            trials: 10,
            first_input: FirstInputSpec::GravityCompensation,
            linearize_along: LinearizeAlong::Measured,
            keep_diverged: false,
        },
        runs: vec![
            law("original", Law::Original),
            law("improved", Law::Improved),
        ],
        analysis: None,
        task: None,
        base_dir: None,
        measurement: None,
        robot_cache: Default::default(),
    }
}

/// A Franka Panda at 1 kHz moving its tool centre point `panda_hand_tcp` through a Cartesian
/// pick-and-place (docs/design.md#task-space): above the pick → down 15 cm → up → across 40 cm
/// turning the tool 45° about the vertical → down → up, 0.5 s per vertical move and 1 s across,
/// the tool pointing down; the joint reference by inverse kinematics from the home pose. A 1 kg
/// payload 10 cm beyond the flange, believed 0.5 kg; half the PD gains of `panda-payload` (with
/// the arm reaching down to the pick, its full `Kd` breaks the sampled loop's bound at 1 kHz);
/// sensors with σ = 0.01° and 0.1°/s. The tool's error is scored in every trial (`[task]`).
/// Runs: improved Q-ILC with joint weights (`joint`), and the same with the weight on the
/// tool's position error instead, `Jᵀ Q_x J` along each trial, of the same trace (`task`).
/// 10 trials: the tool is within 1 mm after 3 (docs/studies.md).
fn panda_pick_place() -> Scenario {
    let deg = PI / 180.0;
    let down = |x: f64, y: f64, z: f64, yaw: f64| PoseSpec {
        position: [x, y, z],
        rpy: Some([PI, 0.0, yaw]),
        quaternion: None,
    };
    let (high, low) = (0.35, 0.20);
    let (pick, place) = ((0.45, -0.20, 0.0), (0.45, 0.20, PI / 4.0));
    let law = |name: &str| RunSpec::new(name, "", Law::Improved, 7, 1e6, 1e3, 1.0);
    Scenario {
        name: "panda-pick-place".into(),
        description: "Franka Panda, 1 kHz Cartesian pick-and-place of its TCP (1 kg payload believed 0.5 kg): the tool's error in mm, joint vs task-space weights".into(),
        robot: RobotSpec {
            robot: Some("panda".into()),
            parameters: Some(ParameterKind::Payload.into()),
            payload: Some(PayloadSpec {
                mass: 1.0,
                com: [0.0, 0.0, 0.1],
                inertia: None,
            }),
            ..RobotSpec::default()
        },
        nominal: NominalSpec {
            payload: Some(PayloadSpec {
                mass: 0.5,
                com: [0.0, 0.0, 0.1],
                inertia: None,
            }),
            ..NominalSpec::default()
        },
        grid: GridSpec {
            dt: 0.001,
            samples: 3000,
        },
        reference: ReferenceSpec::CartesianWaypoints {
            frame: "panda_hand_tcp".into(),
            poses: vec![
                down(pick.0, pick.1, high, pick.2),
                down(pick.0, pick.1, low, pick.2),
                down(pick.0, pick.1, high, pick.2),
                down(place.0, place.1, high, place.2),
                down(place.0, place.1, low, place.2),
                down(place.0, place.1, high, place.2),
            ],
            durations: vec![0.5, 0.5, 1.0, 0.5, 0.5],
            home: Some(PANDA_HOME.to_vec()),
            orientation: None,
        },
        servo: ServoSpec {
            kp: vec![300.0, 300.0, 300.0, 300.0, 120.0, 80.0, 30.0],
            kd: vec![25.0, 25.0, 25.0, 25.0, 15.0, 12.0, 3.0],
            torque_limit: None,
            torque_rate_limit: None,
            delay_samples: 0,
        },
        plant: PlantSpec {
            noise_sigma: Some([vec![0.01 * deg; 7], vec![0.1 * deg; 7]].concat()),
            seed: 5,
        },
        monte_carlo: None,
        learning: LearningSpec {
            trials: 10,
            first_input: FirstInputSpec::GravityCompensation,
            linearize_along: LinearizeAlong::Measured,
            keep_diverged: false,
        },
        runs: vec![
            law("joint"),
            RunSpec {
                q: vec![0.0; 7],
                task_weights: Some(TaskWeightSpec {
                    // The trace of the joint run's Q along the reference: 7·10⁶ rad⁻² over the
                    // mean ‖J_v‖_F² = 1.10 m² (tests/task_space.rs).
                    position: 6.4e6,
                    orientation: 0.0,
                    velocity: 0.0,
                    angular_velocity: 0.0,
                }),
                ..law("task")
            },
        ],
        analysis: None,
        task: Some(TaskSpec {
            frame: "panda_hand_tcp".into(),
        }),
        base_dir: None,
        measurement: None,
        robot_cache: Default::default(),
    }
}

/// The law families side by side (docs/design.md#law-families): the convergence motion on
/// 100 samples (1 s) with the constrained study's model error (nominal inertias `[0.1, 0.1]`,
/// 20 % off), 15 trials, raw measurements; each family on the torque and, where it can, on
/// the servo's position reference (docs/design.md#learning-the-reference). Gains chosen so
/// that each learns (tests/laws.rs and tests/reference_signal.rs measure the same runs).
fn laws() -> Scenario {
    let base = |name: &str, law: LawKind| RunSpec {
        law,
        q: Vec::new(),
        w: Vec::new(),
        r: Vec::new(),
        ..RunSpec::new(name, "", Law::Improved, 2, 0.0, 0.0, 0.0)
    };
    let pd = |name: &str, kp: f64, kd: f64, lead: usize| RunSpec {
        pd_type: Some(PdTypeSpec {
            kp: vec![kp; 2],
            kd: vec![kd; 2],
            lead,
        }),
        ..base(name, LawKind::PdType)
    };
    let gradient = |name: &str, w: f64, gain: Option<f64>| RunSpec {
        q: vec![1.0; 2],
        w: vec![w; 2],
        gradient: Some(GradientSpec {
            gain,
            line_search: gain.is_none(),
            scale: None,
        }),
        ..base(name, LawKind::Gradient)
    };
    let reference = SignalSpec::Reference;
    let mut s = paper_setting(
        "laws",
        "Law families on the 2-link arm: Q-ILC, PD-type (with a Q-filter), gradient, inversion; torque and reference signals",
        vec![
            RunSpec::new("improved", "", Law::Improved, 2, 1000.0, 200.0, 1.0),
            pd("pd_type", 10.0, 8.0, 1),
            RunSpec {
                q_filter: Some(QFilterSpec {
                    order: 2,
                    cutoff_hz: 10.0,
                }),
                ..pd("pd_type-q", 10.0, 8.0, 1)
            },
            gradient("gradient", 0.03, Some(1000.0)),
            gradient("gradient-ls", 0.03, None),
            RunSpec {
                inversion: Some(InversionSpec {
                    gain: Some(0.8),
                    regularization: None,
                }),
                ..base("inversion", LawKind::Inversion)
            },
            RunSpec {
                signal: reference,
                ..RunSpec::new("improved-ref", "", Law::Improved, 2, 1000.0, 200.0, 4e-4)
            },
            RunSpec {
                signal: reference,
                ..pd("pd_type-ref", 0.2, 0.0, 15)
            },
            RunSpec {
                signal: reference,
                ..gradient("gradient-ref", 0.0, None)
            },
        ],
    );
    s.grid.samples = 100;
    s.nominal.inertia = Some([0.1, 0.1]);
    s
}

/// The law families on the UR5 (docs/studies.md, "Law families"): `ur5-swing`'s arm, servo,
/// payload error (2 kg believed 1 kg) and swing on 1000 samples (2 s at 500 Hz), 15 trials,
/// raw measurements. The model-free and gradient laws' gains follow the servo: the torque that
/// moves joint `j` by one radian at low frequency is about its `Kp_j`, so PD-type's `Γ = Kp/2,
/// Kd/2` halves the slow error per trial, and gradient ILC weighs joint `j`'s error by `Kp_j²`
/// (without it the wrist, 30× more sensitive than the shoulder, takes the whole step). On the
/// reference the same argument gives `R_j = 0.1 / Kp_j²` and `Γ = 0.5`.
fn laws_ur5() -> Scenario {
    let mut s = ur5_swing();
    s.name = "laws-ur5".into();
    s.description = "Law families on the UR5 (ur5-swing's arm and payload error): Q-ILC, PD-type (with a Q-filter), gradient, inversion; torque and reference signals".into();
    s.grid.samples = 1000;
    s.learning.trials = 15;
    let kp = s.servo.kp.clone();
    let kd = s.servo.kd.clone();
    let base = |name: &str, law: LawKind| RunSpec {
        law,
        q: Vec::new(),
        w: Vec::new(),
        r: Vec::new(),
        ..RunSpec::new(name, "", Law::Improved, 6, 0.0, 0.0, 0.0)
    };
    let half = |v: &[f64]| v.iter().map(|x| 0.5 * x).collect::<Vec<_>>();
    let pd = |name: &str, kp: Vec<f64>, kd: Vec<f64>| RunSpec {
        pd_type: Some(PdTypeSpec { kp, kd, lead: 1 }),
        ..base(name, LawKind::PdType)
    };
    let gradient = |name: &str, q: Vec<f64>, gain: Option<f64>| RunSpec {
        q,
        w: vec![0.0; 6],
        gradient: Some(GradientSpec {
            gain,
            line_search: gain.is_none(),
            scale: None,
        }),
        ..base(name, LawKind::Gradient)
    };
    let kp2: Vec<f64> = kp.iter().map(|k| k * k).collect();
    let reference = SignalSpec::Reference;
    s.runs = vec![
        RunSpec::new("improved", "", Law::Improved, 6, 1e6, 3e5, 0.1),
        pd("pd_type", half(&kp), half(&kd)),
        RunSpec {
            q_filter: Some(QFilterSpec {
                order: 2,
                cutoff_hz: 10.0,
            }),
            ..pd("pd_type-q", half(&kp), half(&kd))
        },
        gradient("gradient", kp2.clone(), Some(1.0)),
        gradient("gradient-ls", kp2, None),
        RunSpec {
            inversion: Some(InversionSpec {
                gain: Some(0.8),
                regularization: None,
            }),
            ..base("inversion", LawKind::Inversion)
        },
        RunSpec {
            signal: reference,
            r: kp.iter().map(|k| 0.1 / (k * k)).collect(),
            ..RunSpec::new("improved-ref", "", Law::Improved, 6, 1e6, 3e5, 0.0)
        },
        RunSpec {
            signal: reference,
            ..pd("pd_type-ref", vec![0.5; 6], vec![0.0; 6])
        },
        RunSpec {
            signal: reference,
            ..gradient("gradient-ref", vec![1.0; 6], None)
        },
    ];
    s
}
