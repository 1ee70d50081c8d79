"""`qilc.linearize` (and `simulate`, `step_map`, `Servo`, `Reference`): shapes, agreement with
finite differences of the step map, and with the learning step the library takes."""

from __future__ import annotations

import numpy as np
import pytest

import qilc


def setting(robot: qilc.Robot, n: int = 60, dt: float = 0.01):
    nq = robot.nq
    reference = qilc.Reference.cosine_swing(dt, n, np.linspace(0.4, 0.2, nq))
    servo = qilc.Servo(np.full(nq, 50.0), np.full(nq, 5.0))
    u = robot.gravity(reference.q[:-1])
    return reference, servo, u


@pytest.mark.parametrize("robot", [qilc.Robot.paper_arm(), qilc.Robot.builtin("ur5", "payload", payload={"mass": 1.0, "com": [0, 0, 0.05]})], ids=["paper", "ur5"])
def test_shapes_and_finite_differences(robot):
    nq, nx = robot.nq, robot.nx
    reference, servo, u = setting(robot, dt=0.002 if nq > 2 else 0.01)
    n = reference.samples
    sim = qilc.simulate(robot, servo, reference, u)
    x = sim["states"]
    assert x.shape == (n + 1, nx) and sim["torques"].shape == (n, nq)
    assert np.array_equal(x[0], reference.x[0])
    a, b = qilc.linearize(robot, servo, reference, x[:-1], u)
    assert a.shape == (n, nx, nx) and b.shape == (n, nx, nq)
    assert a.dtype == b.dtype == np.float64
    # x(0..N) is accepted too (the last sample is ignored).
    a2, b2 = qilc.linearize(robot, servo, reference, x, u)
    assert np.array_equal(a, a2) and np.array_equal(b, b2)
    # The step map reproduces the simulation, and central differences of it the Jacobians.
    for t in [0, n // 3, n - 1]:
        assert np.array_equal(qilc.step_map(robot, servo, reference, t, x[t], u[t]), x[t + 1])
        h = 1e-6
        fd_a = np.column_stack([
            (qilc.step_map(robot, servo, reference, t, x[t] + h * e, u[t]) - qilc.step_map(robot, servo, reference, t, x[t] - h * e, u[t])) / (2 * h)
            for e in np.eye(nx)
        ])
        fd_b = np.column_stack([
            (qilc.step_map(robot, servo, reference, t, x[t], u[t] + h * e) - qilc.step_map(robot, servo, reference, t, x[t], u[t] - h * e)) / (2 * h)
            for e in np.eye(nq)
        ])
        np.testing.assert_allclose(a[t], fd_a, rtol=1e-6, atol=1e-6 * np.abs(a[t]).max())
        np.testing.assert_allclose(b[t], fd_b, rtol=1e-6, atol=1e-6 * np.abs(b[t]).max())


def test_servo_as_dict_and_limit():
    robot = qilc.Robot.paper_arm()
    reference, servo, u = setting(robot)
    sim = qilc.simulate(robot, {"kp": [50.0, 50.0], "kd": [5.0, 5.0]}, reference, u)
    assert np.array_equal(sim["states"], qilc.simulate(robot, servo, reference, u)["states"])
    limited = qilc.Servo([50.0, 50.0], [5.0, 5.0], torque_limit=[5.0, 5.0])
    tau = qilc.simulate(robot, limited, reference, u)["torques"]
    assert np.abs(tau).max() <= 5.0 and np.isclose(np.abs(tau).max(), 5.0)
    assert np.array_equal(limited.torque_limit, [5.0, 5.0]) and servo.torque_limit is None


def test_one_learning_step_from_the_jacobians():
    """The improved Q-ILC step solved densely from `linearize`'s A, B (the paper's normal
    equations in numpy) is the step `Stepper` takes (the library's Riccati solver)."""
    scenario = qilc.Scenario.preset("convergence")
    text = scenario.to_toml().replace("trials = 15", "trials = 1")
    scenario = qilc.Scenario.from_toml(text)
    reference, servo = scenario.reference(), scenario.servo()
    nominal = qilc.Robot.paper_arm([0.1, 1.0])
    import tempfile, os

    with tempfile.TemporaryDirectory() as d:
        stepper = qilc.Stepper(scenario, "improved", os.path.join(d, "s.toml"))
        u = stepper.first_input()
        y = scenario.simulated_plant().run_trial(u)["measured"]
        u_next = stepper.step(u, y)
    n, nq, nx = scenario.samples, 2, 4
    xbar = np.vstack([reference.x[:1], y[:-1]])
    a, b = qilc.linearize(nominal, servo, reference, xbar, u)
    # Lifted G (angles) and H (velocities): block (i, j) = Φ(i, j+1) B_j for i ≥ j + 1.
    g = np.zeros((n * nq, n * nq))
    h = np.zeros((n * nq, n * nq))
    for j in range(n):
        s = b[j]
        for i in range(j + 1, n + 1):
            g[(i - 1) * nq : i * nq, j * nq : (j + 1) * nq] = s[:nq]
            h[(i - 1) * nq : i * nq, j * nq : (j + 1) * nq] = s[nq:]
            if i < n:
                s = a[i] @ s
    e = reference.x[1:] - y
    q, w, r = 1000.0, 200.0, 1.0
    lhs = q * g.T @ g + w * h.T @ h + r * np.eye(n * nq)
    rhs = q * g.T @ e[:, :nq].ravel() + w * h.T @ e[:, nq:].ravel()
    du = np.linalg.solve(lhs, rhs).reshape(n, nq)
    np.testing.assert_allclose(u_next - u, du, rtol=1e-7, atol=1e-7 * np.abs(du).max())


def test_reference_constructors():
    r = qilc.Reference.cosine_swing(0.01, 100, [1.0, 0.8], home=[0.0, -0.5])
    assert (r.dt, r.samples, r.nq) == (0.01, 100, 2)
    for arr, shape in [(r.q, (101, 2)), (r.qd, (101, 2)), (r.qdd, (101, 2)), (r.x, (101, 4)), (r.time, (101,))]:
        assert arr.shape == shape and arr.dtype == np.float64
    np.testing.assert_allclose(r.q[50], [1.0, 0.3], atol=1e-12)
    same = qilc.Reference(0.01, r.q, r.qd, r.qdd)
    assert np.array_equal(same.q, r.q) and np.array_equal(same.qdd, r.qdd)
    derived = qilc.Reference(0.01, r.q, r.qd)
    # Central differences of q̇_d: error ≈ q̈ (ω dt)²/6 ≈ 7e-4 relative here.
    np.testing.assert_allclose(derived.qdd[1:-1], r.qdd[1:-1], rtol=1e-3, atol=1e-3)
    w = qilc.Reference.waypoints(0.01, 300, [[0.0], [1.0], [0.5]], [1.0, 1.5])
    np.testing.assert_allclose(w.q[[50, 100, 300], 0], [0.5, 1.0, 0.5], atol=1e-12)
    panda = qilc.Scenario.preset("panda-payload").reference()
    assert panda.q.shape == (4001, 7)


def test_bad_arguments():
    robot = qilc.Robot.paper_arm()
    reference, servo, u = setting(robot)
    n = reference.samples
    x = qilc.simulate(robot, servo, reference, u)["states"]
    with pytest.raises(ValueError, match=r"`u`: expected a float64 array of shape \(N, nq\) = \(60, 2\), got shape \(60, 3\)"):
        qilc.linearize(robot, servo, reference, x, np.zeros((n, 3)))
    with pytest.raises(ValueError, match=r"`x`: .*\(N, nx\) = \(60, 4\)"):
        qilc.linearize(robot, servo, reference, x[:10], u)
    with pytest.raises(ValueError, match="`x`: .*got dtype float32"):
        qilc.linearize(robot, servo, reference, x.astype(np.float32), u)
    with pytest.raises(ValueError, match="`reference`: has 7 joints; the robot has nq = 2"):
        qilc.linearize(robot, servo, qilc.Scenario.preset("panda-payload").reference(), x, u)
    with pytest.raises(ValueError, match=r"`servo`: has gains for 3 joints; expected shape \(nq,\) = \(2,\)"):
        qilc.linearize(robot, qilc.Servo([1.0] * 3, [1.0] * 3), reference, x, u)
    with pytest.raises(ValueError, match="`servo`: unknown key `kv`"):
        qilc.simulate(robot, {"kp": [1.0, 1.0], "kv": [1.0, 1.0]}, reference, u)
    with pytest.raises(ValueError, match="`t`"):
        qilc.step_map(robot, servo, reference, n, x[0], u[0])
    with pytest.raises(qilc.InputError, match="non-finite value in linearization trajectory"):
        bad = x.copy()
        bad[5, 1] = np.inf
        qilc.linearize(robot, servo, reference, bad, u)
    with pytest.raises(qilc.InputError, match="Kp"):
        qilc.Servo([-1.0, 1.0], [1.0, 1.0])
    with pytest.raises(qilc.InputError, match="dt"):
        qilc.Reference.cosine_swing(-0.01, 100, [1.0])
    with pytest.raises(qilc.InputError, match="waypoint"):
        qilc.Reference.waypoints(0.01, 10, [[0.0], [1.0]], [5.0])
    with pytest.raises(qilc.DivergenceError, match="simulation went non-finite"):
        qilc.simulate(robot, servo, reference, np.full((n, 2), 1e200))
