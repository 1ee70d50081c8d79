//! The motor parameters URDFs lack, as entries of θ (docs/design.md#motor-parameters):
//! per-joint armature, viscous and Coulomb friction. Checked against the same chain with the
//! values fixed (an independent code path through the model), their AD derivatives against
//! central differences of the step map, and the scenario's fields and their errors.

use nalgebra::SVector;
use qilc::model::serial::{Parameters, Payload, SerialChain};
use qilc::prelude::*;
use qilc::robot::ModelSource;
use qilc::scenario::Scenario;

const PANDA: &str = include_str!("../robots/panda.urdf");

fn panda() -> SerialChain<7> {
    SerialChain::<7>::from_urdf_str(PANDA, "panda_link0", "panda_link8").unwrap()
}

fn motor_selection() -> Parameters {
    Parameters::payload(Payload::point(0.5, [0.0, 0.0, 0.05]))
        .and(Parameters::Armature)
        .and(Parameters::Viscous)
        .and(Parameters::Coulomb)
}

const ARMATURE: [f64; 7] = [0.1, 0.1, 0.1, 0.1, 0.05, 0.05, 0.02];
const VISCOUS: [f64; 7] = [1.0, 1.0, 0.8, 0.8, 0.5, 0.5, 0.3];
const COULOMB: [f64; 7] = [0.3, 0.3, 0.3, 0.3, 0.2, 0.2, 0.1];

/// The Panda with every motor term as θ, at the given values.
fn panda_motor_theta() -> SerialChain<7> {
    panda()
        .with_armature(ARMATURE)
        .unwrap()
        .with_friction(VISCOUS, COULOMB)
        .unwrap()
        .with_parameters(motor_selection())
        .unwrap()
}

#[test]
fn motor_parameters_are_named_after_the_joints_and_positive() {
    let chain = panda_motor_theta();
    let names = chain.parameter_names();
    assert_eq!(names.len(), 4 + 3 * 7);
    assert_eq!(names[4], "armature_panda_joint1");
    assert_eq!(names[4 + 6], "armature_panda_joint7");
    assert_eq!(names[11], "viscous_panda_joint1");
    assert_eq!(names[18], "coulomb_panda_joint1");
    let th = chain.parameters();
    assert_eq!(th[4..11], ARMATURE);
    assert_eq!(th[11..18], VISCOUS);
    assert_eq!(th[18..25], COULOMB);
    let positive = chain.positive_parameters();
    assert!(positive[4..].iter().all(|&p| p), "{positive:?}");
    // A kind twice is refused, naming it.
    let twice = panda().with_parameters(Parameters::Armature.and(Parameters::Armature));
    let msg = twice.unwrap_err().to_string();
    assert!(msg.contains("armature"), "{msg}");
}

#[test]
fn motor_theta_gives_the_same_dynamics_as_fixed_values() {
    // The reference: the same values written as fixed motor terms (no θ slots).
    let fixed = panda()
        .with_armature(ARMATURE)
        .unwrap()
        .with_friction(VISCOUS, COULOMB)
        .unwrap()
        .with_parameters(Parameters::payload(Payload::point(0.5, [0.0, 0.0, 0.05])))
        .unwrap();
    let theta = panda_motor_theta();
    let q = SVector::<f64, 7>::from([0.1, -0.4, 0.3, -1.9, 0.2, 1.4, -0.5]);
    let qd = SVector::<f64, 7>::from([0.3, -0.2, 0.5, 0.1, -0.7, 0.4, 0.9]);
    let tau = SVector::<f64, 7>::from([1.0, -3.0, 2.0, 4.0, -0.5, 0.3, 0.2]);
    let m1 = fixed.mass_matrix(&q, fixed.parameters());
    let m2 = theta.mass_matrix(&q, theta.parameters());
    assert!((m1 - m2).amax() < 1e-12, "{}", (m1 - m2).amax());
    let a1 = fixed.forward_dynamics(&q, &qd, &tau, fixed.parameters());
    let a2 = theta.forward_dynamics(&q, &qd, &tau, theta.parameters());
    assert!((a1 - a2).amax() < 1e-9 * a1.amax(), "{a1} vs {a2}");
    // Doubling one joint's armature in θ adds exactly that much to M's diagonal there.
    let mut th = theta.parameters().to_vec();
    th[4 + 3] *= 2.0;
    let m3 = theta.mass_matrix(&q, &th);
    let dm = m3 - m2;
    assert!((dm[(3, 3)] - ARMATURE[3]).abs() < 1e-12, "{}", dm[(3, 3)]);
    let off: f64 = (0..7)
        .flat_map(|i| (0..7).map(move |j| (i, j)))
        .filter(|&(i, j)| (i, j) != (3, 3))
        .map(|(i, j)| dm[(i, j)].abs())
        .fold(0.0, f64::max);
    assert!(off < 1e-14, "{off}");
}

#[test]
fn ad_parameter_jacobian_matches_central_differences_for_motor_slots() {
    let chain = panda_motor_theta();
    let servo = Pd::diagonal(
        [600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0],
        [50.0, 50.0, 50.0, 50.0, 30.0, 25.0, 15.0],
    );
    let map = StepMap::new(&chain, &servo, 0.001);
    let x = SVector::<f64, 14>::from_column_slice(&[
        0.1, -0.4, 0.3, -1.9, 0.2, 1.4, -0.5, 0.3, -0.2, 0.5, 0.1, -0.7, 0.4, 0.9,
    ]);
    let tau = SVector::<f64, 7>::from([1.0, -3.0, 2.0, 4.0, -0.5, 0.3, 0.2]);
    let theta = chain.parameters().to_vec();
    let np = theta.len();
    let mut cols = vec![SVector::<f64, 14>::zeros(); np];
    map.rk4_jacobians(&x, &tau, &theta, Some(&mut cols))
        .unwrap();
    let mut worst: f64 = 0.0;
    for k in 4..np {
        let h = 1e-6 * theta[k].abs().max(1e-3);
        let mut tp = theta.clone();
        tp[k] += h;
        let mut tm = theta.clone();
        tm[k] -= h;
        let fd = (map.rk4(&x, &tau, &tp) - map.rk4(&x, &tau, &tm)) / (2.0 * h);
        let err = (fd - cols[k]).amax() / cols[k].amax().max(1e-8);
        assert!(cols[k].amax() > 0.0, "parameter {k} has no effect");
        worst = worst.max(err);
    }
    println!("motor θ: worst relative |AD − FD| over 21 columns = {worst:.2e}");
    assert!(worst < 1e-6, "{worst:e}");
}

fn motor_scenario(robot: &str, nominal: &str) -> String {
    format!(
        r#"
name = "motor"
[robot]
urdf = "{dir}/robots/panda.urdf"
root = "panda_link0"
tip = "panda_link8"
{robot}
[robot.payload]
mass = 0.5
com = [0.0, 0.0, 0.05]
[nominal]
{nominal}
[nominal.payload]
mass = 0.3
com = [0.0, 0.0, 0.0]
[grid]
dt = 0.001
samples = 50
[reference]
kind = "cosine_swing"
home = [0.0, -0.4, 0.0, -1.9, 0.0, 1.5, 0.8]
amplitude = [0.2, 0.2, 0.2, 0.2, 0.2, 0.2, 0.2]
[servo]
kp = [600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0]
kd = [30.0, 30.0, 30.0, 30.0, 10.0, 10.0, 3.0]
[learning]
trials = 1
first_input = "gravity_compensation"
[[run]]
name = "raw"
law = "improved"
q = [1e6, 1e6, 1e6, 1e6, 1e6, 1e6, 1e6]
w = [1e3, 1e3, 1e3, 1e3, 1e3, 1e3, 1e3]
r = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
"#,
        dir = env!("CARGO_MANIFEST_DIR")
    )
}

fn field_error(robot: &str, nominal: &str) -> (Option<String>, String) {
    let err = Scenario::from_toml(&motor_scenario(robot, nominal))
        .and_then(|s| s.chain_models::<7>().map(|_| ()))
        .unwrap_err();
    (err.scenario_field().map(str::to_string), err.to_string())
}

#[test]
fn scenario_motor_fields_are_checked_and_named() {
    let seven = |v: f64| format!("[{v}, {v}, {v}, {v}, {v}, {v}, {v}]");
    // Accepted: the truth's and the belief's values become θ in that order.
    let s = Scenario::from_toml(&motor_scenario(
        &format!(
            "parameters = [\"payload\", \"armature\", \"viscous\"]\narmature = {}\nviscous = {}",
            seven(0.1),
            seven(1.0)
        ),
        &format!("armature = {}\nviscous = {}", seven(0.02), seven(0.2)),
    ))
    .unwrap();
    let models = s.chain_models::<7>().unwrap();
    assert_eq!(models.truth.parameters()[4..11], [0.1; 7]);
    assert_eq!(models.nominal.parameters()[4..11], [0.02; 7]);
    assert_eq!(models.nominal.parameters()[11..18], [0.2; 7]);
    assert_eq!(models.nominal.parameter_names()[11], "viscous_panda_joint1");
    // The belief is required when the kind is selected.
    let (field, msg) = field_error(
        &format!(
            "parameters = [\"payload\", \"armature\"]\narmature = {}",
            seven(0.1)
        ),
        "",
    );
    assert_eq!(field.as_deref(), Some("nominal.armature"), "{msg}");
    assert!(msg.contains("missing"), "{msg}");
    // … and positive (log coordinates), naming the joint 1-based with its name.
    let (field, msg) = field_error(
        &format!(
            "parameters = [\"payload\", \"coulomb\"]\ncoulomb = {}",
            seven(0.3)
        ),
        "coulomb = [0.1, 0.1, 0.1, 0.0, 0.1, 0.1, 0.1]",
    );
    assert_eq!(field.as_deref(), Some("nominal.coulomb"), "{msg}");
    assert!(msg.contains("joint 4 (panda_joint4)"), "{msg}");
    // A belief for a kind that is not uncertain is an error, not silently ignored.
    let (field, msg) = field_error(
        &format!("parameters = \"payload\"\narmature = {}", seven(0.1)),
        &format!("armature = {}", seven(0.02)),
    );
    assert_eq!(field.as_deref(), Some("nominal.armature"), "{msg}");
    // A kind listed twice.
    let (field, msg) = field_error(
        "parameters = [\"payload\", \"viscous\", \"viscous\"]",
        &format!("viscous = {}", seven(0.2)),
    );
    assert_eq!(field.as_deref(), Some("robot.parameters"), "{msg}");
    // The wrong count.
    let (field, msg) = field_error(
        "parameters = [\"payload\", \"armature\"]\narmature = [0.1, 0.1]",
        &format!("armature = {}", seven(0.02)),
    );
    assert_eq!(field.as_deref(), Some("robot.armature"), "{msg}");
}

#[test]
fn an_unselected_motor_value_is_known_to_model_and_plant_alike() {
    let s = Scenario::from_toml(&motor_scenario(
        "parameters = \"payload\"\narmature = [0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]",
        "",
    ))
    .unwrap();
    let models = s.chain_models::<7>().unwrap();
    assert_eq!(models.truth.armature(), models.nominal.armature());
    assert_eq!(models.truth.armature()[0], 0.1);
    assert_eq!(models.truth.parameter_count(), 4);
}

#[test]
fn the_real_arm_presets_check_and_the_bare_wrist_refuses_a_delay() {
    for name in Scenario::extra_preset_names() {
        let s = Scenario::preset(name).unwrap();
        s.check().unwrap();
        // And round-trip through TOML.
        assert_eq!(Scenario::from_toml(&s.to_toml()).unwrap(), s, "{name}");
    }
    // Without the drives' armature the Panda's wrist cannot take its gains one sample late.
    let mut bare = Scenario::preset("panda-delay").unwrap();
    bare.robot.armature = None;
    let err = bare.check().unwrap_err();
    let msg = err.to_string();
    assert!(
        matches!(
            err.root(),
            Error::UnstableServo {
                term: "delayed servo",
                ..
            }
        ),
        "{msg}"
    );
    assert!(
        msg.contains("joints 5 (panda_joint5), 7 (panda_joint7)"),
        "{msg}"
    );
}
