"""qilc — estimation-based quadratic iterative learning control for robot manipulators.

Type stubs of the compiled module ``qilc._qilc``, which the package ``qilc`` re-exports. Shapes: ``nq`` joints, ``nx = 2·nq`` states
``x = [q; q̇]``, ``np`` uncertain parameters θ, ``N`` samples per trial, ``K`` trials of a run.
Every array is numpy ``float64`` (``trial`` is ``int64``). Inputs may be float64 arrays of any
memory layout or nested sequences of numbers; arrays of another dtype and wrong shapes raise
``ValueError`` naming the argument and the expected shape.
"""

from os import PathLike
from typing import Literal, Mapping, Optional, Sequence, TypedDict, Union

import numpy as np
import numpy.typing as npt

__version__: str

ArrayLike = npt.ArrayLike
F64 = npt.NDArray[np.float64]
StrPath = Union[str, PathLike[str]]

# Exceptions ---------------------------------------------------------------------------------

class QilcError(Exception):
    """Base class of every error qilc raises; ``str(e)`` is the library's message."""

    kind: str
    """The Rust error variant, e.g. ``"LengthMismatch"``, ``"ScenarioInvalid"``."""

class InputError(QilcError):
    """A value, setting or file qilc rejects (parameters, weights, constraints, lengths,
    non-finite data, scenario or URDF problems, data or learning-state files, I/O, an
    unstable servo, a state from another scenario or run, an existing state file)."""

class SolverError(QilcError):
    """A computation that could not finish (a matrix or covariance not positive definite,
    a QP infeasible or not converged, an eigenvalue iteration that did not converge)."""

class DivergenceError(QilcError):
    """A simulation, trial or filter that went non-finite or past the divergence limit."""

class ResourceError(QilcError):
    """Valid settings too large for this machine, refused before anything is allocated: a
    computation needing more memory than the budget (``kind == "OutOfMemory"``; the budget is
    the environment variable ``QILC_MEMORY_LIMIT`` in bytes, else the available memory), or a
    dense analysis past its size limit (``"DenseTooLarge"``)."""

# Robots -------------------------------------------------------------------------------------

class Payload(TypedDict, total=False):
    mass: float
    """kg, > 0 (required)."""
    com: ArrayLike
    """(3,) centre of mass in the tip link's frame, m (required)."""
    inertia: ArrayLike
    """(3, 3) rotational inertia about the centre of mass, kg·m² (default 0: a point mass)."""

class Limits(TypedDict):
    lower: F64
    """(nq,) lower position limits (rad or m), -inf where none."""
    upper: F64
    """(nq,) upper position limits."""
    velocity: F64
    """(nq,) largest |q̇| (rad/s or m/s), inf where none."""
    effort: F64
    """(nq,) largest |τ| (N·m or N), inf where none."""

class Robot:
    """A manipulator's rigid-body model with its uncertain parameters θ.

    The dynamics methods take one state, ``(nq,)``, or a batch, ``(K, nq)``, and use the
    robot's own θ unless ``theta`` ``(np,)`` is given.
    """

    @staticmethod
    def from_urdf(
        path: StrPath,
        root: str,
        tip: str,
        parameters: Optional[Literal["payload", "link_masses"]] = None,
        *,
        payload: Optional[Payload] = None,
        gravity: Optional[ArrayLike] = None,
        armature: Optional[ArrayLike] = None,
    ) -> Robot:
        """The serial chain ``root`` → ``tip`` of a URDF file (1 to 7 actuated joints).

        ``parameters``: None (θ empty), ``"payload"`` (θ = [m, m·c_x, m·c_y, m·c_z] of
        ``payload`` on the tip link, np = 4) or ``"link_masses"`` (θ = the moving bodies'
        masses, np = nq). ``gravity`` (3,) in the root frame (default [0, 0, -9.81]);
        ``armature`` (nq,) added to M's diagonal. Raises InputError.
        """
    @staticmethod
    def builtin(
        name: str,
        parameters: Optional[Literal["payload", "link_masses"]] = None,
        *,
        root: Optional[str] = None,
        tip: Optional[str] = None,
        payload: Optional[Payload] = None,
        gravity: Optional[ArrayLike] = None,
        armature: Optional[ArrayLike] = None,
    ) -> Robot:
        """A robot shipped with qilc: ``"two_link"``, ``"panda"``, ``"ur5"``, ``"so101"``."""
    @staticmethod
    def builtin_names() -> list[str]: ...
    @staticmethod
    def paper_arm(
        inertia: Optional[ArrayLike] = None,
        *,
        m: Optional[ArrayLike] = None,
        l1: Optional[float] = None,
        lc: Optional[ArrayLike] = None,
        g: Optional[float] = None,
    ) -> Robot:
        """The paper's 2-link arm (θ = [I1, I2]); defaults m = [1, 1], l1 = 1, lc = [0.5, 0.5],
        inertia = [1/12, 1/12], g = 9.81."""
    @property
    def nq(self) -> int: ...
    @property
    def nx(self) -> int: ...
    @property
    def np(self) -> int: ...
    @property
    def joint_names(self) -> list[str]: ...
    @property
    def parameter_names(self) -> list[str]: ...
    @property
    def positive_parameters(self) -> list[bool]: ...
    @property
    def theta(self) -> F64:
        """(np,)"""
    @property
    def limits(self) -> Limits: ...
    def with_theta(self, theta: ArrayLike) -> Robot:
        """The same robot with θ (np,) (finite; masses and inertias > 0)."""
    def mass_matrix(self, q: ArrayLike, theta: Optional[ArrayLike] = None) -> F64:
        """M(q; θ): q (nq,) → (nq, nq); (K, nq) → (K, nq, nq)."""
    def bias(self, q: ArrayLike, qd: ArrayLike, theta: Optional[ArrayLike] = None) -> F64:
        """C(q, q̇) q̇ + g(q) + friction: (nq,) → (nq,); (K, nq) → (K, nq)."""
    def gravity(self, q: ArrayLike, theta: Optional[ArrayLike] = None) -> F64:
        """g(q): (nq,) → (nq,); (K, nq) → (K, nq)."""
    def forward_dynamics(
        self, q: ArrayLike, qd: ArrayLike, tau: ArrayLike, theta: Optional[ArrayLike] = None
    ) -> F64:
        """q̈ = M⁻¹(τ − bias): (nq,) → (nq,); (K, nq) → (K, nq). SolverError if M is not
        positive definite."""
    def inverse_dynamics(
        self, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike, theta: Optional[ArrayLike] = None
    ) -> F64:
        """τ = M q̈ + bias: (nq,) → (nq,); (K, nq) → (K, nq)."""
    def fk(self, q: ArrayLike, frame: str) -> F64:
        """The pose of link `frame` in the root frame as a 4 × 4 homogeneous transform:
        q (nq,) → (4, 4); (K, nq) → (K, 4, 4). InputError for the paper arm or an unknown
        link."""
    def jacobian(self, q: ArrayLike, frame: str) -> F64:
        """The frame's Jacobian, rows [v; ω] (origin velocity, angular velocity; root axes):
        q (nq,) → (6, nq); (K, nq) → (K, 6, nq)."""
    def ik(
        self,
        pose: ArrayLike,
        frame: str,
        q0: ArrayLike,
        *,
        orientation: Optional[Literal["required", "best_effort", "free"]] = None,
    ) -> F64:
        """q (nq,) putting `frame` at `pose` (4, 4), from the seed q0 (nq,), inside the
        position limits. SolverError (residual in mm and deg) when not reached."""

class ServoDict(TypedDict, total=False):
    kp: ArrayLike
    kd: ArrayLike
    torque_limit: Optional[ArrayLike]
    delay_samples: int

class Servo:
    """τ(t) = sat(u(t) + Kp (q_d(t) − y_q(t−d)) + Kd (q̇_d(t) − y_q̇(t−d))); gains (nq,) ≥ 0,
    optional symmetric actuator limit (nq,) > 0, measurement delay d = delay_samples ≥ 0
    (y(s) = x0 for s ≤ 0). Wherever a Servo is taken, a dict with the same keys works."""

    def __init__(
        self,
        kp: ArrayLike,
        kd: ArrayLike,
        torque_limit: Optional[ArrayLike] = None,
        delay_samples: int = 0,
    ) -> None: ...
    @property
    def kp(self) -> F64: ...
    @property
    def kd(self) -> F64: ...
    @property
    def torque_limit(self) -> Optional[F64]: ...
    @property
    def delay_samples(self) -> int: ...
    @property
    def nq(self) -> int: ...

ServoLike = Union[Servo, ServoDict, Mapping[str, object]]

class Reference:
    """A desired trajectory q_d, q̇_d, q̈_d at t = 0..=N (sample 0 is every trial's x0)."""

    def __init__(
        self, dt: float, q: ArrayLike, qd: ArrayLike, qdd: Optional[ArrayLike] = None
    ) -> None:
        """From samples q, qd (N+1, nq) (qdd (N+1, nq) by central differences of qd if
        not given)."""
    @staticmethod
    def cosine_swing(
        dt: float, samples: int, amplitude: ArrayLike, home: Optional[ArrayLike] = None
    ) -> Reference:
        """q_d = home + (a/2)(1 − cos 2πt/T), T = samples·dt; amplitude, home (nq,)."""
    @staticmethod
    def waypoints(dt: float, samples: int, points: ArrayLike, durations: ArrayLike) -> Reference:
        """Minimum-jerk segments through points (P, nq) with durations (P−1,) (s)."""
    @property
    def dt(self) -> float: ...
    @property
    def samples(self) -> int:
        """N."""
    @property
    def nq(self) -> int: ...
    @property
    def q(self) -> F64:
        """(N+1, nq)"""
    @property
    def qd(self) -> F64:
        """(N+1, nq)"""
    @property
    def qdd(self) -> F64:
        """(N+1, nq)"""
    @property
    def x(self) -> F64:
        """[q_d, q̇_d]: (N+1, nx)"""
    @property
    def time(self) -> F64:
        """(N+1,)"""

def linearize(
    robot: Robot,
    servo: ServoLike,
    reference: Reference,
    x: ArrayLike,
    u: ArrayLike,
    theta: Optional[ArrayLike] = None,
) -> tuple[F64, F64]:
    """A_t = ∂F/∂x, B_t = ∂F/∂u of the closed-loop step map along x(0..N−1) (N, nx) (or
    (N+1, nx)) and u(0..N−1) (N, nq), by automatic differentiation.
    Returns (A (N, nx, nx), B (N, nx, nq))."""

class Trajectory(TypedDict):
    states: F64
    """x(0..=N): (N+1, nx)"""
    torques: F64
    """τ(0..N−1): (N, nq)"""

def simulate(
    robot: Robot,
    servo: ServoLike,
    reference: Reference,
    u: ArrayLike,
    theta: Optional[ArrayLike] = None,
) -> Trajectory:
    """One closed-loop trial from x0 = reference.x[0] under u (N, nq)."""

def step_map(
    robot: Robot,
    servo: ServoLike,
    reference: Reference,
    t: int,
    x: ArrayLike,
    u: ArrayLike,
    theta: Optional[ArrayLike] = None,
) -> F64:
    """x(t+1) = F(x, u, t; θ): x (nx,), u (nq,) → (nx,), 0 ≤ t < N."""

# Scenarios ----------------------------------------------------------------------------------

class SupervisorAction(TypedDict):
    """What the supervisor did to produce a trial's input (issue 20 item 3)."""
    event: Optional[str]
    """growth, no_improvement, joint_bound, torque_bound, step_failed, or None."""
    reason: Optional[str]
    restored_trial: Optional[int]
    step_scale: float
    events: int
    fell_back: bool
    fallen_back: bool

class SupervisorStateDict(TypedDict):
    """The supervisor's part of a learning state (issue 20 item 3)."""
    best_trial: Optional[int]
    best_norm: Optional[float]
    events: int
    step_scale: float
    fallen_back: bool
    probation: bool
    action: str

class RunRecords(TypedDict):
    name: str
    group: str
    law: Literal["original", "improved"]
    estimator: Optional[str]
    diverged: Optional[str]
    trial: npt.NDArray[np.int64]
    """(K,) trial indices, 0 = the initial input."""
    e_theta: F64
    """(K, nq) ‖e_θ,j‖₂ over the trial (rad), from the true states."""
    e_v: F64
    """(K, nq) ‖e_v,j‖₂ (rad/s)."""
    rms_theta: F64
    """(K, nq) RMS angle error (rad)."""
    max_theta: F64
    """(K, nq) largest |e_θ| (rad)."""
    e_theta_sum: F64
    """(K,) Σ_j ‖e_θ,j‖₂."""
    du_norm: F64
    """(K,) ‖u_k − u_{k−1}‖₂."""
    peak_torque: F64
    """(K,) largest |τ| applied (N·m)."""
    update_time: F64
    """(K,) seconds of the learning step that produced the trial's input."""
    theta_hat: Optional[F64]
    """(K, np) the estimate after each trial (NaN rows without one), or None."""
    # --- checked estimates (issue 20 item 2) ---
    theta_used: Optional[F64]
    """(K, np) the θ the step after each trial used (θ̂ if it passed the check, else the θ
    before), or None."""
    theta_rejected: Optional[F64]
    """(K,) 1 where the trial's θ̂ failed the check, else 0; None without an estimator."""
    max_violation: Optional[F64]
    """(K,) worst excess over the actuator or rate limit (N·m), or None."""
    step_solver: Optional[list[Optional[str]]]
    supervisor: Optional[list[Optional[SupervisorAction]]]
    """(K) what the supervisor did to produce each trial's input, or None if it never acted."""
    # --- soft limits (issue 20 item 4) ---
    slack: Optional[F64]
    """(K,) largest slack of the softened step that produced the trial's input (NaN where the
    step was solved hard), or None when no step of the run was softened."""
    slack_total: Optional[F64]
    """(K,) its total slack (NaN where solved hard), or None."""
    slack_kind: Optional[list[Optional[str]]]
    """(K,) the kind of the worst soft row ("applied_torque", "joint_angle",
    "joint_velocity"), or None."""
    # --- end soft limits ---
    tool_pos_rms_mm: Optional[F64]
    """(K,) RMS position error of the `[task]` frame (mm), or None without `[task]`."""
    tool_pos_max_mm: Optional[F64]
    """(K,) its largest position error (mm), or None."""
    tool_rot_max_deg: Optional[F64]
    """(K,) its largest orientation error (deg), or None."""
    last_input: F64
    """(N, nq) the last trial's feed-forward."""
    last_torques: F64
    """(N, nq) its applied torques."""
    last_command: F64
    """(N, nq) the servo's command before saturation."""
    last_states: F64
    """(N, nx) its states x(1..N)."""

class ScenarioResult(TypedDict):
    scenario: str
    joint_names: list[str]
    parameter_names: list[str]
    true_parameters: F64
    """(np,)"""
    reference: F64
    """q_d(0..=N): (N+1, nq)"""
    dt: float
    torque_limit: Optional[F64]
    """(nq,) or None"""
    trials_csv: str
    """The trials.csv `qilc run` writes."""
    runs: dict[str, RunRecords]

class TrialData(TypedDict):
    measured: F64
    """y(1..N): (N, nx)"""
    torques: F64
    """τ(0..N−1): (N, nq)"""
    truth: F64
    """x(1..N): (N, nx)"""

class Plant:
    """A scenario's simulated robot (Scenario.simulated_plant())."""

    def run_trial(self, u: ArrayLike) -> TrialData:
        """One trial under u (N, nq)."""
    @property
    def nq(self) -> int: ...
    @property
    def samples(self) -> int: ...

class PlantSpec(TypedDict):
    """What a scenario's simulated plant is made of (``Scenario.plant_spec()``)."""

    robot: Literal["urdf", "paper_arm"]
    urdf: Optional[str]
    """The URDF text (None for the paper arm, and so are the fields down to ``gravity``)."""
    urdf_file: Optional[str]
    """Its path, or ``"robot:NAME"`` for a shipped robot."""
    root: Optional[str]
    tip: Optional[str]
    joint_names: Optional[list[str]]
    parameters: Optional[Literal["payload", "link_masses"]]
    payload: Optional[Payload]
    """The true payload (``inertia`` (3, 3), zero for a point mass)."""
    masses: Optional[F64]
    """(nq,) the true link masses, or None for the URDF's."""
    armature: Optional[F64]
    """(nq,) or None."""
    gravity: Optional[F64]
    """(3,) in the root frame."""
    kp: F64
    kd: F64
    torque_limit: Optional[F64]
    """(nq,) the plant's saturation: ``servo.torque_limit``, else the URDF's effort limits
    (inf where none), else None."""
    noise_sigma: Optional[F64]
    """(nx,) or None."""
    seed: int

class Scenario:
    """A whole experiment (the TOML files of `qilc run`)."""

    @staticmethod
    def preset(name: str) -> Scenario: ...
    @staticmethod
    def preset_names() -> list[str]: ...
    @staticmethod
    def from_toml(text: str, base_dir: Optional[StrPath] = None) -> Scenario: ...
    @staticmethod
    def from_file(path: StrPath) -> Scenario: ...
    def to_toml(self) -> str: ...
    @property
    def name(self) -> str: ...
    @property
    def description(self) -> str: ...
    @property
    def run_names(self) -> list[str]: ...
    @property
    def dt(self) -> float: ...
    @property
    def samples(self) -> int: ...
    @property
    def trials(self) -> int: ...
    @property
    def nq(self) -> int: ...
    def servo(self) -> Servo:
        """The learner's servo (kp, kd; no saturation)."""
    def reference(self) -> Reference: ...
    def run(self) -> ScenarioResult:
        """Run every run (GIL released). Raises InputError, SolverError, DivergenceError,
        ResourceError (a run that would not fit in memory, refused before it starts)."""
    def simulated_plant(self) -> Plant: ...
    def plant_spec(self) -> PlantSpec:
        """The robot (URDF text, root, tip, true payload or masses, armature, gravity), the
        servo with the plant's saturation and the noise: what another simulator of the same
        plant needs (``qilc.mujoco.MujocoPlant``). Raises InputError if the robot cannot be
        resolved."""

class LearningState(TypedDict):
    scenario: str
    fingerprint: str
    run: str
    trial: int
    samples: int
    schedule: F64
    theta: F64
    estimator: F64
    supervisor: Optional[SupervisorStateDict]
    # checked estimates (issue 20 item 2): the last θ̂ (empty before the first step or without
    # an estimator) and whether the check rejected it (then ``theta`` is the θ before).
    theta_hat: F64
    theta_rejected: bool
    estimate_check: F64
    """[E(θ̂), E(θ_used), b] of the last step's check: the replay errors (rad RMS) and how far
    the bounds moved θ̂ (in its σ); empty without one."""

class Stepper:
    """The learning step between trials on a real robot (`qilc step`), with the learning
    state in ``state_path`` (written atomically). For a run with ``signal = "reference"``
    the inputs and outputs are the absolute position reference [qr, q̇r] (N, 2·nq) instead
    of the torque u (N, nq): see ``signal`` and ``input_columns``."""

    def __init__(self, scenario: Scenario, run: Optional[str], state_path: StrPath) -> None: ...
    def first_input(self) -> F64:
        """Write a fresh state (refuses if the file exists); trial 0's u (N, nq), or for a
        run that learns the reference its reference [q_d, q̇_d] (N, 2·nq)."""
    def step(
        self,
        u: ArrayLike,
        y: ArrayLike,
        input_applied: bool = False,
        accept_implausible: bool = False,
    ) -> F64:
        """Learn from u (N, nq) and y = [q, q̇](1..N) (N, nx); write the state; the next
        u (N, nq). For a run that learns the reference, u and the result are the position
        reference [qr, q̇r] (N, 2·nq): the step learns from u₀ + Kp (qr − q_d) + Kd (q̇r − q̇_d)
        and returns [q_d + v, q̇_d + v̇] for the next offset v. u must be the input the last
        step returned (InputError kind "InputMismatch" otherwise) unless input_applied=True;
        a state locked by another running step raises InputError kind "StateLocked";
        measurements no robot produces (outside the URDF limits by 10 % of the range, jumps
        past 10× the velocity limit) raise InputError kind "ImplausibleMeasurement" unless
        accept_implausible=True."""
    @property
    def state(self) -> Optional[LearningState]: ...
    @property
    def trial(self) -> int: ...
    @property
    def state_path(self) -> str: ...
    @property
    def nq(self) -> int: ...
    @property
    def samples(self) -> int: ...
    @property
    def signal(self) -> Literal["torque", "reference"]:
        """What the step exchanges: the torque u or the absolute position reference."""
    @property
    def input_columns(self) -> list[str]:
        """The input's columns: ["u1", …] or ["qr1", …, "qrn", "qdr1", …, "qdrn"]."""

# Logs ----------------------------------------------------------------------------------------

def read_log(path: Union[str, PathLike], scenario: Scenario, topic: Optional[str] = None) -> F64:
    """A trial's log (a timestamped table read with the scenario's [measurement], or a ROS 2
    bag's JointState messages on `topic`) resampled onto the grid: y(1..N), (N, nx)."""
