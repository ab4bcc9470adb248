"""`Estimator.run` over a 60 000-row 6-DOF log takes at most 1.3x the CLI's time on the same log
(the CLI reads and writes CSV; `run` works on arrays, so it should be faster). Best of 3 each, the
figures printed (`pytest -s`)."""

import time

import sensorless
from conftest import ROOT, synthetic_log, write_log

ROWS = 60_000


def best_of(runs, f):
    best = float("inf")
    for _ in range(runs):
        start = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - start)
    return best


def test_run_is_within_1_3x_of_the_cli(cli, tmp_path):
    urdf = ROOT / "robots" / "ur5.urdf"
    model = sensorless.Model.from_urdf(str(urdf))
    t, q, dq, tau = synthetic_log(model, ROWS)
    log, out = tmp_path / "log.csv", tmp_path / "out.csv"
    write_log(log, model.joint_names, t, q, dq, tau)
    cli_s = best_of(3, lambda: cli("estimate", "--urdf", urdf, "--log", log, "--out", out))
    py_s = best_of(3, lambda: sensorless.Estimator(model).run(t, q, dq, tau))
    print(f"\n{ROWS} rows, 6 DOF: CLI estimate {cli_s:.3f} s, Estimator.run {py_s:.3f} s "
          f"(ratio {py_s / cli_s:.2f})")
    assert py_s <= 1.3 * cli_s
