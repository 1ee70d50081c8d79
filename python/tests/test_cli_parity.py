"""The bindings reproduce the command line: a scenario's `trials.csv` to the bit, its
last inputs to the bit, and the preset files."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np
import pytest

import qilc
from conftest import qilc_cli

# Fast presets covering the paper arm, noise + UKF estimation, the constrained QP with its
# violation and solver columns, a 6-joint URDF robot; and the Panda preset shortened to one
# learning trial (payload θ, UKF, QP with the URDF's limits).
CASES = {
    "convergence": None,
    "robustness": None,
    "constrained": None,
    "ur5-swing": None,
    "panda-payload": lambda t: t.replace("trials = 15", "trials = 1"),
}


def rust_e(v: float) -> str:
    """Rust's `{:.9e}` (what trials.csv uses): `1.234567890e-3`, `NaN`, `inf`."""
    if math.isnan(v):
        return "NaN"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    mantissa, exponent = f"{v:.9e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def scenario_text(name: str) -> str:
    text = qilc.Scenario.preset(name).to_toml()
    edit = CASES[name]
    return edit(text) if edit else text


@pytest.fixture(scope="module", params=list(CASES))
def case(request, tmp_path_factory):
    """(scenario, Python result, CLI output directory) for one preset."""
    name = request.param
    tmp = tmp_path_factory.mktemp(name)
    text = scenario_text(name)
    path = tmp / f"{name}.toml"
    path.write_text(text)
    qilc_cli("--quiet", "run", str(path), "--out", str(tmp / "out"))
    scenario = qilc.Scenario.from_toml(text)
    return scenario, scenario.run(), tmp / "out" / scenario.name


def drop_update_ms(text: str) -> list[list[str]]:
    rows = list(csv.reader(io.StringIO(text)))
    k = rows[0].index("update_ms")
    return [r[:k] + r[k + 1 :] for r in rows]


def test_preset_toml_matches_cli():
    for name in qilc.Scenario.preset_names():
        assert qilc_cli("scenario", name) == qilc.Scenario.preset(name).to_toml(), name
        again = qilc.Scenario.from_toml(qilc.Scenario.preset(name).to_toml())
        assert again == qilc.Scenario.preset(name)


def test_trials_csv_to_the_bit(case):
    """Every column but the wall-clock `update_ms` is the CLI's, character for character."""
    _, result, out = case
    cli = (out / "trials.csv").read_text()
    assert drop_update_ms(result["trials_csv"]) == drop_update_ms(cli)


def test_arrays_are_the_csv_numbers(case):
    """The dict's arrays print as the CSV's cells: the arrays are the numbers the CLI wrote."""
    _, result, out = case
    rows = list(csv.DictReader(io.StringIO((out / "trials.csv").read_text())))
    nq = len(result["joint_names"])
    ours = list(csv.DictReader(io.StringIO(result["trials_csv"])))
    i = 0
    for name, run in result["runs"].items():
        for k in range(len(run["trial"])):
            row = rows[i]
            i += 1
            assert row["law"] == name and int(row["trial"]) == run["trial"][k]
            for j in range(nq):
                assert row[f"e_theta_j{j + 1}"] == rust_e(run["e_theta"][k, j])
                assert row[f"e_v_j{j + 1}"] == rust_e(run["e_v"][k, j])
            assert row["du_norm"] == rust_e(run["du_norm"][k])
            assert row["peak_torque"] == rust_e(run["peak_torque"][k])
            assert ours[i - 1]["update_ms"] == f"{run['update_time'][k] * 1e3:.3f}"
            if run["max_violation"] is not None:
                assert row["max_violation"] == rust_e(run["max_violation"][k])
            if run["step_solver"] is not None:
                assert row["step_solver"] == (run["step_solver"][k] or "")
            if "estimator" in row:
                assert row["estimator"] == (run["estimator"] or "raw")
                for p, pname in enumerate(result["parameter_names"]):
                    cell = row[f"{pname}_hat"]
                    if run["theta_hat"] is None or np.isnan(run["theta_hat"][k, p]):
                        assert cell == ""
                    else:
                        assert cell == rust_e(run["theta_hat"][k, p])
    assert i == len(rows)


def test_last_inputs_to_the_bit(case):
    """`input_<run>.csv` holds the last input in shortest exact form: equal as float64."""
    scenario, result, out = case
    for name, run in result["runs"].items():
        rows = list(csv.reader(io.StringIO((out / f"input_{name}.csv").read_text())))
        assert rows[0] == ["t"] + [f"u{j + 1}" for j in range(run["last_input"].shape[1])]
        # Python's float() rounds correctly, so the shortest form parses to the same bits.
        table = np.array([[float(v) for v in r] for r in rows[1:]])
        assert np.array_equal(table[:, 1:], run["last_input"]), name
        assert np.array_equal(table[:, 0], np.arange(scenario.samples) * scenario.dt)
