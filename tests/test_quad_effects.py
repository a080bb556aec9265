"""Quadcopter identifiable effects (dynamics/quad_effects.py) and the battery: the env runs exactly the model's
quad_step with each effect, the physics of each term, neutral = absent, numpy/JAX parity, jit/vmap over params."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import sixdof  # noqa: F401
from sixdof.dynamics import quadcopter as qd
from sixdof.dynamics.battery import (
    battery_current,
    battery_step,
    battery_voltage,
    crazyflie_battery,
    open_circuit_voltage,
)
from sixdof.dynamics.quad_effects import QUAD_EFFECTS, effect_wrench, rotor_thrust_scale, rotor_thrusts

jax = pytest.importorskip("jax")
jnp = jax.numpy

#: one non-neutral value per effect (large enough to change a 30-step trajectory)
EFFECTS = {
    "thrust_factor": [1.0, 0.8, 1.0, 1.0],
    "battery_exponent": 1.5,
    "ground_effect_gain": 8.0,
    "com_offset": [0.002, -0.001, 0.0005],
    "linear_drag": [0.01, 0.015, 0.02],
    "rotor_drag_moment": 2e-3,
    "external_force": [0.01, -0.005, -0.02],
    "external_torque": [1e-5, -1e-5, 2e-6],
}
ALL = dict(EFFECTS)


def test_registry_covers_the_effects_with_valid_neutral_values():
    assert set(EFFECTS) == set(QUAD_EFFECTS)
    for name, spec in QUAD_EFFECTS.items():
        assert np.shape(EFFECTS[name]) == spec.shape
        assert spec.stage in ("thrust", "wrench") and callable(spec.term) and spec.unit


# ------------------------------------------------------------------------------- env == model, per effect
def _replay_env(effects, backend, steps=30, low=False):
    kw = dict(sensor_noise=False, wind=False, motor_lag=False, backend=backend, substeps=2)
    if low or "ground_effect_gain" in effects:  # fly low so the ground effect matters
        kw.update(target_height=0.06, start_offset=0.0, start_speed=0.05, start_tilt=0.05)
    veh = qd.crazyflie(effects=effects)
    env = gym.make("QuadHover-v0", params=veh, **kw)
    env.reset(seed=4)
    bat = crazyflie_battery()
    rng = np.random.default_rng(1)
    st = env.unwrapped.state
    x_prev, soc = np.asarray(st.task.x, float), float(st.task.soc)
    x_free = x_prev.copy()
    h = 0.01 / 2
    for _ in range(steps):
        a = rng.uniform(-0.3, 0.1, 4).astype(np.float32)
        *_, info = env.step(a)
        x_env, w = info["state"][:13], info["state"][13:17]
        # one step from the env's previous state, and the free-running replay, with the env's rotor speeds
        x1, xf, v = x_prev, x_free, None
        for _ in range(2):  # the env's two RK4 substeps, the battery stepped before each
            soc, v = battery_step(soc, np.sum(veh.k_Q * w**3), bat, h)
            x1 = qd.quad_step(x1, w, veh, h, wind_world=np.zeros(3), vbat=v)
            xf = qd.quad_step(xf, w, veh, h, wind_world=np.zeros(3), vbat=v)
        assert info["battery_voltage"] == pytest.approx(float(v), rel=1e-12)
        np.testing.assert_allclose(x_env, x1, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(x_env, xf, rtol=1e-9, atol=1e-9)
        x_prev, x_free = x_env, xf
    return x_prev


@pytest.mark.parametrize("name", list(EFFECTS))
def test_env_trajectory_with_effect_equals_quad_step(name):
    x_eff = _replay_env({name: EFFECTS[name]}, "numpy")
    # the effect changed the trajectory (so the comparison was not vacuous)
    x_nom = _replay_env({}, "numpy", **({"low": True} if name == "ground_effect_gain" else {}))
    assert np.abs(x_eff - x_nom).max() > 1e-6


@pytest.mark.parametrize("backend", ["numpy", "jax"])
def test_env_trajectory_with_all_effects_equals_quad_step(backend):
    # every effect at once: one jitted env step exercises all the terms on the JAX backend
    _replay_env(ALL, backend, steps=15)


# ------------------------------------------------------------------------------------------- physics
X_LEVEL = qd.make_state(position=(0.0, 0.0, 1.0))
W = np.array([1500.0, 1550.0, 1450.0, 1520.0])


def test_thrust_factor_scales_that_rotors_thrust_and_torque():
    p0 = qd.crazyflie()
    p = qd.crazyflie(effects={"thrust_factor": [0.8, 1.0, 1.0, 1.0]})
    np.testing.assert_allclose(rotor_thrusts(W, X_LEVEL, p) / rotor_thrusts(W, X_LEVEL, p0), [0.8, 1, 1, 1], rtol=1e-14)
    d = qd.quad_derivative(X_LEVEL, W, p) - qd.quad_derivative(X_LEVEL, W, p0)
    T1 = float(rotor_thrusts(W, X_LEVEL, p0)[0])
    assert d[5] == pytest.approx(-0.2 * T1 / p.mass, rel=1e-10)  # level, at rest: only the thrust changes
    A = np.asarray(qd.allocation_matrix(p0))
    sigma = T1 / (p0.k_T * W[0] ** 2)
    dtau = -0.2 * sigma * A[1:, 0] * W[0] ** 2  # rotor 1's roll, pitch and yaw (drag torque) contributions
    np.testing.assert_allclose(np.asarray(p.inertia) @ d[10:13], dtau, rtol=1e-9)


def test_com_offset_gives_torque_minus_c_cross_thrust():
    c = np.array([0.003, -0.002, 0.001])
    p0 = qd.crazyflie()
    p = qd.crazyflie(effects={"com_offset": c})
    T = float(np.sum(rotor_thrusts(W, X_LEVEL, p)))
    d = qd.quad_derivative(X_LEVEL, W, p) - qd.quad_derivative(X_LEVEL, W, p0)
    np.testing.assert_allclose(np.asarray(p.inertia) @ d[10:13], -np.cross(c, [0.0, 0.0, T]), rtol=1e-9,
                               atol=1e-15)
    assert np.all(d[:10] == 0.0)
    # CoM shifted left (+y): the vehicle rolls left wing down (tau_x < 0)
    assert effect_wrench(X_LEVEL, rotor_thrusts(W, X_LEVEL, p), np.zeros(3), qd.crazyflie(effects={"com_offset": [0, 0.01, 0]}))[2][0] < 0


def test_battery_exponent_lower_voltage_less_thrust():
    p = qd.crazyflie(effects={"battery_exponent": 1.2})
    t_hi = rotor_thrusts(W, X_LEVEL, p, vbat=4.1)
    t_lo = rotor_thrusts(W, X_LEVEL, p, vbat=3.5)
    np.testing.assert_allclose(t_lo / t_hi, (3.5 / 4.1) ** 1.2, rtol=1e-13)
    np.testing.assert_allclose(rotor_thrusts(W, X_LEVEL, p, vbat=p.v_ref), rotor_thrusts(W, X_LEVEL, qd.crazyflie()),
                               rtol=1e-15)
    assert qd.quad_derivative(X_LEVEL, W, p, vbat=3.5)[5] < qd.quad_derivative(X_LEVEL, W, p, vbat=4.1)[5]
    # without the effect the voltage does nothing
    p0 = qd.crazyflie()
    np.testing.assert_array_equal(qd.quad_derivative(X_LEVEL, W, p0, vbat=3.3), qd.quad_derivative(X_LEVEL, W, p0))


def test_battery_sags_under_load_and_discharges():
    b = crazyflie_battery()
    p_hover = 4 * float(qd.crazyflie().k_Q) * float(qd.hover_rotor_speed(qd.crazyflie())) ** 3  # W shaft
    soc, v_hover = battery_step(1.0, p_hover, b, 0.01)
    _, v_idle = battery_step(1.0, 0.0, b, 0.01)
    _, v_full = battery_step(1.0, 3 * p_hover, b, 0.01)
    assert v_idle == pytest.approx(b.v_full) and v_full < v_hover < v_idle
    assert 0.15 < v_idle - v_hover < 0.5  # ~0.3 V sag at hover
    I = battery_current(1.0, p_hover, b)
    assert v_hover * I == pytest.approx(p_hover / b.efficiency, rel=1e-12)  # electrical power balance
    assert 1.0 - soc == pytest.approx(I * 0.01 / (3600 * b.capacity), rel=1e-12)
    assert open_circuit_voltage(0.2, b) < open_circuit_voltage(0.9, b)
    assert battery_voltage(0.5, 2.0, b) == pytest.approx(open_circuit_voltage(0.5, b) - 2.0 * b.r_internal)
    flight_min = b.capacity / I * 60  # Bitcraze: ~7 min flight time
    assert 5 < flight_min < 10


def test_ground_effect_grows_near_the_ground():
    K = 8.0
    p = qd.crazyflie(effects={"ground_effect_gain": K})
    R = p.rotor_radius
    g = [float(rotor_thrust_scale(qd.make_state(position=(0, 0, z)), p)[0]) for z in (0.0, 2 * R, 0.1, 0.5, 5.0)]
    assert g[0] == g[1] == pytest.approx(1.0 / (1.0 - K / 64.0))  # h clipped at 2R: (R / 8R)^2 = 1/64
    assert g[1] > g[2] > g[3] > g[4] > 1.0 and g[4] == pytest.approx(1.0, abs=1e-4)
    assert g[2] == pytest.approx(1.0 / (1.0 - K * (R / 0.4) ** 2), rel=1e-14)
    strong = qd.crazyflie(effects={"ground_effect_gain": 1e4})  # the factor is capped at 1 / 0.05
    assert float(rotor_thrust_scale(qd.make_state(), strong)[0]) == pytest.approx(20.0)


def test_linear_drag_and_rotor_drag_moment_use_the_air_velocity():
    p = qd.crazyflie(effects={"linear_drag": [0.01, 0.02, 0.03], "rotor_drag_moment": 1e-3})
    p0 = qd.crazyflie()
    x = qd.make_state(position=(0, 0, 1), velocity=(1.0, 0.5, 0.0))
    wind = np.array([1.0, 0.5, 0.0])  # moving with the air: no effect
    np.testing.assert_allclose(qd.quad_derivative(x, W, p, wind_world=wind), qd.quad_derivative(x, W, p0, wind_world=wind),
                               rtol=0, atol=1e-15)
    d = qd.quad_derivative(x, W, p) - qd.quad_derivative(x, W, p0)
    np.testing.assert_allclose(d[3:6] * p.mass, [-0.01, -0.01, 0.0], rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(np.asarray(p.inertia) @ d[10:13], [0.5e-3, -1e-3, 0.0], rtol=1e-9, atol=1e-15)


def test_external_force_world_and_torque_body():
    f, t = np.array([0.01, -0.02, 0.03]), np.array([1e-5, 2e-5, -3e-5])
    x = qd.make_state(position=(0, 0, 1), euler=(0.3, -0.2, 1.0))
    p = qd.crazyflie(effects={"external_force": f, "external_torque": t})
    p0 = qd.crazyflie()
    np.testing.assert_allclose(qd.quad_derivative(x, W, p), qd.quad_derivative(x, W, p0, f_ext_world=f, tau_ext_body=t),
                               rtol=1e-13, atol=1e-15)


def test_neutral_effects_equal_no_effects_exactly():
    neutral = {n: s.neutral_value() for n, s in QUAD_EFFECTS.items()}
    p, p0 = qd.crazyflie(effects=neutral), qd.crazyflie()
    x = qd.make_state(position=(0, 0, 0.05), velocity=(0.4, -0.3, 0.2), euler=(0.2, -0.1, 0.5), omega=(1, -2, 0.5))
    wind = np.array([0.5, 1.0, -0.2])
    np.testing.assert_array_equal(qd.quad_step(x, W, p, 0.01, wind_world=wind, vbat=3.6),
                                  qd.quad_step(x, W, p0, 0.01, wind_world=wind, vbat=3.6))
    np.testing.assert_array_equal(rotor_thrust_scale(x, p0), np.ones(4))
    for part in effect_wrench(x, rotor_thrusts(W, x, p0), np.ones(3), p0):
        np.testing.assert_array_equal(part, np.zeros(3))


def test_absent_effects_cost_nothing_in_the_traced_step():
    x, w = jnp.asarray(X_LEVEL), jnp.asarray(W)

    def n_eqns(p):
        return len(jax.make_jaxpr(lambda x, w, p: qd.quad_step(x, w, p, 0.01, vbat=3.7))(x, w, p).jaxpr.eqns)

    n0 = n_eqns(qd.crazyflie())
    assert n_eqns(qd.crazyflie(effects={})) == n0
    assert n_eqns(qd.crazyflie(effects={"thrust_factor": np.ones(4)})) > n0


# ------------------------------------------------------------------------------ numpy/JAX, jit, vmap
def test_numpy_and_jax_agree_with_all_effects():
    p = qd.crazyflie(effects=ALL)
    pj = jax.tree_util.tree_map(jnp.asarray, p)
    x = qd.make_state(position=(0.1, 0, 0.08), velocity=(0.4, -0.3, 0.2), euler=(0.2, -0.1, 0.5), omega=(1, -2, 0.5))
    wind = np.array([0.5, 1.0, -0.2])
    ref = qd.quad_step(x, W, p, 0.01, wind_world=wind, vbat=3.9)
    got = jax.jit(lambda x, p, v: qd.quad_step(x, W, p, 0.01, wind_world=wind, vbat=v))(jnp.asarray(x), pj, 3.9)
    np.testing.assert_allclose(np.asarray(got), ref, rtol=1e-12, atol=1e-14)


def test_jit_vmap_and_grad_over_params_with_effects():
    ps = [qd.crazyflie(effects={"thrust_factor": [1.0, 1.0 - 0.1 * i, 1.0, 1.0], "com_offset": [1e-3 * i, 0, 0],
                                "battery_exponent": 0.5 * i}) for i in range(3)]
    stacked = jax.tree_util.tree_map(lambda *a: jnp.stack([jnp.asarray(v) for v in a]), *ps)
    x = qd.make_state(position=(0, 0, 1), velocity=(0.2, 0, 0))
    step = jax.jit(jax.vmap(lambda p: qd.quad_step(x, W, p, 0.01, vbat=3.5)))
    out = np.asarray(step(stacked))
    for i in range(3):
        np.testing.assert_allclose(out[i], qd.quad_step(x, W, ps[i], 0.01, vbat=3.5), rtol=1e-12, atol=1e-14)
    assert np.abs(out[1] - out[0]).max() > 1e-6

    def vz(k):
        p = dataclasses.replace(ps[0], effects={"thrust_factor": k})
        return qd.quad_step(x, W, p, 0.01)[5]

    k0 = np.array([1.0, 0.9, 1.0, 1.1])
    g = np.asarray(jax.jit(jax.grad(vz))(jnp.asarray(k0)))
    for i in range(4):
        e = 1e-5 * np.eye(4)[i]
        fd = (float(vz(k0 + e)) - float(vz(k0 - e))) / 2e-5  # numpy path
        assert g[i] == pytest.approx(fd, rel=1e-6) and g[i] > 0  # more thrust factor, more climb


def test_randomize_an_effect_path_in_the_env():
    veh = qd.crazyflie(effects={"thrust_factor": np.ones(4)})
    try:
        env = gym.make("QuadHover-v0", params=veh, randomize={"vehicle.effects.thrust_factor": 0.2}, backend="numpy")
    except ValueError as exc:  # envs/shell.py switches to dynamics.effects.get_path/set_path (helper C)
        pytest.skip(f"shell.py does not resolve effect paths yet: {exc}")
    seen = []
    for seed in range(3):
        env.reset(seed=seed)
        k = np.asarray(env.unwrapped.state.params.vehicle.effects["thrust_factor"])
        assert np.all((k >= 0.8) & (k <= 1.2))
        seen.append(k)
    assert len({tuple(k) for k in seen}) == 3
