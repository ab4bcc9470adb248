"""Many logs at once, past one machine: `sensorless.Estimator.run` over a folder of joint logs
with `dask.bag`, one task per log, on whatever Dask scheduler the caller has (a laptop's local
cluster, or a real one). Each result is what `sensorless estimate` writes for that log.

    python python/examples/dask_logs.py robots/ur5.urdf logs/ out/

runs a local distributed cluster and writes out/<stem>.csv for every logs/*.csv.
"""

import csv
import pathlib
import sys

import dask.bag as db
import numpy as np

import sensorless


def read_log(path, joints):
    """t, q, dq (None without dq columns), tau of a joint log (our CSV layout)."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], np.array(rows[1:], dtype=float)
    col = {name.strip(): i for i, name in enumerate(header)}
    pick = lambda prefix: body[:, [col[f"{prefix}.{j}"] for j in joints]]
    dq = pick("dq") if f"dq.{joints[0]}" in col else None
    return body[:, col["t"]], pick("q"), dq, pick("tau")


def estimate_one(urdf, path, settings):
    """One log through the estimator: (stem, {column: array})."""
    model = sensorless.Model.from_urdf(str(urdf))
    out = sensorless.Estimator(model, **settings).run(*read_log(path, model.joint_names))
    return pathlib.Path(path).stem, out


def estimate_folder(urdf, folder, **settings):
    """Every `*.csv` of `folder`, in parallel on the current Dask scheduler: {stem: columns}."""
    paths = sorted(str(p) for p in pathlib.Path(folder).glob("*.csv"))
    bag = db.from_sequence(paths, npartitions=max(1, len(paths)))
    return dict(bag.map(lambda p: estimate_one(urdf, p, settings)).compute())


def write_csv(path, columns):
    """The columns as `estimate` writes them (shortest round-trip decimals)."""
    names = list(columns)
    with open(path, "w") as f:
        f.write(",".join(names) + "\n")
        for row in zip(*(columns[n] for n in names)):
            f.write(",".join(repr(float(v)) for v in row) + "\n")


if __name__ == "__main__":
    from distributed import Client, LocalCluster

    urdf, folder, out = sys.argv[1:4]
    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None) as cluster, \
            Client(cluster):
        results = estimate_folder(urdf, folder)
    pathlib.Path(out).mkdir(parents=True, exist_ok=True)
    for stem, columns in results.items():
        write_csv(pathlib.Path(out) / f"{stem}.csv", columns)
