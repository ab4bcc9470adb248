#!/usr/bin/env python3
"""ROS 2 bags for the tests, written without ROS by PyPI's `rosbags` (both storage formats).

    python3 scripts/make_test_bags.py [--out tests/fixtures/bags]

regenerates the committed fixtures (tests/fixtures/bags/README.md lists them); the functions
below also convert any joint log (CSV) into a bag (`csv_to_bag`), which python/tests/test_bags.py
does with the real Panda log at test time. Needs `pip install rosbags numpy`.

A bag message carries the CSV row's t as its header stamp in integer ns, taken from the CSV's
decimal text exactly (Decimal), so `t = stamp / 1e9` in the reader gives back the CSV's double
whenever the CSV's t has at most 9 decimals.
"""

import argparse
import csv
import pathlib
import shutil
from decimal import Decimal

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)
JOINT_STATE = "sensor_msgs/msg/JointState"
STRING = "std_msgs/msg/String"
_T = TYPESTORE.types
STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
UR5_JOINTS = [
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
]


def read_joint_log(path):
    """A joint log (CSV) as (joints, t_ns, q, dq or None, tau); t_ns exact from the decimal text."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header = [h.strip() for h in rows[0]]
    body = [r for r in rows[1:] if r]
    col = {name: i for i, name in enumerate(header)}
    joints = [h[2:] for h in header if h.startswith("q.")]
    t_ns = [int(Decimal(r[col["t"]].strip()) * 10**9) for r in body]
    data = np.array([[float(v) for v in r] for r in body])

    def block(prefix):
        if f"{prefix}.{joints[0]}" not in col:
            return None
        return data[:, [col[f"{prefix}.{j}"] for j in joints]]

    return joints, t_ns, block("q"), block("dq"), block("tau")


def joint_state(stamp_ns, names, position, velocity, effort):
    """A sensor_msgs/msg/JointState."""
    sec, nanosec = divmod(int(stamp_ns), 10**9)
    return _T[JOINT_STATE](
        header=_T["std_msgs/msg/Header"](
            stamp=_T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=""
        ),
        name=list(names),
        position=np.asarray(position, dtype=np.float64),
        velocity=np.asarray(velocity, dtype=np.float64),
        effort=np.asarray(effort, dtype=np.float64),
    )


def write_bag(bag_dir, storage, topics):
    """Writes the bag folder `bag_dir` (replaced if it exists).

    topics: {topic: (msgtype, [(receive_ns, message), ...])}.
    """
    bag_dir = pathlib.Path(bag_dir)
    if bag_dir.exists():
        shutil.rmtree(bag_dir)
    with Writer(bag_dir, version=8, storage_plugin=STORAGES[storage]) as w:
        conns = {
            topic: w.add_connection(topic, msgtype, typestore=TYPESTORE)
            for topic, (msgtype, _) in topics.items()
        }
        stream = [
            (ns, k, topic, msg)
            for topic, (_, msgs) in topics.items()
            for k, (ns, msg) in enumerate(msgs)
        ]
        for ns, _, topic, msg in sorted(stream, key=lambda x: (x[0], x[1])):
            msgtype = topics[topic][0]
            w.write(conns[topic], ns, TYPESTORE.serialize_cdr(msg, msgtype))
    return bag_dir


def csv_to_bag(
    csv_path,
    bag_dir,
    storage,
    topic="/joint_states",
    stamped=True,
    latency_ns=None,
    order=None,
    extra=(),
):
    """A joint log as a bag of JointState messages, one per row.

    stamped: header stamp = the row's t (else 0, and the receive time is t); latency_ns(k): the
    receive time's delay after the stamp; order(k, joints): the joint order of message k;
    extra: (name, value) of joints the model does not have, appended to every message.
    """
    joints, t_ns, q, dq, tau = read_joint_log(csv_path)
    msgs = []
    for k, ns in enumerate(t_ns):
        names = order(k, joints) if order else list(joints)
        idx = [joints.index(n) for n in names]
        velocity = dq[k, idx].tolist() + [0.0] * len(extra) if dq is not None else []
        m = joint_state(
            ns if stamped else 0,
            names + [e[0] for e in extra],
            q[k, idx].tolist() + [e[1] for e in extra],
            velocity,
            tau[k, idx].tolist() + [0.0] * len(extra),
        )
        receive = ns + (latency_ns(k) if latency_ns and stamped else 0)
        msgs.append((receive, m))
    return write_bag(bag_dir, storage, {topic: (JOINT_STATE, msgs)})


def ur5_log(path, rows=250, dt_ns=1_000_000, seed=7):
    """A smooth 6-joint motion (q, dq exact derivatives; tau any smooth signal) as a CSV."""
    rng = np.random.default_rng(seed)
    t_ns = np.arange(rows, dtype=np.int64) * dt_ns + 2 * 10**9
    t = t_ns / 1e9
    amp, freq, phase = (rng.uniform(0.2, 0.6, 6), rng.uniform(0.5, 2.0, 6) * 2 * np.pi,
                        rng.uniform(0, 2 * np.pi, 6))
    q = amp * np.sin(np.outer(t, freq) + phase)
    dq = amp * freq * np.cos(np.outer(t, freq) + phase)
    tau = 5.0 * np.cos(np.outer(t, freq / 2) + phase) + rng.uniform(-10, 10, 6)
    header = ["t"] + [f"{p}.{j}" for p in ("q", "dq", "tau") for j in UR5_JOINTS]
    with open(path, "w") as f:
        f.write(",".join(header) + "\n")
        for k in range(rows):
            # t as the exact ns count in s: the reader's stamp / 1e9 gives this very double
            vals = [int(t_ns[k]) / 1e9, *q[k], *dq[k], *tau[k]]
            f.write(",".join(repr(float(v)) for v in vals) + "\n")
    return path


def error_bag(bag_dir):
    """One bag, one broken topic per error case (five messages each, UR5 joints)."""
    def good(k, **change):
        fields = dict(
            stamp_ns=10**9 + k * 10**6,
            names=UR5_JOINTS,
            position=[0.1 * k] * 6,
            velocity=[0.0] * 6,
            effort=[1.0] * 6,
        )
        receive = fields["stamp_ns"] + 1000  # from the unbroken stamp: the order stays k's
        fields.update(change)
        return (receive, joint_state(**fields))

    def topic(broken_at, **change):
        return (JOINT_STATE, [good(k, **(change if k == broken_at else {})) for k in range(5)])

    topics = {
        # message 3 (1-based) stamped before message 2
        "/unsorted": topic(2, stamp_ns=10**9 + 500_000),
        # message 2 has no effort
        "/no_effort": topic(1, effort=[]),
        # message 3 has no velocity, the others do
        "/partial_velocity": topic(2, velocity=[]),
        # message 2 lacks elbow_joint
        "/missing_joint": topic(
            1,
            names=[j for j in UR5_JOINTS if j != "elbow_joint"],
            position=[0.0] * 5,
            velocity=[0.0] * 5,
            effort=[1.0] * 5,
        ),
        # message 4: a NaN position
        "/nan": topic(3, position=[0.0, float("nan"), 0, 0, 0, 0]),
        # message 2 has a zero header stamp while message 1 is stamped
        "/lost_stamp": topic(1, stamp_ns=0),
        # not a JointState at all
        "/chatter": (STRING, [(10**9 + k, _T[STRING](data=f"hello {k}")) for k in range(3)]),
    }
    return write_bag(bag_dir, "mcap", topics)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    root = pathlib.Path(__file__).resolve().parents[1]
    ap.add_argument("--out", default=root / "tests" / "fixtures" / "bags", type=pathlib.Path)
    out = ap.parse_args().out
    out.mkdir(parents=True, exist_ok=True)
    log = ur5_log(out / "ur5_log.csv")
    rng = np.random.default_rng(11)
    # receive times 0.2-0.9 ms after the stamps, increasing: the stamps must win
    latency = rng.integers(200_000, 300_000, 10**4)

    def shuffled(k, joints):
        # the joint order changes from message to message
        return list(reversed(joints)) if k % 2 else joints[3:] + joints[:3]

    gripper = [("gripper_finger_joint", 0.04)]
    for storage, name in (("mcap", "ur5_mcap"), ("sqlite3", "ur5_db3")):
        csv_to_bag(log, out / name, storage, latency_ns=lambda k: int(latency[k]),
                   order=shuffled, extra=gripper)
    # no header stamps: the receive times are the CSV's t
    csv_to_bag(log, out / "ur5_unstamped_db3", "sqlite3", stamped=False)
    error_bag(out / "errors_mcap")
    for p in sorted(out.rglob("*")):
        if p.is_file():
            print(f"{p.relative_to(root)}: {p.stat().st_size} bytes")


if __name__ == "__main__":
    main()
