//! Every message that names a joint counts from 1 and gives the robot's name for it: the
//! stability check's refusals (servo, damping, friction, delayed servo) and the errors of
//! weights, constraints, estimator settings, references and input digests — one test per kind.

use nalgebra::SVector;
use qilc::Error;
use qilc::hardware::Stepper;
use qilc::model::serial::SerialChain;
use qilc::prelude::*;
use qilc::scenario::{ReferenceSpec, Scenario};

const STIFF7: &str = include_str!("fixtures/stiff7/stiff7.urdf");

/// The Panda preset on a short grid (the same motion, compressed).
fn panda(samples: usize) -> Scenario {
    let mut p = Scenario::preset("panda-payload").unwrap();
    p.grid.samples = samples;
    p.learning.trials = 1;
    if let ReferenceSpec::Waypoints { durations, .. } = &mut p.reference {
        let total: f64 = durations.iter().sum();
        let scale = samples as f64 * p.grid.dt / total;
        for d in durations.iter_mut() {
            *d *= scale;
        }
    }
    p
}

/// The refused field and the library error under it.
fn refusal(e: Error) -> (String, Error) {
    match e {
        Error::ScenarioField { field, source } => (field, *source),
        other => panic!("expected a refused scenario field, got {other:?}"),
    }
}

fn numbers(joints: &[qilc::error::JointId]) -> Vec<usize> {
    joints.iter().map(|j| j.number()).collect()
}

#[test]
fn a_coupled_servo_mode_names_its_joints_and_the_kd_scaling_that_passes() {
    // Joints 1 and 3 of the test arm turn about the same vertical axis while joint 2 is at 0:
    // one velocity mode moves both, and it is that mode's dt·λ the check refuses.
    let arm = SerialChain::<7>::from_urdf_str(STIFF7, "base", "tool")
        .unwrap()
        .without_friction();
    let grid = Grid::new(0.001, 50).unwrap();
    let reference = Reference::cosine_swing_about(&grid, [0.0; 7], [0.01; 7]);
    let servo = Pd::diagonal([100.0; 7], [12.0, 1.0, 12.0, 1.0, 0.1, 0.1, 0.01]);
    let e = servo
        .check_sampled(&arm, &reference, arm.parameters())
        .unwrap_err();
    let Error::UnstableServo {
        term,
        joints,
        value,
        limit,
        ..
    } = &e
    else {
        panic!("{e:?}")
    };
    assert_eq!(*term, "servo");
    assert_eq!(numbers(joints), [1, 3], "{e}");
    let msg = e
        .clone()
        .with_joint_names(
            &arm.joint_names()
                .iter()
                .map(|s| s.to_string())
                .collect::<Vec<_>>(),
        )
        .to_string();
    assert!(msg.contains("joints 1 (joint1), 3 (joint3)"), "{msg}");
    assert!(msg.contains("Kd scaled by ≤"), "{msg}");
    // Neither joint's diagonal ratio dt·Kd_j/M_jj is what fails: the coupled mode is.
    let m = arm.mass_matrix(&SVector::zeros(), arm.parameters());
    assert!(
        0.001 * 12.0 / m[(0, 0)] < 2.0 && 0.001 * 12.0 / m[(2, 2)] < 2.0,
        "{m}"
    );
    // The advice's scaling passes.
    let mut scaled = servo;
    scaled.kd *= 0.95 * limit / value;
    scaled
        .check_sampled(&arm, &reference, arm.parameters())
        .unwrap();
}

#[test]
fn friction_and_damping_too_stiff_for_the_sub_steps_name_the_term_and_the_dt() {
    let grid = Grid::new(0.001, 20).unwrap();
    let reference = Reference::cosine_swing_about(&grid, [0.0; 7], [0.01; 7]);
    let servo = Pd::diagonal([10.0; 7], [0.01; 7]);
    // The stiff arm forced to one RK4 step per sample: its Coulomb friction's slope f_c/ε on
    // the wrist is what one step cannot take.
    let arm = SerialChain::<7>::from_urdf_str(STIFF7, "base", "tool")
        .unwrap()
        .with_substeps(1)
        .unwrap();
    let e = servo
        .check_sampled(&arm, &reference, arm.parameters())
        .unwrap_err();
    match &e {
        Error::UnstableServo {
            term: "friction",
            joints,
            advice,
            ..
        } => {
            assert!(numbers(joints).contains(&7), "{e}");
            assert!(advice.contains("dt ≤"), "{e}");
        }
        other => panic!("{other:?}"),
    }
    // Viscous damping alone (no Coulomb friction) that one step cannot take: "damping".
    let damped = SerialChain::<7>::from_urdf_str(STIFF7, "base", "tool")
        .unwrap()
        .with_friction([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 5.0], [0.0; 7])
        .unwrap()
        .with_substeps(1)
        .unwrap();
    let e = servo
        .check_sampled(&damped, &reference, damped.parameters())
        .unwrap_err();
    match &e {
        Error::UnstableServo {
            term: "damping",
            joints,
            ..
        } => assert_eq!(numbers(joints), [7], "{e}"),
        other => panic!("{other:?}"),
    }
    // With the sub-steps the chain chooses, both pass.
    for chain in [
        SerialChain::<7>::from_urdf_str(STIFF7, "base", "tool").unwrap(),
        SerialChain::<7>::from_urdf_str(STIFF7, "base", "tool")
            .unwrap()
            .with_friction([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 5.0], [0.0; 7])
            .unwrap(),
    ] {
        servo
            .check_sampled(&chain, &reference, chain.parameters())
            .unwrap();
    }
}

#[test]
fn the_servo_refusal_through_a_scenario_names_the_panda_joint() {
    let mut p = panda(200);
    p.servo.kd[6] = 15.0;
    let e = p.check().unwrap_err();
    let text = e.to_string();
    let (field, inner) = refusal(e);
    assert_eq!(field, "servo.kd");
    assert!(
        matches!(inner, Error::UnstableServo { term: "servo", .. }),
        "{text}"
    );
    assert!(text.contains("joint 7 (panda_joint7)"), "{text}");
}

#[test]
fn weights_name_the_joint_one_based_with_its_name() {
    let mut p = panda(200);
    p.runs[0].r[2] = 0.0;
    let e = p.check().unwrap_err();
    let text = e.to_string();
    match e.root() {
        Error::InvalidWeight {
            name: "R", joint, ..
        } => {
            assert_eq!(joint.number(), 3);
            assert_eq!(joint.name.as_deref(), Some("panda_joint3"));
        }
        other => panic!("{other:?}"),
    }
    assert!(text.contains("joint 3 (panda_joint3)"), "{text}");
}

#[test]
fn constraints_name_the_joint_one_based_with_its_name() {
    let mut p = panda(200);
    let constraints = p.runs[2].constraints.get_or_insert_with(Default::default);
    constraints.torque_rate = Some(vec![100.0, -1.0, 100.0, 100.0, 100.0, 100.0, 100.0]);
    let e = p.check().unwrap_err();
    let text = e.to_string();
    match e.root() {
        Error::InvalidConstraint { joint, .. } => assert_eq!(joint.number(), 2, "{text}"),
        other => panic!("{other:?}"),
    }
    assert!(text.contains("joint 2 (panda_joint2)"), "{text}");
}

#[test]
fn estimator_settings_name_the_state_component_and_its_joint() {
    let mut p = panda(200);
    let est = p.runs[1].estimator.as_mut().expect("the preset's UKF run");
    let mut sigma = vec![0.001; 14];
    sigma[8] = -1.0; // q̇ of joint 2
    est.measurement_std = Some(sigma);
    let e = p.check().unwrap_err();
    let text = e.to_string();
    match e.root() {
        Error::InvalidComponent {
            component,
            state: true,
            ..
        } => assert_eq!(component.number(), 9, "{text}"),
        other => panic!("{other:?}"),
    }
    assert!(
        text.contains("state component 9 (panda_joint2 velocity)"),
        "{text}"
    );
}

#[test]
fn an_input_that_is_not_the_emitted_one_names_the_sample_and_joint() {
    let mut p = panda(100);
    p.runs.truncate(1);
    let stepper = Stepper::new(&p, None).unwrap();
    let (u, state) = stepper.init().unwrap();
    let mut edited = u.clone();
    edited[40][4] += 0.5;
    let e = stepper.check_input(&state, &edited, Some(&u)).unwrap_err();
    let text = e.to_string();
    match &e {
        Error::InputMismatch {
            first_difference: Some((40, joint, _, _)),
            ..
        } => assert_eq!(joint.number(), 5),
        other => panic!("{other:?}"),
    }
    assert!(text.contains("sample 40, joint 5 (panda_joint5)"), "{text}");
}
