"""`qilc.Robot`: URDF loading matches `qilc inspect`, the paper arm matches the independent
Lagrangian derivation, shapes and dtypes, batches, parameters."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import qilc
from conftest import REPO, qilc_cli

PANDA = ("panda_link0", "panda_link8")


def states_csv(path: Path, q, qd, tau):
    nq = q.shape[1]
    head = [f"q{j + 1}" for j in range(nq)] + [f"qd{j + 1}" for j in range(nq)] + [f"tau{j + 1}" for j in range(nq)]
    with open(path, "w") as f:
        f.write(",".join(head) + "\n")
        for row in np.hstack([q, qd, tau]):
            f.write(",".join(repr(float(v)) for v in row) + "\n")


def test_panda_matches_inspect_states(panda_urdf, tmp_path):
    """Mass matrix, bias, gravity and q̈ equal `qilc inspect --states`'s (printed in shortest
    exact form) to the bit, one state at a time and as a batch."""
    robot = qilc.Robot.from_urdf(panda_urdf, *PANDA)
    rng = np.random.default_rng(4)
    lim = robot.limits
    k = 25
    q = rng.uniform(lim["lower"], lim["upper"], size=(k, 7))
    qd = rng.uniform(-1.0, 1.0, size=(k, 7))
    tau = rng.uniform(-10.0, 10.0, size=(k, 7))
    states_csv(tmp_path / "states.csv", q, qd, tau)
    out = qilc_cli("inspect", str(panda_urdf), "--root", PANDA[0], "--tip", PANDA[1], "--states", str(tmp_path / "states.csv"))
    rows = [json.loads(line) for line in out.splitlines()]
    assert len(rows) == k
    m, b = robot.mass_matrix(q), robot.bias(q, qd)
    g, a = robot.gravity(q), robot.forward_dynamics(q, qd, tau)
    for i, row in enumerate(rows):
        assert np.array_equal(np.array(row["m"]), m[i])
        assert np.array_equal(np.array(row["bias"]), b[i])
        assert np.array_equal(np.array(row["gravity"]), g[i])
        assert np.array_equal(np.array(row["qdd"]), a[i])
        assert np.array_equal(robot.mass_matrix(q[i]), m[i])
        assert np.array_equal(robot.forward_dynamics(q[i], qd[i], tau[i]), a[i])
    # Inverse dynamics undoes forward dynamics.
    np.testing.assert_allclose(robot.inverse_dynamics(q, qd, a), tau, atol=1e-9)


def test_panda_matches_inspect_table(panda_urdf):
    """Joint names and limits as `qilc inspect` lists them."""
    robot = qilc.Robot.from_urdf(panda_urdf, *PANDA)
    out = qilc_cli("inspect", str(panda_urdf), "--root", PANDA[0], "--tip", PANDA[1])
    lines = out.splitlines()
    assert "7 actuated joints" in lines[0]
    table = [l.split() for l in lines[2:9]]
    assert robot.joint_names == [r[1] for r in table] == [f"panda_joint{j}" for j in range(1, 8)]
    for key, col in [("lower", -6), ("upper", -5), ("velocity", -4), ("effort", -3)]:
        cli = np.array([float(r[col]) for r in table])
        np.testing.assert_allclose(robot.limits[key], cli, atol=5e-4 if key != "effort" else 5e-3)
    gravity_line = next(l for l in lines if l.startswith("gravity torques at q = 0"))
    g0 = np.array(json.loads(gravity_line.split(": ", 1)[1]))
    np.testing.assert_allclose(robot.gravity(np.zeros(7)), g0, atol=5e-7)


def test_paper_arm_matches_lagrange():
    # The independent Lagrangian derivation, committed in tests/data (the shared copy's twin).
    data = json.loads((REPO / "tests" / "data" / "two_link_lagrange.json").read_text())
    p = data["params"]
    robot = qilc.Robot.paper_arm([p["I1"], p["I2"]], m=[p["m1"], p["m2"]], l1=p["l1"], lc=[p["lc1"], p["lc2"]], g=p["g"])
    assert robot.parameter_names == ["I1", "I2"] and robot.joint_names == ["joint1", "joint2"]
    for s in data["samples"]:
        np.testing.assert_allclose(robot.mass_matrix(s["q"]), s["M"], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(robot.bias(s["q"], s["qd"]), s["bias"], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(robot.forward_dynamics(s["q"], s["qd"], s["tau"]), s["qdd"], rtol=1e-11, atol=1e-11)


def test_two_link_urdf_is_the_paper_arm():
    arm = qilc.Robot.paper_arm()
    urdf = qilc.Robot.builtin("two_link")
    rng = np.random.default_rng(1)
    q, qd, tau = rng.normal(size=(3, 50, 2))
    np.testing.assert_allclose(urdf.mass_matrix(q), arm.mass_matrix(q), atol=1e-12)
    np.testing.assert_allclose(urdf.bias(q, qd), arm.bias(q, qd), atol=1e-12)
    np.testing.assert_allclose(urdf.forward_dynamics(q, qd, tau), arm.forward_dynamics(q, qd, tau), atol=1e-10)


def test_builtin_panda_is_the_shipped_one(panda_urdf):
    shipped = qilc.Robot.from_urdf(panda_urdf, *PANDA)
    builtin = qilc.Robot.builtin("panda")
    q = np.linspace(-0.5, 0.5, 7)
    assert np.array_equal(shipped.mass_matrix(q), builtin.mass_matrix(q))


def test_builtin_panda_is_the_shared_one(shared):
    builtin = qilc.Robot.builtin("panda")
    q = np.linspace(-0.5, 0.5, 7)
    shared = qilc.Robot.from_urdf(shared / "robots" / "panda.urdf", *PANDA)
    np.testing.assert_allclose(shared.mass_matrix(q), builtin.mass_matrix(q), rtol=1e-9, atol=1e-12)


def test_parameters(panda_urdf):
    plain = qilc.Robot.from_urdf(panda_urdf, *PANDA)
    assert (plain.nq, plain.nx, plain.np) == (7, 14, 0)
    assert plain.theta.shape == (0,) and plain.theta.dtype == np.float64
    payload = qilc.Robot.from_urdf(panda_urdf, *PANDA, "payload", payload={"mass": 1.5, "com": [0.05, 0.0, 0.0]})
    assert payload.np == 4
    assert payload.parameter_names == ["payload_mass", "payload_mcx", "payload_mcy", "payload_mcz"]
    np.testing.assert_allclose(payload.theta, [1.5, 0.075, 0.0, 0.0])
    assert payload.positive_parameters == [True, False, False, False]
    masses = qilc.Robot.from_urdf(panda_urdf, *PANDA, "link_masses")
    assert masses.np == 7 and all(masses.positive_parameters)
    q = np.full(7, 0.3)
    # A payload adds gravity torque; θ overrides per call and with_theta agree.
    assert not np.allclose(payload.gravity(q), plain.gravity(q))
    heavier = payload.with_theta([3.0, 0.15, 0.0, 0.0])
    assert np.array_equal(heavier.gravity(q), payload.gravity(q, theta=[3.0, 0.15, 0.0, 0.0]))
    np.testing.assert_allclose(masses.mass_matrix(q), plain.mass_matrix(q), rtol=1e-12, atol=1e-14)
    doubled = masses.with_theta(2 * masses.theta)
    np.testing.assert_allclose(doubled.gravity(q), 2 * plain.gravity(q), rtol=1e-12, atol=1e-12)
    # Gravity and armature options.
    flipped = qilc.Robot.from_urdf(panda_urdf, *PANDA, gravity=[0.0, 0.0, 9.81])
    np.testing.assert_allclose(flipped.gravity(q), -plain.gravity(q), atol=1e-12)
    arm = qilc.Robot.from_urdf(panda_urdf, *PANDA, armature=np.full(7, 0.1))
    np.testing.assert_allclose(arm.mass_matrix(q) - plain.mass_matrix(q), 0.1 * np.eye(7), atol=1e-12)


@pytest.mark.parametrize("name", ["two_link", "panda", "ur5", "so101"])
def test_shapes_and_dtypes(name):
    robot = qilc.Robot.builtin(name)
    nq = robot.nq
    assert len(robot.joint_names) == nq
    q = np.zeros(nq)
    checks = [
        (robot.mass_matrix(q), (nq, nq)),
        (robot.bias(q, q), (nq,)),
        (robot.gravity(q), (nq,)),
        (robot.forward_dynamics(q, q, q), (nq,)),
        (robot.inverse_dynamics(q, q, q), (nq,)),
        (robot.mass_matrix(np.zeros((3, nq))), (3, nq, nq)),
        (robot.forward_dynamics(*np.zeros((3, 5, nq))), (5, nq)),
    ]
    for value, shape in checks:
        assert isinstance(value, np.ndarray) and value.dtype == np.float64 and value.shape == shape
    for key, value in robot.limits.items():
        assert value.dtype == np.float64 and value.shape == (nq,), key
    # Lists work; Fortran-ordered and strided float64 arrays give the same as C-ordered ones.
    m = robot.mass_matrix(np.linspace(0.1, 0.5, nq))
    assert np.array_equal(robot.mass_matrix(list(np.linspace(0.1, 0.5, nq))), m)
    batch = np.asfortranarray(np.tile(np.linspace(0.1, 0.5, nq), (4, 1)))
    assert np.array_equal(robot.mass_matrix(batch)[2], m)
    strided = np.repeat(np.linspace(0.1, 0.5, nq), 2)[::2]
    assert not strided.flags["C_CONTIGUOUS"] or strided.strides[0] != 8
    assert np.array_equal(robot.mass_matrix(strided), m)


def test_bad_arguments(panda_urdf, tmp_path):
    robot = qilc.Robot.from_urdf(panda_urdf, *PANDA)
    with pytest.raises(ValueError, match=r"`q`: expected a float64 array of shape \(nq,\) = \(7,\) or \(K, nq\)"):
        robot.mass_matrix(np.zeros(6))
    with pytest.raises(ValueError, match="`q`: .*got dtype int64"):
        robot.mass_matrix(np.zeros(7, dtype=np.int64))
    with pytest.raises(ValueError, match="`qd`: its shape must match `q`'s"):
        robot.bias(np.zeros((2, 7)), np.zeros(7))
    with pytest.raises(ValueError, match=r"`theta`: .*\(np,\) = \(0,\)"):
        robot.gravity(np.zeros(7), theta=[1.0])
    with pytest.raises(ValueError, match="`parameters`"):
        qilc.Robot.from_urdf(panda_urdf, *PANDA, "inertias")
    with pytest.raises(ValueError, match="needs `payload="):
        qilc.Robot.from_urdf(panda_urdf, *PANDA, "payload")
    with pytest.raises(ValueError, match="unknown key `mas`"):
        qilc.Robot.from_urdf(panda_urdf, *PANDA, "payload", payload={"mas": 1.0, "com": [0, 0, 0]})
    # What the library rejects: InputError with its message.
    with pytest.raises(qilc.InputError, match="non-finite value in q at sample 0, component 3"):
        robot.mass_matrix([0, 0, np.nan, 0, 0, 0, 0])
    with pytest.raises(qilc.InputError, match="no tip link `panda_link99`") as e:
        qilc.Robot.from_urdf(panda_urdf, "panda_link0", "panda_link99")
    assert e.value.kind == "Urdf"
    with pytest.raises(qilc.InputError, match="payload needs a finite mass > 0"):
        qilc.Robot.from_urdf(panda_urdf, *PANDA, "payload", payload={"mass": -1.0, "com": [0, 0, 0]})
    with pytest.raises(qilc.InputError, match="theta"):
        qilc.Robot.paper_arm().with_theta([-0.1, 1.0])
    with pytest.raises(qilc.InputError, match="armature"):
        qilc.Robot.from_urdf(panda_urdf, *PANDA, armature=[0.1, 0.1])
    with pytest.raises(qilc.InputError, match="No such file") as e:
        qilc.Robot.from_urdf(tmp_path / "missing.urdf", "a", "b")
    assert e.value.kind == "Io"
    (tmp_path / "bad.urdf").write_text("<robot name='x'><link name='a'/>")
    with pytest.raises(qilc.InputError, match="malformed XML"):
        qilc.Robot.from_urdf(tmp_path / "bad.urdf", "a", "b")
    with pytest.raises(qilc.InputError, match="no shipped robot `kuka`"):
        qilc.Robot.builtin("kuka")
