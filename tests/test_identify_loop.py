"""Calibration loop on synthetic data: filtering, fit recovery, effect selection, reports, calibrated params.

The synthetic logs come from closed-loop simulations (sixdof.identify.synthetic) whose plants implement the
effects physically; the loop only sees the logged signals. Long studies (every effect x magnitude x seed,
the AUV) run with SIXDOF_LONG_TESTS=1; the full confusion table is produced by
``sixdof.identify.synthetic.confusion_study``.
"""

from __future__ import annotations

import dataclasses

import json
import math
import os

import numpy as np
import pytest

from sixdof.identify.model_data import EQUIVALENT, lowpass
from sixdof.identify.marine_model import MarineModel
from sixdof.identify.quad_model import QuadModel
from sixdof.identify.quad_logs import crazyflie_data
from sixdof.identify.fit import fit, residuals
from sixdof.identify.loop import LoopConfig, make_folds, run_loop, score_candidates
from sixdof.identify.synthetic import QUAD_CASES, simulate_crazyflie, simulate_marine

LONG = os.environ.get("SIXDOF_LONG_TESTS") == "1"


@pytest.fixture(scope="module")
def quad() -> QuadModel:
    return QuadModel()


def _data(effects, seed=3, **kw):
    return crazyflie_data(simulate_crazyflie(effects, seed=seed, **kw))


# ----------------------------------------------------------------------------------------------- filter
def test_lowpass_is_zero_phase_with_butterworth_gain():
    fs, fc = 100.0, 4.0
    t = np.arange(3000) / fs
    for f, gain in ((1.0, 1.0 / (1.0 + (1.0 / fc) ** 8)), (12.0, 1.0 / (1.0 + (12.0 / fc) ** 8))):
        x = np.sin(2 * np.pi * f * t)
        y = lowpass(x, [(0, t.size)], fs, fc)
        core = slice(500, 2500)
        amp = np.sqrt(2) * np.std(y[core])
        assert abs(amp - gain) < 5e-3 * max(gain, 1e-3) + 1e-4
        # zero phase: the filtered sine stays in phase with the input
        assert np.corrcoef(x[core], y[core])[0, 1] > 0.999 or gain < 1e-3


def test_lowpass_keeps_segments_separate():
    x = np.concatenate([np.zeros(500), np.ones(500)])
    y = lowpass(x, [(0, 500), (500, 1000)], 100.0, 2.0)
    assert np.allclose(y[:500], 0.0, atol=1e-9) and np.allclose(y[500:], 1.0, atol=1e-9)


# ------------------------------------------------------------------------------------------------- fit
def test_nominal_model_is_exact_on_effect_free_synthetic_data(quad):
    """With no effect, the residual is noise: every candidate's score-test share stays small."""
    md = _data({}, seed=5)
    sc = score_candidates(quad, md, quad.neutral(), [], quad.candidates(md), np.ones(4))
    assert max(sc.values()) < 0.05, sc


@pytest.mark.parametrize("effects,tol", [
    ({"thrust_factor_3": 0.8}, 0.01),
    ({"com_offset_x": 0.004, "com_offset_y": -0.002}, 0.02),
    ({"mass_change": 0.004}, 0.02),
])
def test_fit_recovers_true_parameters(quad, effects, tol):
    md = _data(effects, seed=7)
    fr = fit(quad, md, quad.neutral(), list(effects))
    for k, v in effects.items():
        err = abs(fr.values[k] - v)
        assert err <= tol * abs(v) + 3 * fr.stderr[k], (k, fr.values[k], v, fr.stderr[k])
        assert fr.stderr[k] > 0 and math.isfinite(fr.stderr[k])
    # the channel the effect acts on most is explained: its residual RMS drops at least fivefold
    r0 = np.sqrt(np.mean(residuals(quad, md, quad.neutral())[md.use] ** 2, axis=0))
    r1 = np.sqrt(np.mean(residuals(quad, md, fr.theta)[md.use] ** 2, axis=0))
    assert np.max(r0 / r1) > 5.0, (r0, r1)


def test_folds_cover_all_used_samples_once(quad):
    md = _data({}, seed=1)
    folds, kind = make_folds(md, 4)
    cover = np.sum(np.stack(folds), axis=0)
    assert np.all(cover[md.use] == 1) and np.all(cover[~md.use] == 0)
    assert "time blocks" in kind


# ------------------------------------------------------------------------------------------- selection
QUICK = ["rotor_thrust_loss@3", "com_offset", "mass_change", "battery_thrust", "external_torque@z",
         "motor_time_constant", "linear_drag", "ground_effect", "rotor_drag_moment"]


@pytest.mark.parametrize("key", QUICK if not LONG else list(QUAD_CASES))
def test_loop_names_the_undeclared_effect(quad, key):
    for eff in QUAD_CASES[key][: (2 if LONG else 1)]:
        md = _data(eff, seed=11)
        res = run_loop(quad, md)
        if key in EQUIVALENT and res.effect_keys[:1] == [EQUIVALENT[key]]:
            continue  # indistinguishable in hover with this excitation; the physical prior picks the other
        assert res.effect_keys[:1] == [key], (key, res.effect_keys)
        err = math.sqrt(sum((res.final_fit.values[p] - v) ** 2 for p, v in eff.items()))
        size = math.sqrt(sum((v - quad.spec(p).neutral) ** 2 for p, v in eff.items()))
        se = math.sqrt(sum(res.final_fit.stderr[p] ** 2 for p in eff))
        # stated tolerance: 10 % of the effect's size (20 % for the motor time constant) or 3 standard errors
        tol = 0.2 if key == "motor_time_constant" else 0.1
        assert err < tol * size or err < 3 * se, (key, res.final_fit.values, eff, se)
        assert res.error_after["overall"]["nrmse_mean"] < res.error_before["overall"]["nrmse_mean"]


@pytest.mark.parametrize("seed", [21, 22])
def test_loop_adds_nothing_without_an_effect(quad, seed):
    res = run_loop(quad, _data({}, seed=seed))
    assert res.effect_keys == []
    assert res.error_after == res.error_before


def test_pendulum_load_reported_as_periodic_residual(quad):
    md = _data({"pendulum_mass": 0.004}, seed=2, profile="crazypad")
    res = run_loop(quad, md)
    f_expected = math.sqrt(9.81 / 0.63) / (2 * math.pi)
    u = res.unexplained
    assert u["periodic"] and abs(u["dominant_frequency_hz"] - f_expected) < 0.08
    # the static part of the hanging weight is explained: mass and a CoM shift towards M3 (x < 0, y > 0)
    assert "mass_change" in res.effect_keys and "com_offset" in res.effect_keys
    th = quad.theta_dict(res.theta)
    assert th["com_offset_x"] < 0 < th["com_offset_y"]
    assert abs(th["mass_change"] - 0.004) < 0.0005


def test_spread_blocks_changes_within_normal_variability(quad):
    """A calibration's flight-to-flight spread makes a small real change 'not significant'."""
    md = _data({"thrust_factor_2": 0.97}, seed=4)
    free = run_loop(quad, md)
    assert free.effect_keys[:1] == ["rotor_thrust_loss@2"]
    spread = {p: {"std": 0.05, "mean": 0.0, "n": 5} for p in quad.names}
    blocked = run_loop(quad, md, config=LoopConfig(spread=spread))
    assert blocked.effect_keys == []


def test_spread_test_is_a_student_t_test_of_the_shift_from_the_baseline_mean():
    """z = |change - mean| / (std sqrt(1/n_files + 1/n_baseline)), two-sided Student-t with n_baseline - 1 dof."""
    from scipy import stats

    from sixdof.identify.loop import spread_test

    entry = {"std": 0.01, "mean": 0.004, "n": 5}
    st = spread_test(-0.026, entry, 3)
    se = 0.01 * math.sqrt(1 / 3 + 1 / 5)
    assert st["shift"] == pytest.approx(-0.03) and st["se"] == pytest.approx(se)
    assert st["z"] == pytest.approx(0.03 / se)
    assert st["p_value"] == pytest.approx(2 * stats.t.sf(0.03 / se, 4))
    # what the baseline flights themselves show (their mean) is no shift at all
    assert spread_test(0.004, entry, 1)["z"] == pytest.approx(0.0)
    # one flight against the same spread: larger standard error, smaller z
    assert spread_test(-0.026, entry, 1)["z"] < st["z"]
    assert spread_test(0.1, None, 1) is None


def test_set_search_agrees_with_greedy_on_a_clear_case(quad):
    """One clear effect: the search over effect sets finds the same set as the greedy loop."""
    md = _data({"thrust_factor_3": 0.85}, seed=12)
    res = run_loop(quad, md, config=LoopConfig(search=True))
    assert res.effect_keys[:1] == ["rotor_thrust_loss@3"]
    s = res.search
    assert s is not None and s["agree"] and not s["adopted"] and s["best"] == sorted(res.effect_keys)
    assert "rotor_thrust_loss@3" in s["pool"] and s["n_sets"] >= len(s["pool"])
    assert min(c["score"] for c in s["candidates"] if c["valid"]) == pytest.approx(s["best_score"])


# ----------------------------------------------------------------------------------------------- marine
@pytest.mark.parametrize("key", ["ocean_current", "thruster_loss@5"] + (
    ["buoyancy_offset", "added_mass_mismatch", "linear_damping_mismatch", "quadratic_damping_mismatch",
     "actuator_dead_zone", "velocity_sensor_bias", "sensor_delay"] if LONG else []))
def test_rov_loop_names_the_effect(key):
    from sixdof.identify.synthetic import MARINE_CASES

    m = MarineModel("rov")
    eff = MARINE_CASES["rov"][key][0]
    res = run_loop(m, simulate_marine("rov", eff, seed=3))
    assert res.effect_keys == [key]
    for p, v in eff.items():
        assert abs(res.final_fit.values[p] - v) < 0.02 * abs(v) + 3 * res.final_fit.stderr[p]


@pytest.mark.skipif(not LONG, reason="AUV JIT compile is slow; set SIXDOF_LONG_TESTS=1")
@pytest.mark.parametrize("key", ["ocean_current", "actuator_dead_zone", "thruster_loss", None])
def test_auv_loop_names_the_effect(key):
    from sixdof.identify.synthetic import MARINE_CASES

    m = MarineModel("auv")
    eff = MARINE_CASES["auv"][key][0] if key else {}
    res = run_loop(m, simulate_marine("auv", eff, seed=3))
    assert res.effect_keys == ([key] if key else [])


# ------------------------------------------------------------------------------------- reports, params
def test_report_json_schema_and_files(quad, tmp_path):
    from sixdof.identify.calibrated import calibrate, diagnose, load, save_calibration
    from sixdof.identify.report import build_report, validate_report, write_report

    parts = [_data({}, seed=s) for s in (31, 32, 33)]
    cal, res_cal = calibrate(quad, parts)
    assert cal.effect_keys == [] and set(cal.spread) >= {"thrust_factor_3", "com_offset_x"}
    p = save_calibration(cal, tmp_path / "calibrated.json")
    cal.source = str(p)
    res = diagnose(cal, _data({"thrust_factor_3": 0.8, }, seed=34))
    rep = build_report(res, vehicle="crazyflie", role="diagnosis", calibration=cal)
    assert validate_report(rep) == []
    assert rep["body_frame"] == "FLU"
    e = rep["effects"][0]
    assert e["name"] == "rotor_thrust_loss" and e["rotor"] == 3 and isinstance(e["rotor"], int)
    assert abs(e["thrust_factor"] - 0.8) < 0.01
    assert {"value", "unit", "stderr"} <= set(e["parameters"][0])
    assert rep["error_after"]["overall"]["nrmse_mean"] < rep["error_before"]["overall"]["nrmse_mean"]
    paths = write_report(rep, tmp_path / "diag", res)
    back = json.loads((tmp_path / "diag" / "report.json").read_text())
    assert validate_report(back) == [] and back["effects"][0]["rotor"] == 3
    for f in paths["figures"]:
        assert (tmp_path / "diag" / f).stat().st_size > 1000
    # broken reports are caught
    bad = dict(back)
    bad["effects"] = [dict(back["effects"][0], rotor="three")]
    assert validate_report(bad)
    # CoM effects carry offset_m [x, y, z]
    res2 = run_loop(quad, _data({"com_offset_x": 0.005}, seed=35))
    rep2 = build_report(res2, vehicle="crazyflie", role="calibration")
    com = [x for x in rep2["effects"] if x["name"] == "com_offset"][0]
    assert len(com["offset_m"]) == 3 and abs(com["offset_m"][0] - 0.005) < 3e-4
    params = load(p)
    assert params.effects == {}


def test_calibrated_params_load_into_quad_env(quad, tmp_path):
    """load() gives a plain QuadParams whose fields and effects are the calibrated values, applied by the dynamics."""
    import gymnasium as gym

    import sixdof.envs  # noqa: F401  (registers the ids)
    from sixdof.dynamics import quadcopter as qd
    from sixdof.dynamics.quad_effects import effect_wrench, rotor_thrusts
    from sixdof.identify.calibrated import Calibration, load, model_config, save_calibration

    th = quad.theta_dict(quad.theta_from({"mass_change": 0.006, "thrust_factor_3": 0.8, "com_offset_y": 0.002,
                                          "motor_tau": 0.05}))
    cal = Calibration("crazyflie", model_config(quad), th,
                      [{"key": "mass_change", "name": "mass_change"}, {"key": "rotor_thrust_loss@3",
                                                                      "name": "rotor_thrust_loss"}])
    path = save_calibration(cal, tmp_path / "calibrated.json")
    p = load(path)
    assert type(p) is qd.QuadParams
    base = qd.crazyflie()
    assert abs(p.mass - 0.033) < 1e-12 and p.motor_tau == pytest.approx(0.05)
    assert p.motor_tau_up == pytest.approx(base.motor_tau_up * 0.05 / base.motor_tau)
    assert set(p.effects) == {"thrust_factor", "com_offset"}
    np.testing.assert_allclose(p.effects["thrust_factor"], [1.0, 1.0, 0.8, 1.0])
    np.testing.assert_allclose(p.effects["com_offset"], [0.0, 0.002, 0.0])
    x = qd.make_state((0, 0, 1.0))
    w = np.full(4, 1700.0)
    thr = rotor_thrusts(w, x, p)
    assert thr[2] == pytest.approx(0.8 * thr[0])
    _, _, tau = effect_wrench(x, thr, np.zeros(3), p)
    assert tau[0] == pytest.approx(-0.002 * np.sum(thr))  # -c x [0, 0, T]: roll torque -y_c T
    # rotor drag moment: flying forward (+x, FLU) pitches the nose up (negative torque about +y)
    p2 = dataclasses.replace(p, effects={"rotor_drag_moment": 4e-4})
    x_fwd = qd.make_state((0, 0, 1.0), velocity=(0.5, 0, 0))
    _, _, tau_fwd = effect_wrench(x_fwd, thr, np.array([0.5, 0.0, 0.0]), p2)
    assert tau_fwd[1] == pytest.approx(-4e-4 * 0.5) and abs(tau_fwd[0]) < 1e-15
    # moving with the air: no drag moment, the derivative equals the effect-free one
    wind = np.array([0.5, 0.0, 0.0])
    np.testing.assert_allclose(qd.quad_derivative(x_fwd, w, p2, wind_world=wind),
                               qd.quad_derivative(x_fwd, w, dataclasses.replace(p, effects={}), wind_world=wind),
                               rtol=1e-12, atol=1e-15)
    env = gym.make("QuadHover-v0", params=p)
    obs, _ = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape
    env.close()
