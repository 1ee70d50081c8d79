//! Memory guards: a computation that would need more memory than the machine has is refused
//! with [`Error::OutOfMemory`] naming the bytes, before anything is allocated (instead of
//! growing until the operating system kills the process).
//!
//! The budget is, in this order: the limit an embedding program set with [`set_limit`]; the
//! environment variable `QILC_MEMORY_LIMIT` (bytes) when set; the system's available memory
//! (`MemAvailable` of `/proc/meminfo` on Linux); else 8 GiB.

use std::sync::atomic::{AtomicU64, Ordering};

use crate::error::{Error, Result};

/// The limit set by [`set_limit`]; `u64::MAX` for none.
static LIMIT: AtomicU64 = AtomicU64::new(u64::MAX);

/// Set the memory budget of this process to `bytes` (`None`: back to `QILC_MEMORY_LIMIT` or
/// the available memory). Unlike the environment variable it is safe to change while other
/// threads run; every guard checked afterwards uses it.
///
/// ```
/// qilc::memory::set_limit(Some(1 << 20));
/// assert_eq!(qilc::memory::available(), 1 << 20);
/// assert!(qilc::memory::check("a 2 MiB buffer", 2 << 20).is_err());
/// qilc::memory::set_limit(None);
/// ```
pub fn set_limit(bytes: Option<u64>) {
    LIMIT.store(bytes.unwrap_or(u64::MAX), Ordering::Relaxed);
}

/// The memory budget in bytes (see the module docs).
pub fn available() -> u64 {
    let set = LIMIT.load(Ordering::Relaxed);
    if set != u64::MAX {
        return set;
    }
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
    check_within(what, bytes, available())
}

/// Refuse `bytes` for `what` beyond an explicit budget of `available` bytes
/// ([`Error::OutOfMemory`] naming both).
///
/// ```
/// use qilc::{Error, memory::check_within};
/// assert!(check_within("a buffer", 1000, 1000).is_ok());
/// let e = check_within("a buffer", 1001, 1000).unwrap_err();
/// assert!(matches!(e, Error::OutOfMemory { bytes: 1001, available: 1000, .. }), "{e}");
/// ```
pub fn check_within(what: &'static str, bytes: u128, available: u64) -> Result<()> {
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
