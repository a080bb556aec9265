"""The forms rewritten for XLA's fusion (``backend.materialize``, ``backend.matvec``,
``rotations.quat_derivative`` on JAX, ``envs.common.wrap_angle``, ``magnetometer.mag_heading``) compute what
their definitions say, the quadcopter vector envs' steps hold no batched dot of tiny matrices, and the ROV's
M^-1 product (``rov._matvec_dot``) is one unbatched dot under vmap with the row sums' values.

Each is checked against an independent formula (not the code it replaced): the quaternion product
q ⊗ [0, omega], the complex argument of exp(i a), the angle between two complex numbers, and an explicit
double loop for the matrix-vector product.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sixdof.dynamics.backend import materialize, matvec
from sixdof.dynamics.rotations import quat_derivative
from sixdof.dynamics.sensors.magnetometer import mag_heading
from sixdof.envs.common import wrap_angle

jax = pytest.importorskip("jax")
jnp = jax.numpy

from sixdof.benchmarks.graph_size import iter_jaxpr_eqns  # noqa: E402  (imports JAX)


def _quat_product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b, [w, x, y, z]."""
    w1, v1 = a[0], a[1:]
    w2, v2 = b[0], b[1:]
    return np.concatenate([[w1 * w2 - v1 @ v2], w1 * v2 + w2 * v1 + np.cross(v1, v2)])


def test_materialize_is_identity_and_transparent_to_grad_and_vmap():
    x = np.arange(3.0)
    assert materialize(np, x) is x  # numpy: the same object, nothing inserted

    def f(v):
        return jnp.sum(materialize(jnp, jnp.sin(v)) ** 2)

    assert "optimization_barrier" in str(jax.make_jaxpr(f)(jnp.ones(3)))
    v = jnp.asarray([0.3, -1.2, 2.0])
    np.testing.assert_allclose(f(v), np.sum(np.sin(np.asarray(v)) ** 2), rtol=1e-15)
    np.testing.assert_allclose(jax.grad(f)(v), 2 * np.sin(v) * np.cos(v), rtol=1e-14)
    batch = jnp.stack([v, 2 * v])
    np.testing.assert_allclose(jax.vmap(jax.grad(f))(batch), 2 * np.sin(batch) * np.cos(batch), rtol=1e-14)


def test_quat_derivative_equals_half_quaternion_product_on_numpy_and_jax():
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        om = rng.normal(size=3) * 2.0
        want = 0.5 * _quat_product(q, np.concatenate([[0.0], om]))
        np.testing.assert_allclose(quat_derivative(q, om), want, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(np.asarray(quat_derivative(jnp.asarray(q), jnp.asarray(om))), want,
                                   rtol=1e-13, atol=1e-15)
    qs, oms = rng.normal(size=(8, 4)), rng.normal(size=(8, 3))
    batched = np.asarray(jax.vmap(quat_derivative)(jnp.asarray(qs), jnp.asarray(oms)))
    for i in range(8):
        np.testing.assert_allclose(batched[i], quat_derivative(qs[i], oms[i]), rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize("xp", [np, jnp], ids=["numpy", "jax"])
def test_wrap_angle_is_the_argument_of_exp_i_a_in_the_half_open_interval(xp):
    a = np.concatenate([np.random.default_rng(1).uniform(-60.0, 60.0, 5000),
                        np.arange(-9, 10) * math.pi, [0.0, 1e-12, -1e-12, math.pi / 2]])
    w = np.asarray(wrap_angle(xp.asarray(a)))
    want = np.angle(np.exp(1j * a))  # in [-pi, pi]
    diff = np.abs(np.angle(np.exp(1j * (w - want))))  # the same angle modulo 2 pi
    assert diff.max() < 1e-13
    assert np.all(w > -math.pi) and np.all(w <= math.pi)  # odd multiples of pi land on +pi
    np.testing.assert_array_equal(w[np.abs(np.abs(want) - math.pi) < 1e-9] > 0, True)


def test_mag_heading_is_the_angle_from_the_levelled_field_to_the_world_field():
    rng = np.random.default_rng(2)
    for _ in range(50):
        m = rng.normal(size=3)
        phi, theta = rng.uniform(-1.2, 1.2, 2)
        f = rng.normal(size=3)
        # level the body field: rotate by roll, then by pitch (body -> horizontal frame)
        c, s = math.cos(phi), math.sin(phi)
        m1 = np.array([m[0], c * m[1] - s * m[2], s * m[1] + c * m[2]])
        c, s = math.cos(theta), math.sin(theta)
        mh = np.array([c * m1[0] + s * m1[2], m1[1]])
        want = np.angle((f[0] + 1j * f[1]) / (mh[0] + 1j * mh[1]))
        for xp in (np, jnp):
            got = float(mag_heading(xp.asarray(m), xp.asarray(phi), xp.asarray(theta), xp.asarray(f)))
            assert abs(got - want) < 1e-12


def _loop_matvec(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.array([sum(float(M[i, j]) * float(v[j]) for j in range(M.shape[1])) for i in range(M.shape[0])])


def test_matvec_is_blas_on_numpy_and_elementwise_on_jax():
    rng = np.random.default_rng(3)
    for shape in ((3, 3), (3, 4), (6, 6), (1, 3)):
        M, v = rng.normal(size=shape), rng.normal(size=shape[1])
        np.testing.assert_array_equal(matvec(M, v), M @ v)  # numpy: the BLAS product itself (pinned rounding)
        np.testing.assert_allclose(np.asarray(matvec(jnp.asarray(M), jnp.asarray(v))), _loop_matvec(M, v),
                                   rtol=1e-13, atol=1e-14)
    Ms, vs = rng.normal(size=(5, 3, 3)), rng.normal(size=(5, 3))
    jaxpr = str(jax.make_jaxpr(jax.vmap(matvec))(jnp.asarray(Ms), jnp.asarray(vs)))
    assert "dot_general" not in jaxpr  # under vmap: elementwise over the batch
    batched = np.asarray(jax.vmap(matvec)(jnp.asarray(Ms), jnp.asarray(vs)))
    for i in range(5):
        np.testing.assert_allclose(batched[i], _loop_matvec(Ms[i], vs[i]), rtol=1e-13, atol=1e-14)


def _batched_dots(jaxpr) -> list[str]:
    """dot_general equations with batch dimensions in a closed jaxpr and its sub-jaxprs (cond/scan/pjit)."""
    return [str(eqn) for eqn in iter_jaxpr_eqns(jaxpr)
            if eqn.primitive.name == "dot_general" and eqn.params["dimension_numbers"][1][0]]


@pytest.mark.parametrize("env_id", ["QuadHover-v0", "QuadWaypoint-v0", "QuadTrack-v0"])
def test_quad_vector_step_has_no_batched_dot_of_tiny_matrices(env_id):
    # A per-sub-env matrix times a per-sub-env vector under vmap becomes a batched dot_general, which XLA:CPU
    # runs as a loop of 3x3 products (the quad's sensor rotation, waypoint selection and carried wind filter);
    # the quad task writes them as elementwise sums and shares the wind filter's matrices instead.
    import gymnasium as gym

    venv = gym.make_vec(env_id, num_envs=4)
    venv.reset(seed=0)
    u = venv.unwrapped
    actions = jnp.zeros((4, u.task.action_size))
    jaxpr = u._packed_step().trace(u._keys, u._packed_state, u._needs_reset, actions, u._params_packed,
                                   u._limit_dev).jaxpr
    assert _batched_dots(jaxpr) == []
    venv.close()


def _loops(jaxpr) -> list[str]:
    return [str(eqn)[:80] for eqn in iter_jaxpr_eqns(jaxpr) if eqn.primitive.name in ("while", "scan")]


def test_fori_runs_a_one_trip_loop_as_one_call_and_longer_loops_as_a_fori_loop():
    from sixdof.dynamics import marine

    def body(j, c):
        return c * 1.5 + j

    x = jnp.arange(3.0)
    for n in (1, 3):
        expected = x
        for j in range(n):
            expected = body(j, expected)
        assert np.allclose(np.asarray(marine.fori(n, body, x, jnp)), np.asarray(expected), rtol=1e-6)
        assert np.allclose(marine.fori(n, body, np.arange(3.0), np), np.asarray(expected), rtol=1e-6)
        jaxpr = jax.make_jaxpr(lambda y, n=n: marine.fori(n, body, y, jnp))(x)
        assert len(_loops(jaxpr)) == (0 if n == 1 else 1)


def test_auv_and_rov_steps_trace_their_rk4_stages_without_a_loop():
    # under vmap a loop moves every carried value's batch axis to the front; the AUV's and ROV's four stages
    # are traced as copies (AUV A/B 1.07x-1.17x at N = 1024 / 4096)
    from sixdof.dynamics import auv as av
    from sixdof.dynamics import rov as rv
    from sixdof.dynamics.marine import make_state

    p = av.AUVParams()
    x = jnp.asarray(make_state(nu=(1.5, 0.0, 0.0, 0.0, 0.0, 0.0)))
    u = jnp.zeros(av.CONTROL_SIZE)
    xs = jnp.stack([x, x])
    us = jnp.stack([u, u])
    step = jax.vmap(lambda x, u: av.auv_step(x, u, p, 0.1, check=False, u_mid=u, u_end=u))
    assert _loops(jax.make_jaxpr(step)(xs, us)) == []
    rp = rv.ROVParams()
    ru = jnp.zeros((2, rv.CONTROL_SIZE))
    rstep = jax.vmap(lambda x, u: rv.rov_step(x, u, rp, 0.1, check=False, u_mid=u, u_end=u))
    assert _loops(jax.make_jaxpr(rstep)(xs, ru)) == []


def test_rov_inverse_product_is_one_dot_with_the_row_sums_values():
    from sixdof.dynamics import rov as rv

    rng = np.random.default_rng(8)
    M, v = rng.normal(size=(6, 6)), rng.normal(size=6)
    got = rv._matvec_dot(jnp.asarray(M), [jnp.asarray(x) for x in v])
    np.testing.assert_allclose(np.asarray(jnp.stack(got)), _loop_matvec(M, v), rtol=1e-13, atol=1e-14)
    # under vmap with a shared M: one unbatched dot_general (a matmul of the batch), no per-row recomputation
    vs = jnp.asarray(rng.normal(size=(5, 6)))
    jaxpr = jax.make_jaxpr(jax.vmap(lambda u: jnp.stack(rv._matvec_dot(jnp.asarray(M), [u[i] for i in range(6)]))))(vs)
    dots = [e for e in iter_jaxpr_eqns(jaxpr.jaxpr) if e.primitive.name == "dot_general"]
    assert len(dots) == 1 and not dots[0].params["dimension_numbers"][1][0]
