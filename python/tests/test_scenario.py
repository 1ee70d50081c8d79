"""`qilc.Scenario`: the result dict's keys, shapes and dtypes; every exception class raised
by a case that triggers it; the GIL released during runs; no panic crossing the boundary."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

import qilc


def convergence_text() -> str:
    return qilc.Scenario.preset("convergence").to_toml()


def test_result_shapes_and_dtypes():
    s = qilc.Scenario.preset("robustness")
    r = s.run()
    nq, n, k = s.nq, s.samples, s.trials + 1
    assert r["scenario"] == "robustness" and r["joint_names"] == ["joint1", "joint2"]
    assert r["parameter_names"] == ["I1", "I2"] and r["dt"] == s.dt
    assert r["true_parameters"].shape == (2,) and r["reference"].shape == (n + 1, nq)
    assert r["torque_limit"] is None
    assert list(r["runs"]) == s.run_names == ["raw", "ukf"]
    for name, run in r["runs"].items():
        assert run["name"] == name and run["law"] == "improved"
        assert run["trial"].dtype == np.int64 and np.array_equal(run["trial"], np.arange(k))
        for key, shape in [
            ("e_theta", (k, nq)), ("e_v", (k, nq)), ("rms_theta", (k, nq)), ("max_theta", (k, nq)),
            ("e_theta_sum", (k,)), ("du_norm", (k,)), ("peak_torque", (k,)), ("update_time", (k,)),
            ("last_input", (n, nq)), ("last_torques", (n, nq)), ("last_command", (n, nq)),
            ("last_states", (n, 2 * nq)),
        ]:
            assert run[key].dtype == np.float64 and run[key].shape == shape, (name, key)
        np.testing.assert_allclose(run["e_theta_sum"], run["e_theta"].sum(axis=1), rtol=1e-14)
        assert run["diverged"] is None and run["max_violation"] is None
    assert r["runs"]["raw"]["estimator"] is None and r["runs"]["raw"]["theta_hat"] is None
    ukf = r["runs"]["ukf"]
    assert ukf["estimator"] == "ukf" and ukf["theta_hat"].shape == (k, 2)
    # The estimate moves from the nominal [0.1, 1.0] toward the truth 1/12.
    assert abs(ukf["theta_hat"][-1, 1] - 1 / 12) < abs(1.0 - 1 / 12)


def test_constrained_columns():
    r = qilc.Scenario.preset("constrained").run()
    assert r["torque_limit"].shape == (2,)
    for run in r["runs"].values():
        assert run["max_violation"].shape == run["du_norm"].shape
    header = r["trials_csv"].splitlines()[0].split(",")
    assert "max_violation" in header
    for run in r["runs"].values():
        solvers = run["step_solver"]
        assert solvers is None or len(solvers) == len(run["trial"])


def test_keep_diverged_reports_the_reason():
    text = convergence_text().replace("r = [1.0, 1.0]", "r = [1e-12, 1e-12]").replace(
        'linearize_along = "measured"', 'linearize_along = "measured"\nkeep_diverged = true'
    )
    run = qilc.Scenario.from_toml(text).run()["runs"]["improved"]
    assert "non-finite" in run["diverged"] and len(run["trial"]) < 16


def test_toml_round_trip_and_files(tmp_path):
    s = qilc.Scenario.preset("ur5-swing")
    assert qilc.Scenario.from_toml(s.to_toml()) == s
    (tmp_path / "s.toml").write_text(s.to_toml())
    # (Equal up to the directory relative paths are taken from, which from_file sets.)
    assert qilc.Scenario.from_file(tmp_path / "s.toml").to_toml() == s.to_toml()
    assert s.nq == 6 and s.samples == 1500 and s.trials == 10
    assert set(qilc.Scenario.preset_names()) >= {"convergence", "panda-payload"}
    assert np.array_equal(s.servo().kp, [3000.0, 3000.0, 1500.0, 300.0, 300.0, 100.0])


# Every exception class, each raised by a case that triggers it.


def test_input_errors(tmp_path):
    with pytest.raises(qilc.InputError, match="line 16, column 11") as e:
        qilc.Scenario.from_toml(convergence_text().replace("samples = 200", 'samples = "x"'))
    assert e.value.kind == "ScenarioParse" and isinstance(e.value, qilc.QilcError)
    with pytest.raises(qilc.InputError, match="servo.kp") as e:
        qilc.Scenario.from_toml(convergence_text().replace("kp = [50.0, 50.0]", "kp = [50.0]"))
    assert e.value.kind == "ScenarioInvalid"
    with pytest.raises(qilc.InputError, match="servo unstable") as e:
        qilc.Scenario.from_toml(convergence_text().replace("kd = [10.0, 10.0]", "kd = [100.0, 100.0]")).run()
    with pytest.raises(qilc.InputError, match="no preset `fast`"):
        qilc.Scenario.preset("fast")
    with pytest.raises(qilc.InputError, match="No such file") as e:
        qilc.Scenario.from_file(tmp_path / "missing.toml")
    assert e.value.kind == "Io"


def every_run_with(text: str, table: str) -> str:
    """`text` with `table` (a `[run.…]` sub-table) appended to every `[[run]]`."""
    head, *runs = text.split("\n[[run]]\n")
    return "\n[[run]]\n".join([head] + [r.rstrip("\n") + "\n\n" + table + "\n" for r in runs])


def test_solver_error():
    text = convergence_text().replace("q = [1000.0, 1000.0]", "q = [1e308, 1e308]")
    # Unsupervised, the failed step ends the run with its typed error…
    unsupervised = every_run_with(text, "[run.supervisor]\nenabled = false")
    with pytest.raises(qilc.SolverError, match="not positive definite") as e:
        qilc.Scenario.from_toml(unsupervised).run()
    assert e.value.kind == "NotPositiveDefinite" and isinstance(e.value, qilc.QilcError)
    # …supervised (the default), each failed step is recorded and the best input runs again.
    r = qilc.Scenario.from_toml(text).run()
    for name, rec in r["runs"].items():
        acted = rec["supervisor"]
        assert acted is not None, name
        assert acted[1]["event"] == "step_failed" and "not positive definite" in acted[1]["reason"]
        assert acted[1]["restored_trial"] == 0


def test_divergence_error():
    text = convergence_text().replace("r = [1.0, 1.0]", "r = [1e-12, 1e-12]")
    with pytest.raises(qilc.DivergenceError, match="simulation went non-finite in trial") as e:
        qilc.Scenario.from_toml(text).run()
    assert e.value.kind == "SimulationDiverged" and isinstance(e.value, qilc.QilcError)


def test_resource_error(monkeypatch):
    """A run that would need more memory than the budget is refused before it starts."""
    s = qilc.Scenario.preset("convergence")
    monkeypatch.setenv("QILC_MEMORY_LIMIT", "1000")
    with pytest.raises(qilc.ResourceError, match=r"this scenario .* more than the 1000\.0 B available") as e:
        s.run()
    assert e.value.kind == "OutOfMemory" and isinstance(e.value, qilc.QilcError)
    monkeypatch.delenv("QILC_MEMORY_LIMIT")
    assert len(s.run()["runs"]["improved"]["trial"]) == s.trials + 1


def test_panic_becomes_qilc_error():
    with pytest.raises(qilc.QilcError, match="internal error in qilc.*boom") as e:
        qilc._panic_for_tests("boom")
    assert type(e.value) is qilc.QilcError and e.value.kind == "Panic"
    # The interpreter and the module carry on.
    assert qilc.Robot.paper_arm().nq == 2


def test_exception_hierarchy():
    for cls in (qilc.InputError, qilc.SolverError, qilc.DivergenceError, qilc.ResourceError):
        assert issubclass(cls, qilc.QilcError) and issubclass(cls, Exception)
    assert not issubclass(qilc.QilcError, ValueError)


def ticks_during(call) -> tuple[int, float]:
    """How often another Python thread ran (about once per ms) while `call()` ran, and how
    long it ran. Holding the GIL would leave that thread at most one tick."""
    ticks = []
    done = threading.Event()

    def tick():
        while not done.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.001)

    t = threading.Thread(target=tick)
    t.start()
    time.sleep(0.01)
    start = time.perf_counter()
    call()
    end = time.perf_counter()
    done.set()
    t.join()
    return len([x for x in ticks if start < x < end]), end - start


def test_gil_released_during_run():
    """Another Python thread keeps running while a scenario runs."""
    s = qilc.Scenario.preset("ur5-swing")
    n, seconds = ticks_during(s.run)
    assert seconds > 0.2
    assert n > 10, f"{n} ticks in {seconds:.2f} s"


def test_gil_released_during_step(tmp_path):
    """… and while `Stepper.step` learns (linearization and Riccati sweep, 6 joints)."""
    s = qilc.Scenario.preset("ur5-swing")
    stepper = qilc.Stepper(s, "improved", tmp_path / "state.toml")
    u = stepper.first_input()
    y = s.simulated_plant().run_trial(u)["measured"]
    n, seconds = ticks_during(lambda: stepper.step(u, y))
    assert stepper.trial == 1
    assert n > 5, f"{n} ticks in {seconds * 1e3:.0f} ms"
