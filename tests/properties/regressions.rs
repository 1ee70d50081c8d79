//! Regressions: the bugs these properties found, one test each (each failed before its fix).

use qilc::model::SerialChain;
use qilc::prelude::*;
use qilc::scenario::{BUILTIN_ROBOTS, Scenario};

use crate::harness::budget;

/// `Ukf::weights` with `α = 1e-300`: α²(n + κ) underflowed to 0 and the weights were ±∞
/// (every sigma-point mean NaN). Now a typed error naming α.
#[test]
fn regression_ukf_weights_that_overflow_are_refused() {
    for (alpha, beta) in [(1e-300, 2.0), (1e300, 2.0), (1.0, 1e308 * 10.0)] {
        let ukf = Ukf {
            alpha,
            beta,
            ..Ukf::default()
        };
        match ukf.weights(6) {
            Err(qilc::Error::InvalidParameter { name, .. }) => {
                assert!(name.starts_with("UKF"), "{name}")
            }
            other => panic!("α = {alpha}, β = {beta}: {other:?}"),
        }
    }
    assert!(Ukf::default().weights(6).is_ok());
}

/// A joint `<origin xyz="inf 0 0">` (or an inertial `rpy="nan …"`) was accepted, and M(q) and
/// the bias came out NaN. Now a URDF error naming the joint (link).
#[test]
fn regression_urdf_non_finite_origins_are_refused() {
    let two_link = BUILTIN_ROBOTS[0].urdf;
    let bad_joint = two_link.replacen("<origin xyz=\"0 0 0\"", "<origin xyz=\"inf 0 0\"", 1);
    let e =
        SerialChain::<2>::from_urdf_named(&bad_joint, "bad.urdf", "world", "link2").unwrap_err();
    assert!(
        matches!(&e, qilc::Error::Urdf { element, .. } if element.starts_with("joint")),
        "{e:?}"
    );
    let bad_rpy = two_link.replacen(
        "<origin xyz=\"0.5 0 0\" rpy=\"0 0 0\"/>",
        "<origin xyz=\"0.5 0 0\" rpy=\"nan 0 0\"/>",
        1,
    );
    assert_ne!(bad_rpy, two_link);
    let e = SerialChain::<2>::from_urdf_named(&bad_rpy, "bad.urdf", "world", "link2").unwrap_err();
    assert!(
        matches!(&e, qilc::Error::Urdf { element, .. } if element.starts_with("link")),
        "{e:?}"
    );
    assert!(SerialChain::<2>::from_urdf_named(two_link, "ok.urdf", "world", "link2").is_ok());
}

/// `Grid::new(1e-300, 1)` was accepted and the cosine swing on it had NaN accelerations;
/// `Grid::new(1e300, usize::MAX)` had an infinite duration; `Grid::new(0.01, usize::MAX)` was
/// accepted and the first reference on it panicked with "capacity overflow" (or aborted on
/// out-of-memory for N = 2⁴⁰). Now typed errors.
#[test]
fn regression_grids_that_overflow_are_refused() {
    budget();
    assert!(matches!(
        Grid::new(1e-300, 1),
        Err(qilc::Error::InvalidParameter { name: "dt", .. })
    ));
    assert!(matches!(
        Grid::new(1e300, usize::MAX),
        Err(qilc::Error::InvalidParameter { name: "dt", .. })
    ));
    for n in [usize::MAX, 1 << 40] {
        assert!(
            matches!(Grid::new(0.01, n), Err(qilc::Error::OutOfMemory { .. })),
            "N = {n}"
        );
    }
    assert!(Grid::new(1e-9, 1 << 20).is_ok());
}

/// A Monte-Carlo scenario with 10¹² seeds passed the memory guard (the estimate did not
/// count the values kept per seed) and its sweep ran without end. Now refused by `check`, by
/// the sweep and by a slice of seeds, at once.
#[test]
fn regression_monte_carlo_seeds_count_in_the_estimate() {
    budget();
    let mut s = Scenario::preset("robustness-mc").unwrap();
    s.monte_carlo = Some(qilc::scenario::MonteCarloSpec {
        seeds: 1_000_000_000_000,
    });
    let t = std::time::Instant::now();
    assert!(matches!(s.check(), Err(qilc::Error::OutOfMemory { .. })));
    assert!(matches!(
        s.monte_carlo(&|| {}),
        Err(qilc::Error::OutOfMemory { .. })
    ));
    s.monte_carlo = Some(qilc::scenario::MonteCarloSpec { seeds: 2 });
    assert!(matches!(
        s.monte_carlo_values(0..u64::MAX, &|| {}),
        Err(qilc::Error::OutOfMemory { .. })
    ));
    assert!(t.elapsed() < std::time::Duration::from_secs(1));
}
