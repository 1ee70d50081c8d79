"""Issue 20's table on MuJoCo: each plant variant of ``mujoco_panda.py`` × the three runs of the
``panda-payload`` preset (``raw``: the improved law on the raw measurements; ``ukf``: fed by the
UKF's payload estimate; ``ukf-qp``: the same with the URDF's limits in a QP), the preset's sensor
noise, learning by qilc's ``Stepper`` (the learning step of ``qilc step``: supervisor, estimate
check and soft limits as on a robot).

Per cell it reports Σ_j ‖e_θ,j‖₂ of the true states (rad) of trial 0 and of the last trial, the
worst trial after trial 1 and whether it exceeds trial 0, the payload mass of the last step's
estimate θ̂ and of the θ it used, how many θ̂ the check rejected, and the supervisor's events
(with the fallback to raw). It prints a Markdown table and writes the per-trial numbers to a CSV,
from which ``--from-csv`` prints the table again (so the grid can be run in pieces).

    python examples/mujoco_table.py                                  # the whole grid, 15 trials
    python examples/mujoco_table.py --variants rk4 --runs ukf --trials 2   # one cell
    python examples/mujoco_table.py --variants armature --csv arm.csv
    python examples/mujoco_table.py --from-csv rk4.csv arm.csv ...   # the table of pieces

Not in the table: the slack of softened steps. The ``Stepper`` (like ``qilc step``) keeps the
law's update only as the next input; the slack it carries (``LawUpdate::slack``) is in the
records of ``Scenario.run`` on qilc's own plant, not in the learning state.
"""

from __future__ import annotations

import argparse
import csv
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import mujoco_panda  # noqa: E402  (the variants)

import qilc  # noqa: E402
import qilc.mujoco as qm  # noqa: E402

VARIANTS = mujoco_panda.VARIANTS
RUNS = ["raw", "ukf", "ukf-qp"]
TRUE_MASS = 1.5  # kg, the preset's payload
FIELDS = [
    "variant", "run", "trial", "e_theta_sum", "peak_torque", "plant_s", "step_s",
    "theta_hat_m", "theta_used_m", "theta_rejected", "sup_events", "sup_fallen_back",
    "sup_action", "step_error",
]


def run_cell(variant: str, run: str, trials: int, noise: bool, seed: int, log=print) -> list[dict]:
    """Trial 0 and `trials` learning trials of `run` on MuJoCo variant `variant`: one row per
    trial, the learning step's outputs on the row of the trial whose data it consumed."""
    scenario = qilc.Scenario.preset("panda-payload")
    plant = qm.MujocoPlant(
        scenario, noise_sigma="scenario" if noise else None, seed=seed, **VARIANTS[variant]
    )
    q_ref = scenario.reference().q[1:]
    nq = scenario.nq
    rows: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        stepper = qilc.Stepper(scenario, run, Path(tmp) / "state.toml")
        u = stepper.first_input()
        for trial in range(trials + 1):
            start = time.perf_counter()
            out = plant.run_trial(u)
            row = {
                "variant": variant, "run": run, "trial": trial,
                "e_theta_sum": float(np.linalg.norm(out["truth"][:, :nq] - q_ref, axis=0).sum()),
                "peak_torque": float(np.abs(out["torques"]).max()),
                "plant_s": time.perf_counter() - start,
                "step_s": "", "theta_hat_m": "", "theta_used_m": "", "theta_rejected": "",
                "sup_events": "", "sup_fallen_back": "", "sup_action": "", "step_error": "",
            }
            rows.append(row)
            if trial < trials:
                start = time.perf_counter()
                try:
                    u = stepper.step(u, out["measured"])
                except qilc.QilcError as err:  # reported, never hidden: the cell stops here
                    row["step_error"] = f"{type(err).__name__}: {err}"
                    log(f"  {variant}/{run} trial {trial}: step failed: {row['step_error']}")
                    break
                row["step_s"] = time.perf_counter() - start
                state = stepper.state
                if state["theta_hat"].size:
                    row["theta_hat_m"] = float(state["theta_hat"][0])
                if state["estimator"].size:
                    row["theta_used_m"] = float(state["theta"][0])
                    row["theta_rejected"] = int(state["theta_rejected"])
                sup = state["supervisor"]
                if sup is not None:
                    row["sup_events"] = sup["events"]
                    row["sup_fallen_back"] = int(sup["fallen_back"])
                    row["sup_action"] = sup["action"]
            log(
                f"  {variant}/{run} trial {trial:2}: Σ‖e_θ‖ = {row['e_theta_sum']:.5f} rad"
                + (f", m̂ = {row['theta_hat_m']:.4f}" if row["theta_hat_m"] != "" else "")
                + (" (rejected)" if row["theta_rejected"] == 1 else "")
                + (f", supervisor: {row['sup_action']}" if row["sup_action"] else "")
            )
    return rows


def _num(v) -> float:
    return float(v) if v not in ("", None) else float("nan")


def _event(action: str) -> str:
    """The kind of a supervisor event from its message (empty: the law's step passed)."""
    if "running trial" not in action and "failed" not in action:
        return ""
    for key, kind in (("grew past", "growth"), ("not below", "no improvement"),
                      ("failed", "step failed"), ("torque", "torque bound"), ("joint", "joint bound")):
        if key in action:
            return kind
    return "event"


def summarize(rows: list[dict]) -> dict:
    """One cell's numbers from its per-trial rows (trial order)."""
    rows = sorted(rows, key=lambda r: int(r["trial"]))
    e = np.array([_num(r["e_theta_sum"]) for r in rows])
    later = e[2:]
    worst = int(np.argmax(later)) + 2 if later.size else None
    stepped = [r for r in rows if r["step_s"] not in ("", None)]
    last = stepped[-1] if stepped else {}
    hats = [r for r in stepped if r["theta_hat_m"] not in ("", None)]
    events = [f"{int(r['trial'])} {_event(r['sup_action'])}" for r in rows if _event(r["sup_action"])]
    fell = [int(r["trial"]) for r in rows if "fell back" in r["sup_action"]]
    errors = [f"{int(r['trial'])}: {r['step_error']}" for r in rows if r["step_error"]]
    checked = [r for r in stepped if r["theta_rejected"] not in ("", None) and r["theta_hat_m"] not in ("", None)]
    return {
        "variant": rows[0]["variant"], "run": rows[0]["run"], "e": e,
        "trials": len(e) - 1, "worst": worst,
        "worse_than_0": bool(later.size and (later > e[0]).any()),
        "m_hat": _num(hats[-1]["theta_hat_m"]) if hats else float("nan"),
        "m_hat_trial": int(hats[-1]["trial"]) if hats else None,
        "m_used": _num(last.get("theta_used_m")),
        "rejected": sum(str(r["theta_rejected"]) == "1" for r in checked), "checked": len(checked),
        "has_estimator": any(r["theta_used_m"] not in ("", None) for r in stepped),
        "events": last.get("sup_events", ""), "event_list": events, "fell_back_after": fell,
        "errors": errors,
        "step_s": float(np.mean([_num(r["step_s"]) for r in stepped])) if stepped else float("nan"),
    }


def _mass(m: float) -> str:
    if not np.isfinite(m):
        return "–"
    return f"{m:.4f} ({100 * (m - TRUE_MASS) / TRUE_MASS:+.2f} %)"


def table(cells: list[dict]) -> str:
    """The Markdown table of the cells (in variant, run order), with the last trial against
    the raw run's last trial on the same variant."""
    order = {v: i for i, v in enumerate(VARIANTS)}
    cells = sorted(cells, key=lambda c: (order.get(c["variant"], 99), RUNS.index(c["run"])))
    raw_last = {c["variant"]: c["e"][-1] for c in cells if c["run"] == "raw"}
    out = [
        "| variant | run | trial 0 → last (rad) | worst after trial 1 | > trial 0? | last / raw's last "
        "| m̂ of the last θ̂ (kg) | θ̂ rejected | m used at the end | supervisor events | step s |",
        "|---|---|---|---|---|---:|---|---|---|---|---:|",
    ]
    for c in cells:
        e = c["e"]
        worst = f"{e[c['worst']]:.4f} (trial {c['worst']})" if c["worst"] is not None else "–"
        ratio = raw_last.get(c["variant"])
        ratio = "1" if c["run"] == "raw" else (f"{e[-1] / ratio:.2f}" if ratio else "–")
        if c["has_estimator"]:
            m_hat = _mass(c["m_hat"]) + (f" (trial {c['m_hat_trial']})" if c["m_hat_trial"] != c["trials"] - 1 else "")
            rej = f"{c['rejected']} of {c['checked']}"
            used = _mass(c["m_used"])
        else:
            m_hat = rej = used = "–"
        if c["events"] == "":
            sup = "off"
        else:
            sup = f"{c['events']}" + (f": {', '.join(c['event_list'])}" if c["event_list"] else "")
            if c["fell_back_after"]:
                sup += f"; fell back to raw after trial {c['fell_back_after'][0]}"
        if c["errors"]:
            sup += " **step error**: " + "; ".join(x.replace("|", "/") for x in c["errors"])
        out.append(
            f"| {c['variant']} | {c['run']} | {e[0]:.4f} → {e[-1]:.4f} | {worst} "
            f"| {'**yes**' if c['worse_than_0'] else 'no'} | {ratio} | {m_hat} | {rej} | {used} "
            f"| {sup} | {c['step_s']:.1f} |"
        )
    return "\n".join(out)


def read_csv(paths: list[str]) -> list[dict]:
    rows: list[dict] = []
    for p in paths:
        with open(p, newline="") as f:
            rows.extend(csv.DictReader(f))
    return rows


def cells_of(rows: list[dict]) -> list[dict]:
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        groups.setdefault((r["variant"], r["run"]), []).append(r)
    return [summarize(g) for g in groups.values()]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated (default: all)")
    parser.add_argument("--runs", default=",".join(RUNS), help="comma-separated (default: raw,ukf,ukf-qp)")
    parser.add_argument("--trials", type=int, default=15, help="learning trials after trial 0 (default 15)")
    parser.add_argument("--seed", type=int, default=3, help="the plant's noise seed (default 3)")
    parser.add_argument("--no-noise", action="store_true", help="noise-free measurements")
    parser.add_argument("--csv", default="mujoco_table.csv", help="per-trial CSV to write")
    parser.add_argument("--quiet", action="store_true", help="no per-trial lines")
    parser.add_argument("--from-csv", nargs="+", metavar="CSV", help="only print the table of these CSVs")
    args = parser.parse_args()

    if args.from_csv:
        print(table(cells_of(read_csv(args.from_csv))))
        return
    variants = [v for v in args.variants.split(",") if v]
    runs = [r for r in args.runs.split(",") if r]
    for v in variants:
        if v not in VARIANTS:
            parser.error(f"unknown variant {v!r} (one of {', '.join(VARIANTS)})")
    for r in runs:
        if r not in RUNS:
            parser.error(f"unknown run {r!r} (one of {', '.join(RUNS)})")
    log = (lambda *_: None) if args.quiet else (lambda s: print(s, flush=True))
    rows: list[dict] = []
    with open(args.csv, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=FIELDS)
        writer.writeheader()
        for v in variants:
            for r in runs:
                cell = run_cell(v, r, args.trials, not args.no_noise, args.seed, log)
                writer.writerows(cell)
                f.flush()
                rows.extend(cell)
    print(table(cells_of(read_csv([args.csv]))))


if __name__ == "__main__":
    main()
