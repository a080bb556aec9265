"""Identifiable marine effects in the AUV/ROV envs: each effect of ``params.effects`` acts as the one model
defines it (:mod:`sixdof.dynamics.marine_effects`).

The envs take a vehicle params with effects (constant current, actuator dead band, thrust factors, DVL bias,
sensor delay, ...); these tests compare an env with effects with a nominal env driven so that the effect is
exactly compensated, check the physics (drift with the current), and close the loop: data simulated by the
ROV env with a weak thruster are identified back to the effect that was put in.
"""

from __future__ import annotations

import dataclasses
import json

import gymnasium as gym
import numpy as np
import pytest

import sixdof.envs  # noqa: F401  (registers the ids)
from sixdof.dynamics import auv as av
from sixdof.dynamics import marine_effects as me
from sixdof.dynamics import rov as rv
from sixdof.identify.calibrated import Calibration, load, model_config, save_calibration
from sixdof.identify.marine_model import MarineModel
from sixdof.identify.marine_logs import marine_data
from sixdof.identify.loop import run_loop

QUIET = dict(sensor_noise=False, sensor_timing=False, current=False)
BACKEND = "numpy"  # the effects act identically in JAX (tests/test_marine_one_model.py); numpy compiles nothing


def rov_cal(**effects) -> rv.ROVParams:
    return dataclasses.replace(rv.bluerov2_heavy(), effects=effects)


def auv_cal(**effects) -> av.AUVParams:
    return dataclasses.replace(av.remus100(), effects=effects)


def rollout(env_id: str, actions: np.ndarray, seed: int = 0, **kw):
    """(observations (T+1, n), true states (T+1, 13)) of ``env_id`` under ``actions``."""
    env = gym.make(env_id, **{"backend": BACKEND, **kw})
    obs, _ = env.reset(seed=seed)
    O, X = [obs], [np.asarray(env.unwrapped.state.task.x)]
    for a in actions:
        obs, _, term, trunc, _ = env.step(a)
        assert not (term or trunc)
        O.append(obs)
        X.append(np.asarray(env.unwrapped.state.task.x))
    env.close()
    return np.asarray(O, dtype=np.float64), np.asarray(X)


# --------------------------------------------------------------------------------------------- functions
def test_dead_band_and_delay_helpers_numpy_and_jax():
    jnp = pytest.importorskip("jax.numpy")
    u = np.array([-3.0, -1.0, 0.0, 0.5, 2.0, 5.0])
    want = np.array([-1.0, 0.0, 0.0, 0.0, 0.0, 3.0])
    assert np.array_equal(me.dead_band(u, 2.0), want)
    assert np.allclose(np.asarray(me.dead_band(jnp.asarray(u), 2.0)), want)
    # history newest first: entry j was sampled j dt ago; a delay of 0.25 s at dt 0.1 interpolates j = 2, 3
    hist = np.arange(7.0)[:, None] * np.array([[1.0, -2.0]])
    for d, j in ((0.0, 0.0), (0.2, 2.0), (0.25, 2.5), (0.5, 5.0), (9.0, 6.0)):
        assert np.allclose(me.delayed_sample(hist, d, 0.1), [j, -2 * j])
        assert np.allclose(np.asarray(me.delayed_sample(jnp.asarray(hist), jnp.asarray(d), 0.1)), [j, -2 * j])
    assert me.delay_history_length(0.1) >= 0.5 / 0.1 + 1
    h = me.push_history(hist, np.array([9.0, 9.0]))
    assert h.shape == hist.shape and np.array_equal(h[0], [9, 9]) and np.array_equal(h[1:], hist[:-1])
    # AUV: sqrt(k) on the shaft speed, dead band on the fins only
    out = me.apply_actuator_effects(np.array([0.1, -0.02, 1000.0]), auv_cal(dead_band=0.05, propeller_factor=0.64))
    assert np.allclose(out, [0.05, 0.0, 800.0])
    # the delay history exists only for a vehicle with a sensor delay
    m = np.arange(3.0)
    assert me.init_history(m, rv.bluerov2_heavy(), 0.1).shape == (1, 3)
    assert me.init_history(m, rov_cal(sensor_delay=0.1), 0.1).shape == (me.delay_history_length(0.1), 3)


def test_marine_effect_params_validate_and_name_the_bad_value():
    with pytest.raises(ValueError, match="sensor_delay"):
        rov_cal(sensor_delay=0.9)
    with pytest.raises(ValueError, match="thrust_factor"):
        rov_cal(thrust_factor=np.ones(4))
    with pytest.raises(ValueError, match="dead_band"):
        auv_cal(dead_band=-0.1)
    with pytest.raises(ValueError, match="current_ned"):
        auv_cal(current_ned=np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(ValueError, match="unknown auv effect"):
        auv_cal(thrust_factor=np.ones(8))


def test_marine_calibration_file_loads_into_rov_env(tmp_path):
    m = MarineModel("rov")
    th = m.theta_dict(m.theta_from({"thrust_factor_3": 0.7, "current_n": 0.1, "sensor_delay": 0.2,
                                    "buoyancy_offset": 1.5}))
    cal = Calibration("rov", model_config(m), th, [{"key": "thruster_loss@3", "name": "thruster_loss"},
                                                   {"key": "ocean_current", "name": "ocean_current"}])
    path = save_calibration(cal, tmp_path / "calibrated.json")
    summary = json.loads(path.read_text())["params"]
    assert summary.get("effects", summary).get("sensor_delay") == pytest.approx(0.2)
    p = load(path)
    assert isinstance(p, rv.ROVParams)
    assert float(rv.thruster_forces(np.full(8, 10.0), p)[2]) == pytest.approx(7.0)  # thruster 3 at 0.7
    assert float(rv.rov_constants(p).B) == pytest.approx(float(rv.bluerov2_heavy().B) + 1.5)
    assert float(me.sensor_delay(p)) == pytest.approx(0.2)
    env = gym.make("ROVStationKeep-v0", params=p, backend=BACKEND)
    assert env.unwrapped.params.vehicle is p
    obs, _ = env.reset(seed=1)
    for _ in range(5):
        obs, *_ = env.step(env.action_space.sample())
    assert np.all(np.isfinite(obs))
    env.close()
    venv = gym.make_vec("ROVStationKeep-v0", num_envs=3, params=p)
    obs, _ = venv.reset(seed=0)
    obs, *_ = venv.step(np.zeros((3, 8), np.float32))
    assert obs.shape == (3,) + env.observation_space.shape and np.all(np.isfinite(obs))
    venv.close()


# --------------------------------------------------------------------------------------------- ROV
def _rov_actions(n: int, seed: int, scale: float = 0.3, hold: int = 5) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.repeat(rng.uniform(-scale, scale, (n // hold + 1, 8)), hold, axis=0)[:n].astype(np.float64)


def test_rov_thrust_factors_equal_scaled_commands_on_the_nominal_vehicle():
    # thrust = T_max c (linear in c), the lag is linear and the slew limit does not bind at these commands:
    # thruster i at factor k_i under command c_i moves the vehicle exactly as the nominal one under k_i c_i
    k = np.array([1.0, 0.8, 0.55, 1.0, 0.9, 1.0, 0.7, 1.0])
    A = _rov_actions(60, seed=4)
    _, X_cal = rollout("ROVStationKeep-v0", A, params=rov_cal(thrust_factor=k), **QUIET)
    _, X_nom = rollout("ROVStationKeep-v0", A * k, **QUIET)
    _, X_unc = rollout("ROVStationKeep-v0", A, **QUIET)
    assert np.max(np.abs(X_cal - X_nom)) < 1e-9
    assert np.max(np.abs(X_cal[:, :3] - X_unc[:, :3])) > 0.05  # the factors do change the motion


def test_rov_dead_band_swallows_small_thrust():
    A = np.full((30, 8), 0.02)  # 0.02 T_max (~1 N forward, ~0.8 N reverse) < 2 N dead band on every thruster
    _, X_cal = rollout("ROVStationKeep-v0", A, params=rov_cal(dead_band=2.0), **QUIET)
    _, X_zero = rollout("ROVStationKeep-v0", 0 * A, **QUIET)
    _, X_nom = rollout("ROVStationKeep-v0", A, **QUIET)
    assert np.max(np.abs(X_cal - X_zero)) < 1e-12
    assert np.max(np.abs(X_nom - X_zero)) > 1e-3


def test_rov_drifts_with_the_identified_current():
    # no thrust, no random current: the vehicle is carried until it moves with the water (relative velocity
    # -> 0, Fossen 2021 eq. 10.11), i.e. its NED horizontal velocity tends to current_ned
    c = np.array([0.2, -0.1, 0.0])
    A = np.zeros((400, 8))
    _, X = rollout("ROVStationKeep-v0", A, params=rov_cal(current_ned=c), bound=100.0, station_depth=6.0, **QUIET)
    from sixdof.dynamics.rotations import quat_to_rotmat

    v_ned = np.asarray(quat_to_rotmat(X[-1, 3:7])) @ X[-1, 7:10]
    assert np.allclose(v_ned[:2], c[:2], atol=0.004)
    _, X0 = rollout("ROVStationKeep-v0", A[:50], **QUIET)
    assert np.max(np.abs(X0[-1, 7:9])) < 0.05  # without it the vehicle only settles from its start speed


def test_rov_dvl_bias_and_sensor_delay_act_on_the_observations():
    A = _rov_actions(40, seed=5)
    O_nom, X_nom = rollout("ROVStationKeep-v0", A, **QUIET)
    b = np.array([0.05, -0.02, 0.01])
    O_b, X_b = rollout("ROVStationKeep-v0", A, params=rov_cal(velocity_bias=b), **QUIET)
    assert np.max(np.abs(X_b - X_nom)) < 1e-12  # a sensor effect: the motion is unchanged
    assert np.allclose(O_b[1:, 7:10] - O_nom[1:, 7:10], b, atol=1e-6)  # DVL channels (obs 7:10)
    assert np.allclose(O_b[:, :7], O_nom[:, :7], atol=1e-6)
    # delay of two whole steps: every measurement-derived entry (obs 0:16) is the nominal one 2 steps back
    O_d, X_d = rollout("ROVStationKeep-v0", A, params=rov_cal(sensor_delay=0.2), **QUIET)
    assert np.max(np.abs(X_d - X_nom)) < 1e-12
    assert np.allclose(O_d[3:, :16], O_nom[1:-2, :16], atol=1e-5)
    assert np.allclose(O_d[3:, 16:], O_nom[3:, 16:])  # the previous action is not delayed
    # a fractional delay interpolates: entries linear in the measurements are the mean of 2 and 3 steps back
    O_f, _ = rollout("ROVStationKeep-v0", A, params=rov_cal(sensor_delay=0.25), **QUIET)
    lin = [0, 1, 2] + list(range(7, 16))
    assert np.allclose(O_f[4:, lin], 0.5 * (O_nom[2:-2, lin] + O_nom[1:-3, lin]), atol=1e-5)


def _rov_env_data(thrust_factor: np.ndarray):
    A = _rov_actions(600, seed=6, scale=0.35, hold=10)
    _, X = rollout("ROVStationKeep-v0", A, params=rov_cal(thrust_factor=thrust_factor), thruster_lag=False,
                   bound=100.0, station_depth=6.0, **QUIET)
    U = np.stack([np.asarray(rv.command_to_thrust(a, rv.bluerov2_heavy())) for a in A])
    rng = np.random.default_rng(0)
    Xm = X[:-1].copy()
    Xm[:, 7:13] += 0.002 * rng.standard_normal((len(Xm), 6))  # a little sensor noise on the velocities
    return marine_data(Xm, U, 0.1, "rov", source="env:ROVStationKeep-v0")


def test_rov_env_data_identify_back_to_the_thruster_loss():
    """Close the loop: the calibrated env simulates a vehicle with thruster 3 at 0.6 thrust (60 s at 10 Hz,
    commands held 1 s); the grey-box model, fitted to the env's states and thrust commands, names that effect
    first and recovers the factor. (It then adds a ~17 ms sensor delay, on nominal data too: the env's
    500 N/s thrust slew limit delays each thrust step by about |df| / (2 x 500 N/s).)"""
    k = np.ones(8)
    k[2] = 0.6
    res = run_loop(MarineModel("rov"), _rov_env_data(k))
    assert res.effect_keys[0] == "thruster_loss@3"
    assert res.final_fit.values["thrust_factor_3"] == pytest.approx(0.6, abs=0.02)
    res0 = run_loop(MarineModel("rov"), _rov_env_data(np.ones(8)))
    assert not any(key.startswith("thruster_loss") for key in res0.effect_keys)


# --------------------------------------------------------------------------------------------- AUV
def _auv_params():
    env = gym.make("AUVDepth-v0", **QUIET)
    p = env.unwrapped.params
    env.close()
    return p


def test_auv_propeller_thrust_factor_equals_reduced_shaft_speed():
    # thrust factor k acts as the shaft-speed factor sqrt(k): k = 0.64 at cruise rpm == nominal at 0.8 rpm
    p = _auv_params()
    rpm = float(p.cruise_rpm)
    A = np.zeros((80, 1))
    cal = dataclasses.replace(p, vehicle=auv_cal(propeller_factor=0.64), cruise_rpm=rpm)
    _, X_cal = rollout("AUVDepth-v0", A, params=cal)
    _, X_nom = rollout("AUVDepth-v0", A, params=dataclasses.replace(p, cruise_rpm=0.8 * rpm))
    assert np.max(np.abs(X_cal - X_nom)) < 1e-8
    assert X_cal[-1, 7] < X_cal[0, 7] - 0.1  # the vehicle slows down from cruise speed


def test_auv_fin_dead_band_and_current():
    A = np.full((40, 1), 0.1)  # stern planes 0.1 x 20 deg = 0.035 rad < 0.05 rad dead band
    _, X_cal = rollout("AUVDepth-v0", A, params=auv_cal(dead_band=0.05), **QUIET)
    _, X_zero = rollout("AUVDepth-v0", 0 * A, **QUIET)
    _, X_nom = rollout("AUVDepth-v0", A, **QUIET)
    assert np.max(np.abs(X_cal - X_zero)) < 1e-12
    assert np.max(np.abs(X_nom - X_zero)) > 1e-3
    # the identified current sets the vehicle sideways (east) at its speed once the sway transient is over
    _, X_c = rollout("AUVDepth-v0", 0 * A, params=auv_cal(current_ned=np.array([0.0, 0.3, 0.0])), **QUIET)
    d_east = (X_c[-1, 1] - X_c[-11, 1]) - (X_zero[-1, 1] - X_zero[-11, 1])
    assert d_east == pytest.approx(0.3 * 1.0, abs=0.03)


# ------------------------------------------------------------------------------------- marine logs, CLI
def test_marine_csv_logs_run_through_the_cli(tmp_path, capsys):
    """ROV logs in the project CSV schema (as the simulator writes them): calibrate on an effect-free run,
    diagnose a run with thruster 5 at 0.6 thrust; a log lacking a thruster column is unusable (exit 2)."""
    from sixdof.identify.__main__ import main
    from sixdof.identify.csvlog import write_csv_log
    from sixdof.identify.marine_logs import marine_log, marine_log_data
    from sixdof.identify.logs import load_log
    from sixdof.identify.synthetic import simulate_marine

    paths = {}
    for name, eff, seed in (("normal", {}, 1), ("thruster5", {"thrust_factor_5": 0.6}, 2)):
        md = simulate_marine("rov", eff, seed=seed, duration=40.0)
        log = marine_log(md.inputs["x"], md.inputs["u"], 1.0 / md.fs, "rov", source=name)
        paths[name] = write_csv_log(log, tmp_path / f"{name}.csv", vehicle="rov")
    back = marine_log_data(load_log(paths["normal"]), "rov")
    assert back.n == md.n and np.allclose(back.inputs["u"], simulate_marine("rov", {}, seed=1, duration=40.0).inputs["u"])
    rc = main(["--vehicle", "rov", "--baseline", str(paths["normal"]), "--", str(paths["thruster5"]),
               "--out", str(tmp_path / "out"), "--no-plots", "--quiet"])
    assert rc == 0
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    assert rep["body_frame"] == "FRD" and rep["effects"][0]["key"] == "thruster_loss@5"
    assert rep["effects"][0]["thrust_factor"] == pytest.approx(0.6, abs=0.02)
    assert isinstance(load(tmp_path / "out" / "calibrated.json"), rv.ROVParams)
    # a log without thrust3 is reported, naming the column
    import pandas as pd

    df = pd.read_csv(paths["normal"]).drop(columns=["thrust3[N]"])
    bad = tmp_path / "bad.csv"
    df.to_csv(bad, index=False)
    capsys.readouterr()
    rc = main(["--vehicle", "rov", "--baseline", str(paths["normal"]), "--", str(bad), "--out",
               str(tmp_path / "out2"), "--no-plots", "--quiet"])
    assert rc == 2
    assert "thrust3" in capsys.readouterr().err


def test_auv_marine_log_round_trip_keeps_units(tmp_path):
    """AUV controls survive CSV in any convertible unit: a propeller column in rad/s reads back in rpm."""
    from sixdof.identify.csvlog import write_csv_log
    from sixdof.identify.marine_logs import marine_log, marine_log_data
    from sixdof.identify.logs import Signal, load_log
    from sixdof.identify.synthetic import simulate_marine

    md = simulate_marine("auv", {}, seed=0, duration=10.0)
    X, U = md.inputs["x"], md.inputs["u"]
    log = marine_log(X, U, 1.0 / md.fs, "auv")
    back = marine_log_data(load_log(write_csv_log(log, tmp_path / "auv.csv")), "auv")
    assert np.allclose(back.inputs["u"], U) and np.allclose(back.inputs["x"], X)
    t = log.signals["propeller"].t
    log.signals["propeller"] = Signal("propeller", t, U[:, 2] * 2 * np.pi / 60, "rad/s")
    back2 = marine_log_data(log, "auv")
    assert np.allclose(back2.inputs["u"][:, 2], U[:, 2])
    with pytest.raises(ValueError, match="must be"):
        marine_log(X, U[:, :2], 0.02, "auv")
