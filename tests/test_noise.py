"""The JAX envs' noise streams (sixdof.envs.noise): the split stream is jax.random's, the counter stream draws
independent standard normals and uniforms, and a vector env's sub-env draws what a single env draws."""

from __future__ import annotations

import numpy as np
import pytest

jax = pytest.importorskip("jax")
import jax.numpy as jnp  # noqa: E402
from scipy import stats  # noqa: E402

from sixdof.envs import noise  # noqa: E402


def test_split_stream_is_jax_random_split_normal_uniform():
    key = jax.random.PRNGKey(11)
    k, kn, ku = jax.random.split(key, 3)
    for draws in (noise.reset_draws("split", key, 7, 3), noise.step_draws("split", key, 5, 7, 3)):
        new_key, normal, uniform = draws
        np.testing.assert_array_equal(new_key, k)
        np.testing.assert_array_equal(normal, jax.random.normal(kn, (7,)))
        np.testing.assert_array_equal(uniform, jax.random.uniform(ku, (3,)))


# Random123's known answers for Threefry-2x32 with 20 rounds (kat_vectors: key, counter -> output)
RANDOM123_THREEFRY2X32_20 = (
    ((0x00000000, 0x00000000), (0x00000000, 0x00000000), (0x6B200159, 0x99BA4EFE)),
    ((0xFFFFFFFF, 0xFFFFFFFF), (0xFFFFFFFF, 0xFFFFFFFF), (0x1CB996FC, 0xBB002BE7)),
    ((0x13198A2E, 0x03707344), (0x243F6A88, 0x85A308D3), (0xC4923A9C, 0x483DF7A0)),
)


def test_counter_hash_is_threefry_2x32_bit_for_bit_and_traces_no_loop():
    from jax.extend.random import threefry_2x32

    for key, counter, want in RANDOM123_THREEFRY2X32_20:
        got = noise._hash(jnp.asarray(key, jnp.uint32), jnp.asarray(counter[:1], jnp.uint32),
                          jnp.asarray(counter[1:], jnp.uint32))
        assert [int(v) for v in got] == list(want)
    rng = np.random.default_rng(5)
    for m in (1, 2, 7, 64):
        key, first, second = (jnp.asarray(rng.integers(0, 2**32, n, dtype=np.uint64).astype(np.uint32))
                              for n in (2, m, m))
        np.testing.assert_array_equal(noise._hash(key, first, second),
                                      threefry_2x32((key[0], key[1]), jnp.concatenate([first, second])))
    jaxpr = jax.make_jaxpr(jax.vmap(noise._hash, in_axes=(0, 0, 0)))(
        jnp.zeros((4, 2), jnp.uint32), jnp.zeros((4, 3), jnp.uint32), jnp.zeros((4, 3), jnp.uint32))
    names = {e.primitive.name for e in jaxpr.jaxpr.eqns}
    assert not names & {"while", "scan", "threefry2x32"}, names


def _counter_samples(n_keys: int, n_steps: int, n_normal: int, n_uniform: int):
    keys = jax.vmap(jax.random.PRNGKey)(jnp.arange(n_keys))
    steps = jnp.arange(n_steps)
    draw = jax.vmap(jax.vmap(lambda k, t: noise.step_draws("counter", k, t, n_normal, n_uniform)[1:],
                             in_axes=(None, 0)), in_axes=(0, None))
    normal, uniform = draw(keys, steps)
    return np.asarray(normal), np.asarray(uniform)  # (keys, steps, n)


def test_counter_stream_draws_standard_normals_and_uniforms():
    normal, uniform = _counter_samples(64, 64, 9, 4)
    z, u = normal.ravel(), uniform.ravel()
    assert normal.dtype == np.float64  # the test suite runs under jax_enable_x64: the default float dtype
    assert abs(z.mean()) < 4 / np.sqrt(z.size) and abs(z.var() - 1.0) < 4 * np.sqrt(2 / z.size)
    assert stats.kstest(z, "norm").pvalue > 1e-3
    assert u.min() >= 0.0 and u.max() < 1.0
    assert stats.kstest(u, "uniform").pvalue > 1e-3


def test_counter_stream_draws_are_uncorrelated_across_steps_components_and_keys():
    normal, _ = _counter_samples(32, 128, 8, 0)
    bound = 4 / np.sqrt(32 * 127)
    lag = np.corrcoef(normal[:, :-1, :].ravel(), normal[:, 1:, :].ravel())[0, 1]  # step t against t + 1
    assert abs(lag) < bound
    comp = np.corrcoef(normal[..., 0].ravel(), normal[..., 1].ravel())[0, 1]  # component 0 against 1
    assert abs(comp) < 4 / np.sqrt(32 * 128)
    keys = np.corrcoef(normal[0].ravel(), normal[1].ravel())[0, 1]  # sub-env 0 against sub-env 1
    assert abs(keys) < 4 / np.sqrt(128 * 8)
    # a step's normals are not the next step's or another key's, anywhere
    assert not np.any(np.isclose(normal[:, :-1], normal[:, 1:], rtol=0, atol=0))


def test_counter_stream_keeps_the_key_and_separates_reset_from_step_draws():
    key = jax.random.PRNGKey(3)
    k_step, n_step, u_step = noise.step_draws("counter", key, 0, 6, 2)
    np.testing.assert_array_equal(k_step, key)  # the episode key is not split per step
    k_ep, n_reset, u_reset = noise.reset_draws("counter", key, 6, 2)
    assert k_ep.dtype == key.dtype and k_ep.shape == key.shape and not np.array_equal(k_ep, key)
    _, n_ep0, _ = noise.step_draws("counter", k_ep, 0, 6, 2)
    assert not np.any(np.asarray(n_reset) == np.asarray(n_ep0))
    assert not np.any(np.asarray(n_step) == np.asarray(n_reset))
    # deterministic: the same key and counter give the same draws
    np.testing.assert_array_equal(noise.step_draws("counter", key, 0, 6, 2)[1], n_step)


@pytest.mark.parametrize("dtype, bits", [(jnp.float32, 23), (jnp.float64, 52)])
def test_counter_units_use_the_mantissa_bits_of_their_dtype(dtype, bits):
    u = np.asarray(noise._units(jax.random.PRNGKey(0), 0, 7, 999, dtype))
    assert u.dtype == np.dtype(dtype) and u.shape == (999,)
    assert u.min() >= 0.0 and u.max() < 1.0
    scaled = u.astype(np.float64) * 2.0**bits
    np.testing.assert_array_equal(scaled, np.round(scaled))  # multiples of 2^-bits
    if bits == 52:
        assert np.any(u * 2.0**23 != np.round(u * 2.0**23))  # finer than float32's grid


def test_counter_stream_vmapped_over_keys_equals_one_key_at_a_time():
    keys = jax.vmap(jax.random.PRNGKey)(jnp.arange(5) + 100)
    t = jnp.arange(5) * 3
    batched = jax.vmap(lambda k, s: noise.step_draws("counter", k, s, 5, 2))(keys, t)
    for i in range(5):
        one = noise.step_draws("counter", keys[i], t[i], 5, 2)
        for b, o in zip(batched, one):
            np.testing.assert_array_equal(b[i], o)


@pytest.mark.parametrize("stream", ["counter", "split"])
@pytest.mark.parametrize("n_normal, n_uniform", [(29, 3), (6, 0), (0, 4)])
def test_batched_step_draws_are_one_key_at_a_time_laid_out_component_major(stream, n_normal, n_uniform):
    keys = jax.vmap(jax.random.PRNGKey)(jnp.arange(7) + 40)
    t = jnp.asarray([0, 1, 2, 5, 9, 1000, 2**20], dtype=jnp.int32)
    for dtype in (jnp.float64, jnp.float32):  # float32: both words of a hash used (first words, then second)
        with jax.enable_x64(dtype == jnp.float64):
            new_keys, normal, uniform = noise.step_draws_batch(stream, keys, t, n_normal, n_uniform)
            assert normal.shape == (n_normal, 7) and uniform.shape == (n_uniform, 7)
            assert normal.dtype == uniform.dtype == np.dtype(dtype)
            for i in range(7):
                k, n1, u1 = noise.step_draws(stream, keys[i], t[i], n_normal, n_uniform)
                np.testing.assert_array_equal(new_keys[i], k)
                np.testing.assert_array_equal(normal[:, i], n1)
                np.testing.assert_array_equal(uniform[:, i], u1)


def test_unknown_noise_stream_is_refused_by_name():
    with pytest.raises(ValueError, match="'threefry'"):
        noise.check_noise_stream("threefry")
    import gymnasium as gym

    import sixdof  # noqa: F401

    with pytest.raises(ValueError, match="'bogus'"):
        gym.make("QuadHover-v0", noise_stream="bogus")
    with pytest.raises(ValueError, match="'bogus'"):
        gym.make_vec("ROVStationKeep-v0", num_envs=2, noise_stream="bogus")


@pytest.mark.parametrize("stream", ["counter", "split"])
def test_each_stream_gives_the_same_trajectory_for_the_same_seed_and_a_vector_sub_env_follows_the_single_env(stream):
    import gymnasium as gym

    import sixdof  # noqa: F401

    def run(seed):
        env = gym.make("QuadHover-v0", noise_stream=stream, disable_env_checker=True)
        obs = [env.reset(seed=seed)[0]]
        for _ in range(20):
            obs.append(env.step(np.zeros(4, np.float32))[0])
        return np.stack(obs)

    a, b = run(4), run(4)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, run(5))
    venv = gym.make_vec("QuadHover-v0", num_envs=2, noise_stream=stream)
    vobs = [venv.reset(seed=4)[0]]
    for _ in range(20):
        vobs.append(venv.step(np.zeros((2, 4), np.float32))[0])
    np.testing.assert_allclose(np.stack(vobs)[:, 1], run(5), atol=1e-5)


def test_float32_erf_inv_is_as_accurate_as_xla_erf_inv():
    from jax import lax
    from scipy import special

    # uniform grid on (-1, 1) plus the tails down to the clamp of _normals (nextafter(-1))
    lo = np.nextafter(np.float32(-1.0), np.float32(1.0))
    tails = 1.0 - np.logspace(-7.2, -1, 400)
    x = np.concatenate([np.linspace(-0.999, 0.999, 20001), tails, -tails, [lo, -lo, 0.0]]).astype(np.float32)
    got = np.asarray(noise._erf_inv_float32(jnp.asarray(x)))
    xla = np.asarray(lax.erf_inv(jnp.asarray(x)))
    exact = special.erfinv(x.astype(np.float64))
    assert got.dtype == np.float32 and np.all(np.isfinite(got))

    def rel(v):
        return np.abs(v - exact) / np.maximum(np.abs(exact), 1e-3)

    assert rel(got).max() < 5e-7  # Giles' single-precision bound, a few float32 ulps
    assert rel(got).max() <= rel(xla).max()  # XLA's log1p(-x^2) loses digits near |x| -> 1 (5.7e-6 here)
    np.testing.assert_array_equal(np.sign(got), np.sign(x))  # odd, zero at zero
