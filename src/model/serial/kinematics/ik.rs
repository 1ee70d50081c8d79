//! Inverse kinematics: damped least squares (Levenberg–Marquardt) with joint limits as an
//! active set, task masks for arms with fewer than six joints, a null-space pull toward a home
//! pose, and paths solved sample to sample (see the module docs of `kinematics`).

use nalgebra::{SMatrix, SVector, Vector3};

use super::Frame;
use super::pose::{Pose, right_jacobian_inverse};
use crate::error::{Error, Result};
use crate::model::serial::SerialChain;

/// The largest step of one IK iteration per joint (rad, or m for a prismatic joint).
const MAX_STEP: f64 = 0.5;
/// The damping λ is kept in `[LAMBDA_MIN, LAMBDA_MAX]`; reaching the top means no step helps.
const LAMBDA_MIN: f64 = 1e-15;
const LAMBDA_MAX: f64 = 1e10;
/// A step below this (∞-norm, rad or m) is no progress: the solver has stalled.
const STEP_MIN: f64 = 1e-14;
/// The null-space pull acts while the error is above this multiple of the tolerances.
const PULL_WHILE_ABOVE: f64 = 1e4;

/// Which components of the 6-D pose error `[x, y, z, rx, ry, rz]` IK controls (position in
/// the root frame's axes; orientation as the components of the rotation error
/// `log(R_t Rᵀ)` about the root frame's axes). *Required* components must reach the
/// tolerances; with [`best_effort`](Self::best_effort) the others are driven as close to zero
/// as the joints left over allow, in the null space of the required ones (they are reported in
/// [`IkSolution`] but not required).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TaskMask {
    required: [bool; 6],
    best_effort: bool,
}

impl TaskMask {
    /// Position and orientation, all six components (arms with six or more joints).
    pub const fn full() -> Self {
        Self {
            required: [true; 6],
            best_effort: false,
        }
    }

    /// Position only; the orientation is free.
    pub const fn position() -> Self {
        Self {
            required: [true, true, true, false, false, false],
            best_effort: false,
        }
    }

    /// Position exactly, then the orientation as close as the remaining joints allow (for arms
    /// with fewer than six joints: the SO-101 gets the tool's pitch and roll at that position).
    pub const fn position_then_orientation() -> Self {
        Self {
            required: [true, true, true, false, false, false],
            best_effort: true,
        }
    }

    /// Any selection `[x, y, z, rx, ry, rz]` of required components; the others are free.
    pub const fn new(required: [bool; 6]) -> Self {
        Self {
            required,
            best_effort: false,
        }
    }

    /// The same required components, with the others pursued as far as the joints allow.
    pub const fn with_best_effort(mut self) -> Self {
        self.best_effort = true;
        self
    }

    /// The default for an arm with `nq` joints: [`full`](Self::full) for six or more,
    /// [`position_then_orientation`](Self::position_then_orientation) for fewer.
    pub const fn for_joints(nq: usize) -> Self {
        if nq >= 6 {
            Self::full()
        } else {
            Self::position_then_orientation()
        }
    }

    /// The required components `[x, y, z, rx, ry, rz]`.
    pub const fn required(&self) -> [bool; 6] {
        self.required
    }

    /// Whether the other components are pursued in the null space.
    pub const fn best_effort(&self) -> bool {
        self.best_effort
    }

    /// The components the solver works on (required, plus the rest with best effort).
    fn worked(&self) -> [bool; 6] {
        self.required.map(|r| r || self.best_effort)
    }
}

/// Settings of [`SerialChain::inverse_kinematics`] (a builder: start from `default()`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkSettings<const NQ: usize> {
    /// Largest position residual accepted (m; default 1e-10, far below any robot's
    /// repeatability and well above the ~1e-15 m rounding of the forward kinematics).
    pub position_tolerance: f64,
    /// Largest orientation residual accepted (rad; default 1e-10).
    pub orientation_tolerance: f64,
    /// Iteration limit (default 200; a reachable pose from a nearby seed takes 3–10, a path
    /// sample 1–4).
    pub max_iterations: usize,
    /// The initial Levenberg–Marquardt damping λ (default 1e-3, in the units of `GᵀG`: m² for
    /// position rows, 1 for orientation rows); it adapts from there.
    pub damping: f64,
    /// The controlled components (default [`TaskMask::for_joints`]`(NQ)`).
    pub mask: TaskMask,
    /// The home pose of the null-space pull (default `None`: the seed `q0` — for a path, the
    /// first seed — so the arm keeps the posture it starts from where the task leaves it free).
    /// Clipped into the limits.
    pub home: Option<SVector<f64, NQ>>,
    /// The null-space pull's gain per iteration, in `[0, 1]` (default 0.02; 0 switches it off).
    pub null_space_gain: f64,
}

impl<const NQ: usize> Default for IkSettings<NQ> {
    fn default() -> Self {
        Self {
            position_tolerance: 1e-10,
            orientation_tolerance: 1e-10,
            max_iterations: 200,
            damping: 1e-3,
            mask: TaskMask::for_joints(NQ),
            home: None,
            null_space_gain: 0.02,
        }
    }
}

impl<const NQ: usize> IkSettings<NQ> {
    /// Set the position (m) and orientation (rad) tolerances.
    pub fn with_tolerances(mut self, position: f64, orientation: f64) -> Self {
        self.position_tolerance = position;
        self.orientation_tolerance = orientation;
        self
    }

    /// Set the iteration limit.
    pub fn with_max_iterations(mut self, n: usize) -> Self {
        self.max_iterations = n;
        self
    }

    /// Set the initial damping λ.
    pub fn with_damping(mut self, lambda: f64) -> Self {
        self.damping = lambda;
        self
    }

    /// Set the controlled components.
    pub fn with_mask(mut self, mask: TaskMask) -> Self {
        self.mask = mask;
        self
    }

    /// Set the home pose of the null-space pull (clipped into the limits when used).
    pub fn with_home(mut self, home: SVector<f64, NQ>) -> Self {
        self.home = Some(home);
        self
    }

    /// Set the null-space pull's gain per iteration.
    pub fn with_null_space_gain(mut self, gain: f64) -> Self {
        self.null_space_gain = gain;
        self
    }

    /// Check the settings: tolerances and damping finite and > 0, at least one iteration, a gain
    /// in `[0, 1]`, a finite home pose, at least one required component.
    pub fn validate(&self) -> Result<()> {
        crate::error::positive("IK position tolerance", self.position_tolerance)?;
        crate::error::positive("IK orientation tolerance", self.orientation_tolerance)?;
        crate::error::positive("IK damping", self.damping)?;
        if self.max_iterations == 0 {
            return Err(Error::InvalidParameter {
                name: "IK max iterations",
                value: 0.0,
                reason: "must be at least 1",
            });
        }
        let g = self.null_space_gain;
        if !(g.is_finite() && (0.0..=1.0).contains(&g)) {
            return Err(Error::InvalidParameter {
                name: "IK null-space gain",
                value: g,
                reason: "must be in [0, 1]",
            });
        }
        if let Some(h) = &self.home {
            crate::error::check_finite("IK home pose", std::iter::once(h))?;
        }
        if !self.mask.required.iter().any(|&r| r) {
            return Err(Error::InvalidParameter {
                name: "IK task mask",
                value: 0.0,
                reason: "must require at least one component",
            });
        }
        Ok(())
    }
}

/// A solved IK target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkSolution<const NQ: usize> {
    /// The joint positions, inside the limits.
    pub q: SVector<f64, NQ>,
    /// `‖p_t − p(q)‖` over all three components (m).
    pub position_residual: f64,
    /// `‖log(R_t R(q)ᵀ)‖` (rad), whether or not the mask controls the orientation.
    pub orientation_residual: f64,
    /// Iterations used.
    pub iterations: usize,
}

/// Why a solve stopped short (turned into [`Error::IkNotConverged`]).
struct Failure {
    residual_m: f64,
    residual_rad: f64,
    iterations: usize,
    limiting: Option<usize>,
}

/// The error and its linear model at one `q`.
struct Eval<const NQ: usize> {
    e: SVector<f64, 6>,
    /// `e(q + Δ) ≈ e − G Δ`.
    g: SMatrix<f64, 6, NQ>,
}

impl<const NQ: usize> SerialChain<NQ> {
    /// Joint positions that put `frame` at `target`, starting from `q0` (module docs). Errors:
    /// invalid settings ([`IkSettings::validate`]), a non-finite `q0`
    /// ([`Error::NonFiniteInput`]), a target that is not a pose ([`Error::InvalidPose`]), and a
    /// target not reached ([`Error::IkNotConverged`], with the residual and the limiting joint).
    pub fn inverse_kinematics(
        &self,
        frame: &Frame,
        target: &Pose,
        q0: &SVector<f64, NQ>,
        settings: &IkSettings<NQ>,
    ) -> Result<IkSolution<NQ>> {
        settings.validate()?;
        crate::error::check_finite("IK seed q0", std::iter::once(q0))?;
        target.check(None)?;
        let home = settings.home.unwrap_or(*q0);
        self.solve_ik(frame, target, q0, &home, settings)
            .map_err(|f| self.ik_error(f, None))
    }

    /// IK along a path of target poses, each sample seeded with the previous solution (the
    /// first with `q0`), so the joint path stays on one branch and is continuous where the
    /// poses are. Errors as [`inverse_kinematics`](Self::inverse_kinematics), naming the
    /// sample (0-based) that fails.
    pub fn inverse_kinematics_path(
        &self,
        frame: &Frame,
        targets: &[Pose],
        q0: &SVector<f64, NQ>,
        settings: &IkSettings<NQ>,
    ) -> Result<Vec<IkSolution<NQ>>> {
        settings.validate()?;
        crate::error::check_finite("IK seed q0", std::iter::once(q0))?;
        for (k, t) in targets.iter().enumerate() {
            t.check(Some(k))?;
        }
        let home = settings.home.unwrap_or(*q0);
        let mut out = Vec::with_capacity(targets.len());
        let mut seed = *q0;
        for (k, t) in targets.iter().enumerate() {
            let sol = self
                .solve_ik(frame, t, &seed, &home, settings)
                .map_err(|f| self.ik_error(f, Some(k)))?;
            seed = sol.q;
            out.push(sol);
        }
        Ok(out)
    }

    fn ik_error(&self, f: Failure, sample: Option<usize>) -> Error {
        Error::IkNotConverged {
            sample,
            residual_mm: f.residual_m * 1e3,
            residual_deg: f.residual_rad.to_degrees(),
            iterations: f.iterations,
            limiting_joint: f
                .limiting
                .map(|j| crate::error::JointId::named(j, self.info.joints[j].name.clone())),
        }
    }

    /// The error and its model `G = [J_v; J_r⁻¹(φ) J_ω]` at `q`.
    fn ik_eval(&self, frame: &Frame, target: &Pose, q: &SVector<f64, NQ>) -> Eval<NQ> {
        let (pose, jac) = self.frame_jacobian(frame, q);
        let e = pose.error_to(target);
        let jr = right_jacobian_inverse(&Vector3::new(e[3], e[4], e[5]));
        let mut g = jac;
        let jw = jr * jac.fixed_rows::<3>(3);
        g.fixed_rows_mut::<3>(3).copy_from(&jw);
        Eval { e, g }
    }

    /// [`solve_ik_once`](Self::solve_ik_once), and in best-effort mode, when the best-effort
    /// components are not reached, once more from there with all worked components as one
    /// least-squares task (which may step off the required ones on the way and so get past a
    /// joint limit the prioritised steps stop at); that result is kept only if it converges.
    fn solve_ik(
        &self,
        frame: &Frame,
        target: &Pose,
        q0: &SVector<f64, NQ>,
        home: &SVector<f64, NQ>,
        s: &IkSettings<NQ>,
    ) -> std::result::Result<IkSolution<NQ>, Failure> {
        let first = self.solve_ik_once(frame, target, q0, home, s)?;
        let worked = s.mask.worked();
        if !s.mask.best_effort || worked == s.mask.required {
            return Ok(first);
        }
        let e = self.forward_kinematics(frame, &first.q).error_to(target);
        let reached = (0..6).all(|i| {
            let tol = if i < 3 {
                s.position_tolerance
            } else {
                s.orientation_tolerance
            };
            !worked[i] || e[i].abs() <= tol
        });
        if reached {
            return Ok(first);
        }
        let whole = s.with_mask(TaskMask::new(worked));
        match self.solve_ik_once(frame, target, &first.q, home, &whole) {
            Ok(mut sol) => {
                sol.iterations += first.iterations;
                Ok(sol)
            }
            Err(_) => Ok(first),
        }
    }

    /// The Levenberg–Marquardt iteration (module docs); static sizes only.
    fn solve_ik_once(
        &self,
        frame: &Frame,
        target: &Pose,
        q0: &SVector<f64, NQ>,
        home: &SVector<f64, NQ>,
        s: &IkSettings<NQ>,
    ) -> std::result::Result<IkSolution<NQ>, Failure> {
        let (lo, hi) = (&self.limits.lower, &self.limits.upper);
        let clamp =
            |q: SVector<f64, NQ>| SVector::<f64, NQ>::from_fn(|j, _| q[j].clamp(lo[j], hi[j]));
        let home = clamp(*home);
        let required = s.mask.required;
        let worked = s.mask.worked();
        let best_effort = s.mask.best_effort && worked != required;
        let secondary: [bool; 6] = std::array::from_fn(|i| worked[i] && !required[i]);
        let pull = s.null_space_gain > 0.0 && NQ > worked.iter().filter(|&&w| w).count();
        // ‖position part‖, ‖orientation part‖ of e over the selected rows.
        let norms = |e: &SVector<f64, 6>, rows: &[bool; 6]| {
            let part = |r: std::ops::Range<usize>| {
                r.filter(|&i| rows[i])
                    .fold(0.0, |acc, i| acc + e[i] * e[i])
                    .sqrt()
            };
            (part(0..3), part(3..6))
        };
        let within = |e: &SVector<f64, 6>, rows: &[bool; 6], scale: f64| {
            let (p, r) = norms(e, rows);
            p <= scale * s.position_tolerance && r <= scale * s.orientation_tolerance
        };
        let cost = |e: &SVector<f64, 6>, rows: &[bool; 6]| {
            (0..6)
                .filter(|&i| rows[i])
                .fold(0.0, |acc, i| acc + e[i] * e[i])
        };
        let solution = |q: SVector<f64, NQ>, e: &SVector<f64, 6>, iterations| {
            let all = [true; 6];
            let (p, r) = norms(e, &all);
            IkSolution {
                q,
                position_residual: p,
                orientation_residual: r,
                iterations,
            }
        };

        let mut q = clamp(*q0);
        let mut ev = self.ik_eval(frame, target, &q);
        let mut lambda = s.damping;
        let mut limiting = None;
        let mut iterations = 0;
        // The pull is left out of the step after a refused one: it does not shrink with λ.
        let mut last_accepted = true;
        loop {
            let ok1 = within(&ev.e, &required, 1.0);
            if ok1 && (!best_effort || within(&ev.e, &secondary, 1.0)) {
                return Ok(solution(q, &ev.e, iterations));
            }
            if iterations == s.max_iterations {
                if ok1 {
                    // Best effort: the required components are reached, the others as far as
                    // the iterations went.
                    return Ok(solution(q, &ev.e, iterations));
                }
                break;
            }
            iterations += 1;
            let z = (pull && last_accepted && !within(&ev.e, &required, PULL_WHILE_ABOVE))
                .then(|| (home - q) * s.null_space_gain);
            let (delta, limit) = self.ik_step(&ev, &q, lambda, &required, &secondary, z);
            limiting = limit;
            if delta.amax() < STEP_MIN {
                if ok1 {
                    // Best effort: the orientation cannot get closer at this position.
                    return Ok(solution(q, &ev.e, iterations));
                }
                break;
            }
            let q_new = clamp(q + delta);
            let ev_new = self.ik_eval(frame, target, &q_new);
            let (c1, c1_new) = (cost(&ev.e, &required), cost(&ev_new.e, &required));
            let accept = c1_new < c1
                || (best_effort
                    && within(&ev_new.e, &required, 1.0)
                    && cost(&ev_new.e, &secondary) < cost(&ev.e, &secondary));
            last_accepted = accept;
            if accept {
                q = q_new;
                ev = ev_new;
                lambda = (lambda * 0.1).max(LAMBDA_MIN);
            } else {
                lambda *= 10.0;
                if lambda > LAMBDA_MAX {
                    if ok1 {
                        return Ok(solution(q, &ev.e, iterations));
                    }
                    break;
                }
            }
        }
        let (p, r) = norms(&ev.e, &required);
        Err(Failure {
            residual_m: p,
            residual_rad: r,
            iterations,
            limiting,
        })
    }

    /// One damped step with joint limits as an active set: a joint at a limit that the step
    /// pushes further out is held there and the step solved again; a held joint is let go
    /// again if the required rows' model `½‖e₁ − G₁Δ‖²` would decrease by moving it inward.
    /// Returns the step and the joint, if any, held at a limit it wanted to cross (the one the
    /// unconstrained step pushed hardest).
    fn ik_step(
        &self,
        ev: &Eval<NQ>,
        q: &SVector<f64, NQ>,
        lambda: f64,
        required: &[bool; 6],
        secondary: &[bool; 6],
        pull: Option<SVector<f64, NQ>>,
    ) -> (SVector<f64, NQ>, Option<usize>) {
        let (lo, hi) = (&self.limits.lower, &self.limits.upper);
        let mut free = [true; NQ];
        let mut first: Option<SVector<f64, NQ>> = None;
        let mut delta = SVector::<f64, NQ>::zeros();
        let at_lo = |j: usize| q[j] <= lo[j] + 1e-12 * (1.0 + q[j].abs());
        let at_hi = |j: usize| q[j] >= hi[j] - 1e-12 * (1.0 + q[j].abs());
        for _ in 0..2 * NQ + 1 {
            delta = ik_direction(ev, lambda, required, secondary, &free, pull.as_ref());
            if first.is_none() {
                first = Some(delta);
            }
            let mut changed = false;
            for j in 0..NQ {
                let out = (at_lo(j) && delta[j] < 0.0) || (at_hi(j) && delta[j] > 0.0);
                if free[j] && out {
                    free[j] = false;
                    changed = true;
                }
            }
            if !changed {
                // The model's gradient in the held joints: release the one that most wants in.
                let g1 =
                    SMatrix::<f64, 6, NQ>::from_fn(
                        |i, j| if required[i] { ev.g[(i, j)] } else { 0.0 },
                    );
                let e1 = SVector::<f64, 6>::from_fn(|i, _| if required[i] { ev.e[i] } else { 0.0 });
                let grad = g1.transpose() * (g1 * delta - e1);
                let inward = |j: usize| if at_lo(j) { -grad[j] } else { grad[j] };
                if let Some(j) = (0..NQ)
                    .filter(|&j| !free[j] && inward(j) > 1e-12 * (1.0 + grad.amax()))
                    .max_by(|&a, &b| inward(a).total_cmp(&inward(b)))
                {
                    free[j] = true;
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        let first = first.unwrap_or(delta);
        let limiting = (0..NQ)
            .filter(|&j| !free[j])
            .max_by(|&a, &b| first[a].abs().total_cmp(&first[b].abs()));
        let m = delta.amax();
        if m > MAX_STEP {
            delta *= MAX_STEP / m;
        }
        (delta, limiting)
    }
}

/// The step for the free joints: the required rows by damped least squares,
/// `Δ₁ = (G₁ᵀG₁ + λI)⁻¹ G₁ᵀ e₁`; the best-effort rows in the null space of the required ones,
/// `Δ = Δ₁ + N₁ y`, `y = (ĜᵀĜ + λI)⁻¹ Ĝᵀ (e₂ − G₂Δ₁)`, `Ĝ = G₂N₁`; and the pull `N z` in the
/// null space of all worked rows.
fn ik_direction<const NQ: usize>(
    ev: &Eval<NQ>,
    lambda: f64,
    required: &[bool; 6],
    secondary: &[bool; 6],
    free: &[bool; NQ],
    pull: Option<&SVector<f64, NQ>>,
) -> SVector<f64, NQ> {
    let select = |rows: &[bool; 6]| {
        SMatrix::<f64, 6, NQ>::from_fn(|i, j| {
            if rows[i] && free[j] {
                ev.g[(i, j)]
            } else {
                0.0
            }
        })
    };
    let rows_e =
        |rows: &[bool; 6]| SVector::<f64, 6>::from_fn(|i, _| if rows[i] { ev.e[i] } else { 0.0 });
    let damped_solve = |g: &SMatrix<f64, 6, NQ>, rhs: &SVector<f64, NQ>| {
        let a = g.transpose() * g + SMatrix::<f64, NQ, NQ>::identity() * lambda;
        a.cholesky().map_or(SVector::zeros(), |c| c.solve(rhs))
    };
    let g1 = select(required);
    let e1 = rows_e(required);
    let mut delta = damped_solve(&g1, &(g1.transpose() * e1));
    if secondary.iter().any(|&s| s) {
        let g2 = select(secondary);
        let e2 = rows_e(secondary);
        let n1 = null_projector(&g1, required);
        let gh = g2 * n1;
        let y = damped_solve(&gh, &(gh.transpose() * (e2 - g2 * delta)));
        delta += n1 * y;
    }
    if let Some(z) = pull {
        let all: [bool; 6] = std::array::from_fn(|i| required[i] || secondary[i]);
        let g = select(&all);
        let z = SVector::<f64, NQ>::from_fn(|j, _| if free[j] { z[j] } else { 0.0 });
        delta += null_projector(&g, &all) * z;
    }
    delta
}

/// `N = I − Gᵀ(GGᵀ)⁻¹G` for the rows `rows` of `G` (the others zero), regularised by
/// `1e-12 (1 + tr GGᵀ)` so a singular `G` still has a projector.
fn null_projector<const NQ: usize>(
    g: &SMatrix<f64, 6, NQ>,
    rows: &[bool; 6],
) -> SMatrix<f64, NQ, NQ> {
    let mut m = g * g.transpose();
    let mu = 1e-12 * (1.0 + m.trace());
    for i in 0..6 {
        m[(i, i)] += if rows[i] { mu } else { 1.0 };
    }
    match m.cholesky() {
        Some(c) => SMatrix::<f64, NQ, NQ>::identity() - g.transpose() * c.solve(g),
        None => SMatrix::zeros(),
    }
}
