//! The paper's planar 2-link arm (eq. 69–70).
//!
//! ```text
//! m11 = m1 lc1² + m2 (l1² + lc2² + 2 l1 lc2 cos q2) + I1 + I2
//! m12 = m21 = m2 (lc2² + l1 lc2 cos q2) + I2        (the paper prints "+ l2": a typo for I2)
//! m22 = m2 lc2² + I2
//! h   = −m2 l1 lc2 sin q2
//! C   = [[h q̇2, h q̇1 + h q̇2], [−h q̇1, 0]]
//! d1  = (m1 lc1 + m2 l1) g cos q1 + m2 lc2 g cos(q1 + q2)
//! d2  = m2 lc2 g cos(q1 + q2)
//! ```
//!
//! `q1` is measured from the horizontal, `q2` relative to link 1, gravity along −y. The uncertain
//! parameters are `θ = [I1, I2]`, the link inertias about their centres of mass.

use nalgebra::{SMatrix, SVector};

use super::{Manipulator, Scalar};

/// Geometry and masses of the 2-link arm; the inertias `[I1, I2]` are the parameters `θ`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwoLinkArm {
    /// Link masses `m1, m2` (kg).
    pub m: [f64; 2],
    /// Length of link 1 `l1` (m) (link 2's length does not enter the dynamics).
    pub l1: f64,
    /// Centre-of-mass distances `lc1, lc2` (m).
    pub lc: [f64; 2],
    /// Link inertias about the centres of mass `I1, I2` (kg·m²): the parameters θ.
    pub inertia: [f64; 2],
    /// Gravitational acceleration `g` (m/s²).
    pub g: f64,
}

impl TwoLinkArm {
    /// The parameters used throughout (docs/design.md#the-papers-simulations; the paper gives no table):
    /// `m1 = m2 = 1 kg`, `l1 = 1 m`, `lc1 = lc2 = 0.5 m`, `I1 = I2 = 1/12 kg·m²`, `g = 9.81`.
    ///
    /// ```
    /// use qilc::prelude::*;
    /// let arm = TwoLinkArm::paper();
    /// assert_eq!(arm.parameters()[1], 1.0 / 12.0);
    /// ```
    pub fn paper() -> Self {
        Self {
            m: [1.0, 1.0],
            l1: 1.0,
            lc: [0.5, 0.5],
            inertia: [1.0 / 12.0, 1.0 / 12.0],
            g: 9.81,
        }
    }

    /// The same arm with other inertias `[I1, I2]` (e.g. a nominal model that is wrong).
    pub fn with_inertias(mut self, inertia: [f64; 2]) -> Self {
        self.inertia = inertia;
        self
    }
}

impl Manipulator<2, 4> for TwoLinkArm {
    fn parameters(&self) -> &[f64] {
        &self.inertia
    }

    fn parameter_names(&self) -> Vec<String> {
        vec!["I1".into(), "I2".into()]
    }

    fn mass_matrix<D: Scalar>(&self, q: &SVector<D, 2>, theta: &[D]) -> SMatrix<D, 2, 2> {
        let [m1, m2] = self.m;
        let [lc1, lc2] = self.lc;
        let l1 = self.l1;
        let c2 = q[1].cos();
        let m22 = theta[1] + m2 * lc2 * lc2;
        let m12 = c2 * (m2 * l1 * lc2) + theta[1] + m2 * lc2 * lc2;
        let m11 = c2 * (2.0 * m2 * l1 * lc2)
            + (m1 * lc1 * lc1 + m2 * (l1 * l1 + lc2 * lc2))
            + theta[0]
            + theta[1];
        SMatrix::from([[m11, m12], [m12, m22]])
    }

    fn bias<D: Scalar>(
        &self,
        q: &SVector<D, 2>,
        qd: &SVector<D, 2>,
        _theta: &[D],
    ) -> SVector<D, 2> {
        let [m1, m2] = self.m;
        let [lc1, lc2] = self.lc;
        let l1 = self.l1;
        let h = q[1].sin() * (-m2 * l1 * lc2);
        // C q̇ with C = [[h q̇2, h q̇1 + h q̇2], [−h q̇1, 0]]
        let c1 = h * qd[1] * qd[0] + h * (qd[0] + qd[1]) * qd[1];
        let c2 = -h * qd[0] * qd[0];
        let g12 = (q[0] + q[1]).cos() * (m2 * lc2 * self.g);
        let d1 = q[0].cos() * ((m1 * lc1 + m2 * l1) * self.g) + g12;
        SVector::from([c1 + d1, c2 + g12])
    }
}
