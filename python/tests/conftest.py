"""Shared helpers: where the repository and the shared test data are, and the `qilc` command
line built from the root crate (the oracle the bindings are compared against)."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

PYTHON_DIR = Path(__file__).resolve().parents[1]
REPO = PYTHON_DIR.parent


def shared_data() -> Path | None:
    """`../shared/data` next to the repository (the team's reference data,
    docs/design.md#serial-chains-from-urdf), or None: a user's clone has no `../shared`, and the
    suite must pass on the repository alone (the comparisons with it are then skipped)."""
    env = os.environ.get("QILC_SHARED_DATA")
    candidates = [Path(env)] if env else []
    candidates += [REPO.parent / "shared" / "data", REPO / ".." / "shared" / "data"]
    # A git worktree lives elsewhere; its main checkout's parent holds shared/ too.
    try:
        common = subprocess.run(
            ["git", "rev-parse", "--path-format=absolute", "--git-common-dir"],
            cwd=REPO,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        candidates.append(Path(common).parent.parent / "shared" / "data")
    except (OSError, subprocess.CalledProcessError):
        pass
    for c in candidates:
        if (c / "robots" / "panda.urdf").exists():
            return c.resolve()
    return None


def _cli_command() -> list[str]:
    binary = os.environ.get("QILC_BIN")
    if binary:
        return [binary]
    cargo = shutil.which("cargo")
    if cargo is None:
        pytest.fail("the CLI comparisons need `cargo` (or QILC_BIN pointing at a qilc binary)")
    # Builds the root crate's binary if needed (python/ci.sh sets QILC_BIN instead: after
    # `cargo test --release` this still rebuilds, the test build's features differ).
    return [cargo, "run", "--release", "--quiet", "--manifest-path", str(REPO / "Cargo.toml"), "--"]


def qilc_cli(*args: str, cwd: Path | None = None, env: dict | None = None) -> str:
    """Run the `qilc` binary of the root crate; its standard output."""
    out = subprocess.run(
        _cli_command() + list(args),
        cwd=cwd,
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
    )
    if out.returncode != 0:
        raise AssertionError(f"qilc {' '.join(args)} failed:\n{out.stderr}")
    return out.stdout


@pytest.fixture(scope="session")
def shared() -> Path:
    """The shared reference data; the test is skipped (with its reason printed by pytest -rs)
    where `../shared` is not beside the repository."""
    found = shared_data()
    if found is None:
        print("skipped: no ../shared/data beside the repository")
        pytest.skip("no ../shared/data beside the repository (a comparison with the team's shared copies)")
    return found


@pytest.fixture(scope="session")
def panda_urdf() -> Path:
    """The shipped Panda (robots/panda.urdf)."""
    return REPO / "robots" / "panda.urdf"
