//! Property-based tests (proptest) of every input qilc reads: whatever the input, the outcome
//! is `Ok` or a typed `qilc::Error` — never a panic, never a NaN or an infinity in an `Ok`
//! output, never a changed file on error.
//!
//! * scenario TOML: mutations of every preset (deleted fields, changed types, extreme and
//!   non-finite numbers, wrong list lengths, unknown keys, truncation, bytes that are not
//!   UTF-8), checked, and a share of them run on a shrunk grid (N ≤ 200, ≤ 2 trials, ≤ 2
//!   Monte-Carlo seeds);
//! * the CSV readers (`u`, `y`, reference files, [`qilc::table::read_columns`]): truncation at
//!   every byte, swapped and extra columns, blank lines, CRLF, decimal commas, duplicated
//!   headers, huge, tiny and malformed values;
//! * the `qilc step` state file: mutations and truncation, then a learning step; and the
//!   command line itself on mutated state, input and measurement files (on error the state and
//!   the output file keep their bytes);
//! * the URDF loader on mutated shipped robots;
//! * library entry points: `Grid`, `Weights`, `Pd`, `Constraints`, the UKF and joint-estimator
//!   settings, and the Riccati, dense, IPM and Clarabel steps with random numbers.
//!
//! One module per family of properties (scenarios, CSV files, learning state, `qilc step`,
//! URDF, library entry points, and the regressions they found); `harness` holds the checks
//! and settings every property shares and `toml_mutations` the mutations of TOML and bytes.
//!
//! Case counts are set per property (the whole binary runs in about a minute with
//! `cargo test --release`); the standard `PROPTEST_CASES` environment variable replaces them
//! for every property, e.g. `PROPTEST_CASES=5000 cargo test --release --test properties`.

mod cli_step;
mod csv_files;
mod entry_points;
mod harness;
mod learning_state;
mod regressions;
mod scenarios;
mod toml_mutations;
mod urdf;
