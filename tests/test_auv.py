"""REMUS 100 AUV model (sixdof.dynamics.auv): structure, passivity, equilibria, steady speed, pitch period,
fin/propeller signs, current consistency, numpy/JAX parity and transformations, input validation."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

jax = pytest.importorskip("jax")
import jax.numpy as jnp  # noqa: E402

from sixdof.dynamics import auv, marine  # noqa: E402
from sixdof.dynamics.rotations import euler_to_quat, quat_multiply, quat_to_euler, quat_to_rotmat  # noqa: E402

ZERO3 = np.zeros(3)


def neutral(params: auv.AUVParams | None = None, **kw) -> auv.AUVParams:
    """Params with W = B (volume = mass / rho) and any other replaced fields."""
    p = params or auv.remus100()
    p = dataclasses.replace(p, **kw) if kw else p
    return dataclasses.replace(p, volume=p.mass / p.rho)


CHUNK = 100  # steps per compiled scan; every rollout reuses the one compiled chunk (params and dt traced)


@jax.jit
def _chunk(x0, u, params, dt, v_c_n, a_c_n):
    def body(x, _):
        x1 = auv.auv_step(x, u, params, dt, v_c_n, a_c_n)
        return x1, x1

    return jax.lax.scan(body, x0, None, length=CHUNK)[1]


def rollout(x0, u, params, n, dt, v_c_n=ZERO3, a_c_n=ZERO3):
    """All states (n+1, 13) of an RK4 run with constant controls and current (n a multiple of CHUNK)."""
    assert n % CHUNK == 0
    x = jnp.asarray(x0, dtype=jnp.float64)
    args = (jnp.asarray(u, dtype=jnp.float64), params, jnp.asarray(dt, dtype=jnp.float64),
            jnp.asarray(v_c_n, dtype=jnp.float64), jnp.asarray(a_c_n, dtype=jnp.float64))
    out = [np.asarray(x)[None]]
    for _ in range(n // CHUNK):
        xs = _chunk(x, *args)
        x = xs[-1]
        out.append(np.asarray(xs))
    return np.concatenate(out)


def kinetic(xs, params, nu_c=None):
    M = np.asarray(auv.mass_matrix(params))
    nu = np.asarray(xs)[:, 7:13]
    if nu_c is not None:
        nu = nu - nu_c
    return 0.5 * np.einsum("ni,ij,nj->n", nu, M, nu)


def potential(xs, params):
    """-W z_G + B z_B (NED, z down): weight at the CG, buoyancy at the CB, from first principles."""
    xs = np.asarray(xs)
    R = np.stack([np.asarray(quat_to_rotmat(x[3:7])) for x in xs])
    z_g = xs[:, 2] + (R @ np.asarray(params.r_g))[:, 2]
    z_b = xs[:, 2] + (R @ np.asarray(params.r_b))[:, 2]
    return -params.W * z_g + params.B * z_b


def random_state(rng, scale_lin=1.0, scale_ang=0.5, euler_scale=(0.5, 0.5, math.pi)):
    euler = rng.uniform(-1, 1, 3) * np.asarray(euler_scale)
    nu = np.concatenate([rng.normal(size=3) * scale_lin, rng.normal(size=3) * scale_ang])
    return marine.make_state(rng.normal(size=3), euler, nu)


def euler_of(x):
    return np.asarray(quat_to_euler(np.asarray(x)[3:7]))


# --- parameters -----------------------------------------------------------------------------------------------


def test_default_parameters_match_sources():
    p = auv.remus100()
    assert isinstance(p, auv.AUVParams) and auv.REMUS100Params is auv.AUVParams
    # Fossen (MSS remus100.m): L = 1.6 m, D = 0.19 m, m = 31.9 kg, W = B; n_max = 1525 rpm
    assert p.length == 1.6 and p.diameter == 0.19
    assert abs(p.mass - 31.9) < 0.05
    assert abs(p.W - p.B) < 1e-9 * p.W
    assert p.n_max == 1525.0
    assert auv.CONTROL_SIZE == 3 and auv.STATE_SIZE == 13
    # spheroid added mass: surge << sway = heave < m (slender body), pitch = yaw
    A = np.diag(p.M_A)
    assert 0 < A[0] < 0.1 * p.mass and A[1] == A[2] and 0.8 * p.mass < A[1] < p.mass and A[4] == A[5]
    np.testing.assert_allclose(np.asarray(auv.mass_matrix(p)), np.asarray(auv.mass_matrix(p)).T, atol=0)


def test_hull_params_rederive_the_defaults_and_scale_like_a_spheroid():
    """hull_params(1.6, 0.19) is the default vehicle field by field; another hull scales as a spheroid:
    volume ~ L D^2, the Munk lever of the fins x = -a ~ L, W = B."""
    p, q = auv.remus100(), auv.hull_params(1.6, 0.19)
    for f in dataclasses.fields(p):
        if f.name != "effects":
            np.testing.assert_array_equal(np.asarray(getattr(q, f.name)), np.asarray(getattr(p, f.name)), f.name)
    h = auv.hull_params(1.33, 0.191)
    assert h.volume / p.volume == pytest.approx(1.33 * 0.191**2 / (1.6 * 0.19**2), rel=1e-12)
    assert h.r_rudder[0] / p.r_rudder[0] == pytest.approx(1.33 / 1.6, rel=1e-12)
    assert abs(h.W - h.B) < 1e-9 * h.W and h.fin_cl_alpha == p.fin_cl_alpha
    h.validate()


# --- 1. structure ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_coriolis_matrices_skew_symmetric(seed):
    rng = np.random.default_rng(seed)
    p = auv.remus100()
    p2 = dataclasses.replace(p, r_g=rng.normal(size=3) * 0.05)
    for params in (p, p2):
        M_RB = np.asarray(auv.rigid_body_mass_matrix(params))
        M_A = np.asarray(auv.added_mass_matrix(params))
        for _ in range(5):
            nu = rng.normal(size=6)
            for M in (M_RB, M_A):
                C = np.asarray(marine.coriolis_from_mass(M, nu))
                scale = np.abs(M).max() * np.abs(nu).max()
                np.testing.assert_allclose(C + C.T, 0.0, atol=1e-13 * scale)
                assert abs(nu @ C @ nu) <= 1e-13 * scale * np.abs(nu).max()
        # the model's own Coriolis terms do no work
        x = random_state(rng)
        f = auv.auv_forces(x, np.zeros(3), params)
        nu = x[7:13]
        assert abs(nu @ np.asarray(f["coriolis_rb"])) < 1e-12 * (1 + np.abs(f["coriolis_rb"]).max())
        nu_r = np.asarray(f["nu_r"])
        assert abs(nu_r @ np.asarray(f["coriolis_a"])) < 1e-12 * (1 + np.abs(f["coriolis_a"]).max())


@pytest.mark.parametrize("seed", range(4))
def test_hull_and_fin_forces_dissipative(seed):
    """At zero deflection: fin lift is perpendicular to the local flow, so fins and hull only dissipate."""
    rng = np.random.default_rng(seed)
    p = auv.remus100()
    for _ in range(20):
        x = random_state(rng, 1.5, 1.0)
        v_c = rng.normal(size=3) * 0.3
        f = auv.auv_forces(x, np.zeros(3), p, v_c)
        nu_r = np.asarray(f["nu_r"])
        assert nu_r @ np.asarray(f["tau_fins"]) <= 1e-12
        assert nu_r @ np.asarray(f["damping"]) >= -1e-12
        # with the fin drag and hull drag removed, lift does exactly no work
        q = dataclasses.replace(p, fin_cd0=0.0, fin_cd2=0.0, hull_cd0=0.0, hull_cd_induced=0.0)
        g = auv.auv_forces(x, np.zeros(3), q, v_c)
        power = nu_r @ np.asarray(g["tau_fins"])
        assert abs(power) < 1e-12 * (1 + np.abs(g["tau_fins"]).max())
        power_hull = nu_r @ np.asarray(g["hull_lift_drag"])
        assert abs(power_hull) < 1e-12 * (1 + np.abs(g["hull_lift_drag"]).max())


# --- 2. passivity ---------------------------------------------------------------------------------------------

N_LONG = 20000


def test_passivity_kinetic_energy_never_increases():
    """W = B, r_g = r_b (restoring neutralised), zero input and current: 0.5 nu^T M nu decreases every step."""
    r = np.array([0.01, -0.005, 0.02])
    p = neutral(r_g=r, r_b=r)
    rng = np.random.default_rng(7)
    x0s = np.stack([random_state(rng, 1.0, 0.6) for _ in range(3)])
    for x0 in x0s:
        xs = rollout(x0, np.zeros(3), p, N_LONG, auv.DEFAULT_DT)
        K = kinetic(xs, p)
        dK = np.diff(K)
        assert np.all(dK <= 1e-12 * K[:-1] + 1e-300), f"max relative increase {np.max(dK / K[:-1]):.3g}"
        assert K[-1] < 1e-4 * K[0]  # and it really dissipates


def test_passivity_total_energy_with_restoring():
    """W != B, CG below CB: kinetic + potential energy never increases."""
    p = dataclasses.replace(auv.remus100(), volume=1.01 * auv.remus100().volume,
                            r_g=np.array([0.005, 0.002, 0.02]), r_b=np.array([0.0, 0.0, -0.003]))
    rng = np.random.default_rng(11)
    x0s = np.stack([random_state(rng, 1.0, 0.6) for _ in range(2)])
    for x0 in x0s:
        xs = rollout(x0, np.zeros(3), p, N_LONG, auv.DEFAULT_DT)
        K = kinetic(xs, p)
        E = K + potential(xs, p)
        scale = K[0] + abs(E[0]) + np.abs(E).max()
        assert np.all(np.diff(E) <= 1e-12 * scale), f"max increase {np.diff(E).max():.3g} J"
        assert E[-1] < E[0] - 0.5 * K[0]


# --- 3. equilibrium at rest -----------------------------------------------------------------------------------


def test_neutral_buoyancy_at_rest_stays_at_rest():
    p = neutral()  # default: CG 2 cm directly below the CB
    x0 = marine.make_state((3.0, -1.0, 12.0), (0.0, 0.0, 1.1))
    u = np.array([0.1, -0.15, 0.0])  # deflected fins, no flow: no force
    np.testing.assert_array_equal(np.asarray(auv.auv_derivative(x0, u, p))[7:], 0.0)
    xs = np.asarray(rollout(jnp.asarray(x0), jnp.asarray(u), p, 3000, auv.DEFAULT_DT))
    np.testing.assert_allclose(xs - x0, 0.0, atol=1e-12)


# --- 4. steady surge speed ------------------------------------------------------------------------------------


def _surge_balance(p, U):
    """Thrust - drag [N] of a level straight run at speed U from the formulas (Fossen MSS remus100.m)."""
    n = p.n_max / 60.0
    D = p.prop_diameter
    Va = (1 - p.wake_fraction) * U
    KT = p.KT_0 + (p.KT_max - p.KT_0) / p.Ja_max * Va / (n * D)
    thrust = (1 - p.thrust_deduction) * p.rho * D**4 * KT * n * n
    drag = 0.5 * p.rho * p.hull_area * p.hull_cd0 * U * U + p.D_lin[0] * math.exp(-p.lin_damping_fade * U) * U
    return thrust - drag


def test_steady_surge_speed_at_max_rpm():
    """Fossen (MSS remus100.m / remus100.py): 'maximum speed of 2.5 m/s ... at 1525 rpm'; tolerance 0.1 m/s."""
    from scipy.optimize import brentq

    p = auv.remus100()
    x0 = marine.make_state((0, 0, 20.0))
    xs = np.asarray(rollout(jnp.asarray(x0), jnp.array([0.0, 0.0, p.n_max]), p, 3000, 0.05))  # 150 s
    u = xs[:, 7]
    assert np.ptp(u[-200:]) < 1e-8  # steady over the last 10 s
    U = u[-1]
    assert abs(U - 2.5) <= 0.1, U
    assert np.abs(xs[-1, 8:13]).max() < 1e-9 and abs(euler_of(xs[-1])[1]) < 1e-9  # straight and level
    # (the start-up transient pitches the vehicle: the thrust acts above the CG, so the depth drifts a little)
    U_balance = brentq(lambda s: _surge_balance(p, s), 0.1, 5.0, xtol=1e-14)
    assert abs(U - U_balance) < 1e-8
    # the propeller torque heels the vehicle to phi = K / (W BG)
    K = np.asarray(auv.auv_forces(xs[-1], np.array([0, 0, p.n_max]), p)["tau_prop"])[3]
    phi = euler_of(xs[-1])[0]
    assert abs(math.sin(phi) - K / (p.W * (p.r_g[2] - p.r_b[2]))) < 1e-6


# --- 5. pitch period ------------------------------------------------------------------------------------------


def test_pitch_restoring_period_matches_analytic():
    D_lin = np.array(auv.remus100().D_lin)
    D_lin[4] = 0.0
    # pitch damping removed: linear pitch term, cross-flow drag and fin drag (fin/hull lift do no work)
    p = neutral(D_lin=D_lin, crossflow_cd=0.0, fin_cd0=0.0, fin_cd2=0.0)
    theta0 = 0.02
    x0 = marine.make_state((0, 0, 5.0), (0.0, theta0, 0.0))
    dt = 0.01
    xs = np.asarray(rollout(jnp.asarray(x0), jnp.zeros(3), p, 7000, dt))
    theta = np.array([euler_of(x)[1] for x in xs])
    t = np.arange(len(theta)) * dt
    i = np.nonzero((theta[:-1] < 0) & (theta[1:] >= 0))[0]
    tc = t[i] - theta[i] * dt / (theta[i + 1] - theta[i])
    T_sim = np.mean(np.diff(tc))
    M = np.asarray(auv.mass_matrix(p))
    BG = p.r_g[2] - p.r_b[2]
    T_analytic = 2 * math.pi * math.sqrt(M[4, 4] / (p.W * BG))  # (I_y + M_A[4,4]) about the CO
    assert len(tc) >= 8
    assert abs(T_sim / T_analytic - 1) < 0.01, (T_sim, T_analytic)
    assert np.abs(theta[-800:]).max() > 0.95 * theta0  # undamped


# --- 6. control signs -----------------------------------------------------------------------------------------


def _cruise_state(p, n=None):
    n = p.n_max if n is None else n
    xs = rollout(marine.make_state((0, 0, 20.0)), np.array([0.0, 0.0, n]), p, 3000, 0.05)
    return xs[-1]


def test_fin_signs_at_cruise():
    p = auv.remus100()
    x_c = _cruise_state(p)
    assert x_c[7] > 2.0
    d = math.radians(5.0)
    n = p.n_max
    # positive stern plane: nose down (negative pitch moment, q < 0, theta decreases, the vehicle dives)
    xd = np.asarray(auv.auv_derivative(x_c, np.array([0.0, d, n]), p))
    assert xd[11] < 0
    f = auv.auv_forces(x_c, np.array([0.0, d, n]), p)
    assert np.asarray(f["tau_stern"])[2] < 0 and np.asarray(f["tau_stern"])[4] < 0
    xs = np.asarray(rollout(jnp.asarray(x_c), jnp.array([0.0, d, n]), p, 100, auv.DEFAULT_DT))
    th0 = euler_of(x_c)[1]
    assert euler_of(xs[-1])[1] < th0 - 0.05 and xs[-1, 11] < 0 and xs[-1, 2] > x_c[2]
    xs = np.asarray(rollout(jnp.asarray(x_c), jnp.array([0.0, -d, n]), p, 100, auv.DEFAULT_DT))
    assert euler_of(xs[-1])[1] > th0 + 0.05 and xs[-1, 2] < x_c[2]
    # positive rudder: tail pushed to port, positive yaw moment, turn to starboard (r > 0, psi increases)
    xd = np.asarray(auv.auv_derivative(x_c, np.array([d, 0.0, n]), p))
    assert xd[12] > 0
    f = auv.auv_forces(x_c, np.array([d, 0.0, n]), p)
    assert np.asarray(f["tau_rudder"])[1] < 0 and np.asarray(f["tau_rudder"])[5] > 0
    psi0 = euler_of(x_c)[2]
    xs = np.asarray(rollout(jnp.asarray(x_c), jnp.array([d, 0.0, n]), p, 100, auv.DEFAULT_DT))
    assert euler_of(xs[-1])[2] > psi0 + 0.05 and xs[-1, 12] > 0
    xs = np.asarray(rollout(jnp.asarray(x_c), jnp.array([-d, 0.0, n]), p, 100, auv.DEFAULT_DT))
    assert euler_of(xs[-1])[2] < psi0 - 0.05


def test_fin_force_vanishes_without_flow_and_saturates():
    p = auv.remus100()
    x = marine.make_state(nu=(1.5, 0, 0, 0, 0, 0))
    f_max = np.asarray(auv.auv_forces(x, np.array([0, p.delta_max, 0]), p)["tau_fins"])
    f_over = np.asarray(auv.auv_forces(x, np.array([0, 3 * p.delta_max, 0]), p)["tau_fins"])
    np.testing.assert_array_equal(f_max, f_over)
    # small angles: Z = -1/2 rho A C_L_alpha U^2 delta (Prestero's Z_uu_delta_s = -rho c_L_alpha S_fin)
    d = 1e-4
    Z = np.asarray(auv.auv_forces(x, np.array([0, d, 0]), p)["tau_stern"])[2]
    np.testing.assert_allclose(Z, -0.5 * p.rho * p.stern_area * p.fin_cl_alpha * 1.5**2 * d, rtol=1e-6)


def test_propeller_thrust_monotone_and_zero_at_rest():
    p = auv.remus100()
    rpm = np.linspace(-p.n_max, p.n_max, 61)
    for U in (0.0, 1.0, 2.0):
        x = marine.make_state(nu=(U, 0, 0, 0, 0, 0))
        tp = np.array([np.asarray(auv.auv_forces(x, np.array([0, 0, n]), p)["tau_prop"]) for n in rpm])
        zero = tp[np.argmin(np.abs(rpm))]
        np.testing.assert_array_equal(zero, 0.0)
        np.testing.assert_array_equal(tp[:, [1, 2, 4, 5]], 0.0)
        n_design = (1 - p.wake_fraction) * U / (p.Ja_max * p.prop_diameter) * 60  # J_a <= J_max above this
        sel = rpm >= n_design
        assert np.all(np.diff(tp[sel, 0]) > 0) and np.all(tp[sel & (rpm > 0), 0] > 0)
        assert np.all(tp[rpm < 0, 0] < 0)
        if U == 0.0:
            assert np.all(np.diff(tp[:, 0]) >= 0)
            np.testing.assert_allclose(tp[-1, 0], (1 - p.thrust_deduction) * p.rho * p.prop_diameter**4
                                       * p.KT_0 * (p.n_max / 60) ** 2, rtol=1e-12)


# --- 7. ocean current -----------------------------------------------------------------------------------------


@pytest.mark.parametrize("case", ["free_attitude", "default_cg"])
def test_drifts_with_constant_current(case):
    v_c = np.array([0.4, -0.25, 0.05])
    if case == "free_attitude":
        p = neutral(r_g=ZERO3, r_b=ZERO3)  # any attitude is an equilibrium
        euler = (0.3, -0.2, 2.0)
    else:
        p = neutral()
        euler = (0.0, 0.0, -1.3)
    q = np.asarray(euler_to_quat(*euler))
    R = np.asarray(quat_to_rotmat(q))
    x0 = marine.make_state((1.0, 2.0, 10.0), euler, np.concatenate([R.T @ v_c, ZERO3]))
    u = np.array([0.1, -0.1, 0.0])
    n, dt = 2000, auv.DEFAULT_DT
    xs = np.asarray(rollout(jnp.asarray(x0), jnp.asarray(u), p, n, dt, jnp.asarray(v_c), jnp.zeros(3)))
    nu_r = np.stack([x[7:13] - np.concatenate([np.asarray(quat_to_rotmat(x[3:7])).T @ v_c, ZERO3]) for x in xs])
    assert np.abs(nu_r).max() < 1e-12
    np.testing.assert_allclose(xs[-1, :3], x0[:3] + v_c * n * dt, atol=1e-9)


def test_current_changes_relative_not_absolute_flow():
    """Same relative velocity, different current: identical hydrodynamic forces (Galilean invariance)."""
    p = auv.remus100()
    rng = np.random.default_rng(5)
    x = random_state(rng)
    v_c = rng.normal(size=3) * 0.5
    R = np.asarray(quat_to_rotmat(x[3:7]))
    x2 = x.copy()
    x2[7:10] = x[7:10] + R.T @ v_c
    u = np.array([0.1, 0.05, 1000.0])
    f1 = auv.auv_forces(x, u, p)
    f2 = auv.auv_forces(x2, u, p, v_c)
    for k in ("tau_fins", "tau_prop", "damping", "coriolis_a", "nu_r"):
        np.testing.assert_allclose(np.asarray(f2[k]), np.asarray(f1[k]), rtol=1e-12, atol=1e-12)


# --- 8. numpy / JAX -------------------------------------------------------------------------------------------


def test_numpy_jax_parity_1000_steps():
    p = auv.remus100()
    x0 = marine.make_state((0, 0, 10.0), (0.05, -0.02, 0.3), (1.2, 0.05, -0.03, 0.02, 0.01, -0.02))
    u = np.array([0.06, -0.04, 1200.0])
    v_c = np.array([0.2, -0.1, 0.02])
    a_c = np.array([0.002, 0.001, 0.0])
    n, dt = 1000, auv.DEFAULT_DT
    x = x0.copy()
    xs_np = [x]
    for _ in range(n):
        x = auv.auv_step(x, u, p, dt, v_c, a_c)
        assert isinstance(x, np.ndarray)
        xs_np.append(x)
    xs_np = np.stack(xs_np)
    xs_jx = np.asarray(rollout(jnp.asarray(x0), jnp.asarray(u), p, n, dt, jnp.asarray(v_c), jnp.asarray(a_c)))
    scale = np.abs(xs_np).max(axis=0) + 1.0
    np.testing.assert_allclose(xs_jx, xs_np, rtol=1e-9, atol=1e-9 * scale.max())
    assert np.abs(np.diff(xs_np[:, 10:13], axis=0)).max() > 0  # it manoeuvres


def test_jit_vmap_grad():
    p = auv.remus100()
    rng = np.random.default_rng(9)
    x0 = random_state(rng)
    u = np.array([0.1, -0.05, 1300.0])
    v_c = np.array([0.1, 0.2, 0.0])
    dt = auv.DEFAULT_DT
    ref = auv.auv_step(x0, u, p, dt, v_c)
    # jit: the first state of the compiled scan chunk is one jitted auv_step
    first = _chunk(jnp.asarray(x0), jnp.asarray(u), p, jnp.asarray(dt), jnp.asarray(v_c), jnp.zeros(3))[0]
    np.testing.assert_allclose(np.asarray(first), ref, rtol=1e-12, atol=1e-12)
    # vmap over a batch of states and over stacked params (one compiled function)
    xb = np.stack([random_state(rng) for _ in range(3)])
    p2 = dataclasses.replace(p, mass=1.05 * p.mass, fin_cl_alpha=2.5, r_g=np.array([0.0, 0.0, 0.03]))
    stacked = jax.tree_util.tree_map(lambda a, b: jnp.stack([jnp.asarray(a), jnp.asarray(b)]), p, p2)

    @jax.jit
    def batched(xb, x, pb):
        over_x = jax.vmap(lambda xi: auv.auv_step(xi, jnp.asarray(u), p, dt, jnp.asarray(v_c)))(xb)
        over_p = jax.vmap(lambda pp: auv.auv_step(x, jnp.asarray(u), pp, dt, jnp.asarray(v_c)))(pb)
        return over_x, over_p

    outb, outp = (np.asarray(o) for o in batched(jnp.asarray(xb), jnp.asarray(x0), stacked))
    for xi, oi in zip(xb, outb):
        np.testing.assert_allclose(oi, auv.auv_step(xi, u, p, dt, v_c), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(outp[0], ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(outp[1], auv.auv_step(x0, u, p2, dt, v_c), rtol=1e-12, atol=1e-12)
    assert np.abs(outp[1] - ref).max() > 1e-6

    # grad of a scalar of the next state w.r.t. the mass, against a central finite difference (numpy)
    def scalar(m, x):
        pm = dataclasses.replace(p, mass=m)
        x1 = auv.auv_step(x, jnp.asarray(u), pm, dt, jnp.asarray(v_c))
        return jnp.sum(x1[7:13] ** 2) + x1[2]

    grad = jax.jit(jax.grad(scalar))
    g = float(grad(jnp.asarray(p.mass), jnp.asarray(x0)))

    def scalar_np(m):
        x1 = auv.auv_step(x0, u, dataclasses.replace(p, mass=m), dt, v_c)
        return np.sum(x1[7:13] ** 2) + x1[2]

    h = 1e-4
    fd = (scalar_np(p.mass + h) - scalar_np(p.mass - h)) / (2 * h)
    assert np.isfinite(g) and abs(g) > 1e-8
    np.testing.assert_allclose(g, fd, rtol=1e-6)
    # the gradient is finite at rest too (regularised norms; same compiled function)
    assert np.isfinite(float(grad(jnp.asarray(p.mass), jnp.asarray(marine.make_state()))))


# --- default dt -----------------------------------------------------------------------------------------------


def test_cruise_eigenvalues_support_default_dt():
    """Module docstring: linearisation at the n_max cruise is stable and |lambda| dt <= 0.13 at dt = 0.02 s."""
    p = auv.remus100()
    x_c = _cruise_state(p)
    u = jnp.array([0.0, 0.0, p.n_max])
    q0 = jnp.asarray(x_c[3:7])

    def f(z):
        dq = jnp.concatenate([jnp.ones(1), 0.5 * z[6:9]])
        q = quat_multiply(q0, dq)
        x = jnp.concatenate([jnp.asarray(x_c[:3]), q / jnp.linalg.norm(q), z[:6]])
        xd = auv.auv_derivative(x, u, p)
        return jnp.concatenate([xd[7:13], z[3:6]])  # attitude error rate = omega at the equilibrium

    z0 = jnp.concatenate([jnp.asarray(x_c[7:13]), jnp.zeros(3)])
    J, f0 = jax.jit(jax.jacfwd(lambda z: (f(z), f(z)), has_aux=True))(z0)
    np.testing.assert_allclose(np.asarray(f0), 0.0, atol=1e-10)
    ev = np.linalg.eigvals(np.asarray(J))
    assert ev.real.max() < 1e-8  # stable (one zero eigenvalue: heading)
    assert np.sum(np.abs(ev) < 1e-8) == 1
    assert np.abs(ev).max() * auv.DEFAULT_DT <= 0.13
    # RK4 at DEFAULT_DT vs 8 substeps over a 20 s manoeuvre from cruise
    ctrl = jnp.array([0.15, -0.1, p.n_max])
    a = np.asarray(rollout(jnp.asarray(x_c), ctrl, p, 1000, auv.DEFAULT_DT))[-1]
    b = np.asarray(rollout(jnp.asarray(x_c), ctrl, p, 8000, auv.DEFAULT_DT / 8))[-1]
    assert np.abs(a[7:] - b[7:]).max() < 1e-5 and np.abs(a[:3] - b[:3]).max() < 1e-4


# --- 9. bad input ---------------------------------------------------------------------------------------------


def test_bad_inputs_raise_value_errors_naming_argument():
    p = auv.remus100()
    x = marine.make_state()
    u = np.zeros(3)
    bad_x = x.copy()
    bad_x[8] = np.nan
    for fn in (lambda *a: auv.auv_derivative(*a), lambda *a: auv.auv_step(*a, 0.02), lambda *a: auv.auv_forces(*a)):
        with pytest.raises(ValueError, match=r"^x "):
            fn(bad_x, u, p)
        with pytest.raises(ValueError, match=r"^x must have shape"):
            fn(x[:12], u, p)
        with pytest.raises(ValueError, match=r"^u "):
            fn(x, np.array([0.0, np.inf, 0.0]), p)
        with pytest.raises(ValueError, match=r"^u must have shape"):
            fn(x, np.zeros(2), p)
        with pytest.raises(ValueError, match=r"^v_c_n"):
            fn(x, u, p, np.array([np.nan, 0, 0]))
    with pytest.raises(ValueError, match="a_c_n"):
        auv.auv_derivative(x, u, p, ZERO3, np.zeros(2))
    with pytest.raises(ValueError, match="dt"):
        auv.auv_step(x, u, p, -0.1)


@pytest.mark.parametrize(
    "field,value",
    [
        ("mass", -1.0),
        ("mass", float("nan")),
        ("volume", 0.0),
        ("I_g", -np.eye(3)),
        ("M_A", -np.eye(6)),
        ("M_A", np.ones((6, 5))),
        ("D_lin", -np.ones(6)),
        ("r_g", np.zeros(2)),
        ("delta_max", 2.0),
        ("n_max", 0.0),
        ("thrust_deduction", 1.5),
        ("fin_cd2", -0.1),
        ("crossflow_cd", -1.0),
    ],
)
def test_invalid_params_raise_naming_field(field, value):
    with pytest.raises(ValueError, match=field):
        dataclasses.replace(auv.remus100(), **{field: value})


def test_non_spd_total_mass_matrix_rejected():
    M_A = np.array(auv.remus100().M_A)
    M_A[3, 3] = 0.0
    M_A[1, 3] = M_A[3, 1] = 5.0  # symmetric but makes M indefinite
    with pytest.raises(ValueError, match="M_A|mass matrix"):
        dataclasses.replace(auv.remus100(), M_A=M_A)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_crossflow_strip_sums_agree_between_numpy_and_jax(seed):
    """The JAX cross-flow drag writes the strip sums out strip by strip (no reduction kernels); numpy sums the
    strip arrays. Both integrate the same strips: they agree to rounding, and the wrench resists the motion
    (sway force against v, heave force against w)."""
    p = auv.remus100()
    nu_r = np.random.default_rng(seed).normal(0.0, [1.0, 0.3, 0.3, 0.2, 0.2, 0.2])
    cd = float(p.crossflow_cd)
    ref = auv._crossflow(nu_r, p, cd)
    out = np.asarray(auv._crossflow(jnp.asarray(nu_r), p, jnp.asarray(cd)))
    np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
    assert ref[0] == 0.0 and ref[3] == 0.0
    still = np.array([0.0, nu_r[1], nu_r[2], 0.0, 0.0, 0.0])  # pure sway + heave: the drag opposes each
    f = np.asarray(auv._crossflow(jnp.asarray(still), p, jnp.asarray(cd)))
    assert f[1] * still[1] < 0 and f[2] * still[2] < 0
