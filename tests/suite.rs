//! The integration tests as one binary: one link and one set of generic instances for all of
//! them instead of one per file (each file is still its own module, named as before: run one
//! with `cargo test --release --test suite cli::`). `tests/limits.rs`, whose counting global
//! allocator must see its own allocations only, and the property tests (`tests/properties/`)
//! are binaries of their own. tests/architecture.rs checks that every file here is listed.

#[path = "common/mod.rs"]
mod common;

#[path = "ad.rs"]
mod ad;
#[path = "analysis.rs"]
mod analysis;
#[path = "architecture.rs"]
mod architecture;
#[path = "cli.rs"]
mod cli;
#[path = "delay.rs"]
mod delay;
#[path = "estimate_check.rs"]
mod estimate_check;
#[path = "estimation.rs"]
mod estimation;
#[path = "friction.rs"]
mod friction;
#[path = "ilc.rs"]
mod ilc;
#[path = "ipm.rs"]
mod ipm;
#[path = "ipm_regressions.rs"]
mod ipm_regressions;
#[path = "joint_messages.rs"]
mod joint_messages;
#[path = "kinematics.rs"]
mod kinematics;
#[path = "laws.rs"]
mod laws;
#[path = "logs.rs"]
mod logs;
#[path = "model.rs"]
mod model;
#[path = "motor.rs"]
mod motor;
#[path = "qp.rs"]
mod qp;
#[path = "reference_limits.rs"]
mod reference_limits;
#[path = "reference_signal.rs"]
mod reference_signal;
#[path = "reference_step.rs"]
mod reference_step;
#[path = "reliability.rs"]
mod reliability;
#[path = "robots.rs"]
mod robots;
#[path = "serial.rs"]
mod serial;
#[path = "soft_constraints.rs"]
mod soft_constraints;
#[path = "supervisor.rs"]
mod supervisor;
#[path = "task_space.rs"]
mod task_space;
#[path = "task_two_link.rs"]
mod task_two_link;
#[path = "workflow.rs"]
mod workflow;
