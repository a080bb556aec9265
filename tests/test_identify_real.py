"""Calibration loop on the shared real logs (../shared/data): a few files only, to stay fast.

The full real-data study (every drone and condition, PX4) is ``python -m sixdof.benchmarks.identify_real``;
here: calibrate on the five normal E9 flights (each flight's mass fitted as a per-flight nuisance), diagnose
the taped-propeller flights one by one and pooled (rotor 3 is found) and check the runtime target; the E8
drone, whose normal flights vary widely, with its defect conditions pooled; the misfiled controller-type
files are reported unusable (exit status 2, one line) and the PX4 log runs end to end. Set
SIXDOF_LONG_TESTS=1 for the E8 calibration with default settings and the leave-one-out controls of E9.

Truth (dataset README): every defect is at motor 3 (rear left; FLU x < 0, y > 0): ``cut_propeller_M3_2mm``
(propeller 3 shortened by 2 mm: less thrust on rotor 3), ``tape_on_propeller_M3`` (tape on propeller 3),
``add_weight_W1_near_M3`` (a small mass near motor 3), ``weight_on_string_W2_near_M3`` (a mass hanging on a
63 cm thread near motor 3); the masses are not published.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np
import pytest

from sixdof.identify.model_data import UnusableDataError
from sixdof.identify.quad_logs import crazyflie_data, px4_data, px4_model
from sixdof.identify.logs import load_log
from sixdof.identify.loop import LoopConfig

LONG = os.environ.get("SIXDOF_LONG_TESTS") == "1"


@pytest.fixture(scope="module")
def cp(data_dir) -> Path:
    d = data_dir / "crazypad" / "motor"
    if not d.is_dir():
        pytest.skip("CrazyPAD motor logs not present")
    return d


@pytest.fixture(scope="module")
def e9_calibration(cp):
    from sixdof.identify.calibrated import calibrate
    from sixdof.identify.quad_model import QuadModel

    files = sorted((cp / "normal_flight").glob("E9_log0*.bin"))
    parts = [crazyflie_data(load_log(f)) for f in files]
    model = QuadModel()
    t0 = time.perf_counter()
    cal, res = calibrate(model, parts, LoopConfig(screen_top=2))
    return cal, res, model, time.perf_counter() - t0


def test_normal_flights_need_mass_and_yaw_torque(e9_calibration):
    """Even normal flights lack effects in the nominal (datasheet) model: the decks add mass (fitted per flight
    as a nuisance: battery and payload differ between flights), and the commanded yaw pattern shows a
    constant yaw-torque imbalance."""
    cal, res, model, _ = e9_calibration
    keys = cal.effect_keys
    assert "external_torque@z" in keys, keys
    th = cal.theta
    assert 0.003 < th["mass_change"] < 0.012  # kg: 30-39 g take-off mass with Lighthouse and uSD decks
    per = cal.baseline["nuisance"]["mass_change"]
    assert len(per) == 5 and all(0.003 < r["value"] < 0.012 for r in per)
    assert cal.spread["mass_change"]["nuisance"] and cal.spread["mass_change"]["std"] < 0.003
    assert res.error_after["overall"]["nrmse_mean"] < 0.6 * res.error_before["overall"]["nrmse_mean"]
    assert cal.spread and cal.spread["thrust_factor_3"]["std"] < 0.05


def test_normal_flights_show_a_speed_dependent_pitch_moment(e9_calibration):
    """The nominal model has no moment from horizontal speed; the real flights along x need one (the commanded
    thrust centre follows v_x), with the sign of blade flapping / rotor drag above the CoM (nose up when
    flying forward: k > 0) and a size well above its standard error."""
    cal, res, model, _ = e9_calibration
    assert "rotor_drag_moment" in cal.effect_keys
    e = [x for x in cal.effects if x["key"] == "rotor_drag_moment"][0]
    k, se = e["parameters"][0]["value"], e["parameters"][0]["stderr"]
    assert 1e-4 < k < 2e-3 and k > 5 * se, (k, se)  # N m per m/s


def test_taped_propeller_found_at_rotor_3_in_time(e9_calibration, cp):
    """Truth: tape on propeller 3. One flight: rotor 3 is the finding or the closest candidate (a single flight
    against 5 baseline flights needs 99 % confidence); the three taped flights pooled: rotor 3 with less thrust,
    beyond the flight-to-flight spread with >= 99 % confidence, the same sign in every flight."""
    from sixdof.identify.calibrated import diagnose
    from sixdof.identify.loop import report_extra
    from sixdof.identify.report import build_report, validate_report

    cal, _, model, _ = e9_calibration
    files = sorted((cp / "tape_on_propeller_M3").glob("E9_log0*.bin"))
    t0 = time.perf_counter()
    ds = [crazyflie_data(load_log(f)) for f in files]
    res1 = diagnose(cal, ds[0], model=model)
    dt1 = time.perf_counter() - t0
    rep1 = build_report(res1, vehicle="crazyflie", calibration=cal, runtime_s=dt1, extra=report_extra(res1))
    assert validate_report(rep1) == []
    named = rep1["effects"][0]["key"] if rep1["effects"] else rep1["best_rejected_candidate"]["key"]
    assert named == "rotor_thrust_loss@3", rep1["effects"] or rep1["best_rejected_candidate"]
    t0 = time.perf_counter()
    res = diagnose(cal, ds, model=model)
    dt = time.perf_counter() - t0
    rep = build_report(res, vehicle="crazyflie", calibration=cal, runtime_s=dt,
                       extra={**report_extra(res), "pooled": {"n_flights": len(ds)}})
    assert validate_report(rep) == []
    first = rep["effects"][0]
    assert first["name"] == "rotor_thrust_loss" and first["rotor"] == 3, rep["effects"]
    assert 0.85 < first["thrust_factor"] < 0.99
    c = first["confidence"]
    assert c["n_flights"] == 3 and c["confidence"] >= 0.99 and c["z"] >= 3
    assert c["same_sign"] and all(x["change"] < 0 for x in c["per_flight"])
    assert not [e for e in rep["effects"] if "rotor" in e and e["rotor"] != 3]
    assert "Rotor 3 gives" in rep["verdict"]["sentence"] and "3 flights pooled" in rep["verdict"]["sentence"]
    assert rep["error_after"]["overall"]["nrmse_mean"] < rep["error_before"]["overall"]["nrmse_mean"]
    assert all(d.duration > 10.0 for d in ds)
    assert dt1 < 10.0 and dt < 10.0 * len(ds), f"diagnosis took {dt1:.1f} s (one log), {dt:.1f} s (3 pooled)"


def test_misfiled_controller_logs_are_unusable(cp):
    f = cp / "cut_propeller_M3_2mm" / "E9_log00.bin"
    with pytest.raises(UnusableDataError, match="controller-type"):
        crazyflie_data(load_log(f))


def test_cli_reports_unusable_input_with_exit_status(cp, tmp_path, capsys):
    from sixdof.identify.__main__ import main

    base = sorted((cp / "normal_flight").glob("E9_log0*.bin"))[:1]
    bad = cp / "cut_propeller_M3_2mm" / "E9_log00.bin"
    rc = main(["--vehicle", "crazyflie", "--baseline", *map(str, base), "--", str(bad), "--out", str(tmp_path),
               "--no-plots", "--quiet", "--max-effects", "2", "--force"])
    err = capsys.readouterr().err
    assert rc == 2
    lines = [ln for ln in err.splitlines() if ln.startswith("unusable:")]
    assert len(lines) == 1 and "controller-type" in lines[0]
    summary = json.loads((tmp_path / "report.json").read_text())
    assert summary["logs"][0]["status"] == "unusable"
    assert (tmp_path / "calibrated.json").is_file()
    # only unusable baseline: non-zero with a one-line reason, nothing crashes
    rc = main(["--vehicle", "crazyflie", "--baseline", str(bad), "--out", str(tmp_path / "b"), "--quiet"])
    assert rc == 2
    assert "none of the 1 baseline log(s) is usable" in capsys.readouterr().err


def test_px4_log_runs_end_to_end(data_dir):
    from sixdof.identify.loop import run_loop
    from sixdof.identify.report import build_report, validate_report

    f = data_dir / "px4" / "gps_interference.ulg"
    if not f.is_file():
        pytest.skip("PX4 log not present")
    log = load_log(f)
    m = px4_model(log)
    d = px4_data(log, model=m)
    assert d.meta["has_vbat"] and m.body_frame == "FRD" and m.n_rotors == 4
    m.v_ref = float(np.mean(d.inputs["vbat"][d.use]))
    res = run_loop(m, d)
    rep = build_report(res, vehicle="px4", role="calibration")
    assert validate_report(rep) == [] and rep["body_frame"] == "FRD"
    assert res.effect_keys, "the nominal PX4 model (MPC_THR_HOVER, centred CoM) should need effects"
    assert rep["error_after"]["overall"]["nrmse_mean"] < rep["error_before"]["overall"]["nrmse_mean"]


def test_px4_without_battery_voltage_has_no_battery_candidate(data_dir):
    from sixdof.identify.quad_logs import px4_data

    f = data_dir / "px4" / "battery_brownout.ulg"
    if not f.is_file():
        pytest.skip("PX4 log not present")
    log = load_log(f)
    m = px4_model(log)
    d = px4_data(log, model=m)
    assert not d.meta["has_vbat"]
    assert "battery_thrust" not in [c.key for c in m.candidates(d)]


@pytest.fixture(scope="module")
def e8_calibration(cp):
    """E8 on its seven normal flights (fewer effects screened than the CLI default, to stay fast; the
    benchmark runs the default)."""
    from sixdof.identify.calibrated import calibrate
    from sixdof.identify.quad_model import QuadModel

    parts = [crazyflie_data(load_log(f)) for f in sorted((cp / "normal_flight").glob("E8_log0*.bin"))]
    model = QuadModel()
    cal, _ = calibrate(model, parts, LoopConfig(max_effects=2, screen_top=2))
    return cal, model


def _pooled(cal, model, cp, condition):
    from sixdof.identify.calibrated import diagnose

    ds = [crazyflie_data(load_log(f)) for f in sorted((cp / condition).glob("E8_log0*.bin"))]
    return diagnose(cal, ds, LoopConfig(max_effects=2, screen_top=2), model=model), len(ds)


def _toward_m3(res) -> bool:
    """No finding contradicts the truth (a defect at motor 3): rotors named are rotor 3, a CoM offset points
    to motor 3 (FLU x < 0 < y)."""
    keys = res.effect_keys
    th = res.final_fit.values
    ok = all(k == "rotor_thrust_loss@3" for k in keys if k.startswith("rotor_thrust_loss"))
    if "com_offset" in keys:
        ok = ok and th["com_offset_x"] < 0 < th["com_offset_y"]
    return ok


def test_e8_cut_propeller_pooled_is_rotor_3_with_confidence(e8_calibration, cp):
    """E8's normal flights vary widely (its CoM moves by up to 1.6 mm between flights): no single cut-propeller
    flight need pass the acceptance, but the three pooled do: rotor 3 gives less thrust (truth: propeller 3
    shortened), >= 99 % confidence, the same sign in every flight."""
    cal, model = e8_calibration
    res, n = _pooled(cal, model, cp, "cut_propeller_M3_2mm")
    assert res.effect_keys[:1] == ["rotor_thrust_loss@3"], res.effect_keys
    assert res.final_fit.values["thrust_factor_3"] < cal.theta["thrust_factor_3"]
    c = res.added[0]["confidence"]
    assert c["n_flights"] == n == 3 and c["confidence"] >= 0.99 and c["z"] >= 3
    assert c["same_sign"] and all(x["change"] < 0 for x in c["per_flight"])
    assert _toward_m3(res)


def test_e8_tape_pooled_is_a_finding_with_confidence(e8_calibration, cp):
    """Tape on propeller 3 of E8, pooled: something differs from the normal flights with >= 99 % confidence (an
    effect, or the per-flight mass / thrust-to-weight shift), and no finding points away from motor 3."""
    cal, model = e8_calibration
    res, n = _pooled(cal, model, cp, "tape_on_propeller_M3")
    confs = [a["confidence"]["confidence"] for a in res.added if a.get("confidence")]
    nu = res.nuisance["mass_change"]["vs_baseline"]
    if nu["finding"]:
        confs.append(nu["confidence"])
    assert confs and max(confs) >= 0.99, (res.effect_keys, nu)
    assert _toward_m3(res)


@pytest.mark.skipif(not LONG, reason="full E8 calibration (7 flights); set SIXDOF_LONG_TESTS=1")
def test_e8_full_calibration(cp):
    from sixdof.identify.calibrated import calibrate
    from sixdof.identify.quad_model import QuadModel

    parts = [crazyflie_data(load_log(f)) for f in sorted((cp / "normal_flight").glob("E8_log0*.bin"))]
    cal, res = calibrate(QuadModel(), parts)
    assert "external_torque@z" in cal.effect_keys and 0.003 < cal.theta["mass_change"] < 0.012


@pytest.mark.skipif(not LONG, reason="five E9 calibrations; set SIXDOF_LONG_TESTS=1")
def test_e9_normal_flights_leave_one_out_have_no_finding(cp, tmp_path):
    """Controls: every normal E9 flight diagnosed against a calibration on the other four is no finding."""
    from sixdof.identify.__main__ import main

    base = sorted((cp / "normal_flight").glob("E9_log0*.bin"))
    rc = main(["--vehicle", "crazyflie", "--baseline", *map(str, base), "--out", str(tmp_path), "--no-plots",
               "--quiet", "--loo"])
    assert rc == 0
    s = json.loads((tmp_path / "report.json").read_text())
    assert len(s["controls"]) == len(base)
    for c in s["controls"]:
        assert c["effects"] == [], c
        assert not (c.get("nuisance") or {}).get("mass_change", {}).get("vs_baseline", {}).get("finding"), c
