//! Resource limits, by properties over random sample counts N, trial counts, robots (2, 5, 6 and
//! 7 joints), solvers (Riccati, dense, IPM + Clarabel, Clarabel), estimators and Monte-Carlo
//! seeds:
//!
//! * a run the memory guard refuses returns [`qilc::Error::OutOfMemory`] naming the scenario's
//!   estimate ([`Scenario::memory_needed`]) and the budget, quickly, and before allocating
//!   anything that grows with the run (the heap grows by less than 4 MiB — the URDF and the
//!   models — whatever N, trials and seeds are);
//! * absurd sizes (N = 10¹¹ and beyond, 10⁸ trials and more, 10⁹ seeds and more) are refused
//!   within a second under the machine's real budget;
//! * an accepted run's heap never grows past its estimate.
//!
//! How memory is measured: this test binary counts every heap allocation (a counting global
//! allocator over the system's), so the peak of live heap bytes during a call, minus the
//! bytes live before it, is what the call needed — exact, and independent of the allocator's
//! caching and of pages the process already had (which resident-set figures such as
//! `VmHWM` mix in). The stack and the thread pool's stacks are not heap and not in the
//! estimate. The tests hold one lock so that no other test's allocations are counted, and set
//! the budget through [`qilc::memory::set_limit`] (not the process-wide environment).
//!
//! `PROPTEST_CASES` replaces the case counts, e.g. `PROPTEST_CASES=200 cargo test --release
//! --test limits`.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use proptest::prelude::*;
use proptest::test_runner::TestCaseError;
use qilc::Error;
use qilc::scenario::{
    ConstraintSpec, EstimatorSpec, FilterSpec, MonteCarloSpec, Output, ReferenceSpec, RunSpec,
    Scenario, SolverSpec,
};

struct Counting;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

fn grew(by: usize) {
    let now = LIVE.fetch_add(by, Ordering::Relaxed) + by;
    PEAK.fetch_max(now, Ordering::Relaxed);
}

// SAFETY: every call forwards to the system allocator unchanged; the counters only observe.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            grew(layout.size());
        }
        p
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc_zeroed(layout) };
        if !p.is_null() {
            grew(layout.size());
        }
        p
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) };
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            if new_size >= layout.size() {
                grew(new_size - layout.size());
            } else {
                LIVE.fetch_sub(layout.size() - new_size, Ordering::Relaxed);
            }
        }
        p
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// One measured test at a time (the counters are process-wide).
static SERIAL: Mutex<()> = Mutex::new(());

/// Run `f` and return its value, the peak heap growth during it (bytes) and its time.
fn measured<T>(f: impl FnOnce() -> T) -> (T, usize, Duration) {
    let before = LIVE.load(Ordering::Relaxed);
    PEAK.store(before, Ordering::Relaxed);
    let t = Instant::now();
    let out = f();
    let elapsed = t.elapsed();
    let peak = PEAK.load(Ordering::Relaxed);
    (out, peak.saturating_sub(before), elapsed)
}

fn config(cases: u32) -> ProptestConfig {
    let mut c = ProptestConfig::default();
    if std::env::var_os("PROPTEST_CASES").is_none() {
        c.cases = cases;
    }
    c.max_shrink_time = 30_000;
    c.failure_persistence = None;
    c
}

/// Which robot a case runs on.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Robot {
    /// The paper arm (`TwoLinkArm`, 2 joints, θ = inertias).
    Paper,
    /// The shipped 2-link URDF with its link masses as θ.
    TwoLinkUrdf,
    /// SO-101, 5 joints (refusal cases only: no tuned servo here).
    So101,
    /// UR5, 6 joints, payload θ.
    Ur5,
    /// Franka Panda, 7 joints, payload θ.
    Panda,
}

impl Robot {
    fn nq(self) -> usize {
        match self {
            Robot::Paper | Robot::TwoLinkUrdf => 2,
            Robot::So101 => 5,
            Robot::Ur5 => 6,
            Robot::Panda => 7,
        }
    }
    fn np(self) -> usize {
        match self {
            Robot::Paper | Robot::TwoLinkUrdf => 2,
            _ => 4,
        }
    }
}

/// A run of a case: solver and estimator.
#[derive(Debug, Clone, Copy)]
struct RunChoice {
    solver: SolverSpec,
    estimator: Option<FilterSpec>,
}

fn run_choice() -> impl Strategy<Value = RunChoice> {
    (
        prop::sample::select(vec![
            SolverSpec::Riccati,
            SolverSpec::Dense,
            SolverSpec::Qp,
            SolverSpec::Clarabel,
        ]),
        prop::option::weighted(
            0.4,
            prop::sample::select(vec![FilterSpec::Ekf, FilterSpec::Ukf]),
        ),
    )
        .prop_map(|(solver, estimator)| RunChoice { solver, estimator })
}

/// A scenario of `robot` with `samples`, `trials`, the runs and Monte-Carlo seeds asked for.
fn scenario(
    robot: Robot,
    samples: usize,
    trials: usize,
    runs: &[RunChoice],
    seeds: Option<usize>,
) -> Scenario {
    let mut s = match robot {
        Robot::Paper => Scenario::preset("convergence").unwrap(),
        Robot::Ur5 => Scenario::preset("ur5-swing").unwrap(),
        Robot::Panda => Scenario::preset("panda-payload").unwrap(),
        Robot::TwoLinkUrdf | Robot::So101 => {
            let mut s = Scenario::preset("ur5-swing").unwrap();
            let nq = robot.nq();
            s.robot.robot = Some(
                if robot == Robot::So101 {
                    "so101"
                } else {
                    "two_link"
                }
                .into(),
            );
            if robot == Robot::TwoLinkUrdf {
                s.robot.parameters = Some(qilc::scenario::ParameterKind::LinkMasses.into());
                s.robot.payload = None;
                s.nominal.payload = None;
                s.nominal.masses = Some(vec![1.2, 0.8]);
            }
            s.grid.dt = 0.01;
            s.reference = ReferenceSpec::CosineSwing {
                amplitude: vec![0.5; nq],
                home: None,
            };
            s.servo.kp = vec![50.0; nq];
            s.servo.kd = vec![10.0; nq];
            s
        }
    };
    let nq = robot.nq();
    let template = s.runs[0].clone();
    s.runs = runs
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let mut r = RunSpec {
                name: format!("run{i}"),
                solver: c.solver,
                constraints: None,
                estimator: None,
                q: vec![template.q[0]; nq],
                w: vec![template.w[0]; nq],
                r: vec![template.r[0]; nq],
                ..template.clone()
            };
            if matches!(c.solver, SolverSpec::Qp | SolverSpec::Clarabel) {
                r.constraints = Some(ConstraintSpec {
                    from_urdf: robot != Robot::Paper,
                    torque_rate: Some(vec![1e4; nq]),
                    ..ConstraintSpec::default()
                });
            }
            r.estimator = c.estimator.map(|filter| EstimatorSpec {
                filter,
                output: Output::Smoothed,
                measurement_std: Some(vec![1e-3; 2 * nq]),
                state_process_std: vec![1e-4; 2 * nq],
                parameter_process_std: vec![1e-4; robot.np()],
                prior_std: vec![0.3; robot.np()],
                bounds: None,
                check: None,
            });
            r
        })
        .collect();
    // The same motion on the new grid (waypoint durations scaled to it).
    if let ReferenceSpec::Waypoints { durations, .. } = &mut s.reference {
        let total: f64 = durations.iter().sum();
        let scale = (samples as f64 * s.grid.dt / total).min(1e300);
        for d in durations.iter_mut() {
            *d *= scale;
        }
    }
    s.grid.samples = samples;
    s.learning.trials = trials;
    s.learning.keep_diverged = true;
    s.plant.noise_sigma = None;
    s.monte_carlo = seeds.map(|seeds| MonteCarloSpec { seeds });
    s
}

fn robot() -> impl Strategy<Value = Robot> {
    prop::sample::select(vec![
        Robot::Paper,
        Robot::TwoLinkUrdf,
        Robot::So101,
        Robot::Ur5,
        Robot::Panda,
    ])
}

/// Run the scenario the way `qilc run` does: its Monte-Carlo sweep when it has one.
fn run(s: &Scenario) -> qilc::Result<()> {
    match s.monte_carlo {
        Some(_) => s.monte_carlo(&|| {}).map(drop),
        None => s.run(|_, _| {}).map(drop),
    }
}

/// The refusal contract: `OutOfMemory` with the estimate and the budget, named in the message.
fn refused(
    out: qilc::Result<()>,
    estimate: u128,
    budget: u64,
    case: &dyn std::fmt::Debug,
) -> Result<(), TestCaseError> {
    match out {
        Err(Error::OutOfMemory {
            bytes, available, ..
        }) if bytes == estimate && available == budget => Ok(()),
        Err(e @ Error::OutOfMemory { .. }) => Err(TestCaseError::fail(format!(
            "refused with another estimate than memory_needed() = {estimate} (budget {budget}): {e}\n{case:#?}"
        ))),
        other => Err(TestCaseError::fail(format!(
            "not refused (estimate {estimate} > budget {budget}): {other:?}\n{case:#?}"
        ))),
    }
    .and_then(|()| {
        let text = Error::OutOfMemory { what: "x", bytes: estimate, available: budget }.to_string();
        prop_assert!(text.contains(&estimate.to_string()) && text.contains("QILC_MEMORY_LIMIT"), "{text}");
        Ok(())
    })
}

/// Log-uniform sizes from `lo` to `hi`.
fn log_size(lo: f64, hi: f64) -> impl Strategy<Value = usize> {
    (lo.ln()..hi.ln()).prop_map(|x| x.exp().min(usize::MAX as f64) as usize)
}

proptest! {
    #![proptest_config(config(64))]

    /// Any size, a budget below the estimate: refused, naming it, at once, having allocated
    /// nothing that grows with the run (`check`, `run` and the Monte-Carlo sweep).
    #[test]
    fn refused_runs_name_the_estimate_and_allocate_nothing(
        robot in robot(),
        samples in log_size(1.0, 1e15),
        trials in prop_oneof![0usize..20, log_size(1.0, 1e12)],
        runs in prop::collection::vec(run_choice(), 1..=3),
        seeds in prop::option::weighted(0.3, log_size(2.0, 1e12)),
        fraction in 0.0..1.0f64,
    ) {
        let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
        let s = scenario(robot, samples, trials, &runs, seeds);
        let case = (robot, samples, trials, &runs, seeds, fraction);
        qilc::memory::set_limit(None);
        let estimate = s.memory_needed().unwrap();
        // A budget below the estimate (at most 64 GiB, so the size decides).
        let budget = ((estimate.min(64 << 30) as f64 * fraction) as u64).min(estimate as u64 - 1);
        qilc::memory::set_limit(Some(budget));
        for (what, f) in [
            ("check", Box::new(|| s.check()) as Box<dyn Fn() -> qilc::Result<()>>),
            ("run", Box::new(|| run(&s))),
        ] {
            let (out, heap, time) = measured(f);
            refused(out, estimate, budget, &(what, &case))?;
            prop_assert!(time < Duration::from_secs(1), "{what} took {time:?} to refuse: {case:#?}");
            prop_assert!(heap < 4 << 20, "{what} allocated {heap} bytes before refusing: {case:#?}");
        }
        qilc::memory::set_limit(None);
    }

    /// Accepted runs (budget = the estimate): the heap never grows past the estimate.
    #[test]
    fn accepted_runs_stay_within_their_estimate(
        robot in prop::sample::select(vec![Robot::Paper, Robot::TwoLinkUrdf, Robot::Ur5, Robot::Panda]),
        samples in 20usize..400,
        trials in 0usize..=2,
        runs in prop::collection::vec(run_choice(), 1..=3),
        seeds in prop::option::weighted(0.2, 2usize..=3),
    ) {
        let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
        // Dense steps at robot scale take long (O((N·NQ)³)): keep them small.
        let samples = if runs.iter().any(|r| r.solver == SolverSpec::Dense) { samples.min(600 / robot.nq()) } else { samples };
        let s = scenario(robot, samples, trials, &runs, seeds);
        let case = (robot, samples, trials, &runs, seeds);
        qilc::memory::set_limit(None);
        let estimate = s.memory_needed().unwrap();
        qilc::memory::set_limit(Some(estimate as u64));
        let (out, heap, time) = measured(|| run(&s));
        qilc::memory::set_limit(None);
        eprintln!(
            "{robot:?} N = {samples} trials = {trials} {:?} seeds {seeds:?}: heap {heap} B of estimate {estimate} B ({:.0} %), {time:.2?}{}",
            runs.iter().map(|r| (r.solver, r.estimator)).collect::<Vec<_>>(),
            100.0 * heap as f64 / estimate as f64,
            out.as_ref().err().map(|e| format!(" — {e}")).unwrap_or_default()
        );
        if let Err(e) = &out {
            prop_assert!(!matches!(e, Error::OutOfMemory { .. }), "refused within its own estimate: {e}\n{case:#?}");
        }
        prop_assert!(heap as u128 <= estimate, "heap grew by {heap} B, past the estimate {estimate} B: {case:#?}");
    }
}

/// Absurd sizes under the machine's real budget: refused within a second, by `check`, `run`
/// and the Monte-Carlo sweep alike.
#[test]
fn absurd_sizes_are_refused_at_once() {
    let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    qilc::memory::set_limit(None);
    let riccati = [RunChoice {
        solver: SolverSpec::Riccati,
        estimator: None,
    }];
    let cases = [
        (100_000_000_000, 2, None),
        (usize::MAX, 2, None),
        (200, 100_000_000, None),
        (200, usize::MAX, None),
        (200, 2, Some(1_000_000_000)),
        (200, 2, Some(usize::MAX)),
        (usize::MAX, usize::MAX, Some(usize::MAX)),
    ];
    let dense = [RunChoice {
        solver: SolverSpec::Dense,
        estimator: None,
    }];
    for robot in [Robot::Paper, Robot::Panda] {
        for ((samples, trials, seeds), runs) in cases
            .iter()
            .map(|c| (*c, &riccati[..]))
            .chain(cases.iter().map(|c| (*c, &dense[..])))
        {
            let s = scenario(robot, samples, trials, runs, seeds);
            let estimate = s.memory_needed().unwrap();
            for (what, out, time) in [
                {
                    let (o, _, t) = measured(|| s.check());
                    ("check", o, t)
                },
                {
                    let (o, _, t) = measured(|| run(&s));
                    ("run", o, t)
                },
            ] {
                assert!(
                    matches!(out, Err(Error::OutOfMemory { bytes, .. }) if bytes == estimate),
                    "{robot:?} N = {samples}, trials = {trials}, seeds = {seeds:?}: {what} gave {out:?}"
                );
                assert!(time < Duration::from_secs(1), "{what} took {time:?}");
            }
        }
    }
}
