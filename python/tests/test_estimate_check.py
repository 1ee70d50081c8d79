"""Checked estimates (docs/design.md#bounded-and-checked-estimates) on MuJoCo, the independent
plant: the `panda-payload` preset's UKF (payload only) on a Panda whose drives have 0.1 kg·m²
armature the model lacks explains it with an absurd payload; the replay check rejects that
estimate, the nominal θ stays in use, the learning state says so, and the run converges
instead of diverging. The run records carry `theta_used` and `theta_rejected`."""

from __future__ import annotations

import numpy as np
import pytest

mujoco = pytest.importorskip(
    "mujoco",
    reason="qilc.mujoco needs the `mujoco` package (pip install mujoco); python/ci.sh installs it",
)

import qilc  # noqa: E402
import qilc.mujoco as qm  # noqa: E402

NOMINAL_PAYLOAD = np.array([0.3, 0.0, 0.0, 0.0])  # panda-payload's belief: 0.3 kg at the flange


def test_the_absurd_payload_on_mujocos_armature_is_rejected_and_the_run_converges(tmp_path):
    scenario = qilc.Scenario.preset("panda-payload")
    plant = qm.MujocoPlant(scenario, noise_sigma="scenario", seed=3, armature=0.1)
    reference = scenario.reference()
    stepper = qilc.Stepper(scenario, "ukf", tmp_path / "state.toml")
    u = stepper.first_input()
    errors = []
    for trial in range(5):
        out = plant.run_trial(u)
        errors.append(float(np.linalg.norm(out["truth"][:, :7] - reference.q[1:], axis=0).sum()))
        u = stepper.step(u, out["measured"])
        state = stepper.state
        hat, used = state["theta_hat"], state["theta"]
        e_hat, e_used, excess = state["estimate_check"]
        print(
            f"trial {trial}: Σ‖e_θ‖ {errors[-1]:.4f} rad, θ̂ {np.round(hat, 4)}, θ used {np.round(used, 4)}, "
            f"E(θ̂) {e_hat:.3e} E(θ_used) {e_used:.3e}, bounds moved it {excess:.1f} σ, "
            f"rejected {state['theta_rejected']}"
        )
        if trial == 0:
            # The UKF's payload explains the armature: a first moment far beyond the true
            # m·c = [0.075, 0, 0] kg·m (without the bounds m·c_z = 2.05 kg·m); the bounds pull
            # it back onto the 0.5 m ball by many of its σ, and the check rejects it.
            assert np.linalg.norm(hat[1:]) > 0.3, hat
            assert abs(np.linalg.norm(hat[1:]) - 0.5 * hat[0]) < 1e-9 * hat[0], hat
            assert excess > 3.0
            assert state["theta_rejected"]
            assert np.array_equal(used, NOMINAL_PAYLOAD)
        if state["theta_rejected"]:
            assert excess > 3.0 or e_hat > 1.05 * e_used + 1e-6
    out = plant.run_trial(u)
    errors.append(float(np.linalg.norm(out["truth"][:, :7] - reference.q[1:], axis=0).sum()))
    print("Σ‖e_θ‖ per trial:", np.round(errors, 4))
    # No divergence: after trial 1 no trial is worse than trial 0, and the error falls.
    assert max(errors[1:]) < errors[0], errors
    assert errors[-1] < 0.2 * errors[0], errors


def test_run_records_carry_the_theta_used_and_the_rejections():
    """A scenario run (qilc's own plant) with an estimator: `theta_used` (K, np) equals
    `theta_hat` where nothing was rejected; a raw run has neither."""
    result = qilc.Scenario.preset("robustness").run()
    runs = result["runs"]
    ukf = next(r for r in runs.values() if r["estimator"] is not None)
    raw = next(r for r in runs.values() if r["estimator"] is None)
    k = len(ukf["trial"])
    assert ukf["theta_used"].shape == ukf["theta_hat"].shape == (k, 2)
    assert ukf["theta_rejected"].shape == (k,) and not ukf["theta_rejected"].any()
    assert np.array_equal(ukf["theta_used"], ukf["theta_hat"])
    assert raw["theta_used"] is None and raw["theta_rejected"] is None
    header = result["trials_csv"].splitlines()[0].split(",")
    assert header[-3:] == ["I1_used", "I2_used", "theta_rejected"], header
