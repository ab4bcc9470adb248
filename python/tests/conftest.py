"""Shared fixtures of the Python package's tests: the repository, the CLI binary, logs.

The CLI is the reference the Python API must agree with. Its binary is `$SENSORLESS_BIN` when set
(`.ci/run` builds it with `cargo build --release`), else `target/release/sensorless`, built here
when missing.
"""

import csv
import os
import pathlib
import subprocess

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
ROBOTS = sorted((ROOT / "robots").glob("*.urdf"))
# ../shared beside the repository (CI's layout); a worktree two levels down also finds it.
SHARED = next(
    (d for d in (ROOT.parent / "shared", ROOT.parent.parent / "shared") if d.exists()),
    ROOT.parent / "shared",
)
PANDA_REAL = SHARED / "realdata" / "panda_gaz2019"
REFERENCE_URDFS = sorted((SHARED / "reference" / "urdf").glob("*.urdf"))


def _binary():
    env = os.environ.get("SENSORLESS_BIN")
    if env:
        return pathlib.Path(env)
    path = ROOT / "target" / "release" / "sensorless"
    if not path.exists():
        subprocess.run(
            ["cargo", "build", "--release", "--bin", "sensorless"], cwd=ROOT, check=True
        )
    return path


@pytest.fixture(scope="session")
def cli():
    """Runs the CLI; returns the CompletedProcess (text mode)."""
    binary = _binary()

    def run(*args, check=True):
        p = subprocess.run(
            [str(binary), *map(str, args)], capture_output=True, text=True, cwd=ROOT
        )
        if check and p.returncode != 0:
            raise AssertionError(f"sensorless {' '.join(map(str, args))}: {p.stderr}")
        return p

    run.binary = binary
    return run


def read_csv(path):
    """A CSV as {column: float array}."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], np.array(rows[1:], dtype=float)
    return {name: body[:, i] for i, name in enumerate(header)}


def log_arrays(columns, joints):
    """t, q, dq (None without dq columns), tau of a joint log read by read_csv."""
    t = columns["t"]
    q = np.column_stack([columns[f"q.{j}"] for j in joints])
    dq = (
        np.column_stack([columns[f"dq.{j}"] for j in joints])
        if f"dq.{joints[0]}" in columns
        else None
    )
    tau = np.column_stack([columns[f"tau.{j}"] for j in joints])
    return t, q, dq, tau


def synthetic_log(model, rows, dt=1e-3, seed=0):
    """A smooth multi-sine motion of `model` and the torques that drive it (no contact)."""
    rng = np.random.default_rng(seed)
    n = model.nq
    t = np.arange(rows) * dt
    amp = rng.uniform(0.2, 0.6, n)
    freq = rng.uniform(0.2, 0.8, n) * 2 * np.pi
    phase = rng.uniform(0, 2 * np.pi, n)
    q = amp * np.sin(np.outer(t, freq) + phase)
    dq = amp * freq * np.cos(np.outer(t, freq) + phase)
    ddq = -amp * freq**2 * np.sin(np.outer(t, freq) + phase)
    tau = np.array([model.rnea(q[k], dq[k], ddq[k]) for k in range(rows)])
    return t, q, dq, tau


def write_log(path, joints, t, q, dq, tau):
    """Writes a joint log in the CLI's format (full round-trip precision)."""
    header = ["t"] + [f"q.{j}" for j in joints]
    if dq is not None:
        header += [f"dq.{j}" for j in joints]
    header += [f"tau.{j}" for j in joints]
    parts = [t[:, None], q] + ([dq] if dq is not None else []) + [tau]
    data = np.hstack(parts)
    with open(path, "w") as f:
        f.write(",".join(header) + "\n")
        for row in data:
            f.write(",".join(repr(float(v)) for v in row) + "\n")
