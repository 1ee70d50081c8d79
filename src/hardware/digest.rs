//! The digest of a feed-forward input and the first sample where two inputs differ (the
//! check that a step is given the input the last step emitted).

/// FNV-1a (64 bit) of an input's sample count, widths and the bit patterns of its values, as
/// 16 hex digits. Equal for the input a step emitted and the same input read back from its CSV
/// file (the CSV writer prints every `f64` so that it parses back to the same bits).
pub fn input_digest(u: &[Vec<f64>]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bytes: [u8; 8]| {
        for b in bytes {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    eat((u.len() as u64).to_le_bytes());
    for row in u {
        eat((row.len() as u64).to_le_bytes());
        for v in row {
            eat(v.to_bits().to_le_bytes());
        }
    }
    format!("{h:016x}")
}

/// The first `(sample, joint, a, b)` where two inputs differ (`a` from `expected`), if any;
/// a missing sample or joint reads as NaN.
pub(super) fn first_difference(
    expected: &[Vec<f64>],
    found: &[Vec<f64>],
) -> Option<(usize, crate::error::JointId, f64, f64)> {
    let rows = expected.len().max(found.len());
    (0..rows).find_map(|t| {
        let (a, b) = (expected.get(t), found.get(t));
        let width = a.map_or(0, Vec::len).max(b.map_or(0, Vec::len));
        (0..width).find_map(|j| {
            let x = a.and_then(|r| r.get(j)).copied().unwrap_or(f64::NAN);
            let y = b.and_then(|r| r.get(j)).copied().unwrap_or(f64::NAN);
            (x.to_bits() != y.to_bits()).then_some((t, j.into(), x, y))
        })
    })
}
