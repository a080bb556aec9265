"""The ``munk_moment_scale`` AUV effect (sixdof.dynamics.auv.munk_coupling): which C_A terms it scales, the Munk
moments of a steady sideslip / angle of attack, linearity, exact neutrality, passivity, its effect on the
directional stability, JAX parity/gradients, zero cost when absent and validation."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sixdof.dynamics import auv, marine
from sixdof.dynamics.marine_effects import AUV_EFFECTS

P = auv.remus100()
# the eight entries (0-based) of C_A that Fossen's MSS remus100.m sets to zero: pitch/yaw rows of the lower-left
# -S(a) block and their transposes in the upper-right block
FOSSEN_ZEROED = [(4, 0), (4, 2), (5, 0), (5, 1), (0, 4), (2, 4), (0, 5), (1, 5)]


def with_munk(s, p=P):
    return dataclasses.replace(p, effects={"munk_moment_scale": s})


def random_state(rng):
    return marine.make_state(rng.normal(size=3), rng.uniform(-0.5, 0.5, 3),
                             np.r_[1.5 + 0.3 * rng.normal(), 0.2 * rng.normal(size=2), 0.3 * rng.normal(size=3)])


def test_munk_coupling_is_the_fossen_zeroed_part_of_C_A():
    rng = np.random.default_rng(0)
    B = rng.normal(size=(6, 6))
    for M_A in (np.asarray(P.M_A), B @ B.T):  # the default (diagonal) and a full symmetric added mass
        for _ in range(5):
            nu = rng.normal(size=6)
            C = np.asarray(marine.coriolis_from_mass(M_A, nu))
            mask = np.zeros((6, 6))
            for i, j in FOSSEN_ZEROED:
                mask[i, j] = 1.0
            # the other entries of those rows/columns of the off-diagonal blocks are zero (diagonal of -S(a))
            np.testing.assert_allclose(C[4, 1], 0.0, atol=1e-14)
            np.testing.assert_allclose(C[1, 4], 0.0, atol=1e-14)
            np.testing.assert_allclose(np.asarray(auv.munk_coupling(M_A, nu)), (C * mask) @ nu, rtol=1e-12,
                                       atol=1e-12)
            assert abs(nu @ np.asarray(auv.munk_coupling(M_A, nu))) < 1e-12 * (1 + nu @ nu) * np.abs(M_A).max()


@pytest.mark.parametrize("s", [0.0, 0.5, 1.0, 1.7])
def test_pure_sideslip_and_angle_of_attack_give_the_scaled_munk_moments(s):
    """Steady translation nu_r = (u, v, w, 0, 0, 0): C_A nu_r is the Munk moment (pitch (A11 - A33) u w, yaw
    (A22 - A11) u v, left-hand side) times s and nothing else (roll (A33 - A22) v w = 0, axisymmetric); the
    other force terms do not depend on s."""
    A = np.diag(np.asarray(P.M_A))
    u, v, w = 1.5, 0.12, -0.08
    x = marine.make_state((0, 0, 10.0), nu=(u, v, w, 0, 0, 0))
    ctrl = np.array([0.05, -0.03, 900.0])
    f = auv.auv_forces(x, ctrl, with_munk(s))
    f1 = auv.auv_forces(x, ctrl, P)
    want = np.array([0, 0, 0, (A[2] - A[1]) * v * w, s * (A[0] - A[2]) * u * w, s * (A[1] - A[0]) * u * v])
    np.testing.assert_allclose(np.asarray(f["coriolis_a"]), want, rtol=1e-12, atol=1e-12)
    for k in ("tau_fins", "tau_prop", "damping", "restoring", "coriolis_rb"):
        np.testing.assert_array_equal(np.asarray(f[k]), np.asarray(f1[k]))
    # the Munk moments turn the hull broadside to the flow: with s = 0 the moments are what remains of the model
    M = np.asarray(auv.mass_matrix(P))
    d = M @ (np.asarray(f["nu_dot"]) - np.asarray(f1["nu_dot"]))
    np.testing.assert_allclose(d, (1.0 - s) * np.r_[0, 0, 0, 0, (A[0] - A[2]) * u * w, (A[1] - A[0]) * u * v],
                               rtol=1e-9, atol=1e-10)


def test_derivative_is_affine_in_the_scale_and_scale_one_is_exact():
    rng = np.random.default_rng(1)
    for _ in range(5):
        x = random_state(rng)
        ctrl = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(0, 1500)])
        v_c = 0.2 * rng.normal(size=3)
        d = {s: np.asarray(auv.auv_derivative(x, ctrl, with_munk(s), v_c)) for s in (0.0, 0.3, 1.0, 2.0)}
        np.testing.assert_array_equal(d[1.0], np.asarray(auv.auv_derivative(x, ctrl, P, v_c)))
        for s in (0.3, 2.0):
            np.testing.assert_allclose(d[s], d[0.0] + s * (d[1.0] - d[0.0]), rtol=1e-10, atol=1e-12)
        # only the velocity derivatives change
        np.testing.assert_array_equal(d[0.0][:7], d[1.0][:7])
    np.testing.assert_array_equal(auv.auv_step(x, ctrl, with_munk(1.0), 0.1, v_c, substeps=3),
                                  auv.auv_step(x, ctrl, P, 0.1, v_c, substeps=3))


@pytest.mark.parametrize("s", [0.0, 0.5, 3.0])
def test_scaled_model_stays_passive(s):
    """No input, W = B with the CG at the CB (no restoring), still water: the kinetic energy never increases
    for any scale (the Munk part does no work), and it decays."""
    p = with_munk(s, dataclasses.replace(P, r_g=np.zeros(3)))
    M = np.asarray(auv.mass_matrix(p))
    x = marine.make_state((0, 0, 5.0), (0.2, 0.1, 0.3), (1.2, 0.3, -0.2, 0.4, -0.3, 0.5))
    E = []
    for _ in range(200):
        x = auv.auv_step(x, np.zeros(3), p, 0.05)
        E.append(marine.kinetic_energy(x, M))
    E = np.array(E)
    assert np.all(np.diff(E) <= 1e-10 * E[0]) and E[-1] < 0.5 * E[0]


def test_munk_moment_reduces_directional_stability():
    """Straight cruise at 1.54 m/s with a sideslip v = 0.1 m/s (velocity to starboard of the nose): the Munk
    moment N = (A11 - A22) u v < 0 (right-hand side, A22 > A11) turns the nose to port, away from the
    velocity, increasing the sideslip; the yaw acceleration r_dot decreases linearly with the scale."""
    x = marine.make_state((0, 0, 10.0), nu=(1.54, 0.1, 0, 0, 0, 0))
    rdot = [float(auv.auv_derivative(x, np.array([0, 0, 925.0]), with_munk(s))[12]) for s in (0.0, 1.0, 2.0)]
    assert rdot[0] > rdot[1] > rdot[2]
    M = np.asarray(auv.mass_matrix(P))
    A = np.diag(np.asarray(P.M_A))
    # d(r_dot)/ds = [M^-1 (-munk)]_yaw with munk = (0, 0, 0, 0, 0, (A22 - A11) u v) for pure translation
    np.testing.assert_allclose(rdot[2] - rdot[1], -np.linalg.solve(M, np.r_[0, 0, 0, 0, 0, (A[1] - A[0]) * 0.154])[5],
                               rtol=1e-9)


def test_jax_parity_gradient_and_zero_cost_when_absent():
    jax = pytest.importorskip("jax")
    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    rng = np.random.default_rng(2)
    x = random_state(rng)
    ctrl = np.array([0.1, -0.05, 1100.0])
    ref = np.asarray(auv.auv_step(x, ctrl, with_munk(0.4), 0.1, substeps=2))
    step = jax.jit(lambda s: auv.auv_step(jnp.asarray(x), jnp.asarray(ctrl), with_munk(s), 0.1, substeps=2))
    np.testing.assert_allclose(np.asarray(step(jnp.asarray(0.4))), ref, rtol=1e-12, atol=1e-12)
    g = jax.grad(lambda s: jnp.sum(step(s)[7:13] ** 2))(jnp.asarray(0.4))
    h = 1e-6
    fd = (np.sum(np.asarray(step(jnp.asarray(0.4 + h)))[7:13] ** 2)
          - np.sum(np.asarray(step(jnp.asarray(0.4 - h)))[7:13] ** 2)) / (2 * h)
    np.testing.assert_allclose(float(g), fd, rtol=1e-6)
    # absent key: no Munk term is computed (fewer operations than with the neutral value present)
    assert auv.auv_constants(P).munk is None
    n_ops = [len(jax.make_jaxpr(lambda xx: auv.auv_derivative(xx, jnp.asarray(ctrl), q))(jnp.asarray(x)).eqns)
             for q in (P, with_munk(1.0))]
    assert n_ops[0] < n_ops[1]


def test_registry_entry_and_validation():
    spec = AUV_EFFECTS["munk_moment_scale"]
    assert spec.shape == () and float(spec.neutral_value()) == 1.0
    for bad, word in ((np.nan, "finite"), (-0.2, "non-negative"), (np.inf, "finite")):
        with pytest.raises(ValueError, match=f"munk_moment_scale must be {word}"):
            auv.AUVParams(effects={"munk_moment_scale": bad})
    with pytest.raises(ValueError, match="munk_moment_scale must have shape"):
        auv.AUVParams(effects={"munk_moment_scale": np.ones(2)})
    with pytest.raises(ValueError, match="-0.2"):
        auv.AUVParams(effects={"munk_moment_scale": -0.2})
    assert math.isclose(float(with_munk(0.0).effects["munk_moment_scale"]), 0.0)
