"""Marine identification runs the dynamics' one model (issue 9): MarineModel predicts with the vehicle's own
derivative on the params that :func:`sixdof.identify.mapping.params_from_theta` builds, and the loop closes
through the env: env data with an effect -> CSV log -> ``python -m sixdof.identify`` -> calibrated.json ->
``sixdof.identify.load`` -> the env with the loaded params reproduces the data.
"""

from __future__ import annotations

import json
import os

import gymnasium as gym
import numpy as np
import pytest

import sixdof.envs  # noqa: F401  (registers the ids)
from sixdof.dynamics import auv as av
from sixdof.dynamics import marine_effects as me
from sixdof.dynamics import rov as rv
from sixdof.identify.marine_logs import marine_data, marine_log
from sixdof.identify.marine_model import MarineModel

ENV = {"rov": "ROVStationKeep-v0", "auv": "AUVDepth-v0"}
QUIET = dict(sensor_noise=False, sensor_timing=False, current=False)
ENV_KW = {"rov": dict(bound=100.0, station_depth=6.0), "auv": dict(actuators=("rudder", "stern", "propeller"))}
N_U = {"rov": 8, "auv": 3}
LONG = os.environ.get("SIXDOF_LONG_TESTS") == "1"

#: per effect: (vehicle params effects, the same in MarineModel parameters)
COMMON = {
    "current_ned": ({"current_ned": [0.2, -0.1, 0.0]}, {"current_n": 0.2, "current_e": -0.1}),
    "buoyancy_offset": ({"buoyancy_offset": 3.0}, {"buoyancy_offset": 3.0}),
    "cg_offset": ({"cg_offset": [0.01, -0.005, 0.008]}, {"cg_offset_x": 0.01, "cg_offset_y": -0.005, "cg_offset_z": 0.008}),
    "cb_offset": ({"cb_offset": [-0.01, 0.005, -0.01]}, {"cb_offset_x": -0.01, "cb_offset_y": 0.005, "cb_offset_z": -0.01}),
    "added_mass_scale": ({"added_mass_scale": 1.5}, {"added_mass_scale": 1.5}),
    "damping_linear_scale": ({"damping_linear_scale": 2.0}, {"damping_linear_scale": 2.0}),
    "damping_quadratic_scale": ({"damping_quadratic_scale": 0.6}, {"damping_quadratic_scale": 0.6}),
    "velocity_bias": ({"velocity_bias": [0.05, -0.02, 0.01]},
                      {"velocity_bias_u": 0.05, "velocity_bias_v": -0.02, "velocity_bias_w": 0.01}),
    "sensor_delay": ({"sensor_delay": 0.2}, {"sensor_delay": 0.2}),  # two whole control steps of 0.1 s
}
CASES = {
    "rov": {**COMMON,
            "dead_band": ({"dead_band": 2.0}, {"dead_zone": 2.0}),
            "thrust_factor": ({"thrust_factor": [1, 1, 1, 1, 0.7, 1, 1, 1]}, {"thrust_factor_5": 0.7})},
    "auv": {**COMMON,
            "dead_band": ({"dead_band": 0.03}, {"dead_zone": 0.03}),
            "fin_effectiveness": ({"fin_effectiveness": [0.7, 1.2]},
                                  {"fin_effectiveness_rudder": 0.7, "fin_effectiveness_stern": 1.2}),
            "propeller_factor": ({"propeller_factor": 0.8}, {"thrust_factor_1": 0.8}),
            "hull_lift_scale": ({"hull_lift_scale": 1.5}, {"hull_lift_scale": 1.5})},
}


def nominal(vehicle: str):
    return rv.bluerov2_heavy() if vehicle == "rov" else av.remus100()


def with_effects(vehicle: str, effects: dict):
    import dataclasses

    return dataclasses.replace(nominal(vehicle), effects=effects)


def derivative(vehicle: str, x, u, p) -> np.ndarray:
    return np.asarray((rv.rov_derivative if vehicle == "rov" else av.auv_derivative)(x, u, p))


def actions(vehicle: str, n: int, seed: int, scale: float, hold: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.repeat(rng.uniform(-scale, scale, (n // hold + 1, N_U[vehicle])), hold, axis=0)[:n]


def rollout(vehicle: str, params, A: np.ndarray, seed: int = 0, backend: str = "numpy", **kw):
    """(true 13-states (T+1, 13), actuator outputs (T+1, m)) from ``info["state"]`` of the env."""
    env = gym.make(ENV[vehicle], params=params, backend=backend, **QUIET, **ENV_KW[vehicle], **kw)
    _, info = env.reset(seed=seed)
    S = [info["state"]]
    for a in A:
        _, _, term, trunc, info = env.step(np.asarray(a, dtype=np.float32))
        assert not (term or trunc)
        S.append(info["state"])
    env.close()
    S = np.asarray(S, dtype=np.float64)
    return S[:, :13], S[:, 13:13 + N_U[vehicle]]


# ------------------------------------------------------------------ (a) the model is the dynamics' derivative
_MODELS: dict[str, MarineModel] = {}


@pytest.mark.parametrize("vehicle,effect", [(v, e) for v in ("rov", "auv") for e in CASES[v]])
def test_marine_model_predicts_the_dynamics_derivative(vehicle, effect):
    """On env data (noise off) with one effect, MarineModel.predict equals the vehicle's derivative on the env's
    params at the true states, with the inputs the model pairs with a measured sample: u at t_k - d - dt/2
    (zero-order-held controls vs the central-difference nu_dot), here the mean of two held samples."""
    eff, theta = CASES[vehicle][effect]
    p = with_effects(vehicle, eff)
    model = _MODELS.setdefault(vehicle, MarineModel(vehicle))
    # the one mapping: the model's parameters give exactly the env's vehicle params
    q = model.vehicle_params(theta)
    assert set(q.effects) == set(p.effects)
    for k in p.effects:
        np.testing.assert_array_equal(np.asarray(q.effects[k], dtype=float), np.asarray(p.effects[k], dtype=float))
    X, U = rollout(vehicle, p, actions(vehicle, 24, seed=1, scale=0.5, hold=3))
    dt = 0.1
    # the sensors of the dynamics: DVL bias on the velocities, delay d = 2 dt (an integer shift)
    Xm = X.copy()
    Xm[:, 7:13] = np.asarray(me.measured_velocity(X[:, 7:13], p))
    j = int(round(float(me.sensor_delay(p)) / dt))
    Xm = Xm[np.clip(np.arange(len(X)) - j, 0, None)]
    md = marine_data(Xm, U, dt, vehicle)
    pred = model.predict(model.theta_from(theta), md)
    ks = np.arange(j + 1, len(X))
    ref = np.stack([derivative(vehicle, X[k - j], 0.5 * (U[k - j] + U[k - j - 1]), p)[7:13] for k in ks])
    np.testing.assert_allclose(pred[ks], ref, rtol=0.0, atol=1e-9 * max(1.0, np.abs(ref).max()))
    # and the effect matters: the nominal prediction differs (sensor effects: on the data pairing)
    nom = model.predict(model.neutral(), md)[ks]
    assert np.max(np.abs(nom - ref)) > 1e-4


# ------------------------------------------------------------------------------- (b) loop closure via the CLI
def _cli(vehicle: str, X: np.ndarray, U: np.ndarray, dt: float, tmp_path) -> dict:
    from sixdof.identify.__main__ import main
    from sixdof.identify.csvlog import write_csv_log

    path = write_csv_log(marine_log(X, U, dt, vehicle, source="env"), tmp_path / f"{vehicle}_env.csv", vehicle=vehicle)
    rc = main(["--vehicle", vehicle, "--baseline", str(path), "--out", str(tmp_path / "out"), "--no-plots", "--quiet"])
    assert rc == 0
    return json.loads((tmp_path / "out" / "calibrated.json").read_text())


def test_rov_env_thruster_loss_closes_the_loop(tmp_path):
    """ROV env with thruster 5 at 0.7 thrust (60 s at 10 Hz, commands held 1 s, thruster lag off) -> CSV ->
    CLI calibration: thruster_loss@5 is found first with factor 0.7 +- 0.02; the env with the loaded params
    reproduces the data's trajectory (same seed, actions, noise off) within 7 % of the deviation of the
    nominal vehicle (and within 0.1 m / 0.02 m/s). (The env's 500 N/s thrust slew limit ramps each thrust step
    inside the 0.1 s step, where the identification pairs one held sample with it: the fit absorbs that as a
    ~23 ms sensor delay, a sensor effect that leaves the trajectory alone, and as 1.5 % added mass and 1.3 %
    linear damping, which leave 5.7 % of the nominal deviation; measured 2026-12-23.)"""
    import sixdof.identify as si

    k = np.ones(8)
    k[4] = 0.7
    p_true = with_effects("rov", {"thrust_factor": k})
    A = actions("rov", 600, seed=6, scale=0.35, hold=10)
    X, F = rollout("rov", p_true, A, seed=2, thruster_lag=False)
    cal = _cli("rov", X[:-1], F[1:], 0.1, tmp_path)  # the force held over step k is the output after it
    keys = [e["key"] for e in cal["effects"]]
    assert keys[0] == "thruster_loss@5"
    assert cal["theta"]["thrust_factor_5"] == pytest.approx(0.7, abs=0.02)
    p = si.load(tmp_path / "out" / "calibrated.json")
    assert type(p) is rv.ROVParams and float(p.effects["thrust_factor"][4]) == pytest.approx(0.7, abs=0.02)
    X_cal, _ = rollout("rov", p, A, seed=2, thruster_lag=False)
    X_nom, _ = rollout("rov", nominal("rov"), A, seed=2, thruster_lag=False)
    for sl, tol in ((slice(0, 3), 0.1), (slice(7, 10), 0.02)):
        err = np.max(np.abs(X_cal[:, sl] - X[:, sl]))
        err_nom = np.max(np.abs(X_nom[:, sl] - X[:, sl]))
        assert err < tol and err < 0.07 * err_nom, (sl, err, err_nom)


@pytest.mark.skipif(not LONG, reason="AUV loop (JIT compiles per fold) takes ~70 s; set SIXDOF_LONG_TESTS=1")
def test_auv_env_current_closes_the_loop(tmp_path):
    """AUV env (rudder, stern planes and propeller commanded, 50 s at 10 Hz, commands held 1 s) in a constant
    current of (0.3, -0.2, 0) m/s NED carried by the vehicle params -> CSV -> CLI calibration: ocean_current
    is found first with both components within 0.03 m/s; the env with the loaded params reproduces the
    trajectory within 5 % of the nominal vehicle's deviation (and within 0.5 m). (The loop also adds a ~40 ms
    sensor delay: the actuator outputs are lagged, not held, against the model's zero-order-hold pairing.)"""
    import sixdof.identify as si

    c = np.array([0.3, -0.2, 0.0])
    p_true = with_effects("auv", {"current_ned": c})
    A = actions("auv", 500, seed=3, scale=0.3, hold=10)
    A[:, 2] = 0.3 * A[:, 2]  # propeller: around cruise
    X, U = rollout("auv", p_true, A, seed=2)
    cal = _cli("auv", X[:-1], U[1:], 0.1, tmp_path)
    keys = [e["key"] for e in cal["effects"]]
    assert keys[0] == "ocean_current"
    assert cal["theta"]["current_n"] == pytest.approx(c[0], abs=0.03)
    assert cal["theta"]["current_e"] == pytest.approx(c[1], abs=0.03)
    p = si.load(tmp_path / "out" / "calibrated.json")
    assert type(p) is av.AUVParams and "current_ned" in p.effects
    X_cal, _ = rollout("auv", p, A, seed=2)
    X_nom, _ = rollout("auv", nominal("auv"), A, seed=2)
    err = np.max(np.abs(X_cal[:, :3] - X[:, :3]))
    err_nom = np.max(np.abs(X_nom[:, :3] - X[:, :3]))
    assert err < 0.5 and err < 0.05 * err_nom, (err, err_nom)


def test_synthetic_marine_plant_is_the_vehicle_step():
    """simulate_marine's noise-free data are rov_step on the params with the true effects (thrust factor and
    buoyancy), seen through the dynamics' DVL bias."""
    from sixdof.identify.synthetic import simulate_marine

    eff = {"thrust_factor_3": 0.6, "buoyancy_offset": 2.0, "velocity_bias_u": 0.04}
    md = simulate_marine("rov", eff, seed=0, duration=4.0, noise_scale=0.0)
    p = with_effects("rov", {"thrust_factor": [1, 1, 0.6, 1, 1, 1, 1, 1], "buoyancy_offset": 2.0,
                             "velocity_bias": [0.04, 0.0, 0.0]})
    X, U = md.inputs["x"], md.inputs["u"]
    x = X[0].copy()
    x[7:10] -= [0.04, 0.0, 0.0]
    for k in range(len(X) - 1):
        x = np.asarray(rv.rov_step(x, U[k], p, 0.02))
        meas = x.copy()
        meas[7:13] = np.asarray(me.measured_velocity(x[7:13], p))
        np.testing.assert_allclose(X[k + 1], meas, atol=1e-9)
