"""The Python dynamics against Pinocchio (an independent implementation) on every robot of
robots/ and the reference URDFs: RNEA, CRBA, the regressor, frame Jacobians and poses, to 1e-9."""

import xml.etree.ElementTree as ET

import numpy as np
import pytest

import sensorless

pin = pytest.importorskip("pinocchio")

from conftest import PANDA_REAL, REFERENCE_URDFS, ROBOTS

URDFS = ROBOTS + REFERENCE_URDFS + sorted(PANDA_REAL.glob("*.urdf"))
TOL = 1e-9


def mimic_joints(path):
    """The joints of `<mimic>` pairs (leaders and followers): Pinocchio's URDF reader makes each
    an independent joint, ours makes the follower follow, so both models lock them at 0."""
    names = set()
    for joint in ET.parse(path).getroot().iter("joint"):
        mimic = joint.find("mimic")
        if mimic is not None:
            names |= {joint.get("name"), mimic.get("joint")}
    return sorted(names)


def pair(path):
    """Our model without friction (Pinocchio has none) and Pinocchio's of the same URDF."""
    locked = mimic_joints(path)
    ours = sensorless.Model.from_urdf(str(path), friction=False, lock={j: 0.0 for j in locked})
    model = pin.buildModelFromUrdf(str(path))
    if locked:
        ids = [model.getJointId(j) for j in locked]
        model = pin.buildReducedModel(model, ids, pin.neutral(model))
    names = [model.names[i] for i in range(1, model.njoints)]
    assert names == ours.joint_names, "same coordinates in the same order"
    assert model.nv == ours.nq
    return ours, model, model.createData()


def pin_q(model, q):
    """Pinocchio's configuration of our q: a continuous joint is (cos q, sin q) there."""
    out = []
    for i in range(1, model.njoints):
        k = model.joints[i].idx_v
        out += [np.cos(q[k]), np.sin(q[k])] if model.joints[i].nq == 2 else [q[k]]
    return np.array(out)


def states(model, count=5, seed=1):
    rng = np.random.default_rng(seed)
    n = model.nq
    for _ in range(count):
        yield rng.uniform(-1.5, 1.5, n), rng.uniform(-2, 2, n), rng.uniform(-3, 3, n)


def close(a, b):
    err = np.max(np.abs(np.asarray(a) - np.asarray(b)), initial=0.0)
    scale = max(1.0, np.max(np.abs(b), initial=0.0))
    return err <= TOL * scale, err


@pytest.mark.parametrize("path", URDFS, ids=lambda p: p.name)
def test_rnea_crba_regressor_match_pinocchio(path):
    ours, model, data = pair(path)
    for q, dq, ddq in states(ours):
        ok, err = close(ours.rnea(q, dq, ddq), pin.rnea(model, data, pin_q(model, q), dq, ddq))
        assert ok, f"rnea differs by {err}"
        m = pin.crba(model, data, pin_q(model, q))
        m = np.triu(m) + np.triu(m, 1).T
        ok, err = close(ours.crba(q), m)
        assert ok, f"crba differs by {err}"
        ok, err = close(ours.gravity(q), pin.computeGeneralizedGravity(model, data, pin_q(model, q)))
        assert ok, f"gravity differs by {err}"
        y_pin = pin.computeJointTorqueRegressor(model, data, pin_q(model, q), dq, ddq)
        y = ours.regressor(q, dq, ddq)
        assert y.shape == y_pin.shape
        ok, err = close(y, y_pin)
        assert ok, f"regressor differs by {err}"
        tau = ours.rnea(q, dq, ddq)
        ok, err = close(ours.aba(q, dq, tau), pin.aba(model, data, pin_q(model, q), dq, tau))
        assert ok, f"aba differs by {err}"


@pytest.mark.parametrize("path", URDFS, ids=lambda p: p.name)
def test_frame_jacobian_and_pose_match_pinocchio(path):
    ours, model, data = pair(path)
    frame = ours.default_frame
    fid = model.getFrameId(frame)
    for q, _, _ in states(ours, 3, seed=2):
        pin.computeJointJacobians(model, data, pin_q(model, q))
        pin.updateFramePlacements(model, data)
        j = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        ok, err = close(ours.frame_jacobian(frame, q), j)
        assert ok, f"jacobian differs by {err}"
        ok, err = close(ours.frame_pose(frame, q), data.oMf[fid].homogeneous)
        assert ok, f"pose differs by {err}"


def test_with_params_changes_the_dynamics_as_the_regressor_says():
    ours = sensorless.Model.from_urdf(str(ROBOTS[0]))
    rng = np.random.default_rng(3)
    p = ours.params() * rng.uniform(0.5, 1.5, len(ours.param_names))
    other = ours.with_params(p)
    np.testing.assert_array_equal(other.params(), p)
    q, dq, ddq = (rng.uniform(-1, 1, ours.nq) for _ in range(3))
    np.testing.assert_allclose(
        other.rnea(q, dq, ddq), ours.regressor(q, dq, ddq) @ p, rtol=0, atol=1e-10
    )
