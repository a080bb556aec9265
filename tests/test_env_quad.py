"""Quadcopter tasks: every documented episode end, action mapping, noise-free observations, backends."""

from __future__ import annotations

import math

import gymnasium as gym
import jax
import numpy as np
import pytest

import sixdof  # noqa: F401
from sixdof.dynamics import quadcopter as qd
from sixdof.envs.quad import QuadTask

QUIET = dict(sensor_noise=False, wind=False)


def _run(env, action, steps, seed=0):
    env.reset(seed=seed)
    for k in range(steps):
        obs, r, term, trunc, info = env.step(action)
        if term or trunc:
            return k + 1, obs, r, term, trunc, info
    return steps, obs, r, term, trunc, info


def test_motors_off_crashes_into_the_ground():
    env = gym.make("QuadHover-v0")
    k, obs, r, term, trunc, info = _run(env, np.full(4, -1.0, np.float32), 400)
    assert term and not trunc and info["crashed"] == 1.0
    assert r <= -9.0  # crash penalty
    assert np.all(np.isfinite(obs))


def test_full_thrust_leaves_the_bounds():
    env = gym.make("QuadHover-v0")
    k, obs, r, term, trunc, info = _run(env, np.ones(4, np.float32), 400)
    assert term and info["out_of_bounds"] == 1.0 and info["crashed"] == 0.0


def test_differential_thrust_flips_the_vehicle():
    env = gym.make("QuadHover-v0")
    # M3, M4 (left) full, M1, M2 (right) off: a large positive roll torque
    k, obs, r, term, trunc, info = _run(env, np.array([-1.0, -1.0, 1.0, 1.0], np.float32), 400)
    assert term and info["flipped"] == 1.0


def test_waypoint_success_ends_the_episode_with_bonus():
    env = gym.make("QuadWaypoint-v0", tolerance=5.0, bound=20.0)  # acceptance radius 7.5 m: reached each step
    env.reset(seed=0)
    for k in range(4):
        obs, r, term, trunc, info = env.step(np.full(4, -0.1, np.float32))
    assert term and info["success"] == 1.0 and info["waypoint_index"] == 4.0
    assert r > 9.0


def test_time_limit_truncates():
    env = gym.make("QuadHover-v0", max_episode_steps=7)
    k, *_, term, trunc, info = _run(env, np.full(4, -0.1, np.float32), 50)
    assert k == 7 and trunc and not term and not info["diverged"]


def test_noise_free_observation_is_the_truth():
    env = gym.make("QuadTrack-v0", **QUIET)
    obs, info = env.reset(seed=3)
    task = env.unwrapped.task
    for _ in range(5):
        obs, r, term, trunc, info = env.step(np.full(4, -0.1, np.float32))
    x = info["state"][:13]
    st = env.unwrapped.state
    target, target_vel = task._reference(st.task, st.params, st.task.time)
    np.testing.assert_allclose(obs[0:3], x[0:3] - np.asarray(target), atol=1e-5)
    np.testing.assert_allclose(obs[3:6], x[3:6] - np.asarray(target_vel), atol=1e-5)
    w, xq, yq, zq = x[6:10]
    R = np.array([[1 - 2 * (yq**2 + zq**2), 2 * (xq * yq - zq * w), 2 * (xq * zq + yq * w)],
                  [2 * (xq * yq + zq * w), 1 - 2 * (xq**2 + zq**2), 2 * (yq * zq - xq * w)],
                  [2 * (xq * zq - yq * w), 2 * (yq * zq + xq * w), 1 - 2 * (xq**2 + yq**2)]])
    np.testing.assert_allclose(obs[6:15], R.ravel(), atol=1e-5)
    np.testing.assert_allclose(obs[15:18], x[10:13], atol=1e-5)
    # figure-8 reference velocity is the derivative of the reference position
    p = st.params
    w8 = 2 * math.pi / p.track_period
    ph = w8 * float(st.task.time) + float(st.task.track_phase)
    A = p.track_radius
    np.testing.assert_allclose(obs[22:25], [A * w8 * math.cos(ph), A * w8 * math.cos(2 * ph), 0.0], atol=1e-5)


def test_rotor_speed_action_mapping_and_motor_lag():
    env = gym.make("QuadHover-v0", **QUIET)
    _, info0 = env.reset(seed=0)
    v = qd.crazyflie()
    a = np.array([-0.5, 0.0, 0.2, 0.6], np.float32)
    w_cmd = float(v.w_max) * np.sqrt((a + 1) / 2)
    outs = []
    for _ in range(5):
        *_, info = env.step(a)
        outs.append(info["state"][13:17])
    # from the hover speed w0 the exact first-order lag gives w(t) = w_cmd + (w0 - w_cmd) exp(-t / tau)
    w0 = info0["state"][13:17]  # rotors start at the hover speed of the initial altitude
    assert np.allclose(w0, w0[0])
    t = 0.01 * np.arange(1, 6)
    expected = w_cmd[None] + (w0[None] - w_cmd[None]) * np.exp(-t[:, None] / float(v.motor_tau))
    np.testing.assert_allclose(np.asarray(outs), expected, rtol=1e-6)


def test_ctbr_tracks_a_yaw_rate_command():
    env = gym.make("QuadHover-v0", control="ctbr", **QUIET, start_rate=0.0, start_tilt=0.0, start_speed=0.0)
    env.reset(seed=0)
    v = qd.crazyflie()
    frac_hover = float(v.mass) * 9.81 / (4 * float(v.k_T) * float(v.w_max) ** 2)
    cmd = 1.5  # rad/s
    a = np.array([2 * frac_hover - 1, 0.0, 0.0, cmd / 6.0], np.float32)
    for _ in range(100):
        *_, info = env.step(a)
    om = info["state"][10:13]
    assert om[2] == pytest.approx(cmd, rel=0.1)
    assert abs(om[0]) < 0.1 and abs(om[1]) < 0.1


def test_iris_vehicle_hovers_with_its_hover_action():
    env = gym.make("QuadHover-v0", vehicle="iris", **QUIET, start_speed=0.0, start_tilt=0.0, start_rate=0.0)
    env.reset(seed=1)
    v = qd.iris()
    a_h = 2 * (float(qd.hover_rotor_speed(v)) / float(v.w_max)) ** 2 - 1
    for _ in range(50):
        *_, info = env.step(np.full(4, a_h, np.float32))
    assert np.abs(info["state"][3:6]).max() < 0.05  # no drift without wind


@pytest.mark.parametrize("mode", ["hover", "waypoint", "track"])
def test_numpy_and_jax_task_agree_given_the_same_samples(mode):
    task = QuadTask(mode=mode)
    p = task.default_params()
    rng = np.random.default_rng(0)
    rn, ru = task.reset_noise(p)
    sn, su = task.step_noise(p)
    n0, u0 = rng.standard_normal(rn), rng.uniform(size=ru)
    s_np, o_np = task.reset(p, n0, u0)
    s_jx, o_jx = jax.jit(task.reset)(p, n0, u0)
    np.testing.assert_allclose(o_np, o_jx, rtol=1e-9, atol=1e-12)
    step = jax.jit(task.step)
    for k in range(30):
        a = rng.uniform(-0.4, 0.2, 4)
        n, u = rng.standard_normal(sn), rng.uniform(size=su)
        r_np = task.step(s_np, a, p, n, u)
        r_jx = step(s_jx, a, p, n, u)
        np.testing.assert_allclose(r_np.obs, r_jx.obs, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(r_np.reward, r_jx.reward, rtol=1e-9, atol=1e-12)
        s_np, s_jx = r_np.state, r_jx.state
    np.testing.assert_allclose(s_np.x, s_jx.x, rtol=1e-9, atol=1e-12)


def test_domain_randomization_kwarg_changes_mass_per_episode():
    env = gym.make("QuadHover-v0", randomize={"vehicle.mass": 0.2})
    masses = set()
    for seed in range(4):
        env.reset(seed=seed)
        m = float(env.unwrapped.state.params.vehicle.mass)
        assert 0.027 * 0.8 <= m <= 0.027 * 1.2
        masses.add(m)
    assert len(masses) == 4
    venv = gym.make_vec("QuadHover-v0", num_envs=3, randomize={"vehicle.mass": 0.2})
    venv.reset(seed=0)
    vm = np.asarray(venv.state.params.vehicle.mass)
    env.reset(seed=1)
    assert vm[1] == pytest.approx(float(env.unwrapped.state.params.vehicle.mass))
    with pytest.raises(ValueError, match="no parameter"):
        gym.make("QuadHover-v0", randomize={"vehicle.mas": 0.1})


def test_invalid_task_options_raise():
    with pytest.raises(ValueError, match="control"):
        gym.make("QuadHover-v0", control="pwm")
    with pytest.raises(ValueError, match="vehicle"):
        gym.make("QuadHover-v0", vehicle="dji")


def test_vehicle_params_alone_replace_the_default_vehicle():
    v = qd.crazyflie(mass=0.031, motor_tau=0.04)
    env = gym.make("QuadHover-v0", params=v)
    env.reset(seed=0)
    p = env.unwrapped.state.params
    assert float(p.vehicle.mass) == pytest.approx(0.031)
    np.testing.assert_allclose(np.asarray(p.motor.tau), 0.04)  # motor model rebuilt from the new vehicle
    with pytest.raises(ValueError, match="params must be a QuadTaskParams or QuadParams"):
        gym.make("QuadHover-v0", params=3)


def test_vehicle_params_with_effects_act_in_the_env():
    nominal = gym.make("QuadHover-v0", **QUIET)
    weak = qd.crazyflie(effects={"thrust_factor": [1.0, 1.0, 0.6, 1.0]})
    faulty = gym.make("QuadHover-v0", params=weak, **QUIET)
    a = np.full(4, -0.1, np.float32)
    nominal.reset(seed=0)
    faulty.reset(seed=0)
    for _ in range(20):
        *_, i_nom = nominal.step(a)
        *_, i_flt = faulty.step(a)
    # M3 (back-left) weak: the vehicle rolls left (tau_x < 0) and pitches nose-up (tau_y < 0)
    d_om = i_flt["state"][10:13] - i_nom["state"][10:13]
    assert d_om[0] < -0.5 and d_om[1] < -0.5
    same = gym.make("QuadHover-v0", params=qd.crazyflie(effects={}), **QUIET)  # no effect: identical to nominal
    same.reset(seed=0)
    nominal.reset(seed=0)
    for _ in range(20):
        *_, i_s = same.step(a)
        *_, i_n = nominal.step(a)
    np.testing.assert_array_equal(i_s["state"], i_n["state"])


def test_vehicle_keyword_takes_a_name_only():
    with pytest.raises(ValueError, match="params="):
        gym.make("QuadHover-v0", vehicle=qd.crazyflie())


def test_battery_voltage_sags_under_load_and_drops_with_charge():
    env = gym.make("QuadHover-v0", **QUIET)
    env.reset(seed=0)
    bat = env.unwrapped.state.params.battery
    *_, hover = env.step(np.full(4, -0.1, np.float32))
    *_, full = env.step(np.full(4, 0.6, np.float32))
    assert float(bat.v_full) > hover["battery_voltage"] > full["battery_voltage"]
    low = gym.make("QuadHover-v0", battery_soc0=0.2, **QUIET)
    low.reset(seed=0)
    *_, i_low = low.step(np.full(4, -0.1, np.float32))
    assert i_low["battery_voltage"] < hover["battery_voltage"] - 0.5 * (float(bat.v_full) - float(bat.v_empty))
