"""The bindings' sizes come from the library's one table (`qilc::robot`): chains of 1 to 7
joints build and run, an 8-joint chain is refused with the library's error, and references
take the same limit."""

from __future__ import annotations

import numpy as np
import pytest

import qilc

G = 9.81


def planar_chain(n: int) -> str:
    """A chain of `n` revolute joints about y in the vertical x-z plane: link k (1 kg·k) of
    length 1 m along x, its centre of mass at 0.5 m, joint k+1 at its end."""
    links = ['<link name="base"/>']
    joints = []
    for k in range(1, n + 1):
        links.append(
            f'<link name="link{k}"><inertial><origin xyz="0.5 0 0" rpy="0 0 0"/>'
            f'<mass value="{k}"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/>'
            "</inertial></link>"
        )
        parent = "base" if k == 1 else f"link{k - 1}"
        x = 0 if k == 1 else 1
        joints.append(
            f'<joint name="j{k}" type="revolute"><parent link="{parent}"/><child link="link{k}"/>'
            f'<origin xyz="{x} 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>'
            '<limit lower="-3" upper="3" effort="100" velocity="2"/></joint>'
        )
    return f'<robot name="planar{n}">' + "".join(links + joints) + "</robot>"


def gravity_at_zero(n: int) -> np.ndarray:
    """g(0) by hand: V = Σ m_k g z_k with z_k = −(c_k − x_j) sin q_j near q = 0 for positive
    rotation about y, so g_j(0) = ∂V/∂q_j = −g Σ_{k ≥ j} m_k (c_k − x_j), x_j = j − 1 the
    joint's position and c_k = k − 1/2 the centre of mass of link k (m_k = k kg)."""
    return np.array(
        [-G * sum(k * ((k - 0.5) - (j - 1)) for k in range(j, n + 1)) for j in range(1, n + 1)]
    )


@pytest.mark.parametrize("n", [1, 7])
def test_supported_sizes_build_and_run(n, tmp_path):
    """At the smallest and the largest size: the chain builds, its gravity torques at q = 0
    equal the closed form, and a trial fed forward with them stays at rest."""
    path = tmp_path / f"planar{n}.urdf"
    path.write_text(planar_chain(n))
    robot = qilc.Robot.from_urdf(path, "base", f"link{n}", "link_masses")
    assert (robot.nq, robot.nx, robot.np) == (n, 2 * n, n)
    assert robot.joint_names == [f"j{k}" for k in range(1, n + 1)]
    np.testing.assert_allclose(robot.theta, np.arange(1, n + 1), rtol=0, atol=1e-12)
    g0 = robot.gravity(np.zeros(n))
    np.testing.assert_allclose(g0, gravity_at_zero(n), rtol=1e-12, atol=1e-9)

    samples = 20
    q = np.zeros((samples + 1, n))
    reference = qilc.Reference(0.01, q, q)
    servo = qilc.Servo(np.zeros(n), np.zeros(n))
    out = qilc.simulate(robot, servo, reference, np.tile(g0, (samples, 1)))
    assert out["states"].shape == (samples + 1, 2 * n)
    assert np.abs(out["states"]).max() < 1e-9
    # Without the gravity feed-forward the arm falls (the check above could fail).
    fallen = qilc.simulate(robot, servo, reference, np.zeros((samples, n)))
    assert np.abs(fallen["states"][-1, :n]).max() > 1e-3


def test_eight_joints_refused(tmp_path):
    """A chain past the supported sizes raises the library's UnsupportedJointCount as
    InputError, naming the joint count and the largest supported; references refuse nq = 8."""
    path = tmp_path / "planar8.urdf"
    path.write_text(planar_chain(8))
    with pytest.raises(qilc.InputError, match="8 actuated joints.*1 to 7") as e:
        qilc.Robot.from_urdf(path, "base", "link8")
    assert e.value.kind == "UnsupportedJointCount"
    # The same file, cut at seven joints, is fine.
    assert qilc.Robot.from_urdf(path, "base", "link7").nq == 7
    with pytest.raises(ValueError, match=r"1 ≤ nq ≤ 7"):
        qilc.Reference.cosine_swing(0.01, 10, np.ones(8))
    with pytest.raises(ValueError, match=r"1 ≤ nq ≤ 7"):
        qilc.Reference(0.01, np.zeros((11, 8)), np.zeros((11, 8)))
