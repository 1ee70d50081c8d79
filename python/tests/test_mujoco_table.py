"""`examples/mujoco_table.py`, issue 20's MuJoCo table: its one-cell mode runs two learning
trials of the UKF-fed run on the RK4 variant, prints the cell's Markdown row (the estimate
right and used, the error falling) and writes the per-trial CSV that `--from-csv` turns into
the same table."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip(
    "mujoco",
    reason="qilc.mujoco needs the `mujoco` package (pip install mujoco); python/ci.sh installs it",
)

SCRIPT = Path(__file__).resolve().parents[1] / "examples" / "mujoco_table.py"


def test_one_cell_rk4_ukf(tmp_path: Path) -> None:
    out = tmp_path / "cell.csv"
    cmd = [sys.executable, str(SCRIPT), "--variants", "rk4", "--runs", "ukf", "--trials", "2",
           "--csv", str(out), "--quiet"]
    printed = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    rows = [line for line in printed.splitlines() if line.startswith("| rk4 | ukf |")]
    assert len(rows) == 1, printed
    with open(out, newline="") as f:
        trials = list(csv.DictReader(f))
    assert [int(r["trial"]) for r in trials] == [0, 1, 2]
    e = [float(r["e_theta_sum"]) for r in trials]
    # Trial 0 is the gravity-compensated first input (2.19 rad); two steps take it below 0.2 rad.
    assert 2.0 < e[0] < 2.4 and e[2] < 0.1 * e[0], e
    # With nothing unmodelled the payload estimate is right and used: 1.5 kg within 1 %.
    m_hat = float(trials[1]["theta_hat_m"])
    assert abs(m_hat - 1.5) < 0.015, m_hat
    assert [r["theta_rejected"] for r in trials[:2]] == ["0", "0"]
    cols = [c.strip() for c in rows[0].strip("|").split("|")]
    # Not above trial 0 after trial 1; both estimates checked and used; the supervisor on, idle.
    assert cols[4] == "no" and cols[7] == "0 of 2" and cols[9] == "0", cols
    again = subprocess.run([sys.executable, str(SCRIPT), "--from-csv", str(out)],
                           capture_output=True, text=True, check=True).stdout
    assert rows[0] in again.splitlines()
