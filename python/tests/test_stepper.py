"""`qilc.Stepper`: the hardware learning loop from Python. Driven by the scenario's simulated
plant it reproduces `Scenario.run()` to the bit; it reads and writes the same atomic state
file as `qilc step` and refuses what `qilc step` refuses."""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path

import numpy as np
import pytest

import qilc
from conftest import qilc_cli


def drive(scenario: qilc.Scenario, run: str, state: Path):
    """Run the hardware loop on the simulated plant: per trial the input, the plant's data
    and the learning state after the step."""
    stepper = qilc.Stepper(scenario, run, state)
    plant = scenario.simulated_plant()
    u = stepper.first_input()
    trials = []
    for _ in range(scenario.trials):
        data = plant.run_trial(u)
        nxt = stepper.step(u, data["measured"])
        trials.append((u, data, stepper.state))
        u = nxt
    trials.append((u, plant.run_trial(u), stepper.state))
    return trials


# URDF robots shortened to keep the suite quick: the UR5 (6 joints) over two learning trials,
# the Panda (7 joints, payload θ, UKF, QP with the URDF's limits, saturating plant) over one.
SHORTER = {
    "ur5-swing": lambda t: t.replace("trials = 10", "trials = 2"),
    "panda-payload": lambda t: t.replace("trials = 15", "trials = 1"),
}


@pytest.mark.parametrize(
    "preset,run",
    [
        ("convergence", "original"), ("convergence", "improved"), ("robustness", "ukf"), ("robustness", "raw"),
        ("ur5-swing", "improved"), ("panda-payload", "ukf-qp"),
    ],
)
def test_stepper_reproduces_run(preset, run, tmp_path):
    scenario = qilc.Scenario.preset(preset)
    if preset in SHORTER:
        scenario = qilc.Scenario.from_toml(SHORTER[preset](scenario.to_toml()))
        assert scenario.trials < qilc.Scenario.preset(preset).trials
    expected = scenario.run()["runs"][run]
    trials = drive(scenario, run, tmp_path / "state.toml")
    assert len(trials) == len(expected["trial"])
    u_last, data_last, state = trials[-1]
    assert np.array_equal(u_last, expected["last_input"])
    assert np.array_equal(data_last["truth"], expected["last_states"])
    assert np.array_equal(data_last["torques"], expected["last_torques"])
    assert state["trial"] == scenario.trials
    # Per trial: the true error norms and the parameter estimate the state carries.
    ref = scenario.reference().q[1:]
    for k, (u, data, st) in enumerate(trials):
        e = np.sqrt(((ref - data["truth"][:, : ref.shape[1]]) ** 2).sum(axis=0))
        np.testing.assert_allclose(e, expected["e_theta"][k], rtol=1e-12)
        if expected["theta_hat"] is not None and k < len(trials) - 1:
            assert np.array_equal(st["theta"], expected["theta_hat"][k]), k


def test_state_file_is_the_cli_s(tmp_path):
    """A state started from Python continues under `qilc step`, and `qilc step` computes the
    same next input as `Stepper.step` from the same state."""
    scenario = qilc.Scenario.preset("robustness")
    path = tmp_path / "robustness.toml"
    path.write_text(scenario.to_toml())
    state = tmp_path / "state.toml"
    stepper = qilc.Stepper(scenario, "ukf", state)
    plant = scenario.simulated_plant()
    u = stepper.first_input()
    y = plant.run_trial(u)["measured"]
    u1 = stepper.step(u, y)
    y1 = plant.run_trial(u1)["measured"]
    # Both learn from trial 1, from copies of the same state.
    state_cli = tmp_path / "state_cli.toml"
    state_cli.write_bytes(state.read_bytes())
    dt, n = scenario.dt, scenario.samples
    with open(tmp_path / "u.csv", "w") as f:
        f.write("t," + ",".join(f"u{j + 1}" for j in range(u1.shape[1])) + "\n")
        for t, row in enumerate(u1):
            f.write(",".join([repr(float(t * dt))] + [repr(float(v)) for v in row]) + "\n")
    with open(tmp_path / "y.csv", "w") as f:
        nq = u1.shape[1]
        f.write("t," + ",".join([f"q{j + 1}" for j in range(nq)] + [f"qd{j + 1}" for j in range(nq)]) + "\n")
        for t, row in enumerate(y1):
            f.write(",".join([repr(float((t + 1) * dt))] + [repr(float(v)) for v in row]) + "\n")
    qilc_cli(
        "step", "--scenario", str(path), "--run", "ukf", "--state", str(state_cli),
        "--input", str(tmp_path / "u.csv"), "--measured", str(tmp_path / "y.csv"),
        "--output", str(tmp_path / "u2.csv"),
    )
    u2 = stepper.step(u1, y1)
    rows = list(csv.reader(io.StringIO((tmp_path / "u2.csv").read_text())))
    u2_cli = np.array([[float(v) for v in r[1:]] for r in rows[1:]])
    assert np.array_equal(u2, u2_cli)
    # The same state, but for where the emitted input was written (the CLI records its
    # --output file; the Python Stepper returns the input and writes no file) and so the
    # digest of the state's contents.
    def without_input_file(text):
        return [line for line in text.splitlines() if not line.startswith(("input_file", "digest"))]

    assert without_input_file(state.read_text()) == without_input_file(state_cli.read_text())
    assert n == len(u2)


def test_refusals(tmp_path):
    conv = qilc.Scenario.preset("convergence")
    state = tmp_path / "state.toml"
    # Several runs and none chosen; an unknown run.
    with pytest.raises(qilc.InputError, match="choose one"):
        qilc.Stepper(conv, None, state)
    with pytest.raises(qilc.InputError, match="no run named `fast`"):
        qilc.Stepper(conv, "fast", state)
    stepper = qilc.Stepper(conv, "improved", state)
    u0 = stepper.first_input()
    y0 = np.zeros((conv.samples, 4))
    # A second start would overwrite the state.
    before = state.read_text()
    with pytest.raises(qilc.InputError, match="refusing to overwrite") as e:
        stepper.first_input()
    assert e.value.kind == "StateExists"
    assert state.read_text() == before
    # The state belongs to another run, another scenario, another grid.
    with pytest.raises(qilc.InputError, match="belongs to run `improved`, not `original`"):
        qilc.Stepper(conv, "original", state).step(u0, y0)
    # Other servo gains change what the run learns with: refused, naming the section (another
    # plant seed does not, tests/reliability.rs).
    other = qilc.Scenario.from_toml(conv.to_toml().replace("kp = [50.0, 50.0]", "kp = [60.0, 50.0]"))
    with pytest.raises(qilc.InputError, match=r"the scenario changed .* learns with: servo") as e:
        qilc.Stepper(other, "improved", state).step(u0, y0)
    assert str(e.value).startswith(str(state)) and e.value.kind == "ScenarioChanged"
    # A corrupt state, a missing one.
    bad = tmp_path / "bad.toml"
    bad.write_text("scenario = 'convergence'\ntrial = 'x'\n")
    with pytest.raises(qilc.InputError, match="learning state") as e:
        qilc.Stepper(conv, "improved", bad).step(u0, y0)
    assert e.value.kind == "DataFile"
    with pytest.raises(qilc.InputError, match="first_input") as e:
        qilc.Stepper(conv, "improved", tmp_path / "none.toml").step(u0, y0)
    assert e.value.kind == "Io"
    # Data of the wrong shape or dtype: ValueError naming the argument and shape.
    with pytest.raises(ValueError, match=r"`u`: expected a float64 array of shape \(N, nq\) = \(200, 2\), got shape \(199, 2\)"):
        stepper.step(u0[:-1], y0)
    with pytest.raises(ValueError, match=r"`y`: .*\(N, nx\) = \(200, 4\)"):
        stepper.step(u0, y0[:, :2])
    with pytest.raises(ValueError, match="`u`: .*got dtype float32"):
        stepper.step(u0.astype(np.float32), y0)
    # Non-finite measurements: the library's InputError, the state untouched.
    y_nan = y0.copy()
    y_nan[3, 1] = np.nan
    with pytest.raises(qilc.InputError, match=r"non-finite value in measured states at sample 3, component 2 \(joint2\)"):
        stepper.step(u0, y_nan)
    assert state.read_text() == before
    assert stepper.trial == 0


def test_atomic_write_keeps_the_old_state(tmp_path, monkeypatch):
    """A crash between writing and renaming (injected) leaves the old state and no temp file."""
    conv = qilc.Scenario.preset("convergence")
    state = tmp_path / "state.toml"
    stepper = qilc.Stepper(conv, "improved", state)
    u0 = stepper.first_input()
    y0 = conv.simulated_plant().run_trial(u0)["measured"]
    before = state.read_text()
    # Not a number: every atomic write of the process fails (a number K fails only the K-th).
    monkeypatch.setenv("QILC_FAIL_BEFORE_RENAME", "every")
    with pytest.raises(qilc.InputError, match="injected failure before rename"):
        stepper.step(u0, y0)
    monkeypatch.delenv("QILC_FAIL_BEFORE_RENAME")
    assert state.read_text() == before
    # No temporary file; the lock file stays on purpose (it is not held: the repeat works).
    assert sorted(p.name for p in tmp_path.iterdir()) == [".state.toml.lock", "state.toml"]
    u1 = stepper.step(u0, y0)  # repeating the step works and moves on
    assert stepper.trial == 1 and u1.shape == u0.shape


def test_an_input_the_state_did_not_emit_is_refused_unless_applied(tmp_path):
    scenario = qilc.Scenario.preset("convergence")
    stepper = qilc.Stepper(scenario, "improved", tmp_path / "state.toml")
    plant = scenario.simulated_plant()
    u0 = stepper.first_input()
    y0 = plant.run_trial(u0)["measured"]
    u1 = stepper.step(u0, y0)
    # Trial 0's input again: refused, the state stays at trial 1.
    with pytest.raises(qilc.InputError) as e:
        stepper.step(u0, y0)
    assert e.value.kind == "InputMismatch"
    assert "not the one emitted for trial 1" in str(e.value)
    assert stepper.trial == 1
    # Said to be what the robot ran: learned from.
    edited = u1.copy()
    edited[37, 1] += 0.5
    stepper.step(edited, y0, input_applied=True)
    assert stepper.trial == 2


def test_a_locked_state_is_refused(tmp_path):
    import fcntl

    scenario = qilc.Scenario.preset("convergence")
    state = tmp_path / "state.toml"
    stepper = qilc.Stepper(scenario, "improved", state)
    u0 = stepper.first_input()
    y0 = scenario.simulated_plant().run_trial(u0)["measured"]
    # Another process's step holds the lock (an flock on .state.toml.lock).
    with open(tmp_path / ".state.toml.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(qilc.InputError) as e:
            stepper.step(u0, y0)
        assert e.value.kind == "StateLocked"
    assert stepper.trial == 0
    stepper.step(u0, y0)
    assert stepper.trial == 1


def test_a_glitch_sample_is_refused_unless_accepted(tmp_path):
    """One sample of one joint at 764 rad (a sensor glitch): refused naming the sample and
    joint, learned from with accept_implausible=True."""
    scenario = qilc.Scenario.preset("convergence")
    state = tmp_path / "state.toml"
    stepper = qilc.Stepper(scenario, "improved", state)
    u0 = stepper.first_input()
    y0 = scenario.simulated_plant().run_trial(u0)["measured"]
    glitch = y0.copy()
    glitch[56, 1] = 764.0
    before = state.read_text()
    with pytest.raises(qilc.InputError, match=r"^.*sample 57 \(t = 0\.57.*joint 2 `joint2`: q jumps by") as e:
        stepper.step(u0, glitch)
    assert e.value.kind == "ImplausibleMeasurement"
    assert state.read_text() == before
    stepper.step(u0, glitch, accept_implausible=True)
    assert stepper.trial == 1


def test_read_log_gives_the_grid_measurements(tmp_path):
    """A whitespace-separated log in ms with its own column names, on the grid, read through the
    scenario's [measurement]: the same y(1..N) as the simulated plant's, to round-off."""
    base = qilc.Scenario.preset("convergence")
    toml = base.to_toml() + (
        '\n[measurement]\ntime_column = "stamp_ms"\ntime_unit = "ms"\n'
        'q_columns = ["pos_a", "pos_b"]\nqd_columns = ["vel_a", "vel_b"]\n'
    )
    scenario = qilc.Scenario.from_toml(toml)
    stepper = qilc.Stepper(scenario, "improved", tmp_path / "state.toml")
    u0 = stepper.first_input()
    y0 = scenario.simulated_plant().run_trial(u0)["measured"]
    rows = np.vstack([y0[:1], y0])  # the state at t = 0 (its value is not learned from)
    lines = ["stamp_ms pos_a pos_b vel_a vel_b"]
    lines += [f"{5000 + 10 * k}.000 " + " ".join(repr(float(v)) for v in r) for k, r in enumerate(rows)]
    log = tmp_path / "trial0.log"
    log.write_text("\n".join(lines) + "\n")
    y = qilc.read_log(log, scenario)
    assert y.shape == y0.shape
    np.testing.assert_allclose(y, y0, rtol=0, atol=1e-12)
    # Cut inside its last number: refused, naming the file and line.
    log.write_text("\n".join(lines)[:-3])
    with pytest.raises(qilc.InputError, match="trial0.log"):
        qilc.read_log(log, scenario)


def write_grid_csv(path: Path, columns: list[str], rows: np.ndarray, dt: float, first: int) -> None:
    """A grid file `t,<columns>` with t = (k + first)·dt, values printed exactly."""
    with open(path, "w") as f:
        f.write(",".join(["t"] + columns) + "\n")
        for k, row in enumerate(rows):
            f.write(",".join([repr(float((k + first) * dt))] + [repr(float(v)) for v in row]) + "\n")


def test_a_reference_run_exchanges_the_absolute_reference(tmp_path):
    """A run with signal = "reference" (the `laws` preset's improved-ref): first_input() and
    step() return the position reference [qr, q̇r] (N, 2·nq), step() takes it back, and the
    step is `qilc step`'s on the same files to the bit."""
    scenario = qilc.Scenario.preset("laws")
    text = scenario.to_toml()
    assert "kp = [50.0, 50.0]" in text and "kd = [10.0, 10.0]" in text
    kp, kd = 50.0, 10.0
    path = tmp_path / "laws.toml"
    path.write_text(text)
    n, dt = scenario.samples, scenario.dt
    state = tmp_path / "state.toml"
    stepper = qilc.Stepper(scenario, "improved-ref", state)
    assert stepper.signal == "reference"
    assert stepper.input_columns == ["qr1", "qr2", "qdr1", "qdr2"]
    torque = qilc.Stepper(scenario, "improved", tmp_path / "torque.toml")
    assert torque.signal == "torque" and torque.input_columns == ["u1", "u2"]
    u0 = torque.first_input()
    r0 = stepper.first_input()
    assert r0.shape == (n, 4)
    # Trial 0's reference is the scenario's own, q_d and q̇_d at t = 0..N−1.
    ref = scenario.reference()
    np.testing.assert_array_equal(r0, np.hstack([ref.q[:n], ref.qd[:n]]))
    # The robot's servo tracks [qr, q̇r] with u₀: the torque equivalent on the simulated plant.
    def torque_of(r):
        return u0 + kp * (r[:, :2] - ref.q[:n]) + kd * (r[:, 2:] - ref.qd[:n])

    plant = scenario.simulated_plant()
    y0 = plant.run_trial(torque_of(r0))["measured"]
    # The torque's width is refused naming the shape wanted; the state stays.
    before = state.read_text()
    with pytest.raises(ValueError, match=r"`u`: expected a float64 array of shape \(N, 2·nq\) = \(100, 4\), got shape \(100, 2\)"):
        stepper.step(u0, y0)
    assert state.read_text() == before
    # The same step by `qilc step` on files, from a copy of the state.
    state_cli = tmp_path / "state_cli.toml"
    state_cli.write_bytes(state.read_bytes())
    write_grid_csv(tmp_path / "r0.csv", stepper.input_columns, r0, dt, 0)
    write_grid_csv(tmp_path / "y0.csv", ["q1", "q2", "qd1", "qd2"], y0, dt, 1)
    out = qilc_cli(
        "step", "--scenario", str(path), "--run", "improved-ref", "--state", str(state_cli),
        "--input", str(tmp_path / "r0.csv"), "--measured", str(tmp_path / "y0.csv"),
        "--output", str(tmp_path / "r1.csv"),
    )
    assert "reference for trial 1" in out
    r1 = stepper.step(r0, y0)
    assert r1.shape == (n, 4) and stepper.trial == 1
    rows = list(csv.reader(io.StringIO((tmp_path / "r1.csv").read_text())))
    assert rows[0] == ["t", "qr1", "qr2", "qdr1", "qdr2"]
    assert len(rows) == n + 1 and float(rows[-1][0]) == pytest.approx((n - 1) * dt)
    r1_cli = np.array([[float(v) for v in r[1:]] for r in rows[1:]])
    assert np.array_equal(r1, r1_cli)
    # The step moved the reference; its velocity column is the backward difference of the
    # position offset (v(−1) = 0).
    v = r1[:, :2] - ref.q[:n]
    vd = r1[:, 2:] - ref.qd[:n]
    assert np.abs(v).max() > 1e-4
    np.testing.assert_allclose(vd, np.diff(v, axis=0, prepend=0.0) / dt, rtol=0, atol=1e-9)
    # The previous reference is refused; the next step learns from the emitted one.
    y1 = plant.run_trial(torque_of(r1))["measured"]
    with pytest.raises(qilc.InputError) as e:
        stepper.step(r0, y1)
    assert e.value.kind == "InputMismatch"
    r2 = stepper.step(r1, y1)
    assert r2.shape == (n, 4) and stepper.trial == 2
