//! The Newton system of one interior-point iteration: its reduction to an equality-constrained
//! LQ problem, the Riccati factorisation of that problem, and the (refined) solves with it.
//!
//! # The Newton system
//!
//! With duals `λ ≥ 0` for the rows, `ν` for the dynamics, `S = diag(s)`, `Λ = diag(λ)` and the
//! residuals `r_d = Hv + g + Gᵀλ + Eᵀν`, `r_p = Gv + s − h`, `r_c = Sλ − σμ·1`
//! (`μ = sᵀλ/m`), a primal-dual step solves
//!
//! ```text
//! H Δv + GᵀΔλ + EᵀΔν = −r_d,   E Δv = 0,   G Δv + Δs = −r_p,   Λ Δs + S Δλ = −r_c.
//! ```
//!
//! Eliminating `Δs = −r_p − GΔv` leaves `ΛGΔv − SΔλ = r_c − Λr_p`, and eliminating
//! `Δλ = Σ(GΔv) − (r_c − Λr_p)/s` with `Σ = Λ/S` leaves an equality-constrained LQ problem
//!
//! ```text
//! min ½Δvᵀ(H + GᵀΣG)Δv + (Hv + g + Gᵀλ − Gᵀ[(r_c − Λr_p)/s])ᵀΔv   s.t.  E Δv = 0
//! ```
//!
//! (`Eᵀν` drops out on the null space of `E`). `GᵀΣG` is stage-wise: with `σ` the sum of a box's
//! two `λ/s` per joint, `K = [diag Kp, diag Kd]`, the stage Hessian in `(δx, w, Δu)` is
//!
//! ```text
//! H_xx = Q̄ + diag(σ_angle, σ_velocity) + Kᵀ diag(σ_applied) K,   H_ww = diag(σ_rate),
//! H_uu = R + diag(σ_ff + σ_applied + σ_rate),  H_ux = −diag(σ_applied) K,  H_uw = −diag(σ_rate).
//! ```
//!
//! # The Riccati factorisation
//!
//! The value function `V_t(z) = ½zᵀP_t z + p_tᵀz` is kept in 2×2 blocks
//! `P = [P_xx P_xw; P_wx P_ww]` (NX×NX, NX×NQ, NQ×NQ), so every matrix has size NQ or NX. From
//! `P_N = [H_xx(N) 0; 0 0]`, `p_N = [h_x(N); 0]`, for `t = N−1 … 0` (`Â` zeroes the `w` columns):
//!
//! ```text
//! Q_uu = H_uu + BᵀP_xx B + BᵀP_xw + P_wx B + P_ww          (Cholesky: L Lᵀ)
//! Q_ux = H_ux + (BᵀP_xx + P_wx) A,      Q_uw = H_uw
//! K_x = −Q_uu⁻¹ Q_ux,   K_w = −Q_uu⁻¹ Q_uw
//! P_xx ← H_xx + AᵀP_xx A + Q_uxᵀK_x,   P_xw ← Q_uxᵀK_w,   P_ww ← H_ww + Q_uwᵀK_w
//! ```
//!
//! and for each right-hand side (linear terms `h_x(t)`, `h_u(t)`) one backward vector sweep and
//! one forward sweep:
//!
//! ```text
//! q_u = h_u + Bᵀp_x + p_w,   k_t = −Q_uu⁻¹ q_u,   p_x ← h_x + Aᵀp_x + K_xᵀq_u,   p_w ← K_wᵀq_u
//! Δu(t) = K_x Δδx(t) + K_w Δu(t−1) + k_t,   Δδx(t+1) = A Δδx(t) + B Δu(t).
//! ```
//!
//! The factorisation costs `O(N·NX³)`; the predictor and the corrector reuse it.
//!
//! # Regularisation and iterative refinement
//!
//! Near the solution `λ/s` grows without bound on active rows, and the Riccati blocks lose
//! digits to cancellation (`P_ww = σ − σ²/(σ + …)`). The factorisation therefore uses a
//! regularised system, `H_uu + ε_p I` and `S + δΛ` in place of `S` (so `Σ ≤ 1/δ`;
//! `ε_p = ε·max R`, `δ = ε/max R`, [`IpmSettings::regularization`]), and each solve is refined
//! against the exact (unregularised) system: the residuals
//!
//! ```text
//! ρ₁ = HΔv + GᵀΔλ + r_d (projected onto the null space of E by one adjoint sweep),
//! ρ₂ = ΛGΔv − SΔλ − (r_c − Λr_p)
//! ```
//!
//! are solved again with the same factorisation and the correction added, while they exceed
//! [`IpmSettings::refinement_tol`] of the right-hand side and keep halving, at most
//! [`IpmSettings::refinement_steps`] times. (Which solves are refined is the iteration's
//! choice, in `mehrotra`.) Because the dual regularisation is refined in the full system (not
//! in the reduced Hessian, where capping `Σ` would make the iteration diverge), each correction
//! contracts its share of the error by the eigenvalues of `δ(S/Λ + δ + GH̃⁻¹Gᵀ)⁻¹`, all in
//! (0, 1). A factorisation that still fails is retried with 100× the regularisation, then
//! reported as [`IpmStatus::NumericalError`](super::IpmStatus::NumericalError).

use nalgebra::Cholesky;

use super::rows::{KINDS, Kind, add_transpose_stage, phi, sign};
use super::workspace::{Data, Work, max_abs, worse};
use super::{IpmSettings, M, V};

impl<const NQ: usize, const NX: usize> Work<NQ, NX> {
    /// Factorise the regularised Newton system at the iterate. False on a failed Cholesky.
    pub(super) fn factor(&mut self, p: &Data<'_, NQ, NX>, eps_p: f64, delta: f64) -> bool {
        let n = self.n;
        let kpd = p.kpd;
        // 1/(s + δλ) and Σ_δ per row of stage t; Σ per kind and stage is the sum over the two
        // sides. (Computed in the backward loop, stage by stage, while the rows are in cache.)
        let update_sigma = |w: &mut Self, t: usize| {
            for k in 0..KINDS {
                let rs = w.rows[k];
                let Some(i) = rs.index(t) else { continue };
                for side in 0..2 {
                    let mask = rs.mask[side];
                    let (s, l) = (&w.s[k][side][i], &w.l[k][side][i]);
                    let inv = V::<NQ>::from_fn(|j, _| {
                        if mask[j] > 0.0 {
                            1.0 / (s[j] + delta * l[j])
                        } else {
                            0.0
                        }
                    });
                    w.sig[k][side][i] = inv.component_mul(l);
                    w.inv[k][side][i] = inv;
                }
            }
        };
        let sigma = |w: &Self, k: usize, i: usize| -> V<NQ> { w.sig[k][0][i] + w.sig[k][1][i] };
        // Stage Hessian blocks of (δx(t), w(t), Δu(t)).
        let hess = |w: &Self, t: usize| {
            let mut hxx = p.q_mat(t);
            let mut hww = M::<NQ, NQ>::zeros();
            let mut huu = M::<NQ, NQ>::from_diagonal(&p.r.add_scalar(eps_p));
            let mut hux = M::<NQ, NX>::zeros();
            let mut huw = M::<NQ, NQ>::zeros();
            for k in 0..KINDS {
                let rs = &w.rows[k];
                let Some(i) = rs.index(t) else { continue };
                let sg = sigma(w, k, i);
                match rs.kind {
                    Kind::Feedforward => {
                        for j in 0..NQ {
                            huu[(j, j)] += sg[j];
                        }
                    }
                    Kind::Applied => {
                        for j in 0..NQ {
                            huu[(j, j)] += sg[j];
                        }
                        let sk = M::<NQ, NX>::from_fn(|j, c| sg[j] * kpd[(j, c)]);
                        hux -= sk;
                        hxx += kpd.tr_mul(&sk);
                    }
                    Kind::Rate => {
                        for j in 0..NQ {
                            huu[(j, j)] += sg[j];
                            huw[(j, j)] -= sg[j];
                            hww[(j, j)] += sg[j];
                        }
                    }
                    Kind::Angle => {
                        for j in 0..NQ {
                            hxx[(j, j)] += sg[j];
                        }
                    }
                    Kind::Velocity => {
                        for j in 0..NQ {
                            hxx[(NQ + j, NQ + j)] += sg[j];
                        }
                    }
                }
            }
            (hxx, hww, huu, hux, huw)
        };
        update_sigma(self, n);
        let (mut pxx, _, _, _, _) = hess(self, n);
        let mut pxw = M::<NX, NQ>::zeros();
        let mut pww = M::<NQ, NQ>::zeros();
        for t in (0..n).rev() {
            update_sigma(self, t);
            let (hxx, hww, huu, hux, huw) = hess(self, t);
            let (a, b) = (&p.a[t], &p.b[t]);
            let pb = pxx * b + pxw; // NX×NQ: P_xx B + P_xw
            let mut quu = huu + b.tr_mul(&pb) + pxw.tr_mul(b) + pww;
            quu = (quu + quu.transpose()) * 0.5;
            let qux = hux + pb.tr_mul(a);
            let Some(chol) = Cholesky::new(quu) else {
                return false;
            };
            let mut kx = -qux;
            chol.solve_mut(&mut kx);
            let mut kw = -huw;
            chol.solve_mut(&mut kw);
            self.f.chol[t] = chol;
            self.f.kx[t] = kx;
            self.f.kw[t] = kw;
            if t >= 1 {
                let p_new = hxx + a.tr_mul(&(pxx * a)) + qux.tr_mul(&kx);
                pxx = (p_new + p_new.transpose()) * 0.5;
                pxw = qux.tr_mul(&kw);
                let w_new = hww + huw.tr_mul(&kw);
                pww = (w_new + w_new.transpose()) * 0.5;
                if !(pxx.iter().all(|v| v.is_finite()) && pww.iter().all(|v| v.is_finite())) {
                    return false;
                }
            }
        }
        true
    }

    /// Solve the regularised system for `(c1, c2)` into the direction, then refine it against
    /// the exact system while the residual exceeds `refinement_tol` (relative to the
    /// right-hand side) and keeps halving, at most `refinement_steps` times.
    pub(super) fn solve_refined(&mut self, p: &Data<'_, NQ, NX>, set: &IpmSettings) {
        self.solve_once(p, false);
        if set.refinement_steps == 0 {
            return;
        }
        let bnorm = self.c1_norm.max(self.c2_norm);
        let target = set.refinement_tol * (1.0 + bnorm);
        let mut last = f64::INFINITY;
        for _ in 0..set.refinement_steps {
            let r = self.refinement_residual(p);
            if r.is_nan() || r <= target || r > 0.5 * last {
                break;
            }
            last = r;
            self.solve_once(p, true);
            self.refinements += 1;
        }
    }

    /// Exact residual of the current direction against `(c1, c2)`, into `(r1, r2)`;
    /// returns its max norm (stationarity projected onto the null space of E). One backward
    /// pass: each stage's rows, its stationarity residual and the adjoint sweep.
    fn refinement_residual(&mut self, p: &Data<'_, NQ, NX>) -> f64 {
        let n = self.n;
        let mut r2n = 0.0f64;
        let mut worst = 0.0f64;
        let mut pending = V::<NQ>::zeros();
        let mut nu = V::<NX>::zeros();
        for t in (0..=n).rev() {
            let mut rx = if t >= 1 {
                p.q_mul(t, &self.ddx[t]) - self.c1x[t]
            } else {
                V::zeros()
            };
            let mut ru = if t < n {
                p.r.component_mul(&self.ddu[t]) - self.c1u[t] + pending
            } else {
                V::zeros()
            };
            pending = V::zeros();
            for k in 0..KINDS {
                let rs = self.rows[k];
                let Some(i) = rs.index(t) else { continue };
                let ph = phi(rs.kind, &p.kpd, &self.ddx, &self.ddu, t);
                for side in 0..2 {
                    let (s, l) = (&self.s[k][side][i], &self.l[k][side][i]);
                    let r = (l.component_mul(&(ph * sign(side)))
                        - s.component_mul(&self.dl[k][side][i])
                        - self.c2[k][side][i])
                        .component_mul(&rs.mask[side]);
                    r2n = worse(r2n, max_abs(&r));
                    self.r2[k][side][i] = r;
                }
                let eta = self.dl[k][0][i] - self.dl[k][1][i];
                add_transpose_stage(rs.kind, &p.kpd, &eta, t, &mut rx, &mut ru, &mut pending);
            }
            self.r1x[t] = rx;
            if t == n {
                nu = rx;
            } else {
                self.r1u[t] = ru;
                worst = worse(worst, max_abs(&(ru + p.b[t].tr_mul(&nu))));
                if t >= 1 {
                    nu = rx + p.a[t].tr_mul(&nu);
                }
            }
        }
        worse(worst, r2n)
    }

    /// One solve with the factorisation: the direction from `(c1, c2)`, or (`correction`) the
    /// correction from `−(r1, r2)` added to the direction. One backward sweep (building the LQ
    /// linear terms `h = −(c1 + Gᵀ(c2/(s + δλ)))` stage by stage) and one forward sweep (with
    /// `Δλ = Σ_δ·(GΔv) − c2/(s + δλ)` of each stage's rows).
    pub(super) fn solve_once(&mut self, p: &Data<'_, NQ, NX>, correction: bool) {
        let Work {
            n,
            rows,
            inv,
            sig,
            c2,
            r2,
            dl,
            ddu,
            ddx,
            cdu,
            cdx,
            c1x,
            c1u,
            r1x,
            r1u,
            f,
            ..
        } = self;
        let n = *n;
        let sgn = if correction { -1.0 } else { 1.0 };
        let (c1x, c1u, c2) = if correction {
            (&*r1x, &*r1u, &*r2)
        } else {
            (&*c1x, &*c1u, &*c2)
        };
        // The rows' share of h at stage t (into x(t), u(t) and, for rate rows, u(t−1)).
        let rows_h = |t: usize, hx: &mut V<NX>, hu: &mut V<NQ>, hu_prev: &mut V<NQ>| {
            for k in 0..KINDS {
                let rs = &rows[k];
                let Some(i) = rs.index(t) else { continue };
                let eta = (c2[k][1][i].component_mul(&inv[k][1][i])
                    - c2[k][0][i].component_mul(&inv[k][0][i]))
                    * sgn;
                add_transpose_stage(rs.kind, &p.kpd, &eta, t, hx, hu, hu_prev);
            }
        };
        // Backward vector sweep.
        let mut px = -c1x[n] * sgn;
        let (mut unused, mut pending) = (V::<NQ>::zeros(), V::<NQ>::zeros());
        rows_h(n, &mut px, &mut unused, &mut pending);
        let mut pw = V::<NQ>::zeros();
        for t in (0..n).rev() {
            let mut hx = -c1x[t] * sgn;
            let mut hu = -c1u[t] * sgn + pending;
            pending = V::zeros();
            rows_h(t, &mut hx, &mut hu, &mut pending);
            let qu = hu + p.b[t].tr_mul(&px) + pw;
            let mut k = -qu;
            f.chol[t].solve_mut(&mut k);
            f.kff[t] = k;
            if t >= 1 {
                px = hx + p.a[t].tr_mul(&px) + f.kx[t].tr_mul(&qu);
                pw = f.kw[t].tr_mul(&qu);
            }
        }
        // Forward sweep, with Δλ of each stage's rows.
        let mut forward = |outx: &mut [V<NX>], outu: &mut [V<NQ>]| {
            outx[0] = V::zeros();
            let mut prev = V::<NQ>::zeros();
            for t in 0..=n {
                if t < n {
                    outu[t] = f.kx[t] * outx[t] + f.kw[t] * prev + f.kff[t];
                }
                for k in 0..KINDS {
                    let rs = &rows[k];
                    let Some(i) = rs.index(t) else { continue };
                    let ph = phi(rs.kind, &p.kpd, outx, outu, t);
                    for side in 0..2 {
                        // Δλ = Σ_δ·(sign φ) − c2/(s + δλ)  (0 where absent: inv = Σ_δ = 0).
                        let v = sig[k][side][i].component_mul(&ph) * sign(side)
                            - c2[k][side][i].component_mul(&inv[k][side][i]) * sgn;
                        if correction {
                            dl[k][side][i] += v;
                        } else {
                            dl[k][side][i] = v;
                        }
                    }
                }
                if t < n {
                    let d = outu[t];
                    outx[t + 1] = p.a[t] * outx[t] + p.b[t] * d;
                    prev = d;
                }
            }
        };
        if correction {
            forward(cdx, cdu);
            for (d, c) in ddu.iter_mut().zip(cdu.iter()) {
                *d += c;
            }
            for (d, c) in ddx.iter_mut().zip(cdx.iter()) {
                *d += c;
            }
        } else {
            forward(ddx, ddu);
        }
    }
}
