use nalgebra::SVector;
use qilc::ilc::{Constraints, Qp};
use qilc::prelude::*;
use std::time::Instant;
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
    for n in [200usize, 500, 1000, 2000] {
        let s = step(n);
        let p = s.problem();
        let qp = Qp::new(s.constraints()).unwrap();
        let reps = 10;
        let (c0, w0) = (cpu_ns(), Instant::now());
        for _ in 0..reps {
            StepSolver::<2, 4>::solve(&qp, &p).unwrap();
        }
        let (c, w) = (
            (cpu_ns() - c0) as f64 / reps as f64 / 1e6,
            w0.elapsed().as_secs_f64() * 1e3 / reps as f64,
        );
        println!("N {n}: cpu {c:.1} ms, wall {w:.1} ms per solve");
    }
}
