"""The package layout: `qilc` (pure Python) re-exports the compiled `qilc._qilc` whole, with its
stubs and `py.typed` installed next to it."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

import qilc


def test_everything_native_is_reexported():
    native = qilc._qilc
    public = [n for n in dir(native) if not n.startswith("__")]
    assert {"Robot", "Scenario", "Stepper", "QilcError", "_panic_for_tests"} <= set(public)
    for name in public:
        assert getattr(qilc, name) is getattr(native, name), name
    assert qilc.__version__ == native.__version__
    namespace: dict = {}
    exec("from qilc import *", namespace)
    assert {n for n in public if not n.startswith("_")} <= set(namespace)


def test_classes_and_exceptions_keep_the_module_name():
    for cls in (qilc.Robot, qilc.Scenario, qilc.Stepper, qilc.Plant, qilc.QilcError, qilc.InputError):
        assert cls.__module__ == "qilc", cls
    assert issubclass(qilc.InputError, qilc.QilcError) and issubclass(qilc.QilcError, Exception)
    with pytest.raises(qilc.InputError):
        qilc.Scenario.preset("no-such-preset")


def test_stubs_ship_with_the_package():
    package = Path(qilc.__file__).parent
    assert (package / "py.typed").is_file() and (package / "_qilc.pyi").is_file()
    stub = (package / "_qilc.pyi").read_text()
    for name in ("class Robot", "class Scenario", "def plant_spec", "class PlantSpec"):
        assert name in stub, name
    assert (package / "mujoco.py").is_file()


def test_mujoco_module_is_imported_on_first_use():
    if importlib.util.find_spec("mujoco") is None:
        with pytest.raises(ImportError):
            qilc.mujoco  # noqa: B018
    else:
        import qilc.mujoco as qm

        assert qilc.mujoco is qm and qm.MujocoPlant is not None
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        qilc.nothing  # noqa: B018
