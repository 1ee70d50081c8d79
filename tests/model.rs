//! The arm's dynamics against an independent Lagrangian derivation, and AD against finite
//! differences.

use crate::common;

use common::{arm_setup, rel_diff, rng, uniform};
use nalgebra::SVector;
use qilc::prelude::*;
use rand::RngExt;

#[test]
fn two_link_matches_independent_lagrangian_derivation() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/two_link_lagrange.json"
    ))
    .unwrap();
    let data: serde_json::Value = serde_json::from_str(&text).unwrap();
    let p = &data["params"];
    let f = |k: &str| p[k].as_f64().unwrap();
    let arm = TwoLinkArm {
        m: [f("m1"), f("m2")],
        l1: f("l1"),
        lc: [f("lc1"), f("lc2")],
        inertia: [f("I1"), f("I2")],
        g: f("g"),
    };
    assert_eq!(arm, TwoLinkArm::paper());
    let v2 = |v: &serde_json::Value| SVector::<f64, 2>::from_fn(|i, _| v[i].as_f64().unwrap());
    let samples = data["samples"].as_array().unwrap();
    assert!(samples.len() >= 20);
    let theta = arm.parameters();
    for s in samples {
        let (q, qd, tau) = (v2(&s["q"]), v2(&s["qd"]), v2(&s["tau"]));
        let qdd = arm.forward_dynamics(&q, &qd, &tau, theta);
        let want = v2(&s["qdd"]);
        assert!(rel_diff(qdd.iter(), want.iter()) < 1e-12, "{qdd} vs {want}");
        let m = arm.mass_matrix(&q, theta);
        for i in 0..2 {
            for j in 0..2 {
                let w = s["M"][i][j].as_f64().unwrap();
                assert!((m[(i, j)] - w).abs() < 1e-12 * w.abs().max(1.0));
            }
        }
        let bias = arm.bias(&q, &qd, theta);
        assert!(rel_diff(bias.iter(), v2(&s["bias"]).iter()) < 1e-12);
        // Inverse dynamics inverts forward dynamics.
        let back = arm.inverse_dynamics(&q, &qd, &qdd, theta);
        assert!(rel_diff(back.iter(), tau.iter()) < 1e-11);
    }
}

#[test]
fn ad_step_jacobians_equal_central_differences() {
    let (arm, servo, reference) = arm_setup(50);
    let map = StepMap::new(&arm, &servo, 0.01);
    let mut r = rng(11);
    for _ in 0..25 {
        // Angles and velocities anywhere in [−3, 3] rad, rad/s.
        let x = SVector::<f64, 4>::from_fn(|_, _| uniform(&mut r, -3.0, 3.0));
        let u = SVector::<f64, 2>::from_fn(|_, _| uniform(&mut r, -10.0, 10.0));
        let ref_t = reference.state::<4>(r.random_range(0..50));
        let theta = arm.parameters();
        let (a, b) = map.jacobians(&x, &u, &ref_t, theta);
        let (afd, bfd) = map.jacobians_fd(&x, &u, &ref_t, theta, 1e-6, Difference::Central);
        let (ea, eb) = (
            rel_diff(a.iter(), afd.iter()),
            rel_diff(b.iter(), bfd.iter()),
        );
        assert!(ea < 1e-6 && eb < 1e-6, "A rel {ea:e}, B rel {eb:e}");
        // The forward scheme is a worse reference but must still be close.
        let (afw, _) = map.jacobians_fd(&x, &u, &ref_t, theta, 1e-7, Difference::Forward);
        assert!(rel_diff(a.iter(), afw.iter()) < 1e-4);
    }
}

#[test]
fn lifted_sensitivities_from_ad_equal_finite_difference_resimulation() {
    let (arm, servo, reference) = arm_setup(40);
    let nominal = arm.with_inertias([0.1, 1.0]);
    let map = StepMap::new(&nominal, &servo, 0.01);
    let theta = nominal.parameters();
    let u: Vec<SVector<f64, 2>> = (0..40)
        .map(|t| arm.gravity(&reference.q(t), theta))
        .collect();
    let traj = map.simulate(&reference, &u, theta).unwrap();
    let lin = map.linearize(&reference, &traj.states, &u, theta).unwrap();
    let ad = lin.lifted().unwrap();
    let fd = map.lifted_fd(&reference, &u, theta, 1e-5).unwrap();
    assert_eq!(ad.g.shape(), (80, 80));
    let (eg, eh) = (
        rel_diff(ad.g.iter(), fd.g.iter()),
        rel_diff(ad.h.iter(), fd.h.iter()),
    );
    assert!(eg < 1e-5 && eh < 1e-5, "G rel {eg:e}, H rel {eh:e}");
    // Causality: no output depends on a later (or the same-sample) input.
    for i in 1..=40 {
        for j in i..40 {
            assert_eq!(ad.g[((i - 1) * 2, j * 2)], 0.0);
        }
    }
    // And the sensitivity is not trivially zero below the diagonal.
    assert!(ad.h[(2, 0)].abs() > 1e-4);
}
