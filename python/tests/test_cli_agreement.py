"""The Python API gives the CLI's numbers on the same log (to 1e-12; the CLI writes shortest
round-trip decimals, so in practice they are equal), and the CLI's messages as ValueError."""

import json
import os

import numpy as np
import pytest

import sensorless
from conftest import PANDA_REAL, ROOT, log_arrays, read_csv, synthetic_log, write_log

TOL = 1e-12


def assert_same_columns(cli_cols, py_cols):
    assert list(cli_cols) == list(py_cols), "same columns in the same order"
    for name, ref in cli_cols.items():
        got = py_cols[name]
        assert got.shape == ref.shape, name
        err = np.max(np.abs(got - ref), initial=0.0)
        assert err <= TOL * max(1.0, np.max(np.abs(ref), initial=0.0)), f"{name}: {err}"


@pytest.fixture(scope="module")
def ur5_log(tmp_path_factory):
    urdf = ROOT / "robots" / "ur5.urdf"
    model = sensorless.Model.from_urdf(str(urdf))
    t, q, dq, tau = synthetic_log(model, 3000)
    # an external torque on joint 2 from t = 2 s on, so that tau_ext is not just noise
    tau = tau.copy()
    tau[t >= 2.0, 1] -= 5.0
    path = tmp_path_factory.mktemp("ur5") / "log.csv"
    write_log(path, model.joint_names, t, q, dq, tau)
    return urdf, path


CASES = {
    "defaults": ([], {}),
    "masses_rls": (
        ["--adapt", "masses", "--cutoff-hz", "15", "--learn-until", "1.5"],
        dict(adapt=["masses"], cutoff_hz=15, learn_until=1.5),
    ),
    "gradient_wrench": (
        ["--adapt", "masses,friction", "--method", "gradient", "--wrench", "--filter-order", "2"],
        dict(adapt="masses,friction", method="gradient", wrench=True, filter_order=2),
    ),
    "momentum_frame": (
        ["--observer", "momentum", "--frame", "wrist_2_link", "--cutoff-hz", "30"],
        dict(observer="momentum", frame="wrist_2_link", cutoff_hz=30.0),
    ),
}


@pytest.mark.parametrize("case", CASES, ids=list(CASES))
@pytest.mark.parametrize("velocities", [True, False], ids=["dq", "no_dq"])
def test_estimator_run_and_step_match_the_cli(cli, ur5_log, tmp_path, case, velocities):
    urdf, log = ur5_log
    model = sensorless.Model.from_urdf(str(urdf))
    cols = read_csv(log)
    if not velocities:
        cols = {k: v for k, v in cols.items() if not k.startswith("dq.")}
        log = tmp_path / "no_dq.csv"
        t, q, _, tau = log_arrays(cols, model.joint_names)
        write_log(log, model.joint_names, t, q, None, tau)
    flags, kwargs = CASES[case]
    out = tmp_path / "out.csv"
    cli("estimate", "--urdf", urdf, "--log", log, "--out", out, *flags)
    ref = read_csv(out)
    t, q, dq, tau = log_arrays(read_csv(log), model.joint_names)
    est = sensorless.Estimator(model, **kwargs)
    assert_same_columns(ref, est.run(t, q, dq, tau))
    # step by step: the same rows
    est = sensorless.Estimator(model, **kwargs)
    rows = [est.step(t[k], q[k], None if dq is None else dq[k], tau[k]) for k in range(len(t))]
    stepped = {name: np.array([r[name] for r in rows]) for name in ref}
    assert_same_columns(ref, stepped)


@pytest.mark.skipif(not PANDA_REAL.exists(), reason="needs ../shared/realdata")
def test_real_panda_log_matches_the_cli(cli, tmp_path):
    urdf, log = PANDA_REAL / "panda_arm.urdf", PANDA_REAL / "log.csv"
    out = tmp_path / "out.csv"
    cli("estimate", "--urdf", urdf, "--log", log, "--out", out, "--adapt", "friction")
    model = sensorless.Model.from_urdf(str(urdf))
    est = sensorless.Estimator(model, adapt=["friction"])
    assert_same_columns(read_csv(out), est.run(*log_arrays(read_csv(log), model.joint_names)))


def test_identify_matches_the_cli(cli, ur5_log):
    urdf, log = ur5_log
    p = cli("identify", "--urdf", urdf, "--log", log, "--params", "masses,friction",
            "--until", "1.9", "--json")
    ref = json.loads(p.stdout)
    model = sensorless.Model.from_urdf(str(urdf))
    fit = sensorless.identify(model, *log_arrays(read_csv(log), model.joint_names),
                              params=["masses", "friction"], until=1.9)
    for key, value in ref.items():
        if key == "params":
            assert [x["name"] for x in fit[key]] == [x["name"] for x in value]
            got = np.array([x["value"] for x in fit[key]])
            want = np.array([x["value"] for x in value])
            np.testing.assert_allclose(got, want, rtol=TOL, atol=TOL)
        elif key == "tau_ext_sd":
            # the CLI also runs `estimate`'s estimator over the window to tabulate the sd per
            # observer cutoff (`by_cutoff`); the package's identify fits the residual model only
            cli_sd = dict(value)
            table = cli_sd.pop("by_cutoff")
            assert len(table) == 12 and all(level["cutoff_hz"] > 0 for level in table)
            assert "by_cutoff" not in fit[key] or not fit[key]["by_cutoff"]
            got = {k: v for k, v in fit[key].items() if k != "by_cutoff"}
            assert got.keys() == cli_sd.keys()
            assert got["joints"] == cli_sd["joints"]
            for k in cli_sd:
                if k != "joints":
                    np.testing.assert_allclose(np.array(got[k], dtype=float), np.array(cli_sd[k], dtype=float), rtol=TOL, atol=TOL)
        elif isinstance(value, (float, list)) and key not in ("map", "constrained", "joints", "descriptions"):
            np.testing.assert_allclose(np.array(fit[key], dtype=float), np.array(value, dtype=float), rtol=TOL, atol=TOL)
        else:
            assert fit[key] == value, key
    # the fit makes a model whose parameters are the fitted ones
    fitted = model.with_params(fit["params_full"])
    assert fitted.params()[0] == pytest.approx(fit["params_full"][0])


def cli_message(p):
    assert p.returncode == 2, p.stderr
    line = p.stderr.strip().splitlines()[-1]
    assert line.startswith("error: ")
    return line[len("error: "):]


def test_errors_carry_the_cli_messages(cli, ur5_log, tmp_path):
    urdf, log = ur5_log
    model = sensorless.Model.from_urdf(str(urdf))
    missing = tmp_path / "missing.urdf"
    p = cli("estimate", "--urdf", missing, "--log", log, check=False)
    with pytest.raises(ValueError) as e:
        sensorless.Model.from_urdf(str(missing))
    assert str(e.value) == cli_message(p)
    for flags, kwargs in [
        (["--frame", "nowhere"], dict(frame="nowhere")),
        (["--adapt", "masses,nonsense"], dict(adapt=["masses", "nonsense"])),
        (["--cutoff-hz=-3"], dict(cutoff_hz=-3.0)),
        (["--filter-order", "3"], dict(filter_order=3)),
    ]:
        p = cli("estimate", "--urdf", urdf, "--log", log, *flags, check=False)
        with pytest.raises(ValueError) as e:
            sensorless.Estimator(model, **kwargs)
        assert str(e.value) == cli_message(p), flags
    p = cli("identify", "--urdf", urdf, "--log", log, "--params", "masses", "--from", "2",
            "--until", "1", check=False)
    with pytest.raises(ValueError) as e:
        sensorless.identify(model, *log_arrays(read_csv(log), model.joint_names),
                            params="masses", start=2.0, until=1.0)
    assert str(e.value) == cli_message(p)
    with pytest.raises(ValueError, match="expected 6 values"):
        model.rnea(np.zeros(5), np.zeros(6), np.zeros(6))
    est = sensorless.Estimator(model)
    t, q, dq, tau = log_arrays(read_csv(log), model.joint_names)
    with pytest.raises(ValueError, match="data row 3"):
        est.run(np.array([0.0, 0.001, 0.001]), q[:3], dq[:3], tau[:3])
    with pytest.raises(ValueError, match="shape"):
        est.run(t, q[:, :5], dq, tau)
