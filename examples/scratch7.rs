use clarabel::solver::*;
use nalgebra::SVector;
use qilc::ilc::{Constraints, Qp};
use qilc::prelude::*;
include!("/tmp/qp-scratch/common.rs");
fn cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .unwrap()
        .split_whitespace()
        .next()
        .unwrap()
        .parse()
        .unwrap()
}
fn main() {
    let s = step(1000);
    let p = s.problem();
    let qp = Qp::new(s.constraints()).unwrap();
    let d = qp.assemble(&p).unwrap();
    let mk = |name: &'static str,
              rel: f64,
              abs: f64,
              on: bool|
     -> (&'static str, Box<dyn Fn(&mut DefaultSettingsBuilder<f64>)>) {
        (
            name,
            Box::new(move |b: &mut DefaultSettingsBuilder<f64>| {
                b.iterative_refinement_enable(on)
                    .iterative_refinement_reltol(rel)
                    .iterative_refinement_abstol(abs);
            }),
        )
    };
    let mut variants = vec![];
    for _ in 0..2 {
        variants.push(mk("default", 1e-13, 1e-12, true));
        variants.push(mk("rel1e-10", 1e-10, 1e-10, true));
        variants.push(mk("rel1e-8", 1e-8, 1e-9, true));
        variants.push(mk("off", 1e-13, 1e-12, false));
    }
    for (name, f) in variants {
        let mut b = DefaultSettingsBuilder::default();
        b.verbose(false);
        f(&mut b);
        let st = b.build().unwrap();
        let c0 = cpu_ns();
        let mut it = 0;
        let mut status = SolverStatus::Unsolved;
        for _ in 0..8 {
            let mut solver =
                DefaultSolver::new(&d.p, &d.q, &d.a, &d.b, &d.cones, st.clone()).unwrap();
            solver.solve();
            it = solver.solution.iterations;
            status = solver.solution.status;
        }
        println!(
            "{name}: cpu {:.1} ms iters {it} {status:?}",
            (cpu_ns() - c0) as f64 / 8e6
        );
    }
}
