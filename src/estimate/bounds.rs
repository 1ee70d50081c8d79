//! Physical bounds on the parameter estimate θ̂, imposed as a projection of each trial's final
//! estimate onto the physically possible set (docs/design.md#bounded-and-checked-estimates).
//!
//! The set `C` is an intersection of simple constraints found from the parameters' names
//! ([`Manipulator::parameter_names`](crate::model::Manipulator::parameter_names)):
//!
//! ```text
//! payload:    m_min ≤ m ≤ m_max,        ‖m c‖ ≤ m · r_max            (c within r_max of the tip)
//! motors:     armature_j ≥ 0,  viscous_j ≥ 0,  coulomb_j ≥ 0
//! masses:     <link>_mass ≥ m_min,  <link>_m ≥ m_min
//! inertias:   I_xx, I_yy, I_zz ≥ 0  and  I_xx ≤ I_yy + I_zz (and cyclic)   (a link whose three
//!             diagonal entries are all in θ)
//! ```
//!
//! The projection `θ ← Π_C(θ)`: the box constraints are clamps; the payload's first moment is
//! scaled back onto the ball, `m c ← m c · m r_max / ‖m c‖`; a violated triangle inequality
//! `I_a − I_b − I_c = δ > 0` moves the three entries by the least-squares step onto its plane,
//! `(I_a, I_b, I_c) ← (I_a − δ/3, I_b + δ/3, I_c + δ/3)`, repeated over the three inequalities
//! until none is violated by more than 1e-12 relative. Where `θ ∈ C` the projection returns it
//! bit for bit: bounds that do not act change nothing.

use crate::error::{Error, Result};

/// The bounds' values; every field has a documented default ([`Default`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoundValues {
    /// Largest payload mass `m_max` (kg). Default 20 kg.
    pub payload_mass_max: f64,
    /// Smallest mass of a payload or a link `m_min` (kg), > 0 (the parallel-axis terms divide by
    /// `m`). Default 1e-6 kg.
    pub mass_min: f64,
    /// Largest distance `r_max` of the payload's centre of mass from the tip frame's origin
    /// (m). Default 0.5 m.
    pub payload_radius: f64,
}

impl Default for BoundValues {
    fn default() -> Self {
        Self {
            payload_mass_max: 20.0,
            mass_min: 1e-6,
            payload_radius: 0.5,
        }
    }
}

impl BoundValues {
    /// Check the values: finite, `m_min > 0`, `m_max ≥ m_min`, `r_max ≥ 0` (the error names the
    /// field).
    pub fn validate(&self) -> Result<()> {
        let bad = |name: &'static str, value: f64, reason: &'static str| {
            Err(Error::InvalidParameter {
                name,
                value,
                reason,
            })
        };
        if !(self.mass_min.is_finite() && self.mass_min > 0.0) {
            return bad("mass_min", self.mass_min, "must be finite and > 0");
        }
        if !(self.payload_mass_max.is_finite() && self.payload_mass_max >= self.mass_min) {
            return bad(
                "payload_mass_max",
                self.payload_mass_max,
                "must be finite and ≥ mass_min",
            );
        }
        if !(self.payload_radius.is_finite() && self.payload_radius >= 0.0) {
            return bad(
                "payload_radius",
                self.payload_radius,
                "must be finite and ≥ 0",
            );
        }
        Ok(())
    }
}

/// One constraint of `C`, on parameter indices.
#[derive(Debug, Clone, PartialEq)]
enum Constraint {
    /// `lo ≤ θ_k ≤ hi`.
    Interval { k: usize, lo: f64, hi: f64 },
    /// `‖θ_mc‖ ≤ θ_m · r`.
    Ball { m: usize, mc: [usize; 3], r: f64 },
    /// `I_a ≤ I_b + I_c` for the three permutations of a link's diagonal.
    Triangle { diag: [usize; 3] },
}

/// The physically possible set `C` of one model's θ and its projection (see the module docs).
///
/// ```
/// use qilc::estimate::{BoundValues, ParameterBounds};
/// let names: Vec<String> = ["payload_mass", "payload_mcx", "payload_mcy", "payload_mcz"]
///     .map(String::from)
///     .to_vec();
/// let bounds = ParameterBounds::from_names(&names, &BoundValues::default())?;
/// let mut theta = [1.5, 0.0, 0.0, 2.05]; // c_z = 1.37 m: beyond the 0.5 m radius
/// assert!(bounds.project(&mut theta));
/// assert!((theta[3] - 0.75).abs() < 1e-12); // m · r_max
/// let mut inside = [1.5, 0.0, 0.0, 0.075];
/// assert!(!bounds.project(&mut inside));
/// # Ok::<(), qilc::Error>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct ParameterBounds {
    constraints: Vec<Constraint>,
    count: usize,
}

impl ParameterBounds {
    /// No constraint on `count` parameters.
    pub fn none(count: usize) -> Self {
        Self {
            constraints: Vec::new(),
            count,
        }
    }

    /// The constraints of the parameters named `names` (the naming of
    /// [`SerialChain`](crate::model::serial::SerialChain): `payload_mass`, `payload_mc{x,y,z}`,
    /// `armature_*`, `viscous_*`, `coulomb_*`, `<link>_mass`, `<link>_{m,ixx,iyy,izz}`); names
    /// of no known kind (the 2-link arm's `I1`, `I2`) get none.
    pub fn from_names(names: &[String], values: &BoundValues) -> Result<Self> {
        values.validate()?;
        let index = |n: &str| names.iter().position(|s| s == n);
        let mut constraints = Vec::new();
        for (k, name) in names.iter().enumerate() {
            if name == "payload_mass" {
                constraints.push(Constraint::Interval {
                    k,
                    lo: values.mass_min,
                    hi: values.payload_mass_max,
                });
            } else if ["armature_", "viscous_", "coulomb_"]
                .iter()
                .any(|p| name.starts_with(p))
                || ["_ixx", "_iyy", "_izz"].iter().any(|s| name.ends_with(s))
            {
                constraints.push(Constraint::Interval {
                    k,
                    lo: 0.0,
                    hi: f64::INFINITY,
                });
            } else if name.ends_with("_mass") || name.ends_with("_m") {
                constraints.push(Constraint::Interval {
                    k,
                    lo: values.mass_min,
                    hi: f64::INFINITY,
                });
            }
            if let Some(link) = name.strip_suffix("_ixx")
                && let (Some(b), Some(c)) =
                    (index(&format!("{link}_iyy")), index(&format!("{link}_izz")))
            {
                constraints.push(Constraint::Triangle { diag: [k, b, c] });
            }
        }
        if let (Some(m), Some(x), Some(y), Some(z)) = (
            index("payload_mass"),
            index("payload_mcx"),
            index("payload_mcy"),
            index("payload_mcz"),
        ) {
            constraints.push(Constraint::Ball {
                m,
                mc: [x, y, z],
                r: values.payload_radius,
            });
        }
        Ok(Self {
            constraints,
            count: names.len(),
        })
    }

    /// The number of parameters the bounds are for.
    pub fn count(&self) -> usize {
        self.count
    }

    /// Whether `theta` is in `C` (to a relative 1e-12 on the triangle inequalities).
    pub fn contains(&self, theta: &[f64]) -> bool {
        let mut copy = theta.to_vec();
        !self.project(&mut copy)
    }

    /// `θ ← Π_C(θ)` (module docs); returns whether anything changed. `theta` must hold
    /// [`count`](Self::count) values (shorter: the constraints beyond it are skipped).
    pub fn project(&self, theta: &mut [f64]) -> bool {
        let mut changed = false;
        let n = theta.len();
        // Boxes first (the ball uses the clamped mass), then the ball, then the triangles.
        for c in &self.constraints {
            if let Constraint::Interval { k, lo, hi } = *c
                && k < n
            {
                let v = theta[k].clamp(lo, hi);
                if v != theta[k] {
                    theta[k] = v;
                    changed = true;
                }
            }
        }
        for c in &self.constraints {
            match *c {
                Constraint::Ball { m, mc, r } if mc.iter().chain([&m]).all(|&i| i < n) => {
                    let norm = mc.iter().map(|&i| theta[i] * theta[i]).sum::<f64>().sqrt();
                    let limit = theta[m] * r;
                    if norm > limit {
                        let s = limit / norm;
                        for &i in &mc {
                            theta[i] *= s;
                        }
                        changed = true;
                    }
                }
                Constraint::Triangle { diag } if diag.iter().all(|&i| i < n) => {
                    for _ in 0..64 {
                        let mut worst = 0.0f64;
                        for a in 0..3 {
                            let (ia, ib, ic) = (diag[a], diag[(a + 1) % 3], diag[(a + 2) % 3]);
                            let scale = theta[ia].abs() + theta[ib].abs() + theta[ic].abs();
                            let delta = theta[ia] - theta[ib] - theta[ic];
                            if delta > 1e-12 * scale {
                                theta[ia] -= delta / 3.0;
                                theta[ib] += delta / 3.0;
                                theta[ic] += delta / 3.0;
                                changed = true;
                                worst = worst.max(delta / scale.max(f64::MIN_POSITIVE));
                            }
                        }
                        if worst == 0.0 {
                            break;
                        }
                    }
                }
                _ => {}
            }
        }
        changed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn payload_mass_is_clamped_and_the_centre_pulled_into_the_ball() {
        let b = ParameterBounds::from_names(
            &names(&["payload_mass", "payload_mcx", "payload_mcy", "payload_mcz"]),
            &BoundValues {
                payload_mass_max: 3.0,
                ..BoundValues::default()
            },
        )
        .unwrap();
        let mut t = [8.0, 3.0, 0.0, 4.0];
        assert!(b.project(&mut t));
        assert_eq!(t[0], 3.0);
        // ‖mc‖ = 5 → m r = 1.5, direction kept.
        assert!((t[1] - 0.9).abs() < 1e-12 && (t[3] - 1.2).abs() < 1e-12);
        assert!(b.contains(&t));
    }

    #[test]
    fn motor_terms_are_non_negative_and_inside_values_are_untouched() {
        let b = ParameterBounds::from_names(
            &names(&["armature_j1", "viscous_j1", "coulomb_j1", "I1"]),
            &BoundValues::default(),
        )
        .unwrap();
        let mut t = [-0.1, 0.2, -3.0, -7.0];
        assert!(b.project(&mut t));
        assert_eq!(t, [0.0, 0.2, 0.0, -7.0]);
        let mut inside = [0.1, 0.2, 0.3, 0.4];
        let bits = inside.map(f64::to_bits);
        assert!(!b.project(&mut inside));
        assert_eq!(inside.map(f64::to_bits), bits);
    }

    #[test]
    fn triangle_inequalities_hold_after_the_projection() {
        let b = ParameterBounds::from_names(
            &names(&["l_ixx", "l_iyy", "l_izz"]),
            &BoundValues::default(),
        )
        .unwrap();
        let mut t = [5.0, 1.0, 1.0];
        assert!(b.project(&mut t));
        assert!(t[0] <= t[1] + t[2] + 1e-9, "{t:?}");
        assert!(t[1] <= t[0] + t[2] && t[2] <= t[0] + t[1]);
        // The least-squares step onto I_xx = I_yy + I_zz: δ = 3 moves each by 1.
        assert!((t[0] - 4.0).abs() < 1e-12 && (t[1] - 2.0).abs() < 1e-12);
    }

    #[test]
    fn bad_values_are_refused_by_name() {
        let e = BoundValues {
            payload_radius: -1.0,
            ..BoundValues::default()
        }
        .validate()
        .unwrap_err();
        assert!(e.to_string().contains("payload_radius"), "{e}");
    }
}
