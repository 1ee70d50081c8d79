"""Soft limits on MuJoCo (issue 20 item 4, docs/design.md#soft-limits): the `panda-payload`
preset's `ukf-qp` run on MuJoCo's friction variant (1 N·m·s/rad viscous damping, 0.3 N·m dry
friction on every joint) stopped at trial 0 with "constrained learning step is infeasible
(Clarabel status PrimalInfeasible)"; with the prediction's limits softened it takes its steps.
With `soften = false` the same step is still the typed infeasibility error.

Measured: Clarabel fails on the softened problem at κ = 1000, 10 and 0.1 and solves it at
κ = 0.001 (ρ lowered a hundredfold three times, docs/design.md#soft-limits); the step gets
past trial 0 but trial 1's error is 144 rad (3.19 at trial 0): the UKF's model (item 2) and
a weak penalty make a step the supervisor (item 3) has to reject. With the estimate
checks (item 2) on, as by default, the UKF's estimates on this variant are rejected, the step
on the nominal model is feasible and nothing is softened; the test reproduces the infeasible
step with the checks, the bounds and the supervisor off."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip(
    "mujoco",
    reason="qilc.mujoco needs the `mujoco` package (pip install mujoco); python/ci.sh installs it",
)

import qilc  # noqa: E402
import qilc.mujoco as qm  # noqa: E402


def friction_run(soften: bool, trials: int, tmp_path: Path, unchecked: bool = True) -> list[float]:
    """Σ_j ‖e_θ,j‖₂ of the true states per trial of `ukf-qp` on MuJoCo with friction; with
    `unchecked`, its estimates unbounded and unchecked and no supervisor (the run as it was
    before issue 20's items 2 and 3)."""
    scenario = qilc.Scenario.preset("panda-payload")
    text = scenario.to_toml()
    if not soften:
        text = text.replace("from_urdf = true", "from_urdf = true\nsoften = false")
    if unchecked:
        # ukf-qp is the preset's last run: these tables attach to it.
        text = text.rstrip("\n") + (
            "\n\n[run.supervisor]\nenabled = false\n\n[run.estimator.bounds]\nenabled = false\n"
            "\n[run.estimator.check]\nenabled = false\n"
        )
    scenario = qilc.Scenario.from_toml(text)
    assert scenario.run_names[-1] == "ukf-qp"
    plant = qm.MujocoPlant(scenario, noise_sigma="scenario", seed=3, damping=1.0, frictionloss=0.3)
    q_ref = scenario.reference().q[1:]
    stepper = qilc.Stepper(scenario, "ukf-qp", tmp_path / f"state-{soften}-{unchecked}.toml")
    u = stepper.first_input()
    errors = []
    for trial in range(trials + 1):
        out = plant.run_trial(u)
        errors.append(float(np.linalg.norm(out["truth"][:, :7] - q_ref, axis=0).sum()))
        if trial < trials:
            u = stepper.step(u, out["measured"])
    return errors


def test_ukf_qp_on_mujoco_friction_gets_past_trial_0(tmp_path):
    with pytest.raises(qilc.QilcError, match="infeasible"):
        friction_run(False, 1, tmp_path)
    errors = friction_run(True, 1, tmp_path)
    print("ukf-qp on MuJoCo friction, unchecked and softened, Σ‖e_θ‖ per trial:", errors)
    assert len(errors) == 2
    assert all(np.isfinite(errors))
    # As shipped (checks and supervisor on), the run learns without softening anything.
    errors = friction_run(True, 2, tmp_path, unchecked=False)
    print("ukf-qp on MuJoCo friction, as shipped, Σ‖e_θ‖ per trial:", errors)
    assert errors[2] < 0.2 * errors[0], errors
