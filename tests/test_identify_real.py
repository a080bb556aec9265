"""Calibration loop on the shared real logs (../shared/data): a few files only, to stay fast.

The full real-data study (every drone and condition, PX4) is run by the CLI commands in the report; here:
calibrate on the five normal E9 flights, diagnose a taped-propeller flight (rotor 3 is found) and check the
runtime target, the misfiled controller-type files are reported unusable (exit status 2, one line) and the
PX4 log runs end to end. Set SIXDOF_LONG_TESTS=1 for the E8 calibration on all seven normal flights.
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
    cal, res = calibrate(model, parts, LoopConfig(screen_top=3))
    return cal, res, model, time.perf_counter() - t0


def test_normal_flights_need_mass_and_yaw_torque(e9_calibration):
    """Even normal flights lack effects in the nominal (datasheet) model: the decks add mass, and the
    commanded yaw pattern shows a constant yaw-torque imbalance."""
    cal, res, model, _ = e9_calibration
    keys = cal.effect_keys
    assert "mass_change" in keys and "external_torque@z" in keys, keys
    th = cal.theta
    assert 0.003 < th["mass_change"] < 0.012  # kg: 30-39 g take-off mass with Lighthouse and uSD decks
    assert res.error_after["overall"]["nrmse_mean"] < 0.5 * res.error_before["overall"]["nrmse_mean"]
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
    from sixdof.identify.calibrated import diagnose
    from sixdof.identify.report import build_report, validate_report

    cal, _, model, _ = e9_calibration
    f = cp / "tape_on_propeller_M3" / "E9_log00.bin"
    t0 = time.perf_counter()
    d = crazyflie_data(load_log(f))
    res = diagnose(cal, d, model=model)
    dt = time.perf_counter() - t0
    rep = build_report(res, vehicle="crazyflie", calibration=cal, runtime_s=dt)
    assert validate_report(rep) == []
    first = rep["effects"][0]
    assert first["name"] == "rotor_thrust_loss" and first["rotor"] == 3, rep["effects"]
    assert 0.85 < first["thrust_factor"] < 0.99
    assert rep["error_after"]["overall"]["nrmse_mean"] < rep["error_before"]["overall"]["nrmse_mean"]
    assert d.duration > 10.0
    assert dt < 30.0, f"diagnosis of one ~25 s log took {dt:.1f} s"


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


@pytest.mark.skipif(not LONG, reason="full E8 calibration (7 flights); set SIXDOF_LONG_TESTS=1")
def test_e8_full_calibration(cp):
    from sixdof.identify.calibrated import calibrate
    from sixdof.identify.quad_model import QuadModel

    parts = [crazyflie_data(load_log(f)) for f in sorted((cp / "normal_flight").glob("E8_log0*.bin"))]
    cal, res = calibrate(QuadModel(), parts)
    assert "mass_change" in cal.effect_keys
