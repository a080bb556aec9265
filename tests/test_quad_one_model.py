"""The quad identification runs the dynamics' one model (issue 9).

(a) The full-state model's predicted channels are quad_derivative on the same states / inputs, for every effect,
    and the env realises the same model (one env step = quad_step with the identified params).
(b) Loop closure: env data with a weak rotor -> quad log CSV -> ``python -m sixdof.identify --vehicle quad`` ->
    the effect and its value -> the env with ``sixdof.identify.load`` reproduces the data's trajectory.
"""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import sixdof.envs  # noqa: F401  (registers the ids)
from sixdof.dynamics import quadcopter as qd
from sixdof.identify.quad_logs import quad_log, quad_log_data, quad_state_data
from sixdof.identify.quad_state_model import QuadStateModel

QUIET = dict(sensor_noise=False, wind=False)

EFFECTS = {
    "rotor_thrust_loss@3": {"thrust_factor_3": 0.8},
    "mass_change": {"mass_change": 0.0054},
    "com_offset": {"com_offset_x": 0.003, "com_offset_y": -0.002},
    "battery_thrust": {"battery_exponent": 1.5},
    "linear_drag": {"drag_linear_x": 0.02, "drag_linear_y": 0.01, "drag_linear_z": 0.03},
    "quadratic_drag": {"drag_quadratic_x": 0.01, "drag_quadratic_z": 0.02},
    "external_force": {"external_force_x": 0.01, "external_force_z": -0.02},
    "external_torque@z": {"external_torque_z": 2e-4},
    "ground_effect": {"ground_effect_gain": 6.0},
    "rotor_drag_moment": {"rotor_drag_moment": 1e-3},
}


def _traj(params, actions, seed=0, motor_lag=True, substeps=2, vbat=False):
    """Privileged env truth after each step: (n, 17) 13-state + rotor speeds [rad/s] (and (n,) battery V)."""
    env = gym.make("QuadHover-v0", params=params, motor_lag=motor_lag, substeps=substeps, **QUIET)
    _, info = env.reset(seed=seed)
    out, volts = [], []
    for a in actions:
        _, _, _, _, info = env.step(a)
        out.append(np.asarray(info["state"], dtype=float))
        volts.append(float(info["battery_voltage"]))
    env.close()
    return (np.array(out), np.array(volts)) if vbat else np.array(out)


@pytest.mark.parametrize("key", sorted(EFFECTS))
def test_state_model_is_quad_derivative_and_the_env(key):
    model = QuadStateModel()
    theta = model.theta_from(EFFECTS[key])
    p = model.vehicle_params(theta)
    rng = np.random.default_rng(1)
    actions = rng.uniform(-0.3, 0.3, (60, 4)).astype(np.float32)
    S, V = _traj(p, actions, motor_lag=False, substeps=1, vbat=True)  # one substep: one battery voltage a step
    X, W = S[:, :13], S[:, 13:]
    md = quad_state_data(X, W, 0.01, V)
    pred = model.predict(theta, md)
    ref = np.stack([qd.quad_derivative(X[k], W[k], p, vbat=V[k]) for k in range(X.shape[0])])
    np.testing.assert_allclose(pred, np.concatenate([ref[:, 3:6], ref[:, 10:13]], axis=1), rtol=1e-9, atol=1e-9)
    # the env realises the same model: with the rotor speeds held over the step (no motor lag), the env's
    # next state is quad_step (RK4) of the identified params with the step's battery voltage
    W_next = S[1:, 13:]
    for k in range(0, X.shape[0] - 1, 7):
        xn = qd.quad_step(X[k], W_next[k], p, 0.01, vbat=V[k + 1])
        np.testing.assert_allclose(xn, X[k + 1], rtol=1e-9, atol=1e-9)
    # and the effect is visible: the nominal prediction differs from the effect's
    assert np.max(np.abs(pred - model.predict(model.neutral(), md))) > 1e-3 or key == "battery_thrust"


def test_loop_closure_weak_rotor_cli_load_env(tmp_path):
    from sixdof.identify import load
    from sixdof.identify.__main__ import main
    from sixdof.identify.csvlog import write_csv_log

    true = QuadStateModel().vehicle_params({"thrust_factor_3": 0.8})
    rng = np.random.default_rng(3)
    actions = np.clip(rng.normal(0.0, 0.15, (400, 4)), -1, 1).astype(np.float32)
    logs = []
    for seed in (0, 1):
        S, V = _traj(true, actions, seed=seed, vbat=True)
        X, W = S[:, :13], S[:, 13:]
        log = quad_log(X, W, 0.01, V, source=f"env-seed{seed}")
        path = tmp_path / f"flight{seed}.csv"
        write_csv_log(log, path)
        logs.append(str(path))
    assert quad_log_data(quad_log(X, W, 0.01)).n == X.shape[0]
    rc = main(["--vehicle", "quad", "--baseline", logs[0], "--", logs[1], "--out", str(tmp_path / "out"),
               "--no-plots", "--quiet", "--max-effects", "2"])
    assert rc == 0
    cal = json.loads((tmp_path / "out" / "calibrated.json").read_text())
    keys = [e["key"] for e in cal["effects"]]
    assert keys[:1] == ["rotor_thrust_loss@3"], keys
    assert abs(cal["theta"]["thrust_factor_3"] - 0.8) < 0.01  # stated tolerance: 1 % of the factor
    p = load(tmp_path / "out" / "calibrated.json")
    assert type(p) is qd.QuadParams and "thrust_factor" in p.effects
    # the env with the loaded params reproduces the data's trajectory (same seed and actions, noise off)
    S_true = _traj(true, actions, seed=0)
    S_cal = _traj(p, actions, seed=0)
    S_nom = _traj(qd.crazyflie(), actions, seed=0)
    err_cal = np.max(np.abs(S_cal[:, :3] - S_true[:, :3]))
    err_nom = np.max(np.abs(S_nom[:, :3] - S_true[:, :3]))
    assert err_cal < 0.02 * err_nom, (err_cal, err_nom)  # open-loop random actions: errors grow with time
