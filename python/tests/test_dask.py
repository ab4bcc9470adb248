"""The Dask example (python/examples/dask_logs.py): a folder of logs through `dask.bag` on a
local distributed cluster gives, log for log, the CLI's output."""

import sys

import numpy as np
import pytest

import sensorless
from conftest import ROOT, read_csv, synthetic_log, write_log

distributed = pytest.importorskip("distributed")
sys.path.insert(0, str(ROOT / "python" / "examples"))
import dask_logs  # noqa: E402


def test_dask_bag_over_a_folder_matches_the_cli(cli, tmp_path):
    urdf = ROOT / "robots" / "ur5.urdf"
    model = sensorless.Model.from_urdf(str(urdf))
    logs = tmp_path / "logs"
    logs.mkdir()
    for seed in range(4):
        t, q, dq, tau = synthetic_log(model, 1500, seed=seed)
        tau[t >= 1.0, 2] += 3.0 * (seed + 1)
        write_log(logs / f"run{seed}.csv", model.joint_names, t, q, dq, tau)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster, distributed.Client(cluster):
        results = dask_logs.estimate_folder(urdf, logs, adapt=["masses"], cutoff_hz=20)
    assert sorted(results) == [f"run{s}" for s in range(4)]
    for stem, columns in results.items():
        out = tmp_path / f"{stem}.out.csv"
        cli("estimate", "--urdf", urdf, "--log", logs / f"{stem}.csv", "--out", out,
            "--adapt", "masses", "--cutoff-hz", "20")
        ref = read_csv(out)
        assert list(ref) == list(columns)
        for name in ref:
            np.testing.assert_allclose(columns[name], ref[name], rtol=1e-12, atol=1e-12)
        # what the example writes reads back to the same numbers
        mine = tmp_path / f"{stem}.dask.csv"
        dask_logs.write_csv(mine, columns)
        for name, values in read_csv(mine).items():
            np.testing.assert_array_equal(values, columns[name])
