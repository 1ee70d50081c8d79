//! The interior-point iteration: the start, Mehrotra's predictor–corrector, the step length
//! and the stopping rule, on the storage of `workspace` with the solves of `factor`.
//!
//! # Mehrotra's predictor–corrector
//!
//! The predictor solves with `r_c = Sλ` (σ = 0); `α_aff` is the largest step in `[0, 1]`
//! keeping `s, λ ≥ 0`, `μ_aff = (s + α_aff Δs)ᵀ(λ + α_aff Δλ)/m` and `σ = (μ_aff/μ)³`. The
//! corrector solves with `r_c = Sλ + ΔS_aff Δλ_aff − σμ·1`, and the iterate moves by
//! `α = min(1, 0.995·α_max)` (one step length for primal and dual). Both solves use the same
//! factorisation. The corrector's solve (the step taken) is always refined; the predictor's
//! (which only sets σ and the second-order term) only after a step shorter than 0.8, when the
//! iteration is in trouble.
//!
//! # The start
//!
//! The start is the unconstrained step (one factorisation with no rows: the [`Riccati`]
//! step), each slack `s = h − Gv` floored at a tenth of its constraint kind's mean `|h|`, and
//! `λ = μ₀/s` — perfectly centred — with `μ₀ = 10·max(1, |½vᵀHv + gᵀv|)/m`, so that `sᵀλ`
//! starts at ten times the objective's scale whatever the rows' units. (Measured on the 2-link
//! bench problem: 10 iterations at N = 1000 against 16 from Mehrotra's least-squares start,
//! whose `sᵀλ` starts 10³ times too high; on the tight rate-limit case 29 against 35.)
//!
//! [`Riccati`]: crate::ilc::Riccati
//!
//! # Stopping rule
//!
//! With `‖·‖` the max norm, the iterate is **Solved** when
//!
//! ```text
//! max_i |r_p,i| / (1 + |h_i|) ≤ tol_feas,
//! ‖r_d,reduced‖ ≤ tol_feas · (1 + max(‖Q̄e‖, ‖RΔu‖, ‖Q̄δx‖, ‖Gᵀλ‖)),
//! sᵀλ ≤ max(tol_gap_abs, tol_gap_rel · |½vᵀHv + gᵀv|)
//! ```
//!
//! (`r_d,reduced` is the gradient of the Lagrangian with respect to `Δu` after `δx` is
//! eliminated by an adjoint sweep). It stops without convergence at the iteration cap
//! ([`IpmStatus::MaxIterations`]), when the residuals stop improving or the step collapses
//! ([`IpmStatus::Stalled`]: while the primal residual is above tolerance, less than 10% decrease
//! of it in 5 iterations — with infeasible limits it cannot reach zero and the step length
//! goes to zero, so this is how they show up, after 5–20 iterations; once it is below, less
//! than 10% decrease of the worse of the scaled dual residual and gap; or a step below 1e-12),
//! or on a numerical failure. A stop whose iterate meets the reduced tolerance
//! ([`IpmSettings::reduced_tolerance`]) is [`IpmStatus::AlmostSolved`].

use super::rows::{KINDS, add_transpose_stage, phi, sign};
use super::workspace::{Data, Work, max_abs, worse};
use super::{IpmReport, IpmSettings, IpmStatus, V};
use crate::ilc::StepProblem;

/// Fraction of the step to the boundary.
const TAU: f64 = 0.995;
/// The predictor's solve is refined only when the last step was shorter than this.
const REFINE_PREDICTOR_BELOW: f64 = 0.8;
/// `μ₀` of the start relative to the objective's scale per row.
const START_MU: f64 = 10.0;
/// Iterations without 10% progress that count as a stall.
const STALL_WINDOW: usize = 5;

impl<const NQ: usize, const NX: usize> Work<NQ, NX> {
    /// The interior-point iterations; the result is left in `self.du`.
    pub(super) fn solve(
        &mut self,
        problem: &StepProblem<'_, NQ, NX>,
        set: &IpmSettings,
    ) -> IpmReport {
        let lin = problem.linearization();
        let w = problem.weights();
        let p = Data {
            a: &lin.a,
            b: &lin.b,
            e: problem.error(),
            qbar: w.stage::<NX>(),
            stage: problem.stage_weights(),
            r: w.r,
            kpd: self.kpd,
        };
        let rmax = max_abs(&p.r).max(f64::MIN_POSITIVE);
        let mut eps = set.regularization;
        self.qe_norm = match p.stage {
            None => {
                p.e.iter()
                    .fold(0.0f64, |m, e| m.max(max_abs(&e.component_mul(&p.qbar))))
            }
            Some(_) => {
                (1..=p.e.len()).fold(0.0f64, |m, t| m.max(max_abs(&p.q_mul(t, &p.e[t - 1]))))
            }
        };

        let mut report = IpmReport {
            status: IpmStatus::NumericalError,
            iterations: 0,
            objective: f64::NAN,
            primal_residual: f64::NAN,
            dual_residual: f64::NAN,
            gap: f64::NAN,
            refinements: 0,
            rows: self.m,
        };

        // Start: the unconstrained step, slacks floored per kind, λ = μ₀/s.
        if !self.start(&p, eps * rmax, eps / rmax) {
            eps *= 100.0;
            if !self.start(&p, eps * rmax, eps / rmax) {
                self.du.iter_mut().for_each(|d| *d = V::zeros());
                return self.finish(&p, report, set);
            }
        }

        // (primal residual, other measure) of the last STALL_WINDOW iterations (a ring).
        let mut window = [(f64::INFINITY, f64::INFINITY); STALL_WINDOW];
        let mut iter: u32 = 0;
        let mut last_alpha = 0.0;
        loop {
            let (pres, dres, gap, gap_tol) = self.residuals(&p, set);
            report.primal_residual = pres;
            report.dual_residual = dres;
            report.gap = gap;
            report.iterations = iter;
            if !(pres.is_finite() && dres.is_finite() && gap.is_finite()) {
                report.status = IpmStatus::NumericalError;
                break;
            }
            if pres <= set.tol_feas && dres <= set.tol_feas && gap <= gap_tol {
                report.status = IpmStatus::Solved;
                break;
            }
            if iter >= set.max_iter {
                report.status = IpmStatus::MaxIterations;
                break;
            }
            // Stall: no 10% progress in STALL_WINDOW iterations — on the primal residual while
            // it is above tolerance (with infeasible limits it cannot reach zero, and the step
            // length collapses), then on the dual residual and the gap.
            let other = (dres / set.tol_feas).max(gap / gap_tol.max(f64::MIN_POSITIVE));
            let slot = iter as usize % STALL_WINDOW;
            let (old_pres, old_other) = window[slot];
            let stalled = if pres > set.tol_feas {
                pres > 0.9 * old_pres
            } else {
                old_pres <= set.tol_feas && other > 0.9 * old_other
            };
            if stalled {
                report.status = IpmStatus::Stalled;
                break;
            }
            window[slot] = (pres, other);

            // Factorise (more regularisation on failure).
            let mut ok = self.factor(&p, eps * rmax, eps / rmax);
            let mut tries = 0;
            while !ok && tries < 2 {
                eps *= 100.0;
                tries += 1;
                ok = self.factor(&p, eps * rmax, eps / rmax);
            }
            if !ok {
                report.status = IpmStatus::NumericalError;
                break;
            }
            let mu = if self.m > 0 { gap / self.m as f64 } else { 0.0 };

            // Predictor: r_c = Sλ (c1 = −r_d was left by `residuals`).
            self.rhs_complementarity(0.0, false);
            // (The predictor only sets σ and the second-order term: refined only after a short
            // step, when the iteration is in trouble.)
            if last_alpha >= REFINE_PREDICTOR_BELOW {
                self.solve_once(&p, false);
            } else {
                self.solve_refined(&p, set);
            }
            let alpha_aff = self.slack_direction(&p).min(1.0);
            let mu_aff = self.mu_after(alpha_aff);
            let sigma = if mu > 0.0 {
                (mu_aff / mu).clamp(0.0, 1.0).powi(3)
            } else {
                0.0
            };
            // Corrector: r_c = Sλ + ΔS_aff Δλ_aff − σμ, same factorisation.
            self.rhs_complementarity(sigma * mu, true);
            self.solve_refined(&p, set);
            let alpha = (TAU * self.slack_direction(&p)).min(1.0);
            if alpha.is_nan() || alpha < 1e-12 {
                report.status = IpmStatus::Stalled;
                break;
            }
            self.take_step(alpha);
            last_alpha = alpha;
            iter += 1;
        }
        report.iterations = iter;
        self.finish(&p, report, set)
    }

    /// Fill in the objective and the AlmostSolved verdict.
    fn finish(
        &mut self,
        p: &Data<'_, NQ, NX>,
        mut report: IpmReport,
        set: &IpmSettings,
    ) -> IpmReport {
        self.rollout(p);
        let mut j = 0.0;
        for t in 0..self.n {
            let de = p.e[t] - self.x[t + 1];
            j += p.q_dot(t + 1, &de, &de) + self.du[t].component_mul(&self.du[t]).dot(&p.r);
        }
        report.objective = j;
        report.refinements = self.refinements;
        if report.status != IpmStatus::Solved {
            let reduced = set.reduced_tol;
            let (pres, dres, gap) = (report.primal_residual, report.dual_residual, report.gap);
            let gap_tol = reduced.max(reduced * self.qp_objective(p).abs());
            if pres <= reduced && dres <= reduced && gap <= gap_tol && j.is_finite() {
                report.status = IpmStatus::AlmostSolved;
            }
        }
        report
    }

    /// `½vᵀHv + gᵀv` at the iterate (with `δx` the rollout of `Δu`).
    fn qp_objective(&self, p: &Data<'_, NQ, NX>) -> f64 {
        let mut f = 0.0;
        for t in 0..self.n {
            let x = &self.x[t + 1];
            f += 0.5 * p.q_dot(t + 1, x, x) - p.q_dot(t + 1, x, &p.e[t])
                + 0.5 * self.du[t].component_mul(&self.du[t]).dot(&p.r);
        }
        f
    }

    /// `δx` from `Δu` through the dynamics.
    fn rollout(&mut self, p: &Data<'_, NQ, NX>) {
        self.x[0] = V::zeros();
        for t in 0..self.n {
            self.x[t + 1] = p.a[t] * self.x[t] + p.b[t] * self.du[t];
        }
    }

    /// The initial point: `Δu` the unconstrained step (one factorisation with no rows), each
    /// slack `s = h − Gv` floored at a tenth of its kind's mean `|h|`, and `λ = μ₀/s` with
    /// `μ₀ = 10·max(1, |½vᵀHv + gᵀv|)/m` (perfectly centred, at the objective's scale).
    /// Returns false if the factorisation failed.
    fn start(&mut self, p: &Data<'_, NQ, NX>, eps_p: f64, delta: f64) -> bool {
        // No rows in the first factorisation: s = 1, λ = 0 (Σ = 0), c2 = 0.
        for k in 0..KINDS {
            for side in 0..2 {
                self.s[k][side].iter_mut().for_each(|v| *v = V::repeat(1.0));
                self.l[k][side].iter_mut().for_each(|v| *v = V::zeros());
                self.c2[k][side].iter_mut().for_each(|v| *v = V::zeros());
            }
        }
        if !self.factor(p, eps_p, delta) {
            return false;
        }
        // c1 = −g: H v = −g on the dynamics.
        self.c1x[0] = V::zeros();
        for t in 1..=self.n {
            self.c1x[t] = p.q_mul(t, &p.e[t - 1]);
        }
        self.c1u.iter_mut().for_each(|v| *v = V::zeros());
        self.solve_once(p, false);
        self.du.copy_from_slice(&self.ddu);
        self.rollout(p);
        let mu0 = START_MU * self.qp_objective(p).abs().max(1.0) / (self.m.max(1) as f64);
        for k in 0..KINDS {
            let rs = self.rows[k];
            if rs.len == 0 {
                continue;
            }
            let mut hsum = 0.0;
            for side in 0..2 {
                for h in &self.h[k][side] {
                    hsum += h.abs().dot(&rs.mask[side]);
                }
            }
            let floor = 0.1 * (hsum / rs.count as f64).max(1e-8);
            for i in 0..rs.len {
                let ph = phi(rs.kind, &p.kpd, &self.x, &self.du, rs.first + i);
                for side in 0..2 {
                    let mask = rs.mask[side];
                    let s = (self.h[k][side][i] - ph * sign(side)).map(|v| v.max(floor));
                    // Absent sides: s = 1, λ = 0 (inert).
                    self.s[k][side][i] = s.component_mul(&mask) + (V::repeat(1.0) - mask);
                    self.l[k][side][i] = s.map(|v| mu0 / v).component_mul(&mask);
                }
            }
        }
        true
    }

    /// Residuals at the iterate: `r_p` into `self.rp`, `−r_d` into `c1`. Returns the scaled
    /// primal residual, the scaled reduced dual residual, `sᵀλ` and the gap tolerance. One
    /// backward pass: each stage's rows, its stationarity and the adjoint sweep.
    fn residuals(&mut self, p: &Data<'_, NQ, NX>, set: &IpmSettings) -> (f64, f64, f64, f64) {
        let n = self.n;
        let (mut pres, mut gap, mut f) = (0.0f64, 0.0, 0.0);
        let (mut hv_norm, mut gl_norm, mut c1_norm, mut dres) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        let kscale = 1.0 + p.kpd.iter().fold(0.0f64, |m, v| worse(m, v.abs()));
        let mut pending = V::<NQ>::zeros();
        let mut nu = V::<NX>::zeros();
        for t in (0..=n).rev() {
            // c1 = −(g + Hv) of the stage, and its share of ½vᵀHv + gᵀv.
            let mut cx = V::<NX>::zeros();
            if t >= 1 {
                let x = &self.x[t];
                let qx = p.q_mul(t, x);
                let qe = p.q_mul(t, &p.e[t - 1]);
                hv_norm = worse(hv_norm, max_abs(&qx));
                f += x.dot(&(qx * 0.5 - qe));
                cx = qe - qx;
            }
            let mut cu = pending;
            if t < n {
                let g = p.r.component_mul(&self.du[t]);
                hv_norm = worse(hv_norm, max_abs(&g));
                f += 0.5 * g.dot(&self.du[t]);
                cu -= g;
            }
            pending = V::zeros();
            // The rows: r_p, sᵀλ, and −Gᵀλ into c1.
            for k in 0..KINDS {
                let rs = self.rows[k];
                let Some(i) = rs.index(t) else { continue };
                let ph = phi(rs.kind, &p.kpd, &self.x, &self.du, t);
                for side in 0..2 {
                    let h = &self.h[k][side][i];
                    let r =
                        (ph * sign(side) + self.s[k][side][i] - h).component_mul(&rs.mask[side]);
                    for j in 0..NQ {
                        pres = worse(pres, r[j].abs() / (1.0 + h[j].abs()));
                    }
                    self.rp[k][side][i] = r;
                    gap += self.s[k][side][i].dot(&self.l[k][side][i]);
                }
                let eta = self.l[k][1][i] - self.l[k][0][i];
                gl_norm = worse(gl_norm, max_abs(&eta) * kscale);
                add_transpose_stage(rs.kind, &p.kpd, &eta, t, &mut cx, &mut cu, &mut pending);
            }
            self.c1x[t] = cx;
            c1_norm = worse(c1_norm, max_abs(&cx));
            // The reduced dual residual by the adjoint sweep.
            if t == n {
                nu = cx;
            } else {
                self.c1u[t] = cu;
                c1_norm = worse(c1_norm, max_abs(&cu));
                dres = worse(dres, max_abs(&(cu + p.b[t].tr_mul(&nu))));
                if t >= 1 {
                    nu = cx + p.a[t].tr_mul(&nu);
                }
            }
        }
        self.c1_norm = c1_norm;
        let dscale = 1.0 + worse(worse(self.qe_norm, hv_norm), gl_norm);
        let gap_tol = set.tol_gap_abs.max(set.tol_gap_rel * f.abs());
        (pres, dres / dscale, gap, gap_tol)
    }

    /// `c2 = r_c − Λr_p` with `r_c = Sλ − target·1`, plus `ΔS Δλ` of the direction in store
    /// (the predictor's) for the corrector.
    fn rhs_complementarity(&mut self, target: f64, corrector: bool) {
        let mut norm = 0.0f64;
        for k in 0..KINDS {
            let rs = self.rows[k];
            for side in 0..2 {
                for i in 0..rs.len {
                    let (s, l, rp) = (
                        &self.s[k][side][i],
                        &self.l[k][side][i],
                        &self.rp[k][side][i],
                    );
                    let mut rc = s.component_mul(l).add_scalar(-target);
                    if corrector {
                        rc += self.ds[k][side][i].component_mul(&self.dl[k][side][i]);
                    }
                    let c2 = (rc - l.component_mul(rp)).component_mul(&rs.mask[side]);
                    norm = worse(norm, max_abs(&c2));
                    self.c2[k][side][i] = c2;
                }
            }
        }
        self.c2_norm = norm;
    }

    /// `Δs = −r_p − GΔv`; returns the largest step in (0, ∞] keeping `s, λ ≥ 0` along
    /// `(Δs, Δλ)`.
    fn slack_direction(&mut self, p: &Data<'_, NQ, NX>) -> f64 {
        let mut alpha = f64::INFINITY;
        let mut bound = |v: &V<NQ>, d: &V<NQ>| {
            for j in 0..NQ {
                // v + α d ≥ 0 limits α to v/(−d) where d < 0; divide only if it binds.
                if d[j] < 0.0 && v[j] < -alpha * d[j] {
                    alpha = v[j] / -d[j];
                }
            }
        };
        for k in 0..KINDS {
            let rs = self.rows[k];
            for i in 0..rs.len {
                let ph = phi(rs.kind, &p.kpd, &self.ddx, &self.ddu, rs.first + i);
                for side in 0..2 {
                    let ds = (-self.rp[k][side][i] - ph * sign(side)).component_mul(&rs.mask[side]);
                    bound(&self.s[k][side][i], &ds);
                    bound(&self.l[k][side][i], &self.dl[k][side][i]);
                    self.ds[k][side][i] = ds;
                }
            }
        }
        alpha
    }

    /// `μ` after a step `alpha` along the direction.
    fn mu_after(&self, alpha: f64) -> f64 {
        if self.m == 0 {
            return 0.0;
        }
        let mut g = 0.0;
        for k in 0..KINDS {
            for side in 0..2 {
                let mask = self.rows[k].mask[side];
                for i in 0..self.rows[k].len {
                    let s = self.s[k][side][i] + self.ds[k][side][i] * alpha;
                    let l = self.l[k][side][i] + self.dl[k][side][i] * alpha;
                    g += s.component_mul(&l).dot(&mask);
                }
            }
        }
        g / self.m as f64
    }

    /// Move the iterate `(Δu, δx, s, λ)` by `alpha` along the direction.
    fn take_step(&mut self, alpha: f64) {
        for t in 0..self.n {
            self.du[t] += self.ddu[t] * alpha;
        }
        for t in 0..=self.n {
            self.x[t] += self.ddx[t] * alpha;
        }
        for k in 0..KINDS {
            for side in 0..2 {
                for (v, d) in self.s[k][side].iter_mut().zip(&self.ds[k][side]) {
                    *v += d * alpha;
                }
                for (v, d) in self.l[k][side].iter_mut().zip(&self.dl[k][side]) {
                    *v += d * alpha;
                }
            }
        }
    }
}
