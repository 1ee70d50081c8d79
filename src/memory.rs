//! Memory guards: a computation that would need more memory than the machine has is refused
//! with [`Error::OutOfMemory`] naming the bytes, before anything is allocated (instead of
//! growing until the operating system kills the process).
//!
//! The budget is the environment variable `QILC_MEMORY_LIMIT` (bytes) when set, else the
//! system's available memory (`MemAvailable` of `/proc/meminfo` on Linux), else 8 GiB.

use crate::error::{Error, Result};

/// The memory budget in bytes (see the module docs).
pub fn available() -> u64 {
    if let Some(v) = std::env::var_os("QILC_MEMORY_LIMIT")
        .and_then(|v| v.to_str().and_then(|s| s.trim().parse::<u64>().ok()))
    {
        return v;
    }
    std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("MemAvailable:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|kb| kb.parse::<u64>().ok())
                .map(|kb| kb * 1024)
        })
        .unwrap_or(8 << 30)
}

/// Refuse `bytes` for `what` beyond the budget ([`Error::OutOfMemory`]).
///
/// ```
/// assert!(qilc::memory::check("a small matrix", 1 << 10).is_ok());
/// let e = qilc::memory::check("an impossible matrix", u128::MAX).unwrap_err();
/// assert!(matches!(e, qilc::Error::OutOfMemory { .. }), "{e}");
/// ```
pub fn check(what: &'static str, bytes: u128) -> Result<()> {
    let available = available();
    if bytes > u128::from(available) {
        return Err(Error::OutOfMemory {
            what,
            bytes,
            available,
        });
    }
    Ok(())
}

/// Bytes of `count` values of `size` bytes each, without overflow.
pub fn bytes(count: u128, size: usize) -> u128 {
    count.saturating_mul(size as u128)
}
