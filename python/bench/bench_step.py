"""One learning iteration: qilc from Python, the same from Rust, and numpy/scipy.

For each setting, one trial is run on the scenario's simulated plant, then the learning step
that turns the trial's feed-forward u and measurements y into the next u is timed:

* **qilc from Python** — `Stepper.step(u, y)`: numpy in, read and check the state file,
  linearize along the measured trajectory (AD), the Riccati step, write the state atomically,
  numpy out.
* **qilc from Rust** — exactly the same work in a loop inside Rust (`qilc._bench_step`): the
  difference is the binding's overhead (argument conversion, releasing and re-taking the GIL,
  the result array). The Rust loop also times the state file's share (read, parse, render,
  atomic write); the rest is the learning computation proper.

The state file lives on a tmpfs (`/dev/shm`) for these rows, so the disk's fsync latency (which
on an ordinary disk dominates a small step; measured and printed separately) does not drown the
comparison.
* **numpy dense** — the paper's normal equations a numpy user writes: lifted G, H by column
  propagation (vectorised over all input samples), `(GᵀQG + HᵀWH + R) Δu = GᵀQ e_θ + HᵀW e_v`
  by `scipy.linalg.cho_factor/cho_solve` (LAPACK). Skipped where G alone would not fit in
  memory.
* **scipy sparse** — the same quadratic problem in the sparse non-condensed form (variables
  `[Δu; δx]`, the linearized dynamics as equality rows), the KKT system solved by
  `scipy.sparse.linalg.spsolve` (SuperLU): what a user reaching for scipy's sparse tools writes.

The numpy/scipy rows are handed the Jacobians A_t, B_t from `qilc.linearize` (its time is
listed on its own): a pure numpy/scipy user would also have to linearize a dynamics model they
wrote in Python, which is not counted here. Every Δu is checked against qilc's.

Run: `python bench/bench_step.py [--quick]` (from python/, with qilc, numpy and scipy installed).
"""

from __future__ import annotations

import argparse
import os

# One BLAS thread unless told otherwise: on this shared 2-core machine OpenBLAS's threads
# spin against the other jobs and made the dense solve ~40× slower (0.9 s instead of 0.02 s
# at N = 200), which would flatter qilc. Set OPENBLAS_NUM_THREADS to compare otherwise.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import scipy.linalg
import scipy.sparse
import scipy.sparse.linalg

import qilc


def setting(name: str) -> tuple[qilc.Scenario, str, qilc.Robot]:
    """(scenario, run, nominal robot) of a benchmark setting."""
    if name == "2-link, N = 200":
        return qilc.Scenario.preset("convergence"), "improved", qilc.Robot.paper_arm([0.1, 1.0])
    if name == "2-link, N = 1000":
        text = qilc.Scenario.preset("convergence").to_toml()
        text = text.replace("dt = 0.01", "dt = 0.002").replace("samples = 200", "samples = 1000")
        return qilc.Scenario.from_toml(text), "improved", qilc.Robot.paper_arm([0.1, 1.0])
    if name == "Panda, N = 4000":
        robot = qilc.Robot.builtin("panda", "payload", payload={"mass": 0.3, "com": [0.0, 0.0, 0.0]})
        return qilc.Scenario.preset("panda-payload"), "raw", robot
    raise ValueError(name)


def weights(scenario: qilc.Scenario, run: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    import tomllib

    spec = next(r for r in tomllib.loads(scenario.to_toml())["run"] if r["name"] == run)
    w = np.array(spec["w"]) if spec["law"] == "improved" else np.zeros(len(spec["w"]))
    return np.array(spec["q"]), w, np.array(spec["r"])


def numpy_dense(a, b, e, q, w, r):
    """Δu from the dense normal equations (the paper's formula, eq. 24–27)."""
    n, nx, nq = b.shape
    m = n * nq
    g = np.zeros((m, m))
    h = np.zeros((m, m))
    # P holds Φ(i, j+1) B_j for every input sample j < i, side by side: (nx, N·nq).
    p = np.zeros((nx, m))
    for i in range(1, n + 1):
        p[:, (i - 1) * nq : i * nq] = b[i - 1]
        g[(i - 1) * nq : i * nq, :] = p[:nq]
        h[(i - 1) * nq : i * nq, :] = p[nq:]
        if i < n:
            p = a[i] @ p
    qd, wd = np.tile(q, n), np.tile(w, n)
    lhs = g.T @ (qd[:, None] * g) + h.T @ (wd[:, None] * h)
    lhs[np.diag_indices(m)] += np.tile(r, n)
    rhs = g.T @ (qd * e[:, :nq].ravel()) + h.T @ (wd * e[:, nq:].ravel())
    du = scipy.linalg.cho_solve(scipy.linalg.cho_factor(lhs), rhs)
    return du.reshape(n, nq)


def scipy_sparse(a, b, e, q, w, r):
    """Δu from the sparse KKT system of min Σ‖e(t) − δx(t)‖²_Q̄ + ‖Δu(t)‖²_R subject to
    δx(t+1) = A_t δx(t) + B_t Δu(t), δx(0) = 0 (variables [Δu(0..N−1); δx(1..N)])."""
    n, nx, nq = b.shape
    nu, ns = n * nq, n * nx
    qbar = np.tile(np.concatenate([q, w]), n)
    hess = scipy.sparse.diags(np.concatenate([np.tile(r, n), qbar]))
    grad = np.concatenate([np.zeros(nu), -qbar * e.ravel()])
    # Equality rows: δx(t+1) − A_t δx(t) − B_t Δu(t) = 0, t = 0..N−1.
    eye = scipy.sparse.eye(ns, format="csr")
    # −A_t at (row block t, column block t − 1), t = 1..N−1: a block subdiagonal.
    lower = scipy.sparse.csr_matrix((ns, ns))
    if n > 1:
        a_blocks = scipy.sparse.block_diag([a[t] for t in range(1, n)], format="csr")
        lower = scipy.sparse.bmat(
            [[scipy.sparse.csr_matrix((nx, ns - nx)), scipy.sparse.csr_matrix((nx, nx))],
             [a_blocks, scipy.sparse.csr_matrix((ns - nx, nx))]],
            format="csr",
        )
    eq = scipy.sparse.hstack([-scipy.sparse.block_diag(list(b), format="csr"), eye - lower], format="csr")
    kkt = scipy.sparse.bmat([[hess, eq.T], [eq, None]], format="csc")
    rhs = np.concatenate([-grad, np.zeros(ns)])
    z = scipy.sparse.linalg.spsolve(kkt, rhs)
    return z[:nu].reshape(n, nq)


def timed(f, reps: int, before=None) -> list[float]:
    out = []
    for _ in range(reps):
        if before is not None:
            before()
        start = time.perf_counter()
        f()
        out.append(time.perf_counter() - start)
    return out


def fmt(ts: list[float]) -> str:
    return f"{statistics.median(ts) * 1e3:10.2f} ms (min {min(ts) * 1e3:.2f})"


def state_dir() -> str | None:
    """A tmpfs for the state file when there is one."""
    return "/dev/shm" if os.path.isdir("/dev/shm") and os.access("/dev/shm", os.W_OK) else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="the 2-link settings only, fewer repetitions")
    args = parser.parse_args()
    names = ["2-link, N = 200", "2-link, N = 1000"] + ([] if args.quick else ["Panda, N = 4000"])
    rows = []
    for name in names:
        scenario, run, nominal = setting(name)
        n, nq = scenario.samples, scenario.nq
        reps = 5 if "Panda" in name else (10 if args.quick else 30)
        with tempfile.TemporaryDirectory(dir=state_dir()) as d, tempfile.TemporaryDirectory() as disk:
            path = Path(d) / "state.toml"
            stepper = qilc.Stepper(scenario, run, path)
            u = stepper.first_input()
            y = scenario.simulated_plant().run_trial(u)["measured"]
            original = path.read_bytes()
            restore = lambda: path.write_bytes(original)  # noqa: E731
            u_next = stepper.step(u, y)
            restore()
            # Interleave Python and Rust rounds so both see the same machine load.
            t_py, t_rs, t_io = [], [], []
            for _ in range(reps):
                t_py += timed(lambda: stepper.step(u, y), 1, restore)
                for total, io in qilc._bench_step(stepper, u, y, 1):
                    t_rs.append(total)
                    t_io.append(io)
            on_disk = qilc.Stepper(scenario, run, Path(disk) / "state.toml")
            on_disk.first_input()
            t_disk = [io for _, io in qilc._bench_step(on_disk, u, y, max(3, reps // 3))]
        reference, servo = scenario.reference(), scenario.servo()
        xbar = np.vstack([reference.x[:1], y[:-1]])
        t_lin = timed(lambda: qilc.linearize(nominal, servo, reference, xbar, u), reps)
        a, b = qilc.linearize(nominal, servo, reference, xbar, u)
        e = reference.x[1:] - y
        q, w, r = weights(scenario, run)
        du_qilc = u_next - u
        scale = np.abs(du_qilc).max()
        dense_bytes = 8 * (n * nq) ** 2
        if dense_bytes <= 1 << 30:
            t_dense = timed(lambda: numpy_dense(a, b, e, q, w, r), max(3, reps // 5))
            err_dense = np.abs(numpy_dense(a, b, e, q, w, r) - du_qilc).max() / scale
        else:
            t_dense, err_dense = None, None
        t_sparse = timed(lambda: scipy_sparse(a, b, e, q, w, r), max(3, reps // 5))
        err_sparse = np.abs(scipy_sparse(a, b, e, q, w, r) - du_qilc).max() / scale
        rows.append((name, t_py, t_rs, t_io, t_disk, t_lin, t_dense, err_dense, t_sparse, err_sparse, dense_bytes))

    print(
        "one learning iteration (improved Q-ILC, Riccati, no estimator); median (min) of the "
        f"repetitions; {os.cpu_count()} CPUs; BLAS threads {os.environ['OPENBLAS_NUM_THREADS']}"
    )
    for name, t_py, t_rs, t_io, t_disk, t_lin, t_dense, err_dense, t_sparse, err_sparse, dense_bytes in rows:
        py, rs = statistics.median(t_py), statistics.median(t_rs)
        learn = [a - b for a, b in zip(t_rs, t_io)]
        print(f"\n{name}")
        print(f"  qilc from Python (Stepper.step)   {fmt(t_py)}")
        print(f"  qilc from Rust (same work)        {fmt(t_rs)}   binding overhead {(py - rs) * 1e3:+.3f} ms median, {(min(t_py) - min(t_rs)) * 1e3:+.3f} ms min")
        print(f"    of which the state file (tmpfs) {fmt(t_io)}; on this disk (fsync) {fmt(t_disk)}")
        print(f"    the learning computation        {fmt(learn)}")
        print(f"  qilc.linearize alone              {fmt(t_lin)}")
        if t_dense is None:
            print(f"  numpy dense normal equations      n/a: G alone would take {dense_bytes / 2**30:.1f} GiB")
        else:
            print(f"  numpy dense normal equations      {fmt(t_dense)}   {statistics.median(t_dense) / py:7.1f}× the Python step, |Δu − qilc| ≤ {err_dense:.1e} rel")
        print(f"  scipy sparse KKT (SuperLU)        {fmt(t_sparse)}   {statistics.median(t_sparse) / py:7.1f}× the Python step, |Δu − qilc| ≤ {err_sparse:.1e} rel")


if __name__ == "__main__":
    main()
