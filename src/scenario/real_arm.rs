//! The presets of real arm dynamics (docs/design.md#motor-parameters,
//! docs/design.md#actuator-delay): a Panda whose drives have the armature and friction its
//! URDF lacks, and the same arm behind a torque interface with one cycle of latency. They run
//! with `qilc scenario NAME` / `qilc run`, not in `qilc reproduce` (the analysis does not model
//! a delay, and the motor study's 25-parameter UKF is its slowest run).

use super::Scenario;
use super::presets::PANDA_HOME;
use super::spec::*;

/// The motor terms of the true Panda: armature 0.1 kg·m² and viscous damping 1 N·m·s/rad on
/// every joint (MuJoCo Menagerie's `franka_emika_panda/panda.xml`, its `armature` and `damping`
/// defaults), Coulomb friction 0.3 N·m (our choice; the Menagerie model has none).
pub(crate) const MOTOR_TRUTH: (f64, f64, f64) = (0.1, 1.0, 0.3);

/// The panda-payload setting (1.5 kg payload believed 0.3 kg, 1 kHz, σ = 0.01° and 0.1°/s),
/// a 2 s home → pick → home motion that moves every joint (a joint that stays still leaves its
/// motor terms unobservable).
fn panda_setting(name: &str, description: &str) -> Scenario {
    let mut s = Scenario::preset("panda-payload").expect("a built-in preset");
    s.name = name.into();
    s.description = description.into();
    // Every joint moves by ≥ 0.28 rad (with the elbow at −2.4, as in panda-payload, its motor
    // terms come out 56 % off: it barely moves).
    let pick = vec![0.4, -0.5, 0.4, -2.0, 0.4, 1.9, 1.2];
    s.reference = ReferenceSpec::Waypoints {
        points: vec![PANDA_HOME.to_vec(), pick, PANDA_HOME.to_vec()],
        durations: vec![1.0, 1.0],
    };
    s.grid.samples = 2000;
    s.runs.clear();
    s
}

fn ukf(parameter_process_std: Vec<f64>, prior_std: Vec<f64>) -> EstimatorSpec {
    EstimatorSpec {
        filter: FilterSpec::Ukf,
        output: Output::Smoothed,
        measurement_std: None,
        state_process_std: vec![1e-5; 14],
        parameter_process_std,
        prior_std,
        bounds: None,
        check: None,
    }
}

/// `panda-motor`: the true Panda has the drives' armature, viscous and Coulomb friction
/// ([`MOTOR_TRUTH`]) on every joint and the model believes a fifth of each, with θ = payload +
/// all 21 motor parameters. Runs: the improved law on the raw measurements (`raw`); fed by the
/// UKF estimating the payload alone, the motor entries held at the belief (prior σ = 1e-6 in log
/// coordinates, no random walk: `ukf-payload`); fed by the UKF estimating all 25 (`ukf-motor`).
pub(super) fn panda_motor() -> Scenario {
    let mut s = panda_setting(
        "panda-motor",
        "Franka Panda whose drives have armature 0.1 kg·m², viscous 1 N·m·s/rad and Coulomb 0.3 N·m per joint, believed a fifth of each, with a 1.5 kg payload believed 0.3 kg: raw vs UKF on the payload vs UKF on payload + motor parameters",
    );
    let (a, b, fc) = MOTOR_TRUTH;
    s.robot.parameters = Some(ParameterSelection::Several(vec![
        ParameterKind::Payload,
        ParameterKind::Armature,
        ParameterKind::Viscous,
        ParameterKind::Coulomb,
    ]));
    s.robot.armature = Some(vec![a; 7]);
    s.robot.viscous = Some(vec![b; 7]);
    s.robot.coulomb = Some(vec![fc; 7]);
    s.nominal.armature = Some(vec![a / 5.0; 7]);
    s.nominal.viscous = Some(vec![b / 5.0; 7]);
    s.nominal.coulomb = Some(vec![fc / 5.0; 7]);
    let law = |name: &str| RunSpec::new(name, "", Law::Improved, 7, 1e6, 1e3, 1.0);
    let payload_prior = [1.0, 0.1, 0.1, 0.1];
    let frozen = ukf(
        [vec![1e-5; 4], vec![0.0; 21]].concat(),
        [payload_prior.to_vec(), vec![1e-6; 21]].concat(),
    );
    let all = ukf(
        [vec![1e-5; 4], vec![1e-4; 21]].concat(),
        [payload_prior.to_vec(), vec![1.5; 21]].concat(),
    );
    s.runs = vec![
        law("raw"),
        RunSpec {
            estimator: Some(frozen),
            ..law("ukf-payload")
        },
        RunSpec {
            estimator: Some(all),
            ..law("ukf-motor")
        },
    ];
    s
}

/// `panda-delay`: the panda-motor arm, its motor terms known to the model (θ = the payload),
/// behind a servo that acts on the measurement one sample (1 ms) late. (Without the drives'
/// armature the Panda's wrist cannot take its servo gains with a delay: the sampled-stability
/// check refuses the mode of joints 5 and 7 at 1.23 ≥ 1.) Runs: the improved law modelling the
/// delay (`modelled`) and ignoring it (`ignored`).
pub(super) fn panda_delay() -> Scenario {
    let mut s = panda_setting(
        "panda-delay",
        "Franka Panda with its drives' armature and friction, a 1.5 kg payload believed 0.3 kg, behind a servo acting on the measurement one sample (1 ms) late: the improved law modelling the delay vs ignoring it",
    );
    let (a, b, fc) = MOTOR_TRUTH;
    s.robot.armature = Some(vec![a; 7]);
    s.robot.viscous = Some(vec![b; 7]);
    s.robot.coulomb = Some(vec![fc; 7]);
    s.servo.delay_samples = 1;
    let law = |name: &str| RunSpec::new(name, "", Law::Improved, 7, 1e6, 1e3, 1.0);
    s.runs = vec![
        law("modelled"),
        RunSpec {
            delay: DelayModel::Ignored,
            ..law("ignored")
        },
    ];
    s
}
