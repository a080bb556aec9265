"""BlueROV2 Heavy model (sixdof.dynamics.rov): structure, passivity, analytic responses, allocation, current,
numpy/JAX parity and transformations, input validation."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

jax = pytest.importorskip("jax")
import jax.numpy as jnp  # noqa: E402

from sixdof.dynamics import marine, rov  # noqa: E402
from sixdof.dynamics.rotations import euler_to_quat, quat_to_rotmat  # noqa: E402

ZERO3 = np.zeros(3)


def neutral(params: rov.ROVParams | None = None, **kw) -> rov.ROVParams:
    """Params with W = B (and any other replaced fields)."""
    p = params or rov.ROVParams()
    return dataclasses.replace(p, B=p.W, **kw)


def rest_state(euler=(0.0, 0.0, 0.0), nu=(0.0,) * 6, pos=(1.0, -2.0, 5.0)) -> np.ndarray:
    return marine.make_state(pos, euler, nu)


CHUNK = 500


@functools.lru_cache(maxsize=None)
def _rollout(dt: float):
    """One compiled lax.scan of CHUNK steps per dt (shared by all tests to keep compile time down)."""

    @jax.jit
    def run(x0, u, params, v_c_n, a_c_n):
        def body(x, _):
            x1 = rov.rov_step(x, u, params, dt, v_c_n, a_c_n)
            return x1, x1

        return jax.lax.scan(body, x0, None, length=CHUNK)[1]

    return run


def make_rollout(params, dt, n, v_c_n=ZERO3, a_c_n=ZERO3):
    """jit + lax.scan rollout with constant inputs; returns the states (n+1, 13), n a multiple of CHUNK."""
    assert n % CHUNK == 0
    run = _rollout(float(dt))

    def rollout(x0, u):
        x = jnp.asarray(x0)
        out = [x[None]]
        for _ in range(n // CHUNK):
            xs = run(x, jnp.asarray(u), params, jnp.asarray(v_c_n), jnp.asarray(a_c_n))
            out.append(xs)
            x = xs[-1]
        return jnp.concatenate(out)

    return rollout


def kinetic(xs, params):
    M = np.asarray(rov.mass_matrix(params))
    nu = np.asarray(xs)[:, 7:13]
    return 0.5 * np.einsum("ni,ij,nj->n", nu, M, nu)


def potential(xs, params):
    """U = -W z_G + B z_B (NED, z down): weight at the CG, buoyancy at the CB, from first principles."""
    xs = np.asarray(xs)
    out = []
    for x in xs:
        R = np.asarray(quat_to_rotmat(x[3:7]))
        z_g = x[2] + (R @ np.asarray(params.r_g))[2]
        z_b = x[2] + (R @ np.asarray(params.r_b))[2]
        out.append(-params.W * z_g + params.B * z_b)
    return np.array(out)


def terminal_speed(force, d_lin, d_quad):
    """Positive root of force = d_lin s + d_quad s^2."""
    return (-d_lin + np.sqrt(d_lin**2 + 4.0 * d_quad * force)) / (2.0 * d_quad)


# --- 1. Coriolis structure ------------------------------------------------------------------------------------


def test_coriolis_skew_symmetric_and_workless():
    rng = np.random.default_rng(0)
    p = rov.ROVParams(r_g=(0.01, -0.005, 0.02))  # CG offset so that M_RB has off-diagonal blocks
    c = rov.rov_constants(p)
    M_RB, M_A = c.M_RB, c.M_A
    assert np.abs(M_RB[:3, 3:]).max() > 0
    for _ in range(20):
        nu = rng.normal(size=6)
        for M in (M_RB, M_A):
            C = marine.coriolis_from_mass(M, nu)
            np.testing.assert_allclose(C + C.T, 0.0, atol=1e-12)
            assert abs(nu @ C @ nu) < 1e-12 * (1 + nu @ nu) * np.abs(M).max()
        # the same through the diagnostic API (no current: nu_r = nu)
        x = rest_state(euler=rng.uniform(-1, 1, 3), nu=nu)
        t = rov.rov_forces(x, np.zeros(8), p)
        assert abs(nu @ t["coriolis_rb"]) < 1e-11
        assert abs(nu @ t["coriolis_a"]) < 1e-11


# --- 2. Passivity --------------------------------------------------------------------------------------------


def test_passivity_kinetic_energy_without_restoring():
    """W = B and r_g = r_b: g(eta) = 0, so d/dt(0.5 nu^T M nu) = -nu^T D nu <= 0."""
    r = (0.004, -0.003, 0.015)
    p = neutral(r_g=r, r_b=r)
    dt, n = rov.DEFAULT_DT, 10000  # 200 s
    run = make_rollout(p, dt, n)
    for seed in range(3):
        rng = np.random.default_rng(seed)
        nu0 = np.concatenate([rng.uniform(-0.6, 0.6, 3), rng.uniform(-3.0, 3.0, 3)])
        x0 = rest_state(euler=rng.uniform(-1.0, 1.0, 3), nu=nu0)
        xs = run(jnp.asarray(x0), jnp.zeros(8))
        ke = kinetic(xs, p)
        assert np.all(np.diff(ke) <= 1e-12 * ke[0]), np.diff(ke).max()
        assert ke[-1] < 0.05 * ke[0]  # it really dissipates


def test_passivity_total_energy_with_restoring():
    """Default W != B and r_g != r_b: KE + PE never increases (PE = -W z_G + B z_B)."""
    p = rov.ROVParams(r_g=(0.005, -0.004, 0.01))  # CB 2 cm above the CG and laterally offset
    dt, n = rov.DEFAULT_DT, 5000  # 100 s
    run = make_rollout(p, dt, n)
    rng = np.random.default_rng(7)
    nu0 = np.concatenate([rng.uniform(-0.5, 0.5, 3), rng.uniform(-2.0, 2.0, 3)])
    x0 = rest_state(euler=(0.8, -0.5, 2.0), nu=nu0)
    xs = np.asarray(run(jnp.asarray(x0), jnp.zeros(8)))[::5]  # every 0.1 s (PE is evaluated in numpy)
    e = kinetic(xs, p) + potential(xs, p)
    assert np.all(np.diff(e) <= 1e-10 * abs(e[0]) + 1e-12), np.diff(e).max()
    assert e[-1] < e[0] - 1.0


# --- 3. Buoyancy ---------------------------------------------------------------------------------------------


def test_neutral_buoyancy_at_rest_stays_at_rest():
    p = neutral()
    x0 = rest_state(euler=(0.0, 0.0, 1.1))
    np.testing.assert_allclose(rov.rov_derivative(x0, np.zeros(8), p), 0.0, atol=1e-13)
    xs = make_rollout(p, rov.DEFAULT_DT, 1000)(jnp.asarray(x0), jnp.zeros(8))
    np.testing.assert_allclose(np.asarray(xs[-1]), x0, atol=1e-12)


def test_positive_buoyancy_terminal_heave_speed():
    p = rov.ROVParams()
    assert p.B > p.W  # default: slightly positive in sea water
    x0 = rest_state(euler=(0.0, 0.0, -0.4))
    xs = np.asarray(make_rollout(p, rov.DEFAULT_DT, 1500)(jnp.asarray(x0), jnp.zeros(8)))  # 30 s
    w = xs[:, 9]
    analytic = terminal_speed(p.B - p.W, p.damping_linear[2], p.damping_quadratic[2])
    assert np.all(np.diff(xs[:, 2]) <= 1e-15)  # z (down) never increases: it rises
    assert w[-1] < 0
    assert abs(-w[-1] - analytic) < 0.01 * analytic, (w[-1], analytic)
    np.testing.assert_allclose(xs[-1, 3:7], x0[3:7], atol=1e-12)  # stays upright, heading kept


# --- 4. Allocation -------------------------------------------------------------------------------------------


def test_allocation_matrix_rank_and_structure():
    p = rov.ROVParams()
    B = np.asarray(rov.allocation_matrix(p))
    assert B.shape == (6, rov.CONTROL_SIZE)
    assert np.linalg.matrix_rank(B) == 6
    # vertical thrusters give no horizontal force and no yaw; horizontal ones no heave
    np.testing.assert_allclose(B[[0, 1, 5], 4:], 0.0, atol=1e-15)
    np.testing.assert_allclose(B[2, :4], 0.0, atol=1e-15)


@pytest.mark.parametrize("axis,mag", [(0, 40.0), (1, -30.0), (2, 60.0), (2, -60.0), (5, 5.0), (3, 3.0), (4, -2.0)])
def test_allocate_reproduces_unsaturated_wrench(axis, mag):
    p = rov.ROVParams()
    tau = np.zeros(6)
    tau[axis] = mag
    f = np.asarray(rov.allocate(tau, p))
    assert np.all(f <= p.thrust_max) and np.all(f >= p.thrust_min)
    np.testing.assert_allclose(np.asarray(rov.allocation_matrix(p)) @ f, tau, atol=1e-10)


def test_pure_surge_command_has_no_yaw_or_roll():
    p = rov.ROVParams()
    B = np.asarray(rov.allocation_matrix(p))
    # equal horizontal thrust, each thruster pushing the vehicle forward (front pair reverse, rear pair forward)
    f = np.array([-20.0, -20.0, 20.0, 20.0, 0, 0, 0, 0])
    tau = B @ f
    assert tau[0] > 0
    np.testing.assert_allclose(tau[[1, 2, 3, 5]], 0.0, atol=1e-12)
    assert tau[0] == pytest.approx(4 * 20.0 * np.sqrt(0.5))
    # the horizontal thrusters sit 8.5 cm below the CO: a surge force pitches the nose up, M = z_t X
    assert tau[4] == pytest.approx(p.thruster_positions[0, 2] * tau[0])


def test_allocate_saturation_keeps_wrench_direction():
    p = rov.ROVParams()
    B = np.asarray(rov.allocation_matrix(p))
    rng = np.random.default_rng(3)
    for tau in [np.array([1000.0, 0, 0, 0, 0, 0]), np.array([300.0, -200.0, 500.0, 10.0, -20.0, 40.0])] + [
        rng.normal(size=6) * [400, 400, 400, 50, 50, 50] for _ in range(10)
    ]:
        f = np.asarray(rov.allocate(tau, p))
        assert np.all(f <= p.thrust_max + 1e-12) and np.all(f >= p.thrust_min - 1e-12)
        at_limit = np.isclose(f, p.thrust_max, rtol=1e-12) | np.isclose(f, p.thrust_min, rtol=1e-12)
        assert at_limit.any()  # saturated: the largest feasible wrench
        achieved = B @ f
        s = achieved @ tau / (tau @ tau)
        assert 0 < s < 1
        np.testing.assert_allclose(achieved, s * tau, atol=1e-10 * np.abs(tau).max())


def test_derivative_saturates_thrust():
    p = rov.ROVParams()
    x = rest_state(nu=(0.2, 0.1, 0.0, 0.1, 0.0, 0.3))
    u = np.array([100.0, -100.0, 30.0, -60.0, 52.0, -41.0, 0.0, 10.0])
    u_sat = np.clip(u, p.thrust_min, p.thrust_max)
    np.testing.assert_allclose(rov.rov_derivative(x, u, p), rov.rov_derivative(x, u_sat, p), rtol=0, atol=0)
    assert not np.allclose(rov.rov_derivative(x, u, p), rov.rov_derivative(x, 0.9 * u_sat, p))
    np.testing.assert_allclose(rov.command_to_thrust(np.array([1, -1, 0.5, -0.5, 2, -2, 0, 0.0]), p),
                               [51.5, -40.2, 25.75, -20.1, 51.5, -40.2, 0, 0])


# --- 5. Surge step -------------------------------------------------------------------------------------------


@pytest.mark.parametrize("X", [20.0, 80.0])
def test_surge_step_terminal_speed(X):
    p = neutral()
    f = rov.allocate(np.array([X, 0, 0, 0, 0, 0]), p)
    assert np.all(np.abs(f) < 40.0)  # unsaturated, so the wrench is exactly X
    # 10 s: the surge time constant is M_11 / (X_u + 2 X_u|u| u) < 0.2 s; longer runs show the Munk instability
    xs = np.asarray(make_rollout(p, rov.DEFAULT_DT, 500)(jnp.asarray(rest_state()), jnp.asarray(f)))
    analytic = terminal_speed(X, p.damping_linear[0], p.damping_quadratic[0])
    assert abs(xs[-1, 7] - analytic) < 0.01 * analytic, (xs[-1, 7], analytic)
    np.testing.assert_allclose(xs[-1, 8:13], 0.0, atol=1e-7)  # no sway/heave/rotation (round-off only)


def test_straight_surge_is_munk_unstable_at_the_analytic_rate():
    """Sway/yaw linearised about steady surge u0 (no linear sway/yaw damping in Table A1):
    M22 v_dot = -(m + A11) u0 r,  M66 r_dot = -(A22 - A11) u0 v  (C_RB + C_A, the Munk moment), so
    lambda = u0 sqrt((m + A11)(A22 - A11) / (M22 M66)) > 0 since A22 > A11."""
    p = neutral()
    X = 80.0
    f = rov.allocate(np.array([X, 0, 0, 0, 0, 0]), p)
    u0 = terminal_speed(X, p.damping_linear[0], p.damping_quadratic[0])
    A = np.asarray(p.added_mass)
    M = np.asarray(rov.mass_matrix(p))
    lam = u0 * np.sqrt((p.mass + A[0]) * (A[1] - A[0]) / (M[1, 1] * M[5, 5]))
    x0 = rest_state(nu=(u0, 0.0, 0.0, 0.0, 0.0, 1e-9))
    xs = np.asarray(make_rollout(p, rov.DEFAULT_DT, 500)(x0, f))  # 10 s
    r = xs[:, 12]
    t1, t2 = 250, 500  # 5 s and 10 s: the stable mode (-lambda) has died out
    rate = np.log(abs(r[t2]) / abs(r[t1])) / ((t2 - t1) * rov.DEFAULT_DT)
    assert rate == pytest.approx(lam, rel=0.02), (rate, lam)
    assert abs(r[t2]) < 1e-5  # still linear


# --- 6. Current ----------------------------------------------------------------------------------------------


def test_drifting_with_the_current_keeps_relative_velocity_zero():
    p = neutral()
    v_c_n = np.array([0.3, -0.2, 0.05])
    q = euler_to_quat(0.0, 0.0, 0.7)
    v_b = np.asarray(quat_to_rotmat(q)).T @ v_c_n
    x0 = rest_state(euler=(0.0, 0.0, 0.7), nu=np.concatenate([v_b, ZERO3]))
    xs = np.asarray(make_rollout(p, rov.DEFAULT_DT, 1000, v_c_n=v_c_n)(jnp.asarray(x0), jnp.zeros(8)))
    for x in xs[::100]:
        nu_r = rov.rov_forces(x, np.zeros(8), p, v_c_n=v_c_n)["nu_r"]
        np.testing.assert_allclose(nu_r, 0.0, atol=1e-12)
    np.testing.assert_allclose(xs[-1, :3], x0[:3] + 1000 * rov.DEFAULT_DT * v_c_n, atol=1e-9)


def test_vehicle_accelerates_towards_current():
    p = neutral()
    v_c_n = np.array([0.25, 0.15, 0.0])
    x0 = rest_state(euler=(0.0, 0.0, 0.3))
    xs = np.asarray(make_rollout(p, rov.DEFAULT_DT, 3000, v_c_n=v_c_n)(jnp.asarray(x0), jnp.zeros(8)))  # 60 s
    v_n = np.array([np.asarray(quat_to_rotmat(x[3:7])) @ x[7:10] for x in xs])
    gap = np.linalg.norm(v_n - v_c_n, axis=1)
    assert np.all(np.diff(gap) <= 1e-12)  # the relative speed never grows
    assert gap[-1] < 0.02 * np.linalg.norm(v_c_n)
    assert v_n[50] @ v_c_n > 0  # it already moves with the current after 1 s


# --- 7. numpy vs JAX, jit/vmap/grad ---------------------------------------------------------------------------


def _inputs():
    u = np.array([10.0, -35.0, 45.0, 60.0, -20.0, 5.0, 15.0, -45.0])  # two of them beyond the limits
    v0 = np.array([0.2, -0.1, 0.03])
    a = np.array([0.002, 0.001, -0.0005])
    x0 = rest_state(euler=(0.1, -0.2, 0.5), nu=(0.1, 0.0, -0.05, 0.0, 0.1, 0.2))
    return x0, u, v0, a


def test_numpy_jax_parity_1000_steps():
    p = rov.ROVParams(r_g=(0.002, 0.0, 0.01))
    x0, u, v0, a = _inputs()
    dt, n = rov.DEFAULT_DT, 1000
    x = x0.copy()
    for k in range(n):
        x = rov.rov_step(x, u, p, dt, v0 + a * k * dt, a)
    assert isinstance(x, np.ndarray)

    @jax.jit
    def run(x0, u):
        def body(x, k):
            return rov.rov_step(x, u, p, dt, v0 + a * k * dt, a), None

        return jax.lax.scan(body, x0, jnp.arange(n, dtype=jnp.float64))[0]

    xj = np.asarray(run(jnp.asarray(x0), jnp.asarray(u)))
    assert np.abs(x[7:]).max() > 0.1  # it moved
    np.testing.assert_allclose(xj, x, rtol=1e-9, atol=1e-9 * np.abs(x).max())


def test_jit_vmap_states_and_params():
    p1 = rov.ROVParams()
    p2 = rov.ROVParams(damping_quadratic=np.asarray(p1.damping_quadratic) * 1.5, mass=14.0)
    x0, u, v0, a = _inputs()
    step = jax.jit(lambda x, p: rov.rov_step(x, u, p, rov.DEFAULT_DT, v0, a))
    xs = np.stack([x0, rest_state(nu=(0.3, 0.1, 0.0, 0.0, 0.0, -0.4))])
    batched = jax.vmap(step, in_axes=(0, None))(jnp.asarray(xs), p1)
    for i in range(2):
        np.testing.assert_allclose(batched[i], rov.rov_step(xs[i], u, p1, rov.DEFAULT_DT, v0, a), rtol=1e-12)
    stacked = jax.tree_util.tree_map(lambda *l: jnp.stack([jnp.asarray(v) for v in l]), p1, p2)
    by_params = jax.vmap(step, in_axes=(None, 0))(jnp.asarray(x0), stacked)
    for i, p in enumerate((p1, p2)):
        np.testing.assert_allclose(by_params[i], rov.rov_step(x0, u, p, rov.DEFAULT_DT, v0, a), rtol=1e-12)
    assert not np.allclose(by_params[0], by_params[1])


def test_grad_wrt_damping_matches_finite_difference():
    """jax.grad through 100 RK4 steps vs a central difference computed with the numpy path."""
    p = rov.ROVParams()
    x0, u, v0, a = _inputs()
    n, d0 = 100, float(p.damping_quadratic[0])

    def final_speed_jax(d_uu):
        d = jnp.asarray(p.damping_quadratic).at[0].set(d_uu)  # .at only in the test, not in the model
        pp = dataclasses.replace(p, damping_quadratic=d)

        def body(x, _):
            return rov.rov_step(x, u, pp, rov.DEFAULT_DT, v0, a), None

        x = jax.lax.scan(body, jnp.asarray(x0), None, length=n)[0]
        return x[7]

    def final_speed_np(d_uu):
        d = np.array(p.damping_quadratic)
        d[0] = d_uu
        pp = dataclasses.replace(p, damping_quadratic=d)
        x = x0
        for _ in range(n):
            x = rov.rov_step(x, u, pp, rov.DEFAULT_DT, v0, a)
        return x[7]

    g = float(jax.jit(jax.grad(final_speed_jax))(d0))
    h = 1e-3
    fd = (final_speed_np(d0 + h) - final_speed_np(d0 - h)) / (2 * h)
    assert abs(g) > 1e-5
    assert g == pytest.approx(fd, rel=1e-6)


# --- default time step ----------------------------------------------------------------------------------------


def test_default_dt_inside_rk4_stability_at_full_actuation():
    """The fastest velocity-Jacobian eigenvalue at saturated steady motions satisfies |lambda| dt << 2.785.

    Restoring is off (W = B, r_b = r_g = 0), so nu = s e_i is an exact equilibrium of the velocity dynamics
    (C(nu) nu = 0 along a principal axis) when the direction-preserving allocation of a huge single-axis
    wrench delivers F_i = (B_T f)_i and s solves F_i = D_lin,i s + D_quad,i s^2.
    """
    p = neutral(r_b=(0.0, 0.0, 0.0))
    B_T = np.asarray(rov.allocation_matrix(p))

    @jax.jit
    def jac_and_rate(nu, f):
        def nu_dot(nu):
            return rov.rov_derivative(jnp.concatenate([jnp.asarray(rest_state()[:7]), nu]), f, p)[7:]

        return jax.jacfwd(nu_dot)(nu), nu_dot(nu)

    worst = 0.0
    for axis in range(6):
        for sign in (1.0, -1.0):
            tau = np.zeros(6)
            tau[axis] = sign * 1e4
            f = np.asarray(rov.allocate(tau, p))
            F = (B_T @ f)[axis]
            s = np.sign(F) * terminal_speed(abs(F), p.damping_linear[axis], p.damping_quadratic[axis])
            nu = np.zeros(6)
            nu[axis] = s
            J, nu_dot = jac_and_rate(jnp.asarray(nu), jnp.asarray(f))
            np.testing.assert_allclose(np.asarray(nu_dot), 0.0, atol=1e-9)  # steady
            worst = max(worst, np.abs(np.linalg.eigvals(np.asarray(J))).max())
    assert 10.0 < worst, worst  # the quadratic damping really is fast at full actuation
    assert worst * rov.DEFAULT_DT < 0.25 * 2.785, worst
    # and the step is accurate there: one DEFAULT_DT step vs 20 substeps from a fast transient
    x0 = rest_state(nu=(0.5, -0.3, 0.4, 3.0, -2.0, 2.5))
    f = rov.allocate(np.array([1e3, 0, 0, 1e3, 0, 1e3]), p)
    coarse = rov.rov_step(x0, f, p, rov.DEFAULT_DT)
    fine = rov.rov_step(x0, f, p, rov.DEFAULT_DT, substeps=20)
    assert np.abs(coarse[7:] - fine[7:]).max() < 1e-4 * np.abs(fine[7:]).max()


# --- 8. Validation -------------------------------------------------------------------------------------------


def test_bad_inputs_raise_naming_the_argument():
    p = rov.ROVParams()
    x = rest_state()
    u = np.zeros(8)
    bad_x = x.copy()
    bad_x[8] = np.nan
    with pytest.raises(ValueError, match=r"\bx\b"):
        rov.rov_step(bad_x, u, p, 0.02)
    with pytest.raises(ValueError, match=r"\bx\b.*shape"):
        rov.rov_derivative(x[:12], u, p)
    with pytest.raises(ValueError, match=r"\bu\b.*shape"):
        rov.rov_step(x, np.zeros(6), p, 0.02)
    with pytest.raises(ValueError, match=r"\bu\b"):
        rov.rov_derivative(x, np.array([0, 0, np.inf, 0, 0, 0, 0, 0.0]), p)
    with pytest.raises(ValueError, match="v_c_n"):
        rov.rov_step(x, u, p, 0.02, v_c_n=np.array([np.nan, 0, 0]))
    with pytest.raises(ValueError, match="a_c_n"):
        rov.rov_derivative(x, u, p, a_c_n=np.zeros(2))
    with pytest.raises(ValueError, match="tau"):
        rov.allocate(np.zeros(5), p)
    with pytest.raises(ValueError, match="dt"):
        rov.rov_step(x, u, p, 0.0)


@pytest.mark.parametrize(
    "changes,name",
    [
        (dict(mass=-1.0), "mass"),
        (dict(B=0.0), "B"),
        (dict(inertia=np.diag([0.26, -0.23, 0.37])), "inertia"),
        (dict(damping_linear=(13.7, 0, -33.0, 0, 0.8, 0)), "damping_linear"),
        (dict(damping_quadratic=(141.0, 217.0)), "damping_quadratic"),
        (dict(added_mass=(6.36, 7.12, -40.0, 0.189, 0.135, 0.222)), "mass matrix"),
        (dict(thrust_min=np.full(8, 5.0)), "thrust_min"),
        (dict(thrust_max=np.full(8, -1.0)), "thrust_max"),
        (dict(thruster_directions=np.tile([1.0, 0.0, 0.0], (8, 1)) * 2), "thruster_directions"),
        (dict(thruster_directions=np.tile([1.0, 0.0, 0.0], (8, 1))), "allocation matrix"),
        (dict(thruster_positions=np.zeros((7, 3))), "thruster_positions"),
        (dict(r_b=(0.0, np.nan, 0.0)), "r_b"),
    ],
)
def test_invalid_params_raise_naming_them(changes, name):
    with pytest.raises(ValueError, match=name):
        rov.ROVParams(**changes)


def test_default_parameters_match_sources():
    p = rov.ROVParams()
    assert p.mass == 13.5
    assert rov.bluerov2_heavy().B == pytest.approx(p.B)
    fresh = rov.bluerov2_heavy(water_density=1000.0)
    assert fresh.B < fresh.W  # the paper's volume is ~1 N heavy in fresh water
    assert p.B - p.W == pytest.approx(marine.GRAVITY * (1026.0 * 0.0134 - 13.5))
    assert rov.CONTROL_SIZE == 8 and rov.STATE_SIZE == 13


def test_marine_rk4_unrolled_stages_equal_the_stage_loop_on_jax():
    """``marine.rk4`` with its stages traced as copies (the default, the AUV's and ROV's JAX steps) equals the
    stage loop (``unroll_stages=False``)."""
    A = jnp.asarray(np.random.default_rng(0).normal(size=(5, 5)))

    def f(x, u):
        return A @ jnp.tanh(x) + u

    x0, u0, u1 = jnp.arange(5.0) * 0.1, jnp.ones(5), 2.0 * jnp.ones(5)
    for kw in ({}, {"args_mid": (u1,), "args_end": (u1,)}):
        loop = jax.jit(lambda x: marine.rk4(f, x, 0.05, (u0,), jnp, unroll_stages=False, **kw))(x0)
        copies = jax.jit(lambda x: marine.rk4(f, x, 0.05, (u0,), jnp, unroll_stages=True, **kw))(x0)
        np.testing.assert_allclose(copies, loop, rtol=1e-13, atol=1e-14)
        assert not np.allclose(loop, x0)
