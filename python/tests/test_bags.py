"""ROS 2 bags of the real Panda log (made here, at test time, by scripts/make_test_bags.py with
`rosbags`: never committed) give `estimate` the CSV's numbers, in both storage formats, and the
MCAP that `estimate --out x.mcap` writes reads back with the Python `mcap` reader, its messages
decoded by `rosbags`."""

import importlib.util

import numpy as np
import pytest

import sensorless
from conftest import PANDA_REAL, ROOT, log_arrays, read_csv

pytestmark = pytest.mark.skipif(
    not (PANDA_REAL / "log.csv").exists(), reason="shared/realdata/panda_gaz2019 is absent"
)

TOL = 1e-12
ARGS = ["--cutoff-hz", "20", "--wrench"]


def _bag_maker():
    spec = importlib.util.spec_from_file_location(
        "make_test_bags", ROOT / "scripts" / "make_test_bags.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def panda(tmp_path_factory, cli):
    """The real log's estimate from the CSV, and its bags."""
    d = tmp_path_factory.mktemp("panda_bags")
    log, urdf = PANDA_REAL / "log.csv", PANDA_REAL / "panda_arm.urdf"
    make = _bag_maker()
    bags = {s: make.csv_to_bag(log, d / f"panda_{s}", s) for s in ("mcap", "sqlite3")}
    ref = d / "from_csv.csv"
    cli("estimate", "--urdf", urdf, "--log", log, "--out", ref, *ARGS)
    return urdf, log, bags, read_csv(ref), d


def assert_close(name, got, ref):
    assert got.shape == ref.shape, name
    err = np.max(np.abs(got - ref), initial=0.0)
    assert err <= TOL * max(1.0, np.max(np.abs(ref), initial=0.0)), f"{name}: {err}"


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_the_real_panda_bag_gives_the_csv_tau_ext(cli, panda, storage):
    urdf, _, bags, ref, d = panda
    out = d / f"from_{storage}.csv"
    cli("estimate", "--urdf", urdf, "--log", bags[storage], "--out", out, *ARGS)
    got = read_csv(out)
    assert list(got) == list(ref)
    names = [n for n in ref if n.startswith("tau_ext.")]
    assert len(names) == 7 and len(ref["t"]) > 19_000
    # tau_ext is not trivially zero: the real arm's model error and friction show in it
    assert max(np.max(np.abs(ref[n])) for n in names) > 0.5
    for name in ref:
        assert_close(name, got[name], ref[name])


def test_the_written_mcap_reads_back(cli, panda):
    from mcap.reader import make_reader
    from rosbags.typesys import Stores, get_typestore

    urdf, log, bags, ref, d = panda
    out = d / "estimate.mcap"
    cli("estimate", "--urdf", urdf, "--log", bags["mcap"], "--out", out, *ARGS)
    typestore = get_typestore(Stores.ROS2_HUMBLE)
    messages = {"/sensorless/wrench": [], "/sensorless/tau_ext": []}
    with open(out, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        for schema, channel, message in reader.iter_messages():
            assert (channel.message_encoding, schema.encoding) == ("cdr", "ros2msg")
            msg = typestore.deserialize_cdr(message.data, schema.name)
            messages[channel.topic].append((message.log_time, msg))
    model = sensorless.Model.from_urdf(str(urdf))
    joints, frame = model.joint_names, model.default_frame
    rows = len(ref["t"])
    wrenches, taus = messages["/sensorless/wrench"], messages["/sensorless/tau_ext"]
    assert len(wrenches) == len(taus) == rows
    _, q, _, _ = log_arrays(read_csv(log), joints)
    force = np.zeros((rows, 3))
    torque = np.zeros((rows, 3))
    for k, (log_time, w) in enumerate(wrenches):
        stamp = w.header.stamp.sec * 10**9 + w.header.stamp.nanosec
        assert stamp == log_time == round(ref["t"][k] * 1e9)
        assert w.header.frame_id == frame
        # the wrench is in the frame's axes: back to the world's, as the CSV writes it
        rot = model.frame_pose(frame, q[k])[:3, :3]
        f, m = w.wrench.force, w.wrench.torque
        force[k] = rot @ [f.x, f.y, f.z]
        torque[k] = rot @ [m.x, m.y, m.z]
    for i, name in enumerate(["fx", "fy", "fz"]):
        assert_close(name, force[:, i], ref[name])
    for i, name in enumerate(["mx", "my", "mz"]):
        assert_close(name, torque[:, i], ref[name])
    effort = np.array([m.effort for _, m in taus])
    assert all(list(m.name) == joints for _, m in taus)
    for j, name in enumerate(joints):
        assert_close(f"tau_ext.{name}", effort[:, j], ref[f"tau_ext.{name}"])
