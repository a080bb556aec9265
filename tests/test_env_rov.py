"""ROVStationKeep-v0 specific behaviour: model consistency, action mapping, sensors, episode ends, parity, control.

Generic checks (check_env, determinism, vector parity) are in tests/test_envs.py. Most tests here use the numpy
backend (no compile); the numpy/JAX parity test jits the task functions once.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sixdof.dynamics import rov as rv
from sixdof.dynamics.integrators import rk4_step
from sixdof.dynamics.rotations import quat_normalize, quat_to_euler, quat_to_rotmat
from sixdof.envs.rov import ROVStationKeepEnv, ROVTask

UP = np.array([0, 0, 0, 0, -1.0, -1.0, -1.0, -1.0])  # vertical thrusters reversed: force up (-z)


def _normalised(f, vehicle):
    """Thruster forces [N] -> normalised commands (inverse of the T200 mapping a -> f)."""
    return np.clip(np.where(f >= 0, f / vehicle.thrust_max, f / -vehicle.thrust_min), -1.0, 1.0)


_V = rv.bluerov2_heavy()
# full surge: the largest pure surge wrench (113.7 N) through the allocation (the horizontal thrusters sit
# 8.5 cm below the CG, so surge alone would pitch the vehicle over; the allocation trims it with the verticals)
SURGE = _normalised(rv.allocate(np.array([113.7, 0, 0, 0, 0, 0]), _V), _V)


def _quiet(**kw):
    """numpy env without noise, sensor timing effects or current unless asked for."""
    base = dict(backend="numpy", sensor_noise=False, sensor_timing=False, current=False)
    base.update(kw)
    return ROVStationKeepEnv(**base)


# --- model -------------------------------------------------------------------------------------------------


def test_rov_step_with_constants_matches_rk4_of_the_full_model():
    """rov_step (precomputed constants, vector-form derivative, staged RK4) equals RK4 of the assembled
    Fossen model (marine.marine_derivative with coriolis_from_mass, restoring_forces, current_in_body)."""
    from sixdof.dynamics import marine

    rng = np.random.default_rng(0)
    p = dataclasses.replace(rv.bluerov2_heavy(), r_g=np.array([0.01, -0.02, 0.03]), r_b=np.array([0.0, 0.01, -0.02]),
                            added_mass=np.array([6.0, 7.0, 18.0, 0.2, 0.15, 0.25]))
    M_RB = np.asarray(marine.rigid_body_mass_matrix(p.mass, p.r_g, p.inertia))
    M_A = np.diag(p.added_mass)
    B_T = np.asarray(rv.allocation_matrix(p))

    def full(x, f, vc, ac):
        nu_c, nu_c_dot = marine.current_in_body(x[3:7], x[10:13], vc, ac)
        nu_r = x[7:13] - nu_c
        damping = (p.damping_linear + p.damping_quadratic * np.abs(nu_r)) * nu_r
        g = marine.restoring_forces(x[3:7], p.W, p.B, p.r_g, p.r_b)
        return marine.marine_derivative(x, B_T @ np.clip(f, p.thrust_min, p.thrust_max), M_RB, M_A, damping, g,
                                        nu_c, nu_c_dot, np.linalg.inv(M_RB + M_A))

    c = rv.rov_constants(p)
    for _ in range(20):
        x = np.r_[rng.normal(size=3), quat_normalize(rng.normal(size=4)), rng.normal(size=6)]
        f = rng.uniform(-60, 60, size=8)  # beyond the limits: both saturate
        vc, ac = rng.normal(size=3), rng.normal(size=3)
        ref = full(x, f, vc, ac)
        np.testing.assert_allclose(rv.rov_derivative(x, f, p, vc, ac), ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
        ref_step = quat_normalize(rk4_step(lambda y: full(y, f, vc, ac), x, 0.02)[3:7])
        got = rv.rov_step(x, f, p, 0.02, vc, ac, consts=c)
        want = rk4_step(lambda y: full(y, f, vc, ac), x, 0.02)
        np.testing.assert_allclose(got[7:], want[7:], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(got[3:7], ref_step, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(got[:3], want[:3], rtol=1e-12, atol=1e-12)


# --- actions -----------------------------------------------------------------------------------------------


def test_action_mapping_zero_full_forward_full_reverse():
    task = ROVTask()
    p = task.default_params()
    np.testing.assert_array_equal(task.thrust_command(np.zeros(8), p), np.zeros(8))
    np.testing.assert_allclose(task.thrust_command(np.ones(8), p), rv.T200_MAX_FORWARD_16V)
    np.testing.assert_allclose(task.thrust_command(-np.ones(8), p), rv.T200_MAX_REVERSE_16V)
    # through the env: the thrust output (info["state"][13:21]) reaches the command; without the lag only the
    # 500 N/s slew limit remains: +-1 is reached after two 0.1 s steps (50 N per step)
    env = _quiet(thruster_lag=False)
    env.reset(seed=0)
    for a, target in ((np.ones(8), 51.5), (-np.ones(8), -40.2), (np.zeros(8), 0.0)):
        thrust = []
        for _ in range(3):
            thrust.append(env.step(a)[4]["state"][13:21])
        assert np.all(np.abs(np.diff(np.r_[[thrust[0]], thrust], axis=0)) <= 50.0 + 1e-9)
        np.testing.assert_allclose(thrust[-1], target, atol=1e-12)
    # with the first-order lag (tau = 0.1 s): exponential approach, no overshoot
    env = _quiet()
    env.reset(seed=0)
    out = np.array([env.step(np.ones(8))[4]["state"][13] for _ in range(40)])
    assert np.all(np.diff(out) >= 0) and out[-1] <= 51.5 and out[-1] == pytest.approx(51.5, rel=1e-9)
    assert out[1] < 50.0  # slower than the bare slew limit


def test_wrench_control_gives_the_scaled_wrench_and_keeps_direction_when_saturated():
    task = ROVTask(control="wrench")
    p = task.default_params()
    B = np.asarray(rv.allocation_matrix(p.vehicle))
    wmax = np.asarray(p.wrench_max)
    assert task.action_size == 6 and task.obs_size == 22
    np.testing.assert_array_equal(task.thrust_command(np.zeros(6), p), np.zeros(8))
    for i in range(6):
        for sign in (1.0, -1.0, 0.3):
            a = np.zeros(6)
            a[i] = sign
            f = task.thrust_command(a, p)
            assert np.all(f <= p.vehicle.thrust_max + 1e-9) and np.all(f >= p.vehicle.thrust_min - 1e-9)
            np.testing.assert_allclose(B @ f, a * wmax, atol=1e-9)
    a = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 1.0])  # infeasible: scaled down along the same direction
    w = B @ task.thrust_command(a, p)
    s = w / (a * wmax + (a == 0))
    assert 0 < s[0] < 1 and np.allclose(s[[0, 1, 2, 5]], s[0]) and np.allclose(w[[3, 4]], 0, atol=1e-9)


# --- observations ------------------------------------------------------------------------------------------


def _expected_obs(truth, truth_prev, station, psi_ref, prev_action, dt):
    p, q, nu = truth[0:3], truth[3:7], truth[7:13]
    psi = quat_to_euler(q)[2]
    e = p - station
    c, s = np.cos(psi), np.sin(psi)
    R1, R0 = quat_to_rotmat(q), quat_to_rotmat(truth_prev[3:7])
    f = R1.T @ ((R1 @ nu[0:3] - R0 @ truth_prev[7:10]) / dt - np.array([0.0, 0.0, 9.81]))
    return np.r_[e, c * e[0] + s * e[1], -s * e[0] + c * e[1], np.sin(psi - psi_ref), np.cos(psi - psi_ref),
                 nu[0:3], nu[3:6], f / 9.81, prev_action]


def test_without_noise_and_timing_the_observation_is_the_truth():
    env = _quiet(current=True, current_speed_min=0.2)
    obs, info = env.reset(seed=3)
    st = env.state.task
    rng = np.random.default_rng(1)
    prev = info["state"]
    for _ in range(25):
        a = rng.uniform(-0.5, 0.5, 8)
        obs, r, term, trunc, info = env.step(a)
        exp = _expected_obs(info["state"], prev, np.asarray(st.station), float(st.psi_ref), a.astype(np.float32), 0.1)
        np.testing.assert_allclose(obs, exp, rtol=1e-5, atol=2e-6)
        assert -0.15 <= r <= 1.0 and not term  # documented per-step reward bounds
        prev = info["state"]
    assert info["current_speed"] > 0.1  # the current was on


def test_sensor_rates_latency_and_noise():
    # noise off, timing on: the 1 Hz USBL fix holds for 10 steps and lags by its 0.2 s latency (2 steps)
    env = _quiet(sensor_timing=True)
    env.reset(seed=0)
    st = env.state.task
    north, truth_north = [], []
    for _ in range(40):
        obs, _, _, _, info = env.step(SURGE * 0.5)
        north.append(obs[0])
        truth_north.append(info["state"][0] - float(st.station[0]))
    north, truth_north = np.array(north), np.array(truth_north)
    changes = np.flatnonzero(np.diff(north) != 0) + 1
    np.testing.assert_array_equal(np.diff(changes), 10)
    # a fix taken on step k (0-based, every 10 steps from the first) appears on step k + 2
    for k in changes:
        assert north[k] == pytest.approx(truth_north[k - 2], abs=1e-6)
    # noise on: the observation differs from the truth but stays close (USBL ~0.15 m, gyro ~1e-3 rad/s)
    env = ROVStationKeepEnv(backend="numpy", sensor_timing=False, current=False)
    env.reset(seed=0)
    st = env.state.task
    d = []
    for _ in range(50):
        obs, _, _, _, info = env.step(np.zeros(8))
        d.append(obs[0:2] - (info["state"][0:2] - np.asarray(st.station[0:2])))
    d = np.array(d)
    assert 0.05 < d.std() < 0.5


# --- episode ends ------------------------------------------------------------------------------------------


def test_full_surge_leaves_the_bound_and_terminates_with_penalty():
    env = _quiet()
    env.reset(seed=0)
    for k in range(200):
        obs, r, term, trunc, info = env.step(SURGE)
        if term or trunc:
            break
    assert term and not trunc and not info["diverged"]
    assert info["out_of_bounds"] == 1.0 and info["broached"] == 0.0 and info["position_error"] > 3.0
    assert r < -9.0 and info["speed"] > 0.5


def test_pushing_up_broaches_the_surface():
    env = _quiet(station_depth=0.6, bound=5.0)
    env.reset(seed=0)
    for k in range(200):
        obs, r, term, trunc, info = env.step(UP)
        if term or trunc:
            break
    assert term and not trunc and info["broached"] == 1.0 and info["out_of_bounds"] == 0.0
    assert info["state"][2] < 0.13


def test_huge_current_diverges_and_truncates_with_finite_observation():
    env = _quiet(current=True, current_speed=1e3, current_speed_min=1e3)
    obs0, _ = env.reset(seed=0)
    obs, r, term, trunc, info = env.step(np.zeros(8))
    assert trunc and not term and info["diverged"] and r == -10.0
    np.testing.assert_array_equal(obs, obs0)  # the last valid observation
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(info["state"]))


# --- reproducibility, randomisation, numpy/JAX parity ------------------------------------------------------


def test_reset_seed_reproduces_current_and_noise_numpy_backend():
    def roll(seed):
        env = ROVStationKeepEnv(backend="numpy", randomize={"vehicle.mass": 0.2})
        out = [env.reset(seed=seed)[0]]
        out += [env.step(np.full(8, 0.1))[0] for _ in range(15)]
        return np.array(out), env.state.params.vehicle.mass, env.state.task.current_mean

    a, b, c = roll(5), roll(5), roll(6)
    np.testing.assert_array_equal(a[0], b[0])
    assert a[1] == b[1] and np.array_equal(a[2], b[2])
    assert not np.array_equal(a[0], c[0]) and a[1] != c[1] and not np.array_equal(a[2], c[2])


def test_domain_randomisation_paths():
    spec = {"vehicle.mass": 0.2, "vehicle.added_mass": 0.3, "vehicle.damping_quadratic": 0.3,
            "thruster.tau": 0.5, "current_speed_max": 0.5}
    env = ROVStationKeepEnv(backend="numpy", randomize=spec)
    nominal = env.params
    masses = []
    for seed in range(6):
        env.reset(seed=seed)
        p = env.state.params
        masses.append(p.vehicle.mass)
        assert abs(p.vehicle.mass / nominal.vehicle.mass - 1) <= 0.2
        r = np.asarray(p.vehicle.added_mass) / nominal.vehicle.added_mass
        assert np.all(np.abs(r - 1) <= 0.3) and np.ptp(r) > 0  # one factor per element
        assert np.all(np.abs(np.asarray(p.thruster.tau) / 0.1 - 1) <= 0.5)
        np.testing.assert_array_equal(p.alloc_pinv, nominal.alloc_pinv)  # the mixer keeps the nominal geometry
    assert len(set(masses)) == 6
    with pytest.raises(ValueError, match="no parameter"):
        ROVStationKeepEnv(backend="numpy", randomize={"vehicle.volume": 0.1})
    # the same randomisation traced under jit (parameters rebuilt from tracers) gives the same values
    jax = pytest.importorskip("jax")
    from sixdof.envs.shell import randomize_params

    u = np.random.default_rng(0).uniform(size=1 + 6 + 6 + 8 + 1)
    ref = randomize_params(nominal, spec, u)
    got = jax.jit(lambda p, u: randomize_params(p, spec, u))(nominal, jax.numpy.asarray(u))
    for x, y in zip(jax.tree_util.tree_leaves(ref), jax.tree_util.tree_leaves(got)):
        np.testing.assert_allclose(np.asarray(y), np.asarray(x), rtol=1e-12)


def test_numpy_and_jax_backends_agree_given_the_same_samples():
    jax = pytest.importorskip("jax")
    jnp = jax.numpy
    task = ROVTask(usbl_latency=0.1)
    p = dataclasses.replace(task.default_params(), current_speed_min=0.2)
    rn, ru = task.reset_noise(p)
    sn, su = task.step_noise(p)
    rng = np.random.default_rng(42)
    reset_j = jax.jit(task.reset)
    step_j = jax.jit(task.step)
    n0, u0 = rng.standard_normal(rn), rng.uniform(size=ru)
    s_np, o_np = task.reset(p, n0, u0)
    s_j, o_j = reset_j(p, jnp.asarray(n0), jnp.asarray(u0))
    np.testing.assert_allclose(np.asarray(o_j), o_np, rtol=1e-9, atol=1e-12)
    for k in range(40):
        a = rng.uniform(-1, 1, 8)
        n, u = rng.standard_normal(sn), rng.uniform(size=su)
        u[0] = 0.5  # no IMU dropout draw below its (zero) probability: any value works, fixed for clarity
        r_np = task.step(s_np, a, p, n, u)
        r_j = step_j(s_j, jnp.asarray(a), p, jnp.asarray(n), jnp.asarray(u))
        s_np, s_j = r_np.state, r_j.state
        for x, y in zip(jax.tree_util.tree_leaves(s_np), jax.tree_util.tree_leaves(s_j)):
            np.testing.assert_allclose(np.asarray(y), np.asarray(x), rtol=1e-9, atol=1e-11)
        np.testing.assert_allclose(np.asarray(r_j.obs), r_np.obs, rtol=1e-9, atol=1e-11)
        assert float(r_j.reward) == pytest.approx(float(r_np.reward), rel=1e-9, abs=1e-12)
        for key in task.info_keys:
            assert float(r_j.info[key]) == pytest.approx(float(r_np.info[key]), rel=1e-9, abs=1e-11), key
        assert bool(r_j.terminated) == bool(r_np.terminated)
    assert task.diverged(s_np, p) == bool(task.diverged(s_j, p))


# --- control -----------------------------------------------------------------------------------------------


def _pd_action(truth, station, psi_ref, params):
    """Position/heading PD on the truth: NED force -> body wrench -> allocate -> normalised commands."""
    p, q, nu = truth[0:3], truth[3:7], truth[7:13]
    Rm = quat_to_rotmat(q)
    phi, theta, psi = quat_to_euler(q)
    f_ned = -150.0 * (p - station) - 100.0 * (Rm @ nu[0:3])
    f_ned[2] += params.vehicle.B - params.vehicle.W  # trim the 2.4 N positive buoyancy
    e_psi = np.arctan2(np.sin(psi - psi_ref), np.cos(psi - psi_ref))
    tau = np.r_[Rm.T @ f_ned, -8.0 * phi - 2.0 * nu[3], -8.0 * theta - 2.0 * nu[4], -15.0 * e_psi - 6.0 * nu[5]]
    return _normalised(rv.allocate(tau, params.vehicle), params.vehicle)


def test_proportional_controller_keeps_station_better_than_zero_action_in_a_current():
    kw = dict(backend="numpy", current_speed=0.25, current_speed_min=0.25)
    errors = {}
    for name in ("zero", "pd"):
        env = ROVStationKeepEnv(**kw)
        obs, info = env.reset(seed=11)
        st = env.state.task
        station, psi_ref = np.asarray(st.station), float(st.psi_ref)
        err, term = [], False
        for _ in range(300):
            a = np.zeros(8) if name == "zero" else _pd_action(info["state"], station, psi_ref, env.params)
            obs, r, term, trunc, info = env.step(a)
            err.append(info["position_error"])
            if term or trunc:
                break
        errors[name] = (np.array(err), term, info)
    zero_err, zero_term, _ = errors["zero"]
    pd_err, pd_term, pd_info = errors["pd"]
    assert zero_term and not pd_term and len(pd_err) == 300
    assert pd_err[-100:].mean() < 0.3 and pd_err.max() < 1.5
    assert pd_info["heading_error"] < 0.1 and pd_info["time_in_tolerance"] > 5.0 and pd_info["energy"] > 0
