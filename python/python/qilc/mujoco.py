"""MuJoCo as an independent plant for qilc: the same URDF, qilc's conventions, the scenario's
servo loop at the sample rate around ``mj_step``.

The model is built by MuJoCo's own URDF importer (``mujoco.MjSpec.from_string``) from a copy
of the URDF prepared to follow qilc's reading of it (``qilc.Robot.from_urdf``):

* the revolute, continuous and prismatic joints on the path ``root`` → ``tip`` are the
  actuated joints, in order; every other movable joint (side branches such as fingers, joints
  beyond the tip or above the root, mimic joints anywhere) becomes a fixed joint at its zero
  position — a mimic joint at its ``offset`` — before loading;
* fixed joints are fused (MuJoCo's ``fusestatic``), so a body is a moving link with everything
  rigidly attached to it; links above the root do not move;
* a payload (mass, centre of mass in the tip link's frame, optional inertia about it) is a
  link fixed to the tip; ``masses`` (qilc's ``link_masses`` truth) scale each body's links'
  mass and inertia, the centre of mass staying put;
* visuals, collisions, meshes are dropped, so there are no contacts (``contacts=True`` keeps
  the ``<collision>`` geometry and MuJoCo's contacts); joint limits are off unless
  ``joint_limits=True``; no inertia balancing (``balanceinertia="false"``);
* the URDF's ``<dynamics damping>`` is MuJoCo's joint damping, as qilc's viscous friction;
  gravity is qilc's (``[0, 0, −9.81]`` in the root frame unless given), turned into MuJoCo's
  world frame (the URDF's root link);
* what qilc's model does not have is added on request: per-joint ``armature`` (kg·m²),
  ``damping`` (viscous, N·m·s/rad) and ``frictionloss`` (MuJoCo's dry friction, N·m), each on
  top of what the true qilc model already has; MuJoCo's ``integrator`` (``"RK4"``,
  ``"Euler"``, ``"implicit"``, ``"implicitfast"``) with ``substeps`` MuJoCo steps per sample.

One trial (:meth:`MujocoPlant.run_trial`) runs the servo loop at the sample rate ``dt``::

    τ(t) = sat( u(t) + Kp (q_d(t) − y_q(s)) + Kd (q̇_d(t) − y_q̇(s)) ),   s = t − d

held over the sample (``qfrc_applied``, constant over the ``substeps`` MuJoCo steps), where
``y(s)`` is the measurement of the state at sample ``s`` (noise from the plant's own seeded
generator) and ``y(s) = x0`` exactly for ``s ≤ 0``. ``d = delay_samples`` models a delay of the
*measurement* path: the feed-forward ``u(t)`` and the desired state ``r(t)`` are on time, the
servo compares them with a state ``d`` samples old. ``sat`` clips at the plant's torque limit
(a scenario's ``servo.torque_limit``, else the URDF's effort limits, as qilc's simulated plant).

With RK4, one step per sample and nothing added, a trial equals qilc's own simulated plant
(``Scenario.simulated_plant()``, ``qilc.simulate``) to round-off: both hold the torque over the
sample and take one classical RK4 step of the same rigid-body dynamics (checked to 1e-8 in
``tests/test_mujoco.py``; the URDF's Coulomb ``friction`` is the one exception: qilc smooths
it as ``f_c tanh(q̇/ε)``, MuJoCo's ``frictionloss`` is exact dry friction — none of the shipped
robots has any).

Needs the ``mujoco`` package (``pip install mujoco``; Python ≥ 3.11 for MuJoCo 4).
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from typing import Any, Mapping, Optional, Union

import numpy as np
import numpy.typing as npt

try:
    import mujoco
except ImportError as e:  # the package is optional for the rest of qilc
    raise ImportError(
        "qilc.mujoco needs the `mujoco` package: pip install mujoco (MuJoCo 4 needs Python >= 3.11)"
    ) from e

from . import _qilc

__all__ = ["INTEGRATORS", "MujocoPlant", "PreparedUrdf", "build_model", "prepare_urdf"]

StrPath = Union[str, "os.PathLike[str]"]

#: The integrators MuJoCo offers for ``integrator=`` (names as in MJCF's ``<option>``).
INTEGRATORS = {
    "RK4": mujoco.mjtIntegrator.mjINT_RK4,
    "Euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}

_MOVABLE = ("revolute", "continuous", "prismatic")
_PAYLOAD_LINK = "qilc_payload"


def _input_error(kind: str, message: str) -> Exception:
    e = _qilc.InputError(message)
    e.kind = kind
    return e


# URDF geometry ------------------------------------------------------------------------------


def _floats(text: Optional[str], n: int, default: float, what: str) -> np.ndarray:
    if text is None:
        return np.full(n, default)
    try:
        v = np.array([float(x) for x in text.split()])
    except ValueError:
        raise _input_error("Urdf", f"{what}: expected {n} numbers, got {text!r}") from None
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise _input_error("Urdf", f"{what}: expected {n} finite numbers, got {text!r}")
    return v


def _rpy_matrix(rpy: np.ndarray) -> np.ndarray:
    """URDF's fixed-axis roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _matrix_rpy(m: np.ndarray) -> np.ndarray:
    """The inverse of :func:`_rpy_matrix` (pitch in [−π/2, π/2])."""
    sp = -m[2, 0]
    if abs(sp) < 1.0 - 1e-12:
        return np.array([math.atan2(m[2, 1], m[2, 2]), math.asin(sp), math.atan2(m[1, 0], m[0, 0])])
    # Gimbal lock: only roll − yaw (or roll + yaw) is defined; put it all in roll.
    pitch = math.copysign(math.pi / 2, sp)
    return np.array([math.atan2(-m[1, 2], m[1, 1]), pitch, 0.0])


def _axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    a = axis / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)


def _origin(joint: ET.Element) -> tuple[np.ndarray, np.ndarray]:
    o = joint.find("origin")
    name = joint.get("name")
    xyz = _floats(None if o is None else o.get("xyz"), 3, 0.0, f"joint `{name}` origin xyz")
    rpy = _floats(None if o is None else o.get("rpy"), 3, 0.0, f"joint `{name}` origin rpy")
    return xyz, rpy


def _fix_joint(joint: ET.Element) -> None:
    """Make a movable joint fixed at its zero position (a mimic joint at its offset)."""
    mimic = joint.find("mimic")
    offset = 0.0 if mimic is None else float(mimic.get("offset", "0"))
    kind = joint.get("type")
    if offset != 0.0 and kind in _MOVABLE:
        xyz, rpy = _origin(joint)
        a = joint.find("axis")
        axis = _floats(None if a is None else a.get("xyz"), 3, 0.0, f"joint `{joint.get('name')}` axis")
        if a is None:
            axis = np.array([1.0, 0.0, 0.0])
        rot = _rpy_matrix(rpy)
        if kind == "prismatic":
            xyz = xyz + rot @ (axis / np.linalg.norm(axis)) * offset
        else:
            rpy = _matrix_rpy(rot @ _axis_rotation(axis, offset))
        o = joint.find("origin")
        if o is None:
            o = ET.SubElement(joint, "origin")
        o.set("xyz", " ".join(repr(float(v)) for v in xyz))
        o.set("rpy", " ".join(repr(float(v)) for v in rpy))
    joint.set("type", "fixed")
    for tag in ("mimic", "limit", "dynamics", "safety_controller", "calibration", "axis"):
        for e in joint.findall(tag):
            joint.remove(e)


@dataclass
class PreparedUrdf:
    """A URDF rewritten to qilc's conventions (:func:`prepare_urdf`)."""

    text: str
    """The URDF MuJoCo loads."""
    joint_names: list[str]
    """The actuated joints root → tip (qilc's joint order)."""
    root_rotation: np.ndarray = field(repr=False)
    """(3, 3) the root link's orientation in the URDF's root link frame (MuJoCo's world)."""


def prepare_urdf(
    text: str,
    root: str,
    tip: str,
    *,
    payload: Optional[Mapping[str, Any]] = None,
    masses: Optional[npt.ArrayLike] = None,
    keep_collision: bool = False,
    source: str = "URDF",
) -> PreparedUrdf:
    """The URDF ``text`` rewritten to qilc's conventions for MuJoCo's importer (see the
    module's docs): off-path and mimic joints fixed, the payload a link fixed to ``tip``,
    ``masses`` (nq,) the true masses of the moving bodies, visuals (and collisions unless
    ``keep_collision``) dropped, MuJoCo's compiler settings added. Raises InputError naming
    the link or joint for a URDF qilc would refuse (unknown root or tip, tip not below the
    root, a floating or planar joint on the path)."""
    try:
        robot = ET.fromstring(text)
    except ET.ParseError as e:
        raise _input_error("Urdf", f"{source}: malformed XML: {e}") from None
    links = {l.get("name"): l for l in robot.findall("link")}
    joints = robot.findall("joint")
    by_child: dict[str, ET.Element] = {}
    for j in joints:
        c = j.find("child")
        if c is not None:
            by_child[c.get("link")] = j
    for name, what in ((root, "root"), (tip, "tip")):
        if name not in links:
            raise _input_error("Urdf", f"{source}: no link `{name}` (the chain's {what})")
    # The path tip → root, then reversed.
    path: list[ET.Element] = []
    link = tip
    while link != root:
        j = by_child.get(link)
        if j is None:
            raise _input_error("Urdf", f"{source}: tip `{tip}` is not below root `{root}`")
        path.append(j)
        link = j.find("parent").get("link")
    path.reverse()
    actuated = []
    for j in path:
        kind = j.get("type")
        if kind in ("floating", "planar"):
            raise _input_error("Urdf", f"{source}: joint `{j.get('name')}` on the chain is {kind}")
        if kind in _MOVABLE and j.find("mimic") is None:
            actuated.append(j)
    # The root link's pose in the URDF's root frame (joints above it held at zero).
    rotation = np.eye(3)
    link = root
    while link in by_child:
        j = by_child[link]
        if j.get("type") != "fixed":
            _fix_joint(j)
        rotation = _rpy_matrix(_origin(j)[1]) @ rotation
        link = j.find("parent").get("link")
    actuated_ids = {id(j) for j in actuated}
    for j in joints:
        if id(j) not in actuated_ids and j.get("type") != "fixed":
            _fix_joint(j)
    if masses is not None:
        _scale_masses(links, by_child, root, actuated, np.asarray(masses, dtype=float), source)
    if payload is not None:
        if _PAYLOAD_LINK in links:
            raise _input_error("Urdf", f"{source}: already has a link `{_PAYLOAD_LINK}`")
        _add_payload(robot, tip, payload)
    for l in robot.findall("link"):
        for tag in ("visual",) + (() if keep_collision else ("collision",)):
            for e in l.findall(tag):
                l.remove(e)
    for tag in ("mujoco", "transmission", "gazebo"):
        for e in robot.findall(tag):
            robot.remove(e)
    # Inertias as written (no balancing, none from geometry); static links fused.
    ext = ET.Element("mujoco")
    ET.SubElement(
        ext,
        "compiler",
        {
            "fusestatic": "true",
            "discardvisual": "true",
            "balanceinertia": "false",
            "inertiafromgeom": "false",
            "angle": "radian",
        },
    )
    robot.insert(0, ext)
    return PreparedUrdf(
        text=ET.tostring(robot, encoding="unicode"),
        joint_names=[j.get("name") for j in actuated],
        root_rotation=rotation,
    )


def _inertial(link: ET.Element) -> tuple[Optional[ET.Element], float]:
    i = link.find("inertial")
    if i is None or i.find("mass") is None:
        return i, 0.0
    return i, float(i.find("mass").get("value", "0"))


def _scale_masses(links, by_child, root, actuated, masses, source) -> None:
    """Scale each moving body's links (mass and inertia about their centres) so the body's
    mass is ``masses[k]`` (qilc's ``link_masses``: the standard parameters scale together)."""
    if masses.shape != (len(actuated),) or not np.all(np.isfinite(masses)) or np.any(masses <= 0):
        raise _input_error(
            "InvalidParameter",
            f"`masses`: expected {len(actuated)} finite masses > 0, got {masses.tolist()}",
        )
    body_of_joint = {id(j): k for k, j in enumerate(actuated)}
    groups: list[list[ET.Element]] = [[] for _ in actuated]
    for name, link in links.items():
        # The first actuated joint above the link names its body; none: a static link.
        l = name
        while l in by_child and l != root:
            j = by_child[l]
            if id(j) in body_of_joint:
                groups[body_of_joint[id(j)]].append(link)
                break
            l = j.find("parent").get("link")
    for k, group in enumerate(groups):
        total = sum(_inertial(l)[1] for l in group)
        if total <= 0:
            raise _input_error(
                "InvalidParameter",
                f"{source}: the body moved by `{actuated[k].get('name')}` has no mass to scale",
            )
        factor = float(masses[k] / total)
        for l in group:
            i, m = _inertial(l)
            if i is None or m == 0:
                continue
            i.find("mass").set("value", repr(float(m * factor)))
            t = i.find("inertia")
            if t is not None:
                for key in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"):
                    t.set(key, repr(float(t.get(key, "0")) * factor))


def _add_payload(robot: ET.Element, tip: str, payload: Mapping[str, Any]) -> None:
    unknown = set(payload) - {"mass", "com", "inertia"}
    if unknown:
        raise ValueError(f"`payload`: unknown key `{sorted(unknown)[0]}` (keys: mass, com, inertia)")
    if "mass" not in payload or "com" not in payload:
        raise ValueError('`payload`: needs "mass" (kg) and "com" ([x, y, z], m)')
    mass = float(payload["mass"])
    com = np.asarray(payload["com"], dtype=float)
    inertia = payload.get("inertia")
    inertia = np.zeros((3, 3)) if inertia is None else np.asarray(inertia, dtype=float)
    if not (math.isfinite(mass) and mass > 0):
        raise _input_error("InvalidParameter", f"`payload`: mass {mass} must be finite and > 0")
    if com.shape != (3,) or inertia.shape != (3, 3):
        raise ValueError('`payload`: "com" must have shape (3,) and "inertia" (3, 3)')
    inertia = 0.5 * (inertia + inertia.T)
    link = ET.SubElement(robot, "link", {"name": _PAYLOAD_LINK})
    i = ET.SubElement(link, "inertial")
    ET.SubElement(i, "origin", {"xyz": " ".join(repr(float(v)) for v in com), "rpy": "0 0 0"})
    ET.SubElement(i, "mass", {"value": repr(mass)})
    keys = {"ixx": (0, 0), "ixy": (0, 1), "ixz": (0, 2), "iyy": (1, 1), "iyz": (1, 2), "izz": (2, 2)}
    ET.SubElement(i, "inertia", {k: repr(float(inertia[a, b])) for k, (a, b) in keys.items()})
    j = ET.SubElement(robot, "joint", {"name": _PAYLOAD_LINK + "_joint", "type": "fixed"})
    ET.SubElement(j, "parent", {"link": tip})
    ET.SubElement(j, "child", {"link": _PAYLOAD_LINK})
    ET.SubElement(j, "origin", {"xyz": "0 0 0", "rpy": "0 0 0"})


# The MuJoCo model ---------------------------------------------------------------------------


def _per_joint(value: Optional[npt.ArrayLike], nq: int, name: str) -> np.ndarray:
    """None → zeros; a number → every joint; (nq,) → as given; finite and ≥ 0."""
    if value is None:
        return np.zeros(nq)
    v = np.asarray(value, dtype=float)
    if v.ndim == 0:
        v = np.full(nq, float(v))
    if v.shape != (nq,):
        raise ValueError(f"`{name}`: expected a number or shape (nq,) = ({nq},), got shape {v.shape}")
    if not np.all(np.isfinite(v)) or np.any(v < 0):
        raise _input_error("InvalidParameter", f"`{name}`: values must be finite and ≥ 0, got {v.tolist()}")
    return v


def _set_scalar_or_first(obj: Any, attr: str, value: float) -> None:
    """MuJoCo 4's spec keeps `damping` as a polynomial (an array); 3.x a number."""
    current = getattr(obj, attr)
    if isinstance(current, np.ndarray) and current.ndim == 1:
        new = current.copy()
        new[0] = value
        setattr(obj, attr, new)
    else:
        setattr(obj, attr, value)


def _first(value: Any) -> float:
    return float(np.atleast_1d(value)[0])


def build_model(
    urdf: str,
    root: str,
    tip: str,
    *,
    dt: float,
    payload: Optional[Mapping[str, Any]] = None,
    masses: Optional[npt.ArrayLike] = None,
    gravity: npt.ArrayLike = (0.0, 0.0, -9.81),
    armature: Optional[npt.ArrayLike] = None,
    damping: Optional[npt.ArrayLike] = None,
    frictionloss: Optional[npt.ArrayLike] = None,
    integrator: str = "RK4",
    substeps: int = 1,
    contacts: bool = False,
    joint_limits: bool = False,
    mesh_dir: Optional[StrPath] = None,
    source: str = "URDF",
) -> tuple[mujoco.MjModel, list[str]]:
    """The MuJoCo model of the chain ``root`` → ``tip`` of the URDF text ``urdf`` with qilc's
    conventions (module docs), MuJoCo time step ``dt / substeps``. ``armature``, ``damping``,
    ``frictionloss``: a number or (nq,), added to what the URDF (and its ``<dynamics>``) gives.
    Returns (model, the actuated joints' names root → tip)."""
    if integrator not in INTEGRATORS:
        raise ValueError(f"`integrator`: expected one of {', '.join(INTEGRATORS)}, got {integrator!r}")
    if not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise ValueError(f"`substeps`: expected an int ≥ 1, got {substeps!r}")
    if not (math.isfinite(dt) and dt > 0):
        raise _input_error("InvalidParameter", f"`dt`: must be finite and > 0, got {dt}")
    g = np.asarray(gravity, dtype=float)
    if g.shape != (3,) or not np.all(np.isfinite(g)):
        raise ValueError(f"`gravity`: expected 3 finite numbers, got {gravity!r}")
    prepared = prepare_urdf(urdf, root, tip, payload=payload, masses=masses, keep_collision=contacts, source=source)
    nq = len(prepared.joint_names)
    extra = {
        "armature": _per_joint(armature, nq, "armature"),
        "damping": _per_joint(damping, nq, "damping"),
        "frictionloss": _per_joint(frictionloss, nq, "frictionloss"),
    }
    try:
        spec = mujoco.MjSpec.from_string(prepared.text)
    except ValueError as e:
        raise _input_error("Urdf", f"{source}: MuJoCo's URDF importer refused it: {e}") from None
    if mesh_dir is not None:
        spec.meshdir = os.fspath(mesh_dir)
    joints = {j.name: j for j in spec.joints}
    if sorted(joints) != sorted(prepared.joint_names):
        raise _input_error(
            "Urdf",
            f"{source}: MuJoCo kept the joints {sorted(joints)}, expected {prepared.joint_names}",
        )
    for k, name in enumerate(prepared.joint_names):
        j = joints[name]
        if not joint_limits:
            j.limited = mujoco.mjtLimited.mjLIMITED_FALSE
        j.armature = float(j.armature) + extra["armature"][k]
        _set_scalar_or_first(j, "damping", _first(j.damping) + extra["damping"][k])
        j.frictionloss = float(j.frictionloss) + extra["frictionloss"][k]
    opt = spec.option
    opt.timestep = dt / substeps
    opt.integrator = INTEGRATORS[integrator]
    opt.gravity = prepared.root_rotation @ g
    flags = 0
    if not contacts:
        flags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    if not joint_limits:
        flags |= mujoco.mjtDisableBit.mjDSBL_LIMIT
    # A diverging trial must show as such, not as a silent reset to qpos0.
    flags |= getattr(mujoco.mjtDisableBit, "mjDSBL_AUTORESET", 0)
    opt.disableflags = int(opt.disableflags) | int(flags)
    try:
        model = spec.compile()
    except ValueError as e:
        raise _input_error("Urdf", f"{source}: MuJoCo could not compile the model: {e}") from None
    return model, prepared.joint_names


# The plant ----------------------------------------------------------------------------------


def _servo_parts(servo: Any) -> tuple[np.ndarray, np.ndarray, Optional[np.ndarray]]:
    if isinstance(servo, _qilc.Servo):
        return servo.kp, servo.kd, servo.torque_limit
    if isinstance(servo, Mapping):
        unknown = set(servo) - {"kp", "kd", "torque_limit"}
        if unknown:
            raise ValueError(f"`servo`: unknown key `{sorted(unknown)[0]}` (keys: kp, kd, torque_limit)")
        s = _qilc.Servo(servo["kp"], servo["kd"], servo.get("torque_limit"))
        return s.kp, s.kd, s.torque_limit
    raise ValueError("`servo`: expected a qilc.Servo or a dict with kp, kd (and torque_limit)")


class MujocoPlant:
    """A robot simulated by MuJoCo under the scenario's servo loop, trial by trial: what
    ``Scenario.simulated_plant()`` is, on an independent physics engine with what qilc's model
    lacks added on request (the module's docs give the model and the loop).

    ``robot``: a ``qilc.Scenario`` (its URDF, root, tip, true payload or link masses,
    armature, gravity, servo gains and the plant's torque limit come from
    ``Scenario.plant_spec()``; ``servo`` and ``reference`` default to the scenario's) or the
    path of a URDF file (then ``root``, ``tip``, ``servo`` and ``reference`` are needed, and
    ``payload``, ``gravity``, ``model_armature`` describe the true robot as
    ``qilc.Robot.from_urdf`` does).

    ``servo``: a ``qilc.Servo`` or a dict (kp, kd, torque_limit). The applied torque saturates
    at ``torque_limit=`` (nq,), else the servo's ``torque_limit``, else the scenario's plant
    limit (``servo.torque_limit`` or the URDF's effort), else for a URDF path the URDF's effort
    limits — as qilc's simulated plant; ``torque_limit=False``: no saturation.
    ``armature``, ``damping``, ``frictionloss``: a number or (nq,), added to the true model.
    ``integrator``: ``"RK4"``, ``"Euler"``, ``"implicit"``, ``"implicitfast"``; ``substeps``
    MuJoCo steps per sample, the torque held over all of them. ``delay_samples``: the servo
    acts on the measurement ``d`` samples old. ``noise_sigma``: (nx,) measurement-noise
    standard deviations, None (none) or ``"scenario"`` (the scenario's ``plant.noise_sigma``),
    from a generator seeded with ``seed`` that runs on across trials.
    """

    def __init__(
        self,
        robot: Union["_qilc.Scenario", StrPath],
        servo: Any = None,
        reference: Optional["_qilc.Reference"] = None,
        *,
        root: Optional[str] = None,
        tip: Optional[str] = None,
        payload: Optional[Mapping[str, Any]] = None,
        masses: Optional[npt.ArrayLike] = None,
        gravity: Optional[npt.ArrayLike] = None,
        model_armature: Optional[npt.ArrayLike] = None,
        torque_limit: Union[None, bool, npt.ArrayLike] = None,
        armature: Optional[npt.ArrayLike] = None,
        damping: Optional[npt.ArrayLike] = None,
        frictionloss: Optional[npt.ArrayLike] = None,
        integrator: str = "RK4",
        substeps: int = 1,
        delay_samples: int = 0,
        noise_sigma: Union[None, str, npt.ArrayLike] = None,
        seed: int = 0,
        contacts: bool = False,
        joint_limits: bool = False,
    ) -> None:
        plant_limit: Optional[np.ndarray] = None
        scenario_noise: Optional[np.ndarray] = None
        mesh_dir = None
        if isinstance(robot, _qilc.Scenario):
            spec = robot.plant_spec()
            if spec["robot"] != "urdf":
                raise _input_error(
                    "ScenarioInvalid",
                    f"scenario `{robot.name}`: the paper arm has no URDF for MuJoCo; "
                    'use robot = "two_link" (the same arm as a URDF)',
                )
            for name, value in (("root", root), ("tip", tip), ("payload", payload), ("masses", masses),
                                ("gravity", gravity), ("model_armature", model_armature)):
                if value is not None:
                    raise ValueError(f"`{name}`: comes from the scenario; not with a Scenario")
            urdf, source = spec["urdf"], spec["urdf_file"]
            root, tip = spec["root"], spec["tip"]
            payload, masses = spec["payload"], spec["masses"]
            gravity, model_armature = spec["gravity"], spec["armature"]
            plant_limit = spec["torque_limit"]
            scenario_noise = spec["noise_sigma"]
            servo = robot.servo() if servo is None else servo
            reference = robot.reference() if reference is None else reference
            if not source.startswith("robot:"):
                mesh_dir = os.path.dirname(source)
        else:
            path = os.fspath(robot)
            if root is None or tip is None or servo is None or reference is None:
                raise ValueError("a URDF path needs `root`, `tip`, `servo` and `reference`")
            try:
                with open(path, encoding="utf-8") as f:
                    urdf = f.read()
            except OSError as e:
                raise _input_error("Io", f"{path}: {e}") from None
            source, mesh_dir = path, os.path.dirname(path)
            # qilc's reading of the same file: the joints, and the effort limits to saturate at.
            check = _qilc.Robot.from_urdf(path, root, tip)
            effort = check.limits["effort"]
            plant_limit = effort if np.any(np.isfinite(effort)) else None
            if isinstance(noise_sigma, str) and noise_sigma == "scenario":
                raise ValueError('`noise_sigma="scenario"` needs a Scenario')
        if not isinstance(reference, _qilc.Reference):
            raise ValueError("`reference`: expected a qilc.Reference")
        kp, kd, servo_limit = _servo_parts(servo)
        if torque_limit is False:
            limit = None
        elif torque_limit is not None and torque_limit is not True:
            limit = np.asarray(torque_limit, dtype=float)
        else:
            limit = servo_limit if servo_limit is not None else plant_limit
        self.model, self.joint_names = build_model(
            urdf, root, tip, dt=reference.dt, payload=payload, masses=masses,
            gravity=(0.0, 0.0, -9.81) if gravity is None else gravity,
            armature=None if model_armature is None and armature is None
            else _per_joint(model_armature, len(kp), "model_armature") + _per_joint(armature, len(kp), "armature"),
            damping=damping, frictionloss=frictionloss, integrator=integrator, substeps=substeps,
            contacts=contacts, joint_limits=joint_limits, mesh_dir=mesh_dir, source=source,
        )
        nq = len(self.joint_names)
        if reference.nq != nq or kp.shape != (nq,):
            raise ValueError(
                f"the robot has nq = {nq} joints; `reference` has {reference.nq}, `servo` {kp.shape[0]}"
            )
        if limit is not None and (limit.shape != (nq,) or np.any(np.isnan(limit)) or np.any(limit <= 0)):
            raise ValueError(f"`torque_limit`: expected (nq,) = ({nq},) values > 0, got {limit!r}")
        if not isinstance(delay_samples, (int, np.integer)) or delay_samples < 0:
            raise ValueError(f"`delay_samples`: expected an int ≥ 0, got {delay_samples!r}")
        if isinstance(noise_sigma, str):
            if noise_sigma != "scenario":
                raise ValueError(f'`noise_sigma`: expected (nx,), None or "scenario", got {noise_sigma!r}')
            noise_sigma = scenario_noise
        sigma = None if noise_sigma is None else np.asarray(noise_sigma, dtype=float)
        if sigma is not None and (sigma.shape != (2 * nq,) or not np.all(np.isfinite(sigma)) or np.any(sigma < 0)):
            raise ValueError(f"`noise_sigma`: expected (nx,) = ({2 * nq},) finite values ≥ 0, got {noise_sigma!r}")
        self.data = mujoco.MjData(self.model)
        self.reference = reference
        self.kp, self.kd, self.torque_limit = kp, kd, limit
        self.substeps, self.delay_samples = int(substeps), int(delay_samples)
        self.integrator = integrator
        self.noise_sigma = sigma
        self.rng = np.random.default_rng(seed)
        self._qadr = np.array([self.model.joint(n).qposadr[0] for n in self.joint_names])
        self._vadr = np.array([self.model.joint(n).dofadr[0] for n in self.joint_names])

    @property
    def nq(self) -> int:
        """Number of actuated joints."""
        return len(self.joint_names)

    @property
    def samples(self) -> int:
        """Samples per trial N."""
        return self.reference.samples

    @property
    def dt(self) -> float:
        """Sampling period (s); MuJoCo's time step is ``dt / substeps``."""
        return self.reference.dt

    def run_trial(self, u: npt.ArrayLike) -> dict[str, np.ndarray]:
        """One trial from x0 = r(0) at rest under the feed-forward u(0..N−1) (N, nq).

        Returns {"measured": y(1..N) (N, nx) (what ``Stepper.step`` takes), "torques":
        τ(0..N−1) (N, nq) (applied, after saturation), "truth": x(1..N) (N, nx)}. Raises
        ValueError for a u of the wrong shape or dtype, InputError for non-finite values,
        DivergenceError when the state goes non-finite (MuJoCo also logs its warning to
        MUJOCO_LOG.TXT in the working directory).
        """
        n, nq = self.samples, self.nq
        nx = 2 * nq
        if isinstance(u, np.ndarray) and u.dtype != np.float64:
            raise ValueError(f"`u`: expected a float64 array of shape (N, nq) = ({n}, {nq}), got dtype {u.dtype}")
        u = np.asarray(u, dtype=float)
        if u.shape != (n, nq):
            raise ValueError(f"`u`: expected a float64 array of shape (N, nq) = ({n}, {nq}), got shape {u.shape}")
        bad = np.argwhere(~np.isfinite(u))
        if bad.size:
            t, j = bad[0]
            raise _input_error("NonFiniteInput", f"non-finite value in feed-forward input u at sample {t}, joint {j}")
        m, d = self.model, self.data
        r = self.reference
        rq, rqd = r.q, r.qd
        x0 = np.concatenate([rq[0], rqd[0]])
        mujoco.mj_resetData(m, d)
        qa, va = self._qadr, self._vadr
        qpos, qvel, qfrc = d.qpos, d.qvel, d.qfrc_applied
        qpos[qa] = rq[0]
        qvel[va] = rqd[0]
        measured = np.empty((n, nx))
        truth = np.empty((n, nx))
        torques = np.empty((n, nq))
        hi = self.torque_limit
        lo = None if hi is None else -hi
        kp, kd, delay, substeps = self.kp, self.kd, self.delay_samples, self.substeps
        sigma, rng = self.noise_sigma, self.rng
        step = mujoco.mj_step
        for t in range(n):
            s = t - delay
            y = x0 if s <= 0 else measured[s - 1]
            tau = torques[t]
            # (u + Kp (q_d − y_q)) + Kd (q̇_d − y_q̇): qilc's servo, in its order of operations.
            np.add(u[t], kp * (rq[t] - y[:nq]), out=tau)
            tau += kd * (rqd[t] - y[nq:])
            if hi is not None:
                np.clip(tau, lo, hi, out=tau)
            qfrc[va] = tau
            for _ in range(substeps):
                step(m, d)
            x = truth[t]
            x[:nq] = qpos[qa]
            x[nq:] = qvel[va]
            if not np.isfinite(x).all():
                e = _qilc.DivergenceError(f"MuJoCo simulation went non-finite at sample {t + 1}")
                e.kind = "SimulationDiverged"
                raise e
            if sigma is None:
                measured[t] = x
            else:
                np.add(x, sigma * rng.standard_normal(nx), out=measured[t])
        return {"measured": measured, "torques": torques, "truth": truth}

    def __repr__(self) -> str:
        return (
            f"MujocoPlant(nq={self.nq}, N={self.samples}, dt={self.dt}, integrator={self.integrator!r}, "
            f"substeps={self.substeps}, delay_samples={self.delay_samples})"
        )
