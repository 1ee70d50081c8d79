"""qilc — estimation-based quadratic iterative learning control for robot manipulators.

Robots (`Robot.from_urdf`, `Robot.builtin`, `Robot.paper_arm`) with their dynamics, whole
experiments (`Scenario`), the learning step between trials on a real robot (`Stepper`), and the
linearization of the closed-loop step map (`linearize`, `simulate`, `step_map`). Arrays are
numpy float64; shapes are in each docstring, with `nq` joints, `nx = 2·nq` states `[q; q̇]`,
`np` parameters θ and `N` samples per trial.

Everything here is the compiled extension `qilc._qilc`, re-exported unchanged (classes and
exceptions keep `__module__ == "qilc"`). Pure-Python modules ship next to it:
`qilc.mujoco` (MuJoCo as an independent plant; needs the `mujoco` package), imported on
first use (`import qilc.mujoco`, or the attribute `qilc.mujoco`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from . import _qilc
from ._qilc import (
    DivergenceError,
    InputError,
    Plant,
    QilcError,
    Reference,
    ResourceError,
    Robot,
    Scenario,
    Servo,
    SolverError,
    Stepper,
    __version__,
    _bench_step,
    _panic_for_tests,
    linearize,
    read_log,
    simulate,
    step_map,
)

if TYPE_CHECKING:  # the stubs' typed dicts (no runtime objects)
    from ._qilc import (
        LearningState,
        Limits,
        Payload,
        PlantSpec,
        RunRecords,
        ScenarioResult,
        ServoDict,
        TrialData,
        Trajectory,
    )

__all__ = [
    "DivergenceError",
    "InputError",
    "Plant",
    "QilcError",
    "Reference",
    "ResourceError",
    "Robot",
    "Scenario",
    "Servo",
    "SolverError",
    "Stepper",
    "__version__",
    "linearize",
    "read_log",
    "simulate",
    "step_map",
]

# Anything the native module gains is re-exported too, without a second list to keep.
for _name in dir(_qilc):
    if not _name.startswith("__") and _name not in globals():
        globals()[_name] = getattr(_qilc, _name)
        if not _name.startswith("_"):
            __all__.append(_name)
del _name


def __getattr__(name: str):
    """`qilc.mujoco` without an explicit `import qilc.mujoco` (it needs the `mujoco`
    package, so it is not imported with `qilc`)."""
    if name == "mujoco":
        import importlib

        return importlib.import_module(".mujoco", __name__)
    raise AttributeError(f"module 'qilc' has no attribute {name!r}")
