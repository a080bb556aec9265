"""Issue 12: goodness-of-fit gate, at-bound effects, --help usage, bad-data cuts, plain verdict."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from sixdof.identify import __main__ as cli
from sixdof.identify.logs import FlightLog, Signal, load_log
from sixdof.identify.loop import LoopConfig, run_loop
from sixdof.identify.model_data import UnusableDataError
from sixdof.identify.quad_logs import crazyflie_data, px4_data
from sixdof.identify.quad_model import QuadModel
from sixdof.identify.report import build_report, markdown, unit_text
from sixdof.identify.synthetic import simulate_crazyflie

PX4 = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "px4" / "gps_interference.ulg"


@pytest.fixture(scope="module")
def logs():
    good = [crazyflie_data(simulate_crazyflie({}, seed=s)) for s in (41, 42, 43)]
    bad = crazyflie_data(simulate_crazyflie({}, seed=44))
    rng = np.random.default_rng(0)  # commands that do not belong to the motion: 1 s blocks shuffled, rescaled
    n, b = bad.n, int(bad.fs)
    blocks = [np.arange(i, min(i + b, n)) for i in range(0, n, b)]
    order = np.concatenate([blocks[k] for k in rng.permutation(len(blocks))])
    gain = np.concatenate([np.full(len(blocks[k]), g) for k, g in enumerate(rng.uniform(0.6, 1.4, len(blocks)))])
    bad.inputs["cmd"] = bad.inputs["cmd"][order] * gain[:, None]
    sick = crazyflie_data(simulate_crazyflie({"thrust_factor_3": 0.8}, seed=45))
    return {"good": good, "bad": bad, "sick": sick}


def _cli(monkeypatch, tmp_path, table, argv):
    monkeypatch.setattr(cli, "_prepare", lambda vehicle, path, prog, fit="simulation": (table[path], None))
    return cli.main(["--vehicle", "crazyflie", "--out", str(tmp_path / "out"), "--no-plots", "--quiet", *argv])


def test_gate_refuses_a_baseline_the_model_cannot_explain(logs, monkeypatch, tmp_path, capsys):
    table = {"base/b.bin": logs["bad"], "diag/x.bin": logs["sick"]}
    rc = _cli(monkeypatch, tmp_path, table, ["--baseline", "base/b.bin", "--", "diag/x.bin", "--max-effects", "2"])
    err = capsys.readouterr().err
    assert rc == 3
    assert "model cannot explain the baseline: f_thrust NRMSE" in err
    assert "not diagnosed: diag/x.bin" in err
    md = (tmp_path / "out" / "calibration" / "report.md").read_text().splitlines()
    assert md[2].startswith("**model cannot explain the baseline:")
    summ = json.loads((tmp_path / "out" / "report.json").read_text())
    assert summ["logs"][0]["status"] == "not diagnosed" and not (tmp_path / "out" / "calibrated.json").exists()
    assert not (tmp_path / "out" / "x").exists()
    # --force diagnoses anyway, the message stays in the diagnosis report
    rc = _cli(monkeypatch, tmp_path, table, ["--baseline", "base/b.bin", "--", "diag/x.bin", "--max-effects", "2",
                                             "--force"])
    assert rc == 0
    assert "model cannot explain the baseline" in (tmp_path / "out" / "report.md").read_text()


def test_good_baseline_passes_and_the_verdict_names_rotor_3(logs, monkeypatch, tmp_path, capsys):
    table = {f"base/b{k}.bin": d for k, d in enumerate(logs["good"])}
    table["diag/x.bin"] = logs["sick"]
    rc = _cli(monkeypatch, tmp_path, table, ["--baseline", *[f"base/b{k}.bin" for k in range(3)], "--",
                                             "diag/x.bin"])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert "cannot explain" not in err
    last = [ln for ln in err.splitlines() if ln.startswith("verdict for")]
    assert last and "Rotor 3 gives" in last[0] and "less thrust" in last[0]
    pct = float(last[0].split("Rotor 3 gives ")[1].split(" %")[0])
    assert abs(pct - 20.0) <= 3.0  # the true loss: factor 0.8
    md = (tmp_path / "out" / "report.md").read_text().splitlines()
    assert md[2].startswith("**Verdict:** Rotor 3 gives")
    assert (tmp_path / "out" / "calibrated.json").exists()


def test_effect_at_its_bound_is_not_a_finding(logs):
    m = QuadModel()
    i = m.index(["thrust_factor_3"])[0]
    m.specs[i] = dataclasses.replace(m.specs[i], lower=0.9)  # the true 0.8 lies beyond: the fit pins at 0.9
    cfg = LoopConfig(max_effects=1, candidates=["rotor_thrust_loss@3"])
    res = run_loop(m, logs["sick"], config=cfg)
    assert "rotor_thrust_loss@3" not in res.effect_keys
    rep = build_report(res, vehicle="crazyflie", role="diagnosis")
    line = "rotor_thrust_loss@3: thrust_factor_3 at its bound 0.9; not reported as a finding"
    assert line in rep["at_bound_notes"] and line in markdown(rep)
    assert "rotor 3" not in rep["verdict"]["sentence"]
    # the same candidate is added when at-bound rejection is switched off (the check is what rejects it)
    res2 = run_loop(m, logs["sick"], config=dataclasses.replace(cfg, reject_at_bound=False))
    assert res2.effect_keys == ["rotor_thrust_loss@3"]


def test_help_usage_line_and_no_unit_one(logs, capsys):
    rc = cli.main(["--vehicle", "crazyflie", "--out", "/tmp/x", "--help"])
    out = capsys.readouterr().out
    usage = out.split("\n\n")[0]
    assert rc == 0 and "--baseline" in usage and "LOG_TO_DIAGNOSE" in usage
    assert unit_text("1") == "-" and unit_text("m/s") == "m/s"
    res = run_loop(QuadModel(), logs["sick"], config=LoopConfig(max_effects=1))
    md = markdown(build_report(res, vehicle="crazyflie", role="diagnosis"))
    import re

    assert not re.search(r"^\| [\w.]+ \| 1 \|", md, re.M) and " 1 (nominal" not in md  # unit columns / params
    assert re.search(r"^\| [\w.]+ \| - \|", md, re.M) or " - (nominal" in md


# ----------------------------------------------------------------------------------------------- bad data
def _doctored(log: FlightLog, name: str, fn) -> FlightLog:
    out = FlightLog(source=log.source, vehicle=log.vehicle, metadata=dict(log.metadata))
    for s in log:
        sig = log[s] if isinstance(s, str) else s
        if sig.name == name:
            sig = Signal(sig.name, sig.t, fn(sig.t, np.array(sig.values, dtype=float)), sig.unit)
        out.add(sig)
    return out


@pytest.mark.skipif(not PX4.exists(), reason="shared PX4 log not present")
def test_px4_position_jump_is_cut_or_unusable():
    log = load_log(PX4)
    d0 = px4_data(log)
    t_mid = float(np.mean([d0.sources[0]["t0"], d0.sources[0]["t1"]]))
    jumped = _doctored(log, "vehicle_local_position.x", lambda t, v: v + 30.0 * ((t > t_mid) & (t < t_mid + 2.0)))
    d1 = px4_data(jumped)
    assert d1.meta["estimator_health"]["cut_s"] >= 2.0
    assert d1.duration <= d0.duration - 2.0
    assert any("EKF2 local position jumps" in w for w in d1.meta["warnings"])
    # jumping over most of the flight: unusable, with a one-line reason naming the estimator
    t0, t1 = d0.sources[0]["t0"], d0.sources[-1]["t1"]
    bad = _doctored(log, "vehicle_local_position.x",
                    lambda t, v: v + 30.0 * (np.arange(t.size) % 2) * ((t > t0) & (t < t1)))
    with pytest.raises(UnusableDataError, match="estimator EKF2 unhealthy") as ei:
        px4_data(bad)
    assert "\n" not in str(ei.value)


def _marine_log(n=3000, dt=0.02):
    from sixdof.identify.marine_logs import marine_log

    t = np.arange(n) * dt
    X = np.zeros((n, 13))
    X[:, 3] = 1.0
    X[:, 7] = 1.0 + 0.1 * np.sin(0.5 * t)
    X[:, 8] = 0.05 * np.cos(0.3 * t)
    X[:, 9] = 0.02 * np.sin(0.7 * t)
    X[:, 0] = np.cumsum(X[:, 7]) * dt
    U = np.stack([0.05 * np.sin(0.2 * t), 0.02 * np.cos(0.25 * t), 1200 + 50 * np.sin(0.1 * t)], axis=1)
    return marine_log(X, U, dt, "auv", source="synthetic.csv"), t


def test_marine_frozen_dvl_nan_and_time_gap_are_cut():
    from sixdof.identify.marine_logs import marine_log_data

    log, t = _marine_log()
    d0 = marine_log_data(log, "auv")
    assert len(d0.segments) == 1 and "bad_data" in d0.meta
    frozen = log
    for c in ("u", "v", "w"):  # DVL stuck between 20 s and 25 s
        frozen = _doctored(frozen, c, lambda tt, v: np.where((tt >= 20) & (tt < 25), v[np.searchsorted(tt, 20)], v))
    d1 = marine_log_data(frozen, "auv")
    assert len(d1.segments) == 2 and d1.duration <= d0.duration - 4.9
    assert d1.meta["bad_data"]["cut_s"]["DVL velocity frozen > 1 s"] >= 4.9
    nan = _doctored(log, "v", lambda tt, v: np.where((tt >= 10) & (tt < 12), np.nan, v))
    d2 = marine_log_data(nan, "auv")
    assert len(d2.segments) == 2 and np.all(np.isfinite(d2.inputs["x"]))
    # a 10 s time gap in every signal: cut, not interpolated across
    keep = (t < 30) | (t >= 40)
    gap = FlightLog(source="gap.csv", vehicle="auv", metadata=dict(log.metadata))
    for s in log:
        sig = log[s] if isinstance(s, str) else s
        gap.add(Signal(sig.name, sig.t[keep], sig.values[keep], sig.unit))
    d3 = marine_log_data(gap, "auv")
    assert len(d3.segments) == 2 and d3.meta["bad_data"]["cut_s"]["time gaps"] > 9.0
    assert not np.any((d3.t > 30.5) & (d3.t < 39.5))
    with pytest.raises(UnusableDataError, match="bad data"):
        marine_log_data(_doctored(log, "u", lambda tt, v: np.where(tt > 10, np.nan, v)), "auv")


def test_crazyflie_state_estimate_jump_is_cut():
    log = simulate_crazyflie({}, seed=46)
    d0 = crazyflie_data(log)
    tm = float(np.mean([d0.sources[0]["t0"], d0.sources[0]["t1"]]))
    j = _doctored(log, "stateEstimate.z", lambda t, v: v + 30.0 * ((t > tm) & (t < tm + 1.0)))
    d1 = crazyflie_data(j)
    assert d1.meta["estimator_health"]["jumps"] >= 2 and len(d1.segments) > len(d0.segments)
    assert not np.any((d1.t > tm + 0.05) & (d1.t < tm + 0.95))


def test_marine_verdicts_speak_of_logs_not_flights():
    from sixdof.identify.report import verdict

    com = {"key": "cg_offset", "offset_m": [0.001, 0.0], "offset_frame": "FRD", "parameters": [],
           "improvement": {"heldout_relative": 0.3}}
    for vehicle, word in (("auv", "baseline logs"), ("rov", "baseline logs"), ("crazyflie", "baseline flights")):
        assert word in verdict({"role": "diagnosis", "vehicle": vehicle, "effects": []})["sentence"]
        assert word in verdict({"role": "diagnosis", "vehicle": vehicle, "effects": [com]})["sentence"]
