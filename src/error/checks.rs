//! The small checks fallible functions share: positive and non-negative settings, finite
//! samples, per-joint settings, and the formatting of byte counts in messages.

use super::{Error, Result};

/// Formatting of byte counts in messages (`1.5 GiB`).
pub(crate) fn human_bytes(b: u128) -> String {
    let units = ["B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"];
    let mut v = b as f64;
    let mut k = 0;
    while v >= 1024.0 && k + 1 < units.len() {
        v /= 1024.0;
        k += 1;
    }
    format!("{v:.1} {}", units[k])
}

/// Check that a scalar setting is finite and strictly positive.
pub(crate) fn positive(name: &'static str, value: f64) -> Result<f64> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(Error::InvalidParameter {
            name,
            value,
            reason: "must be finite and > 0",
        })
    }
}

/// Check that a scalar setting is finite and non-negative.
pub(crate) fn non_negative(name: &'static str, value: f64) -> Result<f64> {
    if value.is_finite() && value >= 0.0 {
        Ok(value)
    } else {
        Err(Error::InvalidParameter {
            name,
            value,
            reason: "must be finite and ≥ 0",
        })
    }
}

/// Check each entry of a per-joint (`state = false`) or per-state setting with `check`
/// ([`positive`], [`non_negative`]), naming the component that fails.
pub(crate) fn per_component<'a>(
    name: &'static str,
    state: bool,
    values: impl IntoIterator<Item = &'a f64>,
    check: fn(&'static str, f64) -> Result<f64>,
) -> Result<()> {
    for (j, &v) in values.into_iter().enumerate() {
        if let Err(Error::InvalidParameter { reason, .. }) = check(name, v) {
            return Err(Error::InvalidComponent {
                name,
                component: j.into(),
                state,
                value: v,
                reason,
            });
        }
    }
    Ok(())
}

/// Check that every entry of a sequence of vectors is finite.
pub(crate) fn check_finite<'a, I, const N: usize>(what: &'static str, samples: I) -> Result<()>
where
    I: IntoIterator<Item = &'a nalgebra::SVector<f64, N>>,
{
    for (sample, v) in samples.into_iter().enumerate() {
        if let Some(component) = v.iter().position(|x| !x.is_finite()) {
            return Err(Error::NonFiniteInput {
                what,
                sample,
                component: component.into(),
            });
        }
    }
    Ok(())
}

/// Accept only an empty saved state (for schedules and estimators that keep none).
pub(crate) fn no_state(name: &'static str, state: &[f64]) -> Result<()> {
    if state.is_empty() {
        Ok(())
    } else {
        Err(Error::InvalidParameter {
            name,
            value: state.len() as f64,
            reason: "this keeps no state: the saved state must be empty",
        })
    }
}

/// Check that every entry of one vector (sample `sample` of `what`) is finite.
pub(crate) fn check_finite_slice(what: &'static str, sample: usize, v: &[f64]) -> Result<()> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(component) => Err(Error::NonFiniteInput {
            what,
            sample,
            component: component.into(),
        }),
        None => Ok(()),
    }
}
