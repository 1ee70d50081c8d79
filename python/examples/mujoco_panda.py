"""The `panda-payload` preset learning on MuJoCo: qilc's `Stepper` (the learning step of a real
robot, `qilc step`) between trials, `qilc.mujoco.MujocoPlant` as the robot — the same URDF and
payload (1.5 kg, 5 cm off the flange, believed 0.3 kg), the preset's PD servo saturating at the
URDF's effort limits, at 1 kHz over the preset's whole 4 s grid, with the preset's sensor noise
(σ = 0.01°, 0.1°/s) from the plant's own generator.

Variants (what MuJoCo has and qilc's model does not):

    rk4           nothing: RK4, one step per sample (= qilc's own plant to round-off)
    implicitfast  MuJoCo's implicitfast integrator, 4 sub-steps per sample
    armature      + 0.1 kg·m² armature on every joint (MuJoCo Menagerie's Panda value)
    friction      + 1 N·m·s/rad viscous damping and 0.3 N·m dry friction on every joint
    delay         + one sample of delay in the servo's measurements
    all           all of the above, with the implicit integrator (4 sub-steps)

Prints per trial Σ_j ‖e_θ,j‖₂ of the true states (rad), the peak applied torque, the seconds
the MuJoCo trial and the learning step took and, for a run with an estimator (ukf, ukf-qp), the
payload estimate θ̂ = [m, m c_x, m c_y, m c_z] (kg, kg·m) after the trial. About 0.4 s per
MuJoCo trial (4000 samples, the implicit variant with 4 sub-steps 0.9 s) and 0.5 s per raw
learning step (3.5 s with the UKF) on a loaded 2-core machine: the preset's grid as shipped.

    python examples/mujoco_panda.py armature             # the raw run, 5 learning trials
    python examples/mujoco_panda.py all --run ukf --trials 3
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

import qilc
import qilc.mujoco as qm

VARIANTS = {
    "rk4": {},
    "implicitfast": {"integrator": "implicitfast", "substeps": 4},
    "armature": {"armature": 0.1},
    "friction": {"damping": 1.0, "frictionloss": 0.3},
    "delay": {"delay_samples": 1},
    "all": {
        "armature": 0.1,
        "damping": 1.0,
        "frictionloss": 0.3,
        "delay_samples": 1,
        "integrator": "implicit",
        "substeps": 4,
    },
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("variant", nargs="?", default="rk4", choices=list(VARIANTS))
    parser.add_argument("--run", default="raw", help="the preset's run: raw, ukf or ukf-qp (default raw)")
    parser.add_argument("--trials", type=int, default=5, help="learning trials after trial 0 (default 5)")
    parser.add_argument("--no-noise", action="store_true", help="noise-free measurements")
    args = parser.parse_args()

    scenario = qilc.Scenario.preset("panda-payload")
    options = VARIANTS[args.variant]
    plant = qm.MujocoPlant(scenario, noise_sigma=None if args.no_noise else "scenario", seed=3, **options)
    reference = scenario.reference()
    print(f"{scenario.name}, run `{args.run}` on MuJoCo {mujoco.__version__}: variant {args.variant} {options or ''}")
    print(f"N = {scenario.samples} samples at dt = {scenario.dt} s; {plant!r}")

    with tempfile.TemporaryDirectory() as tmp:
        stepper = qilc.Stepper(scenario, args.run, Path(tmp) / "state.toml")
        u = stepper.first_input()
        print(f"\n{'trial':>5}  {'Σ‖e_θ‖ (rad)':>13}  {'peak |τ| (N·m)':>14}  {'plant s':>7}  {'step s':>6}  θ̂ after the trial")
        for trial in range(args.trials + 1):
            start = time.perf_counter()
            out = plant.run_trial(u)
            t_plant = time.perf_counter() - start
            e = np.linalg.norm(out["truth"][:, :7] - reference.q[1:], axis=0).sum()
            line = f"{trial:>5}  {e:13.5f}  {np.abs(out['torques']).max():14.2f}  {t_plant:7.2f}"
            if trial < args.trials:
                start = time.perf_counter()
                try:
                    u = stepper.step(u, out["measured"])
                except qilc.QilcError as err:  # e.g. an infeasible constrained step (ukf-qp)
                    print(line + f"  the learning step failed: {type(err).__name__}: {err}")
                    break
                line += f"  {time.perf_counter() - start:6.2f}"
                state = stepper.state
                if state is not None and state["estimator"].size:  # a run with an estimator
                    line += "  " + np.array2string(state["theta"], precision=4, suppress_small=True)
            print(line)


if __name__ == "__main__":
    main()
