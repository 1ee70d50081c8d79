//! What every property shares: the case count and shrink-time configuration, the memory
//! budget, and the checks (no panic, finite numbers) with the failing input shown.

use std::fmt::Debug;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::PathBuf;

use proptest::prelude::*;
use proptest::test_runner::TestCaseError;

/// `cases` unless `PROPTEST_CASES` is set (then proptest's own reading of it stands).
pub(crate) fn config(cases: u32) -> ProptestConfig {
    let mut c = ProptestConfig::default();
    if std::env::var_os("PROPTEST_CASES").is_none() {
        c.cases = cases;
    }
    // A failing property shrinks for at most 30 s, so CI reports instead of hanging.
    c.max_shrink_time = 30_000;
    // Found failures are kept as regression unit tests in the sources, not in files.
    c.failure_persistence = None;
    c
}

/// The memory budget of every property: whatever a mutation asks for, nothing here may take
/// more than 2 GiB (the machine is shared). Set once, to the same value, by every property.
pub(crate) fn budget() {
    qilc::memory::set_limit(Some(2 << 30));
}

/// Run `f`, turning a panic into a test failure that shows the input.
pub(crate) fn no_panic<T>(
    what: &str,
    input: &dyn Debug,
    f: impl FnOnce() -> T,
) -> Result<T, TestCaseError> {
    catch_unwind(AssertUnwindSafe(f)).map_err(|p| {
        let msg = p
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_default();
        TestCaseError::fail(format!("{what} panicked: {msg}\ninput: {input:#?}"))
    })
}

/// Fail unless every number is finite.
pub(crate) fn finite<'a>(
    what: &str,
    values: impl IntoIterator<Item = &'a f64>,
    input: &dyn Debug,
) -> Result<(), TestCaseError> {
    for (i, v) in values.into_iter().enumerate() {
        if !v.is_finite() {
            return Err(TestCaseError::fail(format!(
                "{what}: value {i} is {v} in an Ok output\ninput: {input:#?}"
            )));
        }
    }
    Ok(())
}

/// Fail unless every number of every row is finite.
pub(crate) fn finite_rows(
    what: &str,
    rows: &[Vec<f64>],
    input: &dyn Debug,
) -> Result<(), TestCaseError> {
    finite(what, rows.iter().flatten(), input)
}

/// A fresh directory under the system's temporary directory.
pub(crate) fn tmp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("qilc-prop-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}
