"""`qilc.mujoco`: MuJoCo as an independent plant. With RK4, one step per sample and nothing
the model lacks, a trial equals qilc's own plant; the armature and damping options equal qilc
with the same armature and damping; the options change the motion the way physics says;
`delay_samples` shifts the servo's action; learning with `Stepper` on it reduces the error."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip(
    "mujoco",
    reason="qilc.mujoco needs the `mujoco` package (pip install mujoco); python/ci.sh installs it",
)

import qilc  # noqa: E402
import qilc.mujoco as qm  # noqa: E402
from conftest import REPO  # noqa: E402

ROBOTS = REPO / "robots"


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    """max |a − b| / max |b|."""
    return float(np.abs(a - b).max() / np.abs(b).max())


def noise_free(scenario: qilc.Scenario) -> qilc.Scenario:
    """The scenario without sensor noise, with its first run only (an estimator needs noise)."""
    text = re.sub(r"(?m)^noise_sigma = .*\n", "", scenario.to_toml())
    head, first, *_ = text.split("\n[[run]]\n")
    assert "noise_sigma" not in text
    return qilc.Scenario.from_toml(head + "\n[[run]]\n" + first)


def first_input(scenario: qilc.Scenario, run: str, tmp_path: Path) -> np.ndarray:
    return qilc.Stepper(scenario, run, tmp_path / f"first-{run}.toml").first_input()


# The 2-link arm as a URDF with the true link masses off the URDF's, armature in the true model,
# and an actuator limit the first trial hits.
TWO_LINK = """
name = "two-link-urdf"
description = "the 2-link URDF with link-mass θ"

[robot]
robot = "two_link"
parameters = "link_masses"
masses = [1.2, 0.8]
armature = [0.02, 0.01]

[nominal]

[grid]
dt = 0.01
samples = 150

[reference]
kind = "cosine_swing"
amplitude = [1.0, 0.8]

[servo]
kp = [50.0, 50.0]
kd = [10.0, 10.0]
torque_limit = [25.0, 7.0]

[plant]
seed = 0

[learning]
trials = 3
first_input = "gravity_compensation"
linearize_along = "measured"

[[run]]
name = "improved"
law = "improved"
q = [1000.0, 1000.0]
w = [200.0, 200.0]
r = [1.0, 1.0]
solver = "riccati"
"""


@pytest.fixture(scope="module")
def panda() -> qilc.Scenario:
    return noise_free(qilc.Scenario.preset("panda-payload"))


@pytest.fixture(scope="module")
def two_link() -> qilc.Scenario:
    return qilc.Scenario.from_toml(TWO_LINK)


def test_plant_spec(panda):
    spec = qilc.Scenario.preset("panda-payload").plant_spec()
    assert spec["robot"] == "urdf" and spec["urdf_file"] == "robot:panda"
    assert spec["urdf"] == (ROBOTS / "panda.urdf").read_text()
    assert (spec["root"], spec["tip"]) == ("panda_link0", "panda_link8")
    assert spec["payload"]["mass"] == 1.5 and np.array_equal(spec["payload"]["com"], [0.05, 0.0, 0.0])
    assert np.array_equal(spec["torque_limit"], qilc.Robot.builtin("panda").limits["effort"])
    assert spec["noise_sigma"].shape == (14,) and spec["seed"] == 3
    assert panda.plant_spec()["noise_sigma"] is None
    assert qilc.Scenario.preset("convergence").plant_spec()["robot"] == "paper_arm"


def test_rk4_equals_qilc_panda_payload(panda, tmp_path):
    """Trial 0 of `panda-payload` (noise off; 1.5 kg payload 5 cm off the flange; the hand and
    fingers held fixed): MuJoCo's RK4 at one step per sample = qilc's plant to 1e-8 relative,
    in the true states and the applied torques. The second input has a wrist torque that
    saturates at the URDF's 12 N·m."""
    u = first_input(panda, "raw", tmp_path)
    ours = panda.simulated_plant()
    mj = qm.MujocoPlant(panda)
    assert mj.joint_names == [f"panda_joint{j}" for j in range(1, 8)]
    pushed = u.copy()
    pushed[1000:1100, 6] += 20.0
    for inp in (u, pushed):
        a, b = mj.run_trial(inp), ours.run_trial(inp)
        assert np.array_equal(a["measured"], a["truth"])
        e_x, e_tau = rel_err(a["truth"], b["truth"]), rel_err(a["torques"], b["torques"])
        print(f"panda-payload RK4: states {e_x:.2e}, torques {e_tau:.2e} relative")
        assert e_x < 1e-8 and e_tau < 1e-8
    assert np.abs(b["torques"][:, 6]).max() == 12.0  # the second trial saturated


def test_rk4_equals_qilc_two_link(two_link, tmp_path):
    """The 2-link URDF with true link masses [1.2, 0.8] (the URDF's are 1, 1), armature, and an
    actuator limit that clips trial 0."""
    u = first_input(two_link, "improved", tmp_path)
    a = qm.MujocoPlant(two_link).run_trial(u)
    b = two_link.simulated_plant().run_trial(u)
    e = rel_err(a["truth"], b["truth"])
    print(f"two_link RK4: states {e:.2e} relative")
    assert e < 1e-8 and rel_err(a["torques"], b["torques"]) < 1e-8
    assert np.abs(b["torques"]).max(axis=0).tolist() == [25.0, 7.0]  # both joints saturated
    # A URDF path gives the same plant as the scenario.
    spec = two_link.plant_spec()
    c = qm.MujocoPlant(
        ROBOTS / "two_link.urdf", {"kp": spec["kp"], "kd": spec["kd"], "torque_limit": spec["torque_limit"]},
        two_link.reference(), root="world", tip="link2", masses=[1.2, 0.8], model_armature=[0.02, 0.01],
    ).run_trial(u)
    assert np.array_equal(c["truth"], a["truth"])


def states(robot, n=20, seed=1):
    rng = np.random.default_rng(seed)
    lim = robot.limits
    lo = np.where(np.isfinite(lim["lower"]), lim["lower"], -np.pi)
    hi = np.where(np.isfinite(lim["upper"]), lim["upper"], np.pi)
    return rng.uniform(lo, hi, size=(n, robot.nq)), rng.uniform(-1.5, 1.5, size=(n, robot.nq))


def mujoco_dynamics(model, q, qd):
    """MuJoCo's M(q) and bias C q̇ + g + damping q̇ (qfrc_bias − qfrc_passive)."""
    d = mujoco.MjData(model)
    d.qpos[:], d.qvel[:] = q, qd
    mujoco.mj_forward(model, d)
    m = np.zeros((model.nv, model.nv))
    if hasattr(d, "qM"):  # MuJoCo 3
        mujoco.mj_fullM(model, m, d.qM)
    else:  # MuJoCo 4
        mujoco.mj_fullM(model, d, m)
    return m, d.qfrc_bias - d.qfrc_passive


MIMIC_SIDE_LINK = """
  <link name="side">
    <inertial>
      <origin xyz="0.2 0.1 0.05" rpy="0.3 -0.2 0.1"/>
      <mass value="0.4"/>
      <inertia ixx="0.003" ixy="0.0005" ixz="0" iyy="0.002" iyz="0.0001" izz="0.004"/>
    </inertial>
  </link>
  <joint name="side_joint" type="revolute">
    <parent link="link2"/>
    <child link="side"/>
    <origin xyz="0.5 0.1 0" rpy="0 0.2 0"/>
    <axis xyz="0 1 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/>
    <mimic joint="joint2" multiplier="2" offset="0.7"/>
  </joint>
  <link name="slider">
    <inertial>
      <origin xyz="0.05 0 0" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/>
    </inertial>
  </link>
  <joint name="slider_joint" type="prismatic">
    <parent link="link1"/>
    <child link="slider"/>
    <origin xyz="0.3 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/>
    <mimic joint="joint1" offset="-0.25"/>
  </joint>
</robot>
"""


@pytest.mark.parametrize(
    "name, root, tip, payload",
    [
        ("panda", "panda_link0", "panda_link8", {"mass": 1.5, "com": [0.05, 0, 0]}),
        ("ur5", "base_link", "ee_link", {"mass": 2.0, "com": [0, 0, 0.05], "inertia": np.diag([0.01, 0.02, 0.015])}),
        ("so101", "base_link", "gripper_link", None),
        ("panda", "panda_link2", "panda_link7", None),
        ("mimic", "world", "link2", {"mass": 0.5, "com": [0.1, 0.0, 0.02]}),
    ],
)
def test_dynamics_equal_qilc(name, root, tip, payload, tmp_path):
    """M(q) and the bias torques of the MuJoCo model = qilc's at random states, for every
    shipped robot with a payload, a sub-chain of the Panda (its root turned, so gravity goes
    through the frame change), and the 2-link URDF with a side branch on a mimic joint with an
    offset (revolute, about a tilted axis) and a prismatic mimic joint: held at their offsets,
    lumped into their bodies."""
    if name == "mimic":
        path = tmp_path / "mimic.urdf"
        path.write_text((ROBOTS / "two_link.urdf").read_text().replace("</robot>", MIMIC_SIDE_LINK))
    else:
        path = ROBOTS / f"{name}.urdf"
    params = None if payload is None else "payload"
    robot = qilc.Robot.from_urdf(path, root, tip, params, payload=payload)
    model, names = qm.build_model(path.read_text(), root, tip, dt=0.001, payload=payload)
    assert names == robot.joint_names
    q, qd = states(robot)
    worst = 0.0
    for i in range(len(q)):
        m, bias = mujoco_dynamics(model, q[i], qd[i])
        np.testing.assert_allclose(m, robot.mass_matrix(q[i]), rtol=0, atol=1e-12 * np.abs(m).max())
        np.testing.assert_allclose(bias, robot.bias(q[i], qd[i]), rtol=0, atol=1e-11 * np.abs(bias).max())
        worst = max(worst, rel_err(m, robot.mass_matrix(q[i])))
    print(f"{name}: M(q) equal to {worst:.1e} relative")
    if name == "mimic":
        # The side links matter: without them M differs.
        bare, _ = qm.build_model((ROBOTS / "two_link.urdf").read_text(), root, tip, dt=0.001, payload=payload)
        assert rel_err(mujoco_dynamics(bare, q[0], qd[0])[0], robot.mass_matrix(q[0])) > 1e-2
        # And so do the mimic offsets: held at zero instead, M differs.
        zero = path.read_text().replace('offset="0.7"', 'offset="0"').replace('offset="-0.25"', 'offset="0"')
        at_zero, _ = qm.build_model(zero, root, tip, dt=0.001, payload=payload)
        assert rel_err(mujoco_dynamics(at_zero, q[0], qd[0])[0], robot.mass_matrix(q[0])) > 1e-3


def swing(two_link, **options):
    """A free swing of the 2-link arm from horizontal, no servo, no feed-forward."""
    ref = two_link.reference()
    free = qilc.Servo([0.0, 0.0], [0.0, 0.0])
    plant = qm.MujocoPlant(two_link, free, ref, **options)
    return plant.run_trial(np.zeros((ref.samples, 2)))["truth"]


def test_armature_and_damping_equal_qilc_with_them(two_link, tmp_path):
    """`armature=` is M's diagonal and `damping=` the viscous b q̇ of qilc's model: with them,
    MuJoCo's RK4 equals qilc given the same armature (`Robot(armature=...)`) and the same
    damping (a URDF copy with `<dynamics damping>`), to 1e-8."""
    ref = two_link.reference()
    servo = two_link.servo()
    u = np.random.default_rng(0).normal(0.0, 2.0, size=(ref.samples, 2))
    text = (ROBOTS / "two_link.urdf").read_text()
    damped = text.replace('<axis xyz="0 0 1"/>', '<axis xyz="0 0 1"/>\n    <dynamics damping="0.7"/>')
    assert damped.count("damping") == 2
    (tmp_path / "damped.urdf").write_text(damped)
    armature = np.array([0.12, 0.05])
    robot = qilc.Robot.from_urdf(tmp_path / "damped.urdf", "world", "link2", armature=armature)
    ours = qilc.simulate(robot, servo, ref, u)
    mj = qm.MujocoPlant(
        ROBOTS / "two_link.urdf", servo, ref, root="world", tip="link2", armature=armature, damping=0.7,
        torque_limit=False,
    ).run_trial(u)
    e = rel_err(mj["truth"], ours["states"][1:])
    print(f"armature + damping: {e:.2e} relative")
    assert e < 1e-8


def test_options_change_the_motion_as_physics_says(two_link):
    """From rest at the horizontal, the free arm falls: damping takes energy out (a smaller
    peak speed, a lower final energy), armature makes the fall slower, dry friction above the
    gravity torque holds it (MuJoCo's dry friction is a soft constraint: it creeps, slower than
    2 % of the free fall), and the other integrators come close to RK4 without equalling it."""
    base = swing(two_link)
    damped = swing(two_link, damping=2.0)
    heavy = swing(two_link, armature=0.5)
    held = swing(two_link, frictionloss=[30.0, 10.0])  # gravity: 19.6 and 4.9 N·m at rest
    speed = lambda x: np.abs(x[:, 2:]).max()  # noqa: E731
    assert speed(damped) < 0.8 * speed(base)
    t = np.argmax(base[:, 0] < -0.5)  # the first sample link 1 passes −0.5 rad
    assert t > 0 and heavy[t, 0] > -0.5 + 0.1 and base[t, 0] < -0.5
    assert speed(held) < 0.02 * speed(base) and np.abs(held[:, :2]).max() < 0.05 * np.abs(base[:, :2]).max()
    slipping = swing(two_link, frictionloss=[5.0, 1.0])  # below the gravity torques: it falls
    assert np.abs(slipping[:, 0]).max() > 0.5 * np.abs(base[:, 0]).max()
    for integrator, substeps, tol in [("implicitfast", 4, 5e-2), ("implicit", 4, 5e-2), ("Euler", 10, 5e-2), ("RK4", 4, 1e-5)]:
        other = swing(two_link, integrator=integrator, substeps=substeps)
        e = rel_err(other, base)
        print(f"{integrator} × {substeps}: {e:.1e} from RK4 × 1")
        assert 0 < e < tol


def test_delay_shifts_the_servo_by_d_samples(two_link):
    """τ(t) = sat(u(t) + Kp (q_d(t) − y_q(t−d)) + Kd (q̇_d(t) − y_q̇(t−d))), y(s ≤ 0) = x0, by
    hand from the recorded measurements (noise on, so y ≠ x); the delayed loop moves
    differently, and the undelayed reconstruction does not fit its torques."""
    ref = two_link.reference()
    spec = two_link.plant_spec()
    kp, kd, lim = spec["kp"], spec["kd"], spec["torque_limit"]
    u = np.random.default_rng(1).normal(0.0, 3.0, size=(ref.samples, 2))
    x0 = ref.x[0]
    runs = {}
    for d in (0, 3):
        plant = qm.MujocoPlant(two_link, delay_samples=d, noise_sigma=[1e-3, 1e-3, 1e-2, 1e-2], seed=5)
        out = plant.run_trial(u)
        y = np.vstack([x0, out["measured"]])  # y[s] = measurement at sample s, y[0] = x0
        past = np.array([y[max(t - d, 0)] for t in range(ref.samples)])
        tau = np.clip(u + kp * (ref.q[:-1] - past[:, :2]) + kd * (ref.qd[:-1] - past[:, 2:]), -lim, lim)
        np.testing.assert_allclose(out["torques"], tau, rtol=1e-13, atol=1e-12)
        assert np.array_equal(out["torques"][: d + 1], np.clip(u[: d + 1] + kp * (ref.q[: d + 1] - x0[:2]) + kd * (ref.qd[: d + 1] - x0[2:]), -lim, lim))
        runs[d] = (out, past)
    (delayed, _), (plain, _) = runs[3], runs[0]
    assert rel_err(delayed["truth"], plain["truth"]) > 1e-3
    y = np.vstack([x0, delayed["measured"]])[:-1]
    undelayed = np.clip(u + kp * (ref.q[:-1] - y[:, :2]) + kd * (ref.qd[:-1] - y[:, 2:]), -lim, lim)
    assert np.abs(undelayed - delayed["torques"]).max() > 1e-2


def test_noise_is_seeded_and_sized(two_link):
    sigma = np.array([1e-3, 2e-3, 1e-2, 2e-2])
    a = qm.MujocoPlant(two_link, noise_sigma=sigma, seed=11)
    u = np.zeros((two_link.samples, 2))
    t1, t2 = a.run_trial(u), a.run_trial(u)
    again = qm.MujocoPlant(two_link, noise_sigma=sigma, seed=11).run_trial(u)
    assert np.array_equal(t1["measured"], again["measured"])
    assert not np.array_equal(t1["measured"], t2["measured"])  # the generator runs on
    v = np.vstack([t1["measured"] - t1["truth"], t2["measured"] - t2["truth"]])
    # 300 samples per state: the sample σ within 20 % (a 3.5-σ band of its spread).
    np.testing.assert_allclose(v.std(axis=0), sigma, rtol=0.2)
    with_scenario = qm.MujocoPlant(qilc.Scenario.preset("panda-payload"), noise_sigma="scenario")
    assert np.array_equal(with_scenario.noise_sigma, qilc.Scenario.preset("panda-payload").plant_spec()["noise_sigma"])


def test_joint_limits_when_asked(panda):
    """A wrist pushed by 2 N·m spins through its 2.8973 rad limit unless `joint_limits=True`;
    with it, the wrist comes to rest on the limit (MuJoCo's soft limit: a few mrad in)."""
    ref = panda.reference()
    spec = panda.plant_spec()
    kp, kd = spec["kp"].copy(), spec["kd"].copy()
    kp[6] = kd[6] = 0.0
    servo = qilc.Servo(kp, kd)
    n = ref.samples
    u = np.zeros((n, 7))
    u[:, 6] = 2.0
    u += qilc.Robot.builtin("panda", "payload", payload={"mass": 1.5, "com": [0.05, 0, 0]}).gravity(ref.q[:-1])
    free = qm.MujocoPlant(panda, servo, ref).run_trial(u)["truth"][:, 6]
    limited = qm.MujocoPlant(panda, servo, ref, joint_limits=True).run_trial(u)["truth"][:, 6]
    assert free.max() > 10.0 and limited.max() < 3.2
    assert np.abs(limited[-500:] - 2.8973).max() < 0.02


FLOOR = """
  <link name="floor">
    <collision>
      <origin xyz="0 0 -0.6" rpy="0 0 0"/>
      <geometry><box size="10 10 0.1"/></geometry>
    </collision>
  </link>
  <joint name="floor_joint" type="fixed">
    <parent link="world"/>
    <child link="floor"/>
  </joint>
</robot>
"""


def test_contacts_when_asked(tmp_path):
    """The 2-link arm falling onto a floor 0.55 m below its shoulder (a box on the world, a
    5 cm sphere at the elbow): it falls through unless `contacts=True`, then the elbow comes to
    rest on the floor, its centre 0.50 m below the shoulder. Visual geometry (here a mesh that
    does not exist) is dropped either way."""
    text = (ROBOTS / "two_link.urdf").read_text()
    elbow = '<collision><origin xyz="1 0 0"/><geometry><sphere radius="0.05"/></geometry></collision>\n'
    elbow += '    <visual><geometry><mesh filename="package://nowhere/missing.stl"/></geometry></visual>\n  </link>'
    text = text.replace("</inertial>\n  </link>", "</inertial>\n    " + elbow, 1).replace("</robot>", FLOOR)
    path = tmp_path / "floor.urdf"
    path.write_text(text)
    ref = qilc.Reference.cosine_swing(0.01, 150, [0.0, 0.0])
    free = qilc.Servo([0.0, 0.0], [0.0, 0.0])
    runs = {}
    for contacts in (False, True):
        plant = qm.MujocoPlant(path, free, ref, root="world", tip="link2", torque_limit=False, contacts=contacts)
        assert plant.model.ngeom == (2 if contacts else 0)
        runs[contacts] = np.sin(plant.run_trial(np.zeros((150, 2)))["truth"][:, 0])  # the elbow's height
    assert runs[False].min() < -0.95
    assert -0.53 < runs[True].min() < -0.5 and abs(runs[True][-1] + 0.5) < 0.005


def test_learning_on_mujoco_reduces_the_error(tmp_path):
    """Three learning steps of `panda-payload`'s raw run (the improved law on the noisy
    measurements) with the MuJoCo plant (RK4) in the loop: the error of the true states falls
    every trial."""
    scenario = qilc.Scenario.preset("panda-payload")
    plant = qm.MujocoPlant(scenario, noise_sigma="scenario", seed=3)
    ref = scenario.reference()
    stepper = qilc.Stepper(scenario, "raw", tmp_path / "state.toml")
    u = stepper.first_input()
    errors = []
    for trial in range(4):
        out = plant.run_trial(u)
        errors.append(np.linalg.norm(out["truth"][:, :7] - ref.q[1:], axis=0).sum())
        if trial < 3:
            u = stepper.step(u, out["measured"])
    print("panda-payload raw on MuJoCo, Σ‖e_θ‖:", np.round(errors, 4))
    assert all(b < 0.7 * a for a, b in zip(errors, errors[1:]))


def test_bad_arguments(two_link, panda, tmp_path, monkeypatch):
    plant = qm.MujocoPlant(two_link)
    with pytest.raises(ValueError, match=r"`u`: expected a float64 array of shape \(N, nq\) = \(150, 2\), got shape \(150, 3\)"):
        plant.run_trial(np.zeros((150, 3)))
    with pytest.raises(ValueError, match="got dtype float32"):
        plant.run_trial(np.zeros((150, 2), dtype=np.float32))
    bad = np.zeros((150, 2))
    bad[7, 1] = np.nan
    with pytest.raises(qilc.InputError, match="sample 7, joint 1"):
        plant.run_trial(bad)
    with pytest.raises(ValueError, match="`integrator`: expected one of RK4, Euler, implicit, implicitfast"):
        qm.MujocoPlant(two_link, integrator="rk45")
    with pytest.raises(ValueError, match="`delay_samples`"):
        qm.MujocoPlant(two_link, delay_samples=-1)
    with pytest.raises(qilc.InputError, match="`armature`: values must be finite and ≥ 0"):
        qm.MujocoPlant(two_link, armature=[-0.1, 0.0])
    with pytest.raises(ValueError, match=r"`damping`: expected a number or shape \(nq,\) = \(2,\)"):
        qm.MujocoPlant(two_link, damping=[1.0, 2.0, 3.0])
    with pytest.raises(qilc.InputError, match="paper arm has no URDF"):
        qm.MujocoPlant(qilc.Scenario.preset("convergence"))
    with pytest.raises(qilc.InputError, match="tip `panda_link0` is not below root `panda_link8`"):
        qm.build_model((ROBOTS / "panda.urdf").read_text(), "panda_link8", "panda_link0", dt=0.001)
    with pytest.raises(qilc.InputError, match="no link `nowhere`"):
        qm.build_model((ROBOTS / "panda.urdf").read_text(), "panda_link0", "nowhere", dt=0.001)
    with pytest.raises(ValueError, match="`payload`: comes from the scenario"):
        qm.MujocoPlant(panda, payload={"mass": 1.0, "com": [0, 0, 0]})
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warning to MUJOCO_LOG.TXT here
    with pytest.raises(qilc.DivergenceError, match="non-finite at sample 1$"):
        qm.MujocoPlant(two_link, torque_limit=False).run_trial(np.full((150, 2), 1e300))
    assert "unstable" in (tmp_path / "MUJOCO_LOG.TXT").read_text()
