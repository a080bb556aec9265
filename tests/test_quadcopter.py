"""Quadcopter model: equilibria, analytic motions, mixer/firmware signs, ISA, drag, gyroscopic torque,
numpy/JAX parity and jit/vmap/grad, input and parameter validation."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sixdof.dynamics import quadcopter as qc
from sixdof.dynamics.atmosphere import isa_pressure, isa_temperature
from sixdof.dynamics.rotations import quat_to_rotmat

jax = pytest.importorskip("jax")
jnp = jax.numpy

QUADS = {"crazyflie": qc.crazyflie, "iris": qc.iris}


def _quat_from_axis_angle(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])


def _state(p=(0, 0, 0), v=(0, 0, 0), q=(1, 0, 0, 0), om=(0, 0, 0)):
    return np.concatenate([p, v, q, om]).astype(float)


# --------------------------------------------------------------------------------------------- equilibria
@pytest.mark.parametrize("name", QUADS)
def test_hover_equilibrium(name):
    p = QUADS[name]()
    w_analytic = math.sqrt(p.mass * p.gravity / (4.0 * p.k_T))  # rho = rho0 at sea level
    w_h = float(qc.hover_rotor_speed(p))
    assert w_h == pytest.approx(w_analytic, rel=1e-14)
    assert w_h < p.w_max
    w = np.full(4, w_h)
    x0 = qc.make_state(position=(0.3, -0.2, 0.0), euler=(0.0, 0.0, 0.7))
    xd = qc.quad_derivative(x0, w, p)
    assert np.max(np.abs(xd[3:6])) < 1e-12  # m/s^2
    assert np.max(np.abs(xd[10:13])) < 1e-12  # rad/s^2
    assert np.max(np.abs(xd[6:10])) == 0.0
    x = x0
    for _ in range(500):
        x = qc.quad_step(x, w, p, 0.002)
    assert np.max(np.abs(x - x0)) < 1e-10


@pytest.mark.parametrize("name", QUADS)
def test_hover_at_altitude_needs_faster_rotors(name):
    h = 2500.0
    p = QUADS[name](ground_altitude=h)
    sigma = float(qc.air_density(h) / qc.air_density(0.0))
    w_h = float(qc.hover_rotor_speed(p, altitude=h))
    assert w_h == pytest.approx(float(qc.hover_rotor_speed(p)) / math.sqrt(sigma), rel=1e-12)
    x0 = qc.make_state()
    assert np.max(np.abs(qc.quad_derivative(x0, np.full(4, w_h), p)[3:13])) < 1e-12
    # the sea-level hover speed no longer holds the vehicle: it sinks with (sigma - 1) g
    w0 = np.full(4, float(qc.hover_rotor_speed(p)))
    assert qc.quad_derivative(x0, w0, p)[5] == pytest.approx((sigma - 1.0) * p.gravity, rel=1e-10)


def test_free_fall_is_exact_parabola():
    p = qc.crazyflie(body_drag=np.zeros(3), k_drag_xy=0.0, k_drag_z=0.0)
    x0 = _state(p=(1.0, 2.0, 50.0), v=(0.4, -0.3, 3.0), q=_quat_from_axis_angle([1, 2, 3], 0.8), om=(0, 0, 0))
    dt, n = 0.01, 300
    x = x0
    for k in range(1, n + 1):
        x = qc.quad_step(x, np.zeros(4), p, dt)
        t = k * dt
        expected = x0[0:3] + x0[3:6] * t + np.array([0.0, 0.0, -0.5 * p.gravity * t * t])
        assert np.max(np.abs(x[0:3] - expected)) < 1e-9
    assert np.max(np.abs(x[6:10] - x0[6:10])) < 1e-15  # no torque, no rotation


def test_quaternion_norm_over_1e5_steps_tumbling():
    p = qc.crazyflie()
    dt = 1e-3
    n = 100_000
    x0 = jnp.asarray(_state(om=(4.0, -3.0, 6.0)))
    w_h = float(qc.hover_rotor_speed(p))
    k = jnp.arange(n)
    torques = 2e-6 * jnp.stack([jnp.sin(0.011 * k), jnp.cos(0.007 * k), jnp.sin(0.003 * k + 1.0)], axis=1)
    ws = w_h * (1.0 + 0.05 * jnp.stack([jnp.sin(0.002 * k + i) for i in range(4)], axis=1))

    @jax.jit
    def run(x0, ws, torques):
        def body(x, inp):
            xn = qc.quad_step(x, inp[0], p, dt, tau_ext_body=inp[1])
            return xn, (jnp.abs(jnp.linalg.norm(xn[6:10]) - 1.0), xn[6])

        return jax.lax.scan(body, x0, (ws, torques))

    xf, (norm_err, qw) = run(x0, ws, torques)
    assert float(jnp.max(norm_err)) < 1e-9
    assert bool(jnp.all(jnp.isfinite(xf)))
    assert float(jnp.min(qw)) < -0.5 and float(jnp.max(qw)) > 0.5  # it really tumbled through many attitudes


# ---------------------------------------------------------------------------------------- mixer and signs
@pytest.mark.parametrize("name", QUADS)
def test_yaw_torque_sign_cw_rotors(name):
    """Speeding up the rotors spinning clockwise seen from above yaws the body counter-clockwise (+z)."""
    p = QUADS[name]()
    w_h = float(qc.hover_rotor_speed(p))
    cw = np.array(p.spin) < 0
    w = np.where(cw, 1.05 * w_h, w_h)
    xd = qc.quad_derivative(qc.make_state(), w, p)
    assert xd[12] > 0.0
    assert xd[5] > 0.0  # more thrust too
    w = np.where(~cw, 1.05 * w_h, w_h)
    assert qc.quad_derivative(qc.make_state(), w, p)[12] < 0.0


LAYOUT_CASES = {
    "x": dict(layout="x", rotor_order=("FR", "BR", "BL", "FL"), spin=(1.0, -1.0, 1.0, -1.0)),
    "x_reordered": dict(layout="x", rotor_order=("FL", "BR", "FR", "BL"), spin=(-1.0, -1.0, 1.0, 1.0)),
    "+": dict(layout="+", rotor_order=("F", "R", "B", "L"), spin=(1.0, -1.0, 1.0, -1.0)),
}
LEFT = {"FL", "BL", "L"}
BACK = {"BL", "BR", "B"}


@pytest.mark.parametrize("case", LAYOUT_CASES)
def test_layout_mixer_signs(case):
    p = qc.crazyflie(**LAYOUT_CASES[case])
    names = p.rotor_order
    w_h = float(qc.hover_rotor_speed(p))
    base = qc.rotor_wrench(np.full(4, w_h), p)
    # speeding up the left rotors rolls right-wing-down (+tau_x, FLU right-hand roll)
    w = np.array([1.05 * w_h if n in LEFT else w_h for n in names])
    d = qc.rotor_wrench(w, p) - base
    assert d[1] > 0.0 and abs(d[2]) < 1e-12 * abs(d[1])  # (a single "+" rotor also yaws; not checked)
    # speeding up the rear rotors pitches the nose down (+tau_y)
    w = np.array([1.05 * w_h if n in BACK else w_h for n in names])
    d = qc.rotor_wrench(w, p) - base
    assert d[2] > 0.0 and abs(d[1]) < 1e-12 * abs(d[2])
    # clockwise rotors -> +tau_z
    w = np.where(np.array(p.spin) < 0, 1.05 * w_h, w_h)
    assert (qc.rotor_wrench(w, p) - base)[3] > 0.0
    # the inverse mixer produces pure body-axis angular accelerations of the right sign
    x0 = qc.make_state()
    for axis in range(3):
        tau = np.zeros(3)
        tau[axis] = 1e-5
        w = qc.rotor_speeds_from_wrench(p.mass * p.gravity, tau, p)
        omd = qc.quad_derivative(x0, w, p)[10:13]
        expected = np.linalg.solve(p.inertia, tau)
        np.testing.assert_allclose(omd, expected, rtol=1e-9, atol=1e-9 * np.max(np.abs(expected)))


@pytest.mark.parametrize("case", ["x", "+", "iris"])
def test_allocation_times_inverse_is_identity(case):
    p = qc.iris() if case == "iris" else qc.crazyflie(**LAYOUT_CASES[case])
    A = np.asarray(qc.allocation_matrix(p))
    M = np.asarray(qc.mixer_matrix(p))
    assert A.shape == (4, 4)
    np.testing.assert_allclose(A @ M, np.eye(4), atol=1e-10)
    np.testing.assert_allclose(M @ A, np.eye(4), atol=1e-10)


def test_rotor_speeds_from_wrench_roundtrip_and_clipping():
    for p in (qc.crazyflie(), qc.iris()):
        wrench = np.array([1.1 * p.mass * p.gravity, 2e-5 * p.mass / 0.027, -1e-5 * p.mass / 0.027, 3e-6])
        w = qc.rotor_speeds_from_wrench(wrench[0], wrench[1:], p)
        np.testing.assert_allclose(qc.rotor_wrench(w, p), wrench, rtol=1e-10, atol=1e-12 * wrench[0])
        # at altitude the same wrench needs sigma^-1/2 faster rotors
        w_alt = qc.rotor_speeds_from_wrench(wrench[0], wrench[1:], p, altitude=3000.0)
        np.testing.assert_allclose(qc.rotor_wrench(w_alt, p, 3000.0), wrench, rtol=1e-10, atol=1e-12 * wrench[0])
        assert np.all(w_alt > w)
        # infeasible requests saturate per rotor
        w_big = qc.rotor_speeds_from_wrench(100.0 * p.mass * p.gravity, np.zeros(3), p)
        np.testing.assert_allclose(w_big, p.w_max, rtol=1e-12)
        w_neg = qc.rotor_speeds_from_wrench(-1.0, np.zeros(3), p)
        np.testing.assert_allclose(w_neg, p.w_min, atol=1e-12)


def test_firmware_mixer_reproduces_formula():
    rng = np.random.default_rng(3)
    for _ in range(20):
        T, roll, pitch, yaw = rng.uniform(-30000, 60000), *rng.uniform(-20000, 20000, size=3)
        r, p = roll / 2.0, pitch / 2.0
        expected = [T - r + p + yaw, T - r - p - yaw, T + r - p + yaw, T + r + p - yaw]
        np.testing.assert_allclose(qc.crazyflie_firmware_mixer(T, roll, pitch, yaw), expected, rtol=1e-15)
    out = qc.crazyflie_firmware_mixer(jnp.asarray(100.0), 10.0, 20.0, 30.0)
    assert isinstance(out, jax.Array) and out.shape == (4,)


def test_firmware_mixer_physical_signs():
    """Firmware +roll -> +tau_x (FLU roll), +pitch -> -tau_y (nose up), +yaw -> -tau_z (M1/M3 are CCW)."""
    p = qc.crazyflie()
    A = np.asarray(qc.allocation_matrix(p))
    signs = qc.CRAZYFLIE_FIRMWARE_TORQUE_SIGNS
    for axis, cmd in enumerate([(0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0)]):
        dw2 = qc.crazyflie_firmware_mixer(*cmd)  # thrust per motor proportional to the command
        wrench = A @ dw2
        assert abs(wrench[0]) < 1e-12 * np.max(np.abs(A)) * 4  # differential: no net thrust change
        tau = wrench[1:]
        assert np.sign(tau[axis]) == signs[axis]
        others = [i for i in range(3) if i != axis]
        assert np.all(np.abs(tau[others]) < 1e-9 * abs(tau[axis]))
    assert signs == (1.0, -1.0, -1.0)
    # closed loop-free check of "nose up": positive firmware pitch raises body x above the horizon
    w_h = float(qc.hover_rotor_speed(p))
    m = qc.crazyflie_firmware_mixer(1.0, 0.0, 0.1, 0.0)
    w = w_h * np.sqrt(m)  # w^2 proportional to the motor command around hover
    x = qc.make_state()
    for _ in range(20):
        x = qc.quad_step(x, w, p, 0.002)
    R = np.asarray(quat_to_rotmat(x[6:10]))
    assert R[2, 0] > 1e-4  # world-z component of body x: nose up
    assert abs(R[2, 1]) < 0.1 * R[2, 0]  # small roll from the off-diagonal inertia only


# ------------------------------------------------------------------------------------------------- ISA
def test_isa_density_matches_standard_atmosphere():
    # U.S. Standard Atmosphere 1976 (= ICAO ISA below 32 km), Table I, geopotential altitude:
    # rho(0) = 1.2250, rho(1000 m) = 1.1117, rho(5000 m) = 0.73643 kg/m^3; tropopause 216.65 K, 22632 Pa.
    assert float(qc.air_density(0.0)) == pytest.approx(1.225, rel=1e-5)
    assert float(qc.air_density(1000.0)) == pytest.approx(1.1117, rel=5e-3)
    assert float(qc.air_density(5000.0)) == pytest.approx(0.73643, rel=5e-3)
    assert float(isa_temperature(11000.0)) == pytest.approx(216.65, rel=1e-9)
    assert float(isa_pressure(11000.0)) == pytest.approx(22632.0, rel=5e-3)
    h = np.linspace(0.0, 10000.0, 11)
    rho = qc.air_density(jnp.asarray(h))
    np.testing.assert_allclose(np.asarray(rho), [float(qc.air_density(v)) for v in h], rtol=1e-13)
    assert np.all(np.diff(np.asarray(rho)) < 0)


def test_density_scales_thrust_and_can_be_disabled():
    p = qc.crazyflie()
    w = np.array([1400.0, 1500.0, 1600.0, 1700.0])
    sigma = float(qc.air_density(4000.0) / qc.air_density(0.0))
    np.testing.assert_allclose(qc.rotor_wrench(w, p, 4000.0), sigma * qc.rotor_wrench(w, p, 0.0), rtol=1e-13)
    p_off = qc.crazyflie(isa_density=False)
    np.testing.assert_allclose(qc.rotor_wrench(w, p_off, 4000.0), qc.rotor_wrench(w, p_off, 0.0), rtol=0)


# ------------------------------------------------------------------------------------------------ drag
@pytest.mark.parametrize("name", QUADS)
def test_no_drag_when_wind_equals_ground_velocity(name):
    p = QUADS[name](body_drag=[0.01, 0.02, 0.03], k_drag_z=1e-6)
    p_nodrag = dataclasses.replace(p, body_drag=np.zeros(3), k_drag_xy=0.0, k_drag_z=0.0)
    x = _state(p=(0, 0, 10.0), v=(3.0, -1.5, 0.7), q=_quat_from_axis_angle([0.3, -1, 0.4], 0.6), om=(0.5, -1, 2))
    w = float(qc.hover_rotor_speed(p)) * np.array([0.9, 1.1, 1.05, 0.95])
    wind = x[3:6].copy()
    np.testing.assert_allclose(qc.quad_derivative(x, w, p, wind_world=wind), qc.quad_derivative(x, w, p_nodrag),
                               rtol=1e-13, atol=1e-13)
    assert np.linalg.norm(qc.quad_derivative(x, w, p)[3:6] - qc.quad_derivative(x, w, p_nodrag)[3:6]) > 1e-3


def test_rotor_drag_opposes_relative_horizontal_velocity():
    p = qc.crazyflie()
    rng = np.random.default_rng(0)
    w = np.full(4, float(qc.hover_rotor_speed(p)))
    for _ in range(20):
        vb = rng.normal(size=3) * 2.0
        f = qc.drag_force_body(vb, w, p)
        assert np.dot(f[:2], vb[:2]) < 0.0
        assert abs(f[0] * vb[1] - f[1] * vb[0]) < 1e-12 * np.linalg.norm(f[:2]) * np.linalg.norm(vb[:2])
        np.testing.assert_allclose(f[:2], -p.k_drag_xy * np.sum(w) * vb[:2], rtol=1e-13)
    # in the world frame, level attitude: flying +x into still air decelerates; side wind pushes downwind
    x = _state(v=(2.0, 0.0, 0.0))
    xd = qc.quad_derivative(x, w, p)
    assert xd[3] == pytest.approx(-p.k_drag_xy * np.sum(w) * 2.0 / p.mass, rel=1e-12)
    xd = qc.quad_derivative(_state(), w, p, wind_world=np.array([0.0, 3.0, 0.0]))
    assert xd[4] > 0.0 and abs(xd[3]) < 1e-15


def test_quadratic_body_drag():
    p = qc.crazyflie(body_drag=[0.01, 0.02, 0.03], k_drag_xy=0.0, k_drag_z=0.0)
    vb = np.array([2.0, -3.0, 1.0])
    np.testing.assert_allclose(qc.drag_force_body(vb, np.zeros(4), p), -np.array([0.01, 0.02, 0.03]) * np.abs(vb) * vb)
    assert np.allclose(qc.drag_force_body(2 * vb, np.zeros(4), p), 4 * qc.drag_force_body(vb, np.zeros(4), p))


# -------------------------------------------------------------------------------------------- gyroscopic
def test_gyroscopic_torque():
    for p in (qc.crazyflie(), qc.iris()):
        om = np.array([1.5, -2.0, 0.7])
        assert np.all(qc.gyroscopic_torque(om, np.full(4, 1000.0), p) == 0.0)  # sum s_i w_i = 0
        w = np.array([500.0, 700.0, 650.0, 400.0])
        tau = qc.gyroscopic_torque(om, w, p)
        h = p.J_r * np.dot(p.spin, w)
        assert abs(h) > 0 and np.linalg.norm(tau) > 0
        assert abs(np.dot(tau, om)) < 1e-12 * np.linalg.norm(tau) * np.linalg.norm(om)
        assert tau[2] == 0.0
        assert np.linalg.norm(tau) == pytest.approx(abs(h) * np.linalg.norm(om[:2]), rel=1e-12)
        # it enters J omega_dot exactly
        x = _state(om=om)
        d = qc.quad_derivative(x, w, p)[10:13] - qc.quad_derivative(x, w, dataclasses.replace(p, J_r=0.0))[10:13]
        np.testing.assert_allclose(d, np.linalg.solve(p.inertia, tau), rtol=1e-9)


# --------------------------------------------------------------------------------- numpy / JAX and transforms
def _inputs(p, n, dt):
    k = np.arange(n)
    w_h = float(qc.hover_rotor_speed(p))
    ws = w_h * (1.0 + 0.03 * np.stack([np.sin(2 * np.pi * 0.7 * k * dt + 1.3 * i) for i in range(4)], axis=1))
    winds = np.stack([1.5 + 0.5 * np.sin(0.9 * k * dt), -0.8 * np.cos(1.7 * k * dt), 0.2 + 0 * k], axis=1)
    return ws, winds


@pytest.mark.parametrize("name", QUADS)
def test_numpy_jax_parity_1000_steps(name):
    p = QUADS[name](body_drag=[0.002, 0.002, 0.004] if name == "crazyflie" else [0.05, 0.05, 0.1])
    n, dt = 1000, 0.002
    ws, winds = _inputs(p, n, dt)
    x0 = qc.make_state(position=(0.0, 0.0, 1.0), velocity=(0.5, -0.2, 0.1), euler=(0.05, -0.03, 0.4),
                       omega=(0.2, 0.1, -0.3))
    xs_np = []
    x = x0
    for k in range(n):
        x = qc.quad_step(x, ws[k], p, dt, wind_world=winds[k])
        xs_np.append(x)
    xs_np = np.array(xs_np)

    @jax.jit
    def run(x0, ws, winds):
        def body(x, inp):
            xn = qc.quad_step(x, inp[0], p, dt, wind_world=inp[1])
            return xn, xn

        return jax.lax.scan(body, x0, (ws, winds))[1]

    xs_jax = np.asarray(run(jnp.asarray(x0), jnp.asarray(ws), jnp.asarray(winds)))
    assert np.max(np.abs(xs_np[-1, 0:3] - x0[0:3])) > 0.1  # it moved
    for block in (slice(0, 3), slice(3, 6), slice(6, 10), slice(10, 13)):
        scale = np.max(np.abs(xs_np[:, block]))
        assert np.max(np.abs(xs_jax[:, block] - xs_np[:, block])) <= 1e-9 * scale


def test_jit_and_vmap_over_states_and_stacked_params():
    masses = [0.027, 0.030, 0.033]
    ps = [qc.crazyflie(mass=m, k_T=qc.crazyflie().k_T * (1 + 0.05 * i)) for i, m in enumerate(masses)]
    stacked = jax.tree_util.tree_map(lambda *a: jnp.stack([jnp.asarray(v) for v in a]), *ps)
    xs = np.stack([qc.make_state(velocity=(0.1 * i, 0, 0), euler=(0.1, -0.05 * i, 0.2), omega=(1, -1, 0.5 * i))
                   for i in range(3)])
    w = np.array([1500.0, 1550.0, 1480.0, 1520.0])
    wind = np.array([1.0, 0.5, 0.0])
    step = jax.jit(jax.vmap(lambda x, p: qc.quad_step(x, w, p, 0.01, wind_world=wind, substeps=2)))
    out = np.asarray(step(jnp.asarray(xs), stacked))
    for i in range(3):
        ref = qc.quad_step(xs[i], w, ps[i], 0.01, wind_world=wind, substeps=2)
        np.testing.assert_allclose(out[i], ref, rtol=1e-12, atol=1e-14)
    hover = jax.vmap(qc.hover_rotor_speed)(stacked)
    np.testing.assert_allclose(np.asarray(hover), [float(qc.hover_rotor_speed(p)) for p in ps], rtol=1e-13)


def test_grad_of_next_state_wrt_k_T_and_mass_matches_finite_differences():
    base = qc.crazyflie(body_drag=[0.002, 0.002, 0.004])
    x0 = qc.make_state(velocity=(0.5, 0.0, -0.2), euler=(0.1, 0.05, 0.3), omega=(0.5, -0.4, 0.2))
    w = np.array([1450.0, 1600.0, 1500.0, 1550.0])
    wind = np.array([0.5, -1.0, 0.0])

    def scalar(k_T, mass):
        p = dataclasses.replace(base, k_T=k_T, mass=mass)
        xn = qc.quad_step(x0, w, p, 0.02, wind_world=wind)
        return xn[2] + 3.0 * xn[5] + 10.0 * xn[10] - 5.0 * xn[8]

    v0 = (float(base.k_T), float(base.mass))
    grads = jax.jit(jax.grad(scalar, argnums=(0, 1)))(jnp.asarray(v0[0]), jnp.asarray(v0[1]))
    for i, g in enumerate(grads):
        h = 1e-5 * v0[i]
        up = list(v0)
        dn = list(v0)
        up[i] += h
        dn[i] -= h
        fd = (float(scalar(*up)) - float(scalar(*dn))) / (2 * h)  # numpy path
        assert float(g) == pytest.approx(fd, rel=1e-6)
        assert abs(float(g)) > 0


# ----------------------------------------------------------------------------------------------- validation
def test_bad_inputs_raise_value_error_naming_argument():
    p = qc.crazyflie()
    x = qc.make_state()
    w = np.full(4, 1500.0)
    bad_x = x.copy()
    bad_x[4] = np.nan
    with pytest.raises(ValueError, match=r"\bx\b"):
        qc.quad_step(bad_x, w, p, 0.01)
    with pytest.raises(ValueError, match=r"\bx\b"):
        qc.quad_derivative(x[:12], w, p)
    with pytest.raises(ValueError, match=r"\bw\b"):
        qc.quad_step(x, w[:3], p, 0.01)
    with pytest.raises(ValueError, match=r"\bw\b"):
        qc.quad_derivative(x, np.array([1.0, np.inf, 0.0, 0.0]), p)
    with pytest.raises(ValueError, match="wind_world"):
        qc.quad_step(x, w, p, 0.01, wind_world=np.array([0.0, np.nan, 0.0]))
    with pytest.raises(ValueError, match="f_ext_world"):
        qc.quad_derivative(x, w, p, f_ext_world=np.zeros(2))
    with pytest.raises(ValueError, match="tau_ext_body"):
        qc.quad_derivative(x, w, p, tau_ext_body=[0.0, np.nan, 0.0])
    with pytest.raises(ValueError, match="dt"):
        qc.quad_step(x, w, p, -0.01)
    with pytest.raises(ValueError, match="torque"):
        qc.rotor_speeds_from_wrench(0.3, np.zeros(2), p)
    with pytest.raises(ValueError, match="euler"):
        qc.make_state(euler=(0.0, np.nan, 0.0))


@pytest.mark.parametrize(
    "change, match",
    [
        (dict(mass=-0.1), "mass"),
        (dict(inertia=np.diag([1e-5, -1e-5, 2e-5])), "inertia"),
        (dict(inertia=np.array([[1e-5, 2e-6, 0], [0, 1e-5, 0], [0, 0, 2e-5]])), "inertia"),
        (dict(k_T=0.0), "k_T"),
        (dict(k_Q=-1e-10), "k_Q"),
        (dict(motor_tau=0.0), "motor_tau"),
        (dict(w_max=0.0), "w_max"),
        (dict(w_min=3000.0), "w_max"),
        (dict(arm_length=float("nan")), "arm_length"),
        (dict(body_drag=[0.1, -0.1, 0.0]), "body_drag"),
        (dict(layout="hexa"), "layout"),
        (dict(rotor_order=("FR", "BR", "BL", "F")), "rotor_order"),
        (dict(spin=(1.0, 1.0, 1.0, 1.0)), "singular"),
        (dict(spin=(1.0, -1.0, 2.0, -1.0)), "spin"),
        (dict(ground_altitude=20000.0), "ground_altitude"),
        (dict(v_ref=0.0), "v_ref"),
        (dict(rotor_radius=-0.01), "rotor_radius"),
        (dict(effects={"thrust_fator": np.ones(4)}), "thrust_fator"),
        (dict(effects={"com_offset": [0.0, 0.0]}), "com_offset"),
        (dict(effects={"thrust_factor": [1.0, 1.0, -0.5, 1.0]}), "thrust_factor"),
        (dict(effects={"ground_effect_gain": float("nan")}), "ground_effect_gain"),
    ],
)
def test_invalid_params_raise_value_error_naming_them(change, match):
    with pytest.raises(ValueError, match=match):
        qc.crazyflie(**change)


def test_params_json_roundtrip():
    import json

    from sixdof.dynamics.params import from_dict, to_dict

    for p in (qc.crazyflie(), qc.iris(), qc.crazyflie(effects={"thrust_factor": [1, 0.9, 1, 1], "com_offset": [1e-3, 0, 0]})):
        p2 = from_dict(qc.QuadParams, json.loads(json.dumps(to_dict(p))))
        assert sorted(p2.effects) == sorted(p.effects)
        assert p2.spin == p.spin and p2.rotor_order == p.rotor_order and p2.layout == p.layout
        np.testing.assert_array_equal(qc.allocation_matrix(p2), qc.allocation_matrix(p))
        x = qc.make_state(omega=(0.1, 0.2, 0.3))
        w = np.full(4, float(qc.hover_rotor_speed(p)))
        np.testing.assert_array_equal(qc.quad_step(x, w, p2, 0.01), qc.quad_step(x, w, p, 0.01))


def test_make_state_and_frames():
    x = qc.make_state(position=(1, 2, 3), velocity=(4, 5, 6), euler=(0.0, 0.0, math.pi / 2), omega=(7, 8, 9))
    assert x.shape == (13,)
    R = np.asarray(quat_to_rotmat(x[6:10]))
    np.testing.assert_allclose(R @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)  # ENU yaw +90 deg: nose north
    np.testing.assert_allclose(x[[0, 1, 2, 3, 4, 5, 10, 11, 12]], [1, 2, 3, 4, 5, 6, 7, 8, 9])
    # thrust acts along +z_body: rolled +30 deg (right wing down), hover thrust accelerates towards -y (right)
    p = qc.crazyflie()
    x = qc.make_state(euler=(math.radians(30), 0.0, 0.0))
    xd = qc.quad_derivative(x, np.full(4, float(qc.hover_rotor_speed(p))), p)
    assert xd[4] == pytest.approx(-p.gravity * math.sin(math.radians(30)), rel=1e-12)
    # negative rotor speeds are clipped to zero: free fall
    xd = qc.quad_derivative(qc.make_state(), np.full(4, -500.0), p)
    assert xd[5] == pytest.approx(-p.gravity, rel=1e-15)


def test_crazyflie_pwm_map_is_foerster_linear_rpm_and_invertible():
    a, b = qc.CF_PWM_TO_RPM
    pwm = np.array([0.0, 10000.0, 65535.0])
    w = qc.crazyflie_pwm_to_speed(pwm)
    np.testing.assert_allclose(w * 60.0 / (2 * math.pi), a * pwm + b, rtol=1e-14)
    np.testing.assert_allclose(qc.crazyflie_speed_to_pwm(w), pwm, atol=1e-9)
    assert float(w[-1]) == pytest.approx(float(qc.crazyflie().w_max), rel=1e-14)  # full PWM = w_max


def test_closed_form_inertia_solve_matches_linalg():
    rng = np.random.default_rng(0)
    for J in (np.asarray(qc.crazyflie().inertia), np.asarray(qc.iris().inertia)):
        lu = qc._lu3(J)
        for b in rng.standard_normal((200, 3)) * 1e-4:
            np.testing.assert_allclose(qc._lu3_solve(lu, tuple(b)), np.linalg.solve(J, b), rtol=1e-14, atol=1e-20)
    M = rng.standard_normal((3, 3))
    J = M @ M.T + 0.5 * np.eye(3)  # general SPD
    b = rng.standard_normal(3)
    np.testing.assert_allclose(qc._lu3_solve(qc._lu3(J), tuple(b)), np.linalg.solve(J, b), rtol=1e-12)


@pytest.mark.parametrize("backend", ["numpy", "jax"])
def test_component_derivative_equals_the_matrix_equations(backend):
    """The model is written on components (for batching); it must equal the Newton-Euler equations written
    with matrices (module docstring), here for a general SPD inertia, drag, wind and an external wrench."""
    rng = np.random.default_rng(11)
    M = rng.standard_normal((3, 3)) * 3e-6
    J = M @ M.T + np.diag([1.4e-5, 1.4e-5, 2.2e-5])
    p = qc.crazyflie(inertia=J, body_drag=[0.002, 0.003, 0.004], isa_density=True, ground_altitude=800.0)
    for _ in range(20):
        q = rng.standard_normal(4)
        x = np.concatenate([rng.standard_normal(3), rng.standard_normal(3), q / np.linalg.norm(q), 3 * rng.standard_normal(3)])
        w = float(qc.hover_rotor_speed(p)) * (1 + 0.3 * rng.standard_normal(4))
        wind, f_ext, tau_ext = rng.standard_normal(3), 1e-2 * rng.standard_normal(3), 1e-5 * rng.standard_normal(3)
        R = quat_to_rotmat(x[6:10])
        sigma = float(qc.density_ratio(p.ground_altitude + x[2]))
        wc = np.maximum(w, 0.0)
        wrench = sigma * (np.asarray(qc.allocation_matrix(p)) @ wc**2)
        vb = R.T @ (x[3:6] - wind)
        kd = np.array([p.k_drag_xy, p.k_drag_xy, p.k_drag_z])
        f_body = sigma * (-wc.sum() * kd * vb - np.asarray(p.body_drag) * np.abs(vb) * vb)
        v_dot = (R @ (f_body + [0.0, 0.0, wrench[0]]) + f_ext) / p.mass - [0.0, 0.0, p.gravity]
        om = x[10:13]
        h = p.J_r * np.sum(np.asarray(p.spin) * wc)
        tau = wrench[1:] - np.cross(om, J @ om) - np.cross(om, [0.0, 0.0, h]) + tau_ext
        wq, a, b, c = x[6:10]
        q_dot = 0.5 * np.array([[-a, -b, -c], [wq, -c, b], [c, wq, -a], [-b, a, wq]]) @ om
        want = np.concatenate([x[3:6], v_dot, q_dot, np.linalg.solve(J, tau)])
        args = (x, w, p, wind, f_ext, tau_ext)
        if backend == "jax":
            args = tuple(jnp.asarray(a) if isinstance(a, np.ndarray) else a for a in args)
        got = np.asarray(qc.quad_derivative(*args[:3], wind_world=args[3], f_ext_world=args[4], tau_ext_body=args[5]))
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12 * np.max(np.abs(want)))


def test_cross_numpy_fast_path_is_bit_identical_and_keeps_other_dtypes():
    """rotations.cross on float64 numpy 3-vectors runs on Python floats: the same products and differences as
    the component formula (bit-identical), against np.cross to rounding; float32 and JAX keep their dtype."""
    from sixdof.dynamics import rov
    from sixdof.dynamics.rotations import cross

    assert rov.cross is cross  # the ROV derivative's cross products are this function

    rng = np.random.default_rng(0)
    for _ in range(2000):
        a, b = rng.normal(size=3) * rng.uniform(0.0, 100.0), rng.normal(size=3)
        formula = np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])
        got = cross(a, b)
        assert got.dtype == np.float64 and got.shape == (3,)
        np.testing.assert_array_equal(got, formula)
        np.testing.assert_allclose(got, np.cross(a, b), rtol=1e-12, atol=1e-12)
    a32 = np.ones(3, np.float32)
    assert cross(a32, np.array([1.0, 2.0, 3.0], np.float32)).dtype == np.float32
    jnp = pytest.importorskip("jax.numpy")
    np.testing.assert_allclose(np.asarray(cross(jnp.asarray([1.0, 0, 0]), jnp.asarray([0, 1.0, 0]))), [0, 0, 1])
