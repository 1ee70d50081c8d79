"""The `panda-payload` preset from Python: a Franka Panda at 1 kHz carrying a 1.5 kg payload
its controller believes weighs 0.3 kg, learning a 4 s pick-and-place with improved Q-ILC —
from the raw measurements, from a UKF that estimates the payload, and with the UKF plus the
constrained step (the URDF's effort limits and a torque-rate limit).

Prints the error per trial and the payload estimate; with matplotlib installed (optional:
`pip install matplotlib`) also plots them to `panda_payload.png`.

    python examples/panda_payload.py              # the preset as shipped (≈ 2 min here)
    python examples/panda_payload.py --trials 3   # a shorter run
"""

from __future__ import annotations

import argparse
import time

try:
    import tomllib  # Python ≥ 3.11: the believed payload, read from the scenario's TOML
except ModuleNotFoundError:  # Python 3.9, 3.10: the figure goes without that line
    tomllib = None

import qilc


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--trials", type=int, help="learning trials (default: the preset's 15)")
    parser.add_argument("--out", default="panda_payload.png", help="figure file (needs matplotlib)")
    args = parser.parse_args()

    scenario = qilc.Scenario.preset("panda-payload")
    if args.trials is not None:
        text = scenario.to_toml().replace(f"trials = {scenario.trials}", f"trials = {args.trials}")
        scenario = qilc.Scenario.from_toml(text)
    print(f"{scenario.name}: {scenario.description}")
    print(f"N = {scenario.samples} samples at dt = {scenario.dt} s, {scenario.trials} learning trials, runs {scenario.run_names}")

    start = time.perf_counter()
    result = scenario.run()  # the GIL is released meanwhile
    print(f"ran in {time.perf_counter() - start:.1f} s\n")

    truth = dict(zip(result["parameter_names"], result["true_parameters"]))
    print(f"{'trial':>5}  " + "  ".join(f"{name:>12}" for name in result["runs"]) + "   Σ_j ‖e_θ,j‖₂ (rad)")
    k = min(len(run["trial"]) for run in result["runs"].values())
    for t in range(k):
        print(f"{t:>5}  " + "  ".join(f"{run['e_theta_sum'][t]:12.5f}" for run in result["runs"].values()))
    for name, run in result["runs"].items():
        if run["theta_hat"] is not None:
            m = run["theta_hat"][-1, 0]
            print(f"{name}: payload mass estimate {m:.4f} kg after trial {run['trial'][-1]} (truth {truth['payload_mass']} kg)")
        if run["max_violation"] is not None:
            print(f"{name}: worst limit excess in the last trial {run['max_violation'][-1]:.3g} N·m")

    try:
        import matplotlib
        import matplotlib.ticker

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("\n(matplotlib is not installed: no figure; `pip install matplotlib` for one)")
        return
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    for name, run in result["runs"].items():
        ax1.semilogy(run["trial"], run["e_theta_sum"], marker="o", label=name)
        if run["theta_hat"] is not None:
            ax2.plot(run["trial"], run["theta_hat"][:, 0], marker="o", label=name)
    ax1.set(xlabel="trial", ylabel="Σ_j ‖e_θ,j‖₂ (rad)", title="tracking error per trial")
    ax2.axhline(truth["payload_mass"], color="k", linestyle="--", label="truth")
    if tomllib is not None:
        believed = tomllib.loads(scenario.to_toml())["nominal"]["payload"]["mass"]
        ax2.axhline(believed, color="gray", linestyle=":", label="believed (nominal)")
    ax2.set(xlabel="trial", ylabel="payload mass estimate (kg)", title="UKF payload estimate")
    for ax in (ax1, ax2):
        ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
