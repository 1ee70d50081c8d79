"""Task space in Python: `Robot.fk` and `Robot.jacobian` against `qilc inspect --frame`
(the root crate's binary), the Jacobian against finite differences of `fk`, `Robot.ik`
round trips and refusals, and the tool-error columns of a scenario's records."""

from __future__ import annotations

import json

import numpy as np
import pytest

import qilc
from conftest import REPO, qilc_cli

PANDA = ("panda_link0", "panda_link8")
TCP = "panda_hand_tcp"
URDF = REPO / "robots" / "panda.urdf"


def test_fk_and_jacobian_match_inspect(tmp_path):
    robot = qilc.Robot.builtin("panda")
    rng = np.random.default_rng(8)
    lim = robot.limits
    q = rng.uniform(lim["lower"], lim["upper"], size=(5, 7))
    head = [f"{p}{j}" for p in ("q", "qd", "tau") for j in range(1, 8)]
    with open(tmp_path / "states.csv", "w") as f:
        f.write(",".join(head) + "\n")
        for row in q:
            f.write(",".join([repr(float(v)) for v in row] + ["0"] * 14) + "\n")
    out = qilc_cli(
        "inspect", str(URDF), "--root", PANDA[0], "--tip", PANDA[1],
        "--frame", TCP, "--states", str(tmp_path / "states.csv"),
    )
    rows = [json.loads(line) for line in out.splitlines()]
    t, j = robot.fk(q, TCP), robot.jacobian(q, TCP)
    assert t.shape == (5, 4, 4) and j.shape == (5, 6, 7)
    for i, row in enumerate(rows):
        np.testing.assert_allclose(np.array(row["frame_pose"]), t[i], rtol=0, atol=1e-14)
        assert np.array_equal(np.array(row["frame_jacobian"]), j[i])
        assert np.array_equal(robot.fk(q[i], TCP), t[i])
    np.testing.assert_array_equal(t[:, 3, :], np.tile([0.0, 0.0, 0.0, 1.0], (5, 1)))


def test_jacobian_is_the_derivative_of_fk():
    robot = qilc.Robot.builtin("ur5")
    q = np.array([0.3, -1.1, 1.2, -1.6, -1.4, 0.5])
    jac = robot.jacobian(q, "ee_link")
    h = 1e-6
    for k in range(6):
        dq = np.zeros(6)
        dq[k] = h
        tp, tm = robot.fk(q + dq, "ee_link"), robot.fk(q - dq, "ee_link")
        v = (tp[:3, 3] - tm[:3, 3]) / (2 * h)
        # ω from Ṙ Rᵀ = [ω]×, by central differences of R.
        w_skew = (tp[:3, :3] - tm[:3, :3]) / (2 * h) @ robot.fk(q, "ee_link")[:3, :3].T
        w = np.array([w_skew[2, 1], w_skew[0, 2], w_skew[1, 0]])
        np.testing.assert_allclose(jac[:3, k], v, atol=1e-8)
        np.testing.assert_allclose(jac[3:, k], w, atol=1e-8)


def test_ik_round_trips_and_refuses():
    robot = qilc.Robot.builtin("panda")
    home = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
    target_q = home + np.array([0.2, 0.1, -0.15, 0.2, 0.1, -0.1, 0.3])
    pose = robot.fk(target_q, TCP)
    q = robot.ik(pose, TCP, home)
    assert q.shape == (7,)
    got = robot.fk(q, TCP)
    np.testing.assert_allclose(got[:3, 3], pose[:3, 3], atol=1e-9)
    np.testing.assert_allclose(got[:3, :3], pose[:3, :3], atol=1e-9)
    assert np.all(q >= robot.limits["lower"]) and np.all(q <= robot.limits["upper"])
    # The position only: the orientation left free.
    free = robot.ik(pose, TCP, home, orientation="free")
    np.testing.assert_allclose(robot.fk(free, TCP)[:3, 3], pose[:3, 3], atol=1e-9)
    far = pose.copy()
    far[:3, 3] = [2.0, 0.0, 0.5]
    with pytest.raises(qilc.SolverError, match="mm"):
        robot.ik(far, TCP, home)
    bad = pose.copy()
    bad[0, 0] = 2.0
    with pytest.raises(qilc.InputError, match="orthonormal"):
        robot.ik(bad, TCP, home)
    with pytest.raises(qilc.InputError, match="panda_tool"):
        robot.fk(home, "panda_tool")
    with pytest.raises(ValueError, match="orientation"):
        robot.ik(pose, TCP, home, orientation="some")
    with pytest.raises(qilc.InputError, match="no URDF frames"):
        qilc.Robot.paper_arm().fk(np.zeros(2), "link2")


def test_scenario_records_the_tool_error():
    text = qilc.Scenario.preset("panda-pick-place").to_toml().replace("trials = 10", "trials = 1")
    r = qilc.Scenario.from_toml(text).run()
    header = r["trials_csv"].splitlines()[0].split(",")
    for key in ("tool_pos_rms_mm", "tool_pos_max_mm", "tool_rot_max_deg"):
        assert key in header
        for run in r["runs"].values():
            assert run[key].shape == (2,) and run[key].dtype == np.float64
    for run in r["runs"].values():
        # Trial 0 misses the path by centimetres; one learning trial brings it down.
        assert run["tool_pos_max_mm"][0] > 10.0
        assert run["tool_pos_max_mm"][1] < 0.5 * run["tool_pos_max_mm"][0]
        assert np.all(run["tool_pos_rms_mm"] <= run["tool_pos_max_mm"])
    plain = qilc.Scenario.preset("convergence").run()
    assert all(run["tool_pos_max_mm"] is None for run in plain["runs"].values())
