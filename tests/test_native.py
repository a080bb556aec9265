"""backend="native": the jaxpr -> C translator rule by rule against XLA, and the native env against the JAX env."""

from __future__ import annotations

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import lax

import sixdof  # noqa: F401  (registers the ids)
from sixdof.envs.jaxpr_c import UnsupportedPrimitive
from sixdof.envs.native import NativeFunction
from sixdof.envs.registration import ENV_IDS

RNG = np.random.default_rng(0)
F = RNG.normal(size=(3, 4)).astype(np.float32)
G = RNG.normal(size=(3, 4)).astype(np.float32)
POS = np.abs(F) + 0.1


def _same(fn, *args, rtol=0.0, atol=0.0):
    """The native function's outputs equal jax.jit's (exactly, or within the tolerances)."""
    want = jax.tree_util.tree_leaves(jax.jit(fn)(*args))
    got = jax.tree_util.tree_leaves(NativeFunction(fn, *args)(*args))
    assert len(want) == len(got)
    for w, g in zip(want, got):
        w = np.asarray(w)
        assert g.shape == w.shape and g.dtype == w.dtype, (g.shape, w.shape, g.dtype, w.dtype)
        if rtol == 0 and atol == 0:
            np.testing.assert_array_equal(g, w)
        else:
            np.testing.assert_allclose(g, w, rtol=rtol, atol=atol)


# --- elementwise arithmetic: IEEE ops in program order are exact ----------------------------------------------
@pytest.mark.parametrize("fn", [
    lambda x, y: x * y + x / y - y,
    lambda x, y: -x + jnp.abs(y) * jnp.sign(x),
    lambda x, y: (lax.integer_pow(x, 3), lax.integer_pow(y, 2), lax.integer_pow(x, -2), lax.integer_pow(y, 5)),
    lambda x, y: jnp.floor(x * 3.0) + lax.round(y * 2.0, lax.RoundingMethod.TO_NEAREST_EVEN)
    + lax.round(x * 2.0, lax.RoundingMethod.AWAY_FROM_ZERO),
    lambda x, y: lax.rem(x * 7.0, y),
    lambda x, y: jnp.sqrt(jnp.abs(x)) + jnp.clip(y, -0.5, 0.25),
    lambda x, y: jnp.where(x > y, x, y * 2.0) + jnp.where((x < 0) & (y >= 0) | (x == y), 1.0, 0.0),
], ids=["mul-div", "neg-abs-sign", "integer_pow", "floor-round", "rem", "sqrt-clip", "select-compare"])
def test_arithmetic_is_bit_equal_to_xla(fn):
    _same(fn, F, G)


def test_max_min_propagate_nan_and_is_finite_flags_it():
    x = np.array([1.0, np.nan, -2.0, np.inf], np.float32)
    y = np.array([np.nan, 0.5, -3.0, 1.0], np.float32)
    _same(lambda a, b: (jnp.maximum(a, b), jnp.minimum(a, b), jnp.isfinite(a), jnp.max(a), jnp.min(b)), x, y)


@pytest.mark.parametrize("fn", [jnp.exp, jnp.log, jnp.sin, jnp.cos, jnp.arcsin, jnp.expm1, jnp.tanh,
                                lambda x: jnp.arctan2(x, x - 0.5), lambda x: jnp.power(x, 1.7)],
                         ids=["exp", "log", "sin", "cos", "asin", "expm1", "tanh", "atan2", "pow"])
def test_transcendentals_agree_with_xla_to_float_rounding(fn):
    x = np.linspace(0.05, 0.95, 24, dtype=np.float32).reshape(4, 6)
    _same(fn, x, rtol=3e-6, atol=1e-7)


def test_uint32_hashing_is_exact():
    """The env's counter-based noise is a uint32 hash: shifts, rotations, xor, wrapping adds."""
    def mix(a, b):
        for r in (13, 15, 26, 6):
            a = a + b
            b = (b << r) | (b >> (32 - r))
            b = b ^ a
        bits = (a >> 9) | jnp.uint32(0x3F800000)
        return a, b, lax.bitcast_convert_type(bits, jnp.float32) - 1.0, lax.shift_left(a, jnp.uint32(40))

    a = RNG.integers(0, 2**32, size=16, dtype=np.uint32)
    b = RNG.integers(0, 2**32, size=16, dtype=np.uint32)
    _same(mix, a, b)


def test_jax_random_keys_and_bits_are_exact():
    """Typed keys, split, fold_in and random_bits through the threefry2x32 primitive: bit for bit."""
    def draw(raw):
        key = jax.random.wrap_key_data(raw)
        k1, k2 = jax.random.split(key)
        k3 = jax.random.fold_in(k2, 7)
        bits = jax.random.bits(k3, (5,))
        return jax.random.key_data(k1), bits, jax.random.uniform(k1, (3,)), jax.random.key_data(jax.random.split(k3, 3))

    _same(draw, np.array([12345, 678], np.uint32))
    _same(lambda raw: jax.random.normal(jax.random.wrap_key_data(raw), (6,)), np.array([1, 2], np.uint32),
          rtol=1e-5, atol=1e-6)


def test_conversions_match_xla():
    x = np.array([1.7, -1.7, 3e9, -3e9, 0.5, 0.0], np.float32)
    _same(lambda v: (v.astype(jnp.int32), (v > 0).astype(jnp.float32), v.astype(jnp.uint32) + 1,
                     jnp.arange(6, dtype=jnp.int32).astype(jnp.float32) * v), x)


# --- layout ops, reductions, contractions ---------------------------------------------------------------------
def test_layout_ops_reindex_without_changing_values():
    def f(x):
        y = jnp.concatenate([x[:, ::2].T.reshape(-1), jnp.flip(x[1]), jnp.tile(x[0, :2], 3)])
        z = jnp.stack([x[0], x[2]], axis=1) + jnp.broadcast_to(x[1, :, None], (4, 2))
        return y, z, jnp.pad(x[0], (1, 2), constant_values=9.0), jnp.squeeze(x[None, 1:2]), lax.iota(jnp.int32, 5)

    _same(f, F)


def test_reductions_and_dot_general():
    a = RNG.normal(size=(2, 3, 3)).astype(np.float32)
    b = RNG.normal(size=(2, 3, 4)).astype(np.float32)

    def f(a, b):
        return (jnp.einsum("bij,bjk->bik", a, b), a[0] @ b[0, :, 1], jnp.sum(b, axis=(0, 2)), jnp.prod(a, axis=1),
                jnp.any(a > 1.0, axis=0), jnp.all(b > -3.0))

    _same(f, a, b, rtol=1e-6, atol=1e-6)  # sums may associate in another order


# --- control flow and linear algebra --------------------------------------------------------------------------
def test_scan_cond_and_select_n():
    def f(x, i):
        def body(c, xi):
            c = c * 0.9 + xi
            return c, c * 2.0

        carry, ys = lax.scan(body, x[0], x, reverse=False)
        back, _ = lax.scan(body, x[0], x, reverse=True)
        picked = lax.select_n(i, x[0], x[1], x[2])
        branch = lax.cond(i > 0, lambda v: v * 3.0, lambda v: v - 1.0, x[1])
        switched = lax.switch(i, [lambda v: v, lambda v: -v, lambda v: v * v], x[2])
        return carry, ys, back, picked, branch, switched

    for i in (0, 1, 2):
        _same(f, F, np.int32(i), rtol=1e-6, atol=1e-6)


def test_gather_with_runtime_indices():
    x = RNG.normal(size=(5, 3)).astype(np.float32)
    perm = np.array([4, 0, 3, 3, 1], np.int32)
    _same(lambda v, p: (v[p], v[:, 1][p], jnp.take(v, p - 2, axis=0, mode="clip"),
                        jnp.take(v, p + 1, axis=0, mode="fill", fill_value=-7.0)), x, perm)


def test_linear_solve_with_pivoting():
    a = RNG.normal(size=(6, 6)).astype(np.float32) + 4.0 * np.eye(6, dtype=np.float32)
    a[0, 0] = 0.0  # the first pivot must come from another row
    b = RNG.normal(size=(6, 2)).astype(np.float32)
    _same(lambda m, v: (jnp.linalg.solve(m, v), jnp.linalg.inv(m)), a, b, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(a @ NativeFunction(jnp.linalg.solve, a, b)(a, b), b, atol=1e-5)


def test_erf_inv_matches_xla_in_float32_and_float64():
    v = np.linspace(-0.999, 0.999, 41)
    _same(lax.erf_inv, v.astype(np.float32), rtol=2e-5, atol=1e-6)
    with jax.enable_x64(True):
        _same(lax.erf_inv, v, rtol=1e-14, atol=1e-15)
        _same(lax.erf_inv, np.array([-1.0, 1.0, 1.5, 0.0]))


def test_float64_when_x64_is_on():
    x = RNG.normal(size=7)
    with jax.enable_x64(True):
        _same(lambda v: (v * 1.0000001 + jnp.float64(1e-12), jnp.sum(v ** 2)), x, rtol=1e-15)


def test_a_primitive_without_a_rule_is_named():
    def loop(x):
        return lax.while_loop(lambda c: c[0] < 10.0, lambda c: (c[0] * 2.0 + 1.0,), (x,))[0]

    with pytest.raises(UnsupportedPrimitive, match="while"):
        NativeFunction(loop, np.float32(1.0))


def test_outputs_may_overwrite_their_own_inputs():
    """out[j] = in[j] (the native vector env's in-place state): every output is computed before one is written,
    so reversed, rolled and passed-through elements of the same buffer come out as out of place."""
    import ctypes

    def fn(x, k, y):  # a permutation of x, x passed through in part, a cross read of k into y's output
        return jnp.concatenate([x[::-1][:2] * 2.0, x[2:]]), jnp.roll(k, 1), y + k[0].astype(jnp.float32)

    x, k, y = np.arange(5, dtype=np.float32) + 1, np.array([7, 9], np.uint32), np.float32(0.5)
    native = NativeFunction(fn, x, k, y)
    want = [np.asarray(w) for w in jax.jit(fn)(x, k, y)]
    bufs = [x.copy(), k.copy(), np.array(y)]
    ptrs = (ctypes.c_void_p * 3)(*[b.ctypes.data for b in bufs])
    native._func(ptrs, ptrs)  # the same buffers in and out
    for got, w in zip(bufs, want):
        np.testing.assert_array_equal(got, w)
    np.testing.assert_array_equal(native(x, k, y)[0], want[0])  # and out of place (the single env's call)
    assert "if ((const void *)out0 != (const void *)in0)" in native.source  # x[2:] is not rewritten in place


def test_wrong_argument_shape_is_refused():
    fn = NativeFunction(lambda x: x * 2.0, np.zeros(3, np.float32))
    with pytest.raises(ValueError, match=r"\(4,\).*\(3,\)"):
        fn(np.zeros(4, np.float32))


# --- the native env -------------------------------------------------------------------------------------------
def _episodes(env, actions, seeds):
    """(obs, reward, terminated, truncated, info) of every step of one episode per seed (reset included)."""
    out = []
    for seed in seeds:
        obs, info = env.reset(seed=seed)
        out.append((obs, 0.0, False, False, info))
        for a in actions:
            step = env.step(a)
            out.append(step)
            if step[2] or step[3]:
                break
    return out


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_native_env_follows_the_jax_env(env_id):
    """Same seeds, same actions: the native env's observations, rewards, flags and info follow the JAX env's to
    float rounding over whole episodes; both resets after the first (the native reset) included."""
    actions = np.random.default_rng(2).uniform(-1, 1, (150, gym.spec(env_id).kwargs.get("action_size", 0) or
                                                         gym.make(env_id).action_space.shape[0])).astype(np.float32)
    jx = _episodes(gym.make(env_id, backend="jax"), actions, seeds=(3, 4, 5))
    nv = _episodes(gym.make(env_id, backend="native"), actions, seeds=(3, 4, 5))
    assert len(jx) == len(nv)
    for (oj, rj, tj, trj, ij), (on, rn, tn, trn, inn) in zip(jx, nv):
        assert on.dtype == np.float32 and on.shape == oj.shape
        np.testing.assert_allclose(on, oj, rtol=1e-4, atol=1e-4)
        assert rn == pytest.approx(rj, rel=1e-4, abs=1e-4)
        assert (tn, trn) == (tj, trj)
        assert set(inn) == set(ij) and all(type(inn[k]) is type(ij[k]) for k in ij)
        np.testing.assert_allclose(inn["state"], ij["state"], rtol=1e-4, atol=1e-4)


def test_native_env_with_randomisation_and_reset_params_follows_the_jax_env():
    """Domain randomisation and ``reset(options={"params": ...})`` go through the compiled reset as inputs."""
    import dataclasses

    actions = np.random.default_rng(4).uniform(-1, 1, (40, 8)).astype(np.float32)
    runs = []
    for backend in ("jax", "native"):
        env = gym.make("ROVStationKeep-v0", backend=backend, randomize={"vehicle.mass": 0.2, "current_speed_max": 0.5})
        out = _episodes(env, actions, seeds=(1, 2))
        u = env.unwrapped
        heavy = dataclasses.replace(u.params, vehicle=dataclasses.replace(u.params.vehicle, mass=2 * u.params.vehicle.mass))
        obs, _ = env.reset(seed=5, options={"params": heavy})
        out += [(obs,)] + [env.step(a) for a in actions[:5]]  # the heavier vehicle's own response
        runs.append((out, float(np.asarray(u.state.params.vehicle.mass))))
    (jx, mass_j), (nv, mass_n) = runs
    assert mass_n == pytest.approx(mass_j, rel=1e-6) and mass_n != pytest.approx(11.5, rel=1e-3)
    for sj, sn in zip(jx, nv):
        np.testing.assert_allclose(sn[0], sj[0], rtol=1e-4, atol=1e-4)


def test_native_env_in_float32_follows_the_jax_env():
    """The default precision (float32, x64 off) in a fresh process: the same agreement as in float64, and the
    native vector env's float32 rows."""
    script = (
        "import jax, numpy as np, gymnasium as gym, sixdof\n"
        "assert not jax.config.jax_enable_x64\n"
        "acts = np.random.default_rng(0).uniform(-1, 1, (100, 4)).astype(np.float32)\n"
        "ej, en = gym.make('QuadTrack-v0', backend='jax'), gym.make('QuadTrack-v0', backend='native')\n"
        "for seed in (0, 1):\n"
        "    oj, _ = ej.reset(seed=seed); on, _ = en.reset(seed=seed)\n"
        "    assert on.dtype == np.float32 and np.allclose(on, oj, rtol=1e-4, atol=1e-4)\n"
        "    for a in acts:\n"
        "        oj, rj, tj, trj, _ = ej.step(a); on, rn, tn, trn, _ = en.step(a)\n"
        "        assert np.allclose(on, oj, rtol=1e-4, atol=1e-4) and (tj, trj) == (tn, trn), (oj, on)\n"
        "        if tj or trj: break\n"
        # the native vector env in float32 (its C output pass for float32 rows) with the exact lane step (SIMD,
        # the C library lane by lane): sub-env i is the native single env at seed + i bit for bit, with
        # NEXT_STEP autoreset
        "vacts = np.random.default_rng(1).uniform(-1, 1, (120, 2, 4)).astype(np.float32)\n"
        "ve = gym.make_vec('QuadTrack-v0', 2, backend='native', native_lanes='exact')\n"
        "assert ve.unwrapped.native_lanes in ('exact', 'off') and ve.unwrapped._native.batch.packed.dtype == np.float32\n"
        "vo, _ = ve.reset(seed=3); steps = [ve.step(a) for a in vacts]\n"
        "assert steps[0][0].dtype == np.float32 and steps[0][1].dtype == np.float64 and steps[0][2].dtype == bool\n"
        "ends = 0\n"
        "for i in range(2):\n"
        "    o, _ = en.reset(seed=3 + i); assert np.array_equal(vo[i], o); pending = False\n"
        "    for k, a in enumerate(vacts):\n"
        "        if pending:\n"
        "            o, _ = en.reset(); r, te, tr, pending = 0.0, False, False, False\n"
        "        else:\n"
        "            o, r, te, tr, _ = en.step(a[i]); pending = te or tr; ends += pending\n"
        "        got = steps[k]\n"
        "        assert np.array_equal(got[0][i], o) and (got[1][i], got[2][i], got[3][i]) == (r, te, tr), (i, k)\n"
        "assert ends >= 1, ends\n"
        "lanes_on = ve.unwrapped.native_lanes == 'exact'\n"
        "assert ve.unwrapped._native.batch.lane_resets == lanes_on\n"  # the resets run as lane code too
        # SAME_STEP autoreset on the lanes: the ended rows reset at once (one row at a time, on the tiles)
        "vs = gym.make_vec('QuadTrack-v0', 2, backend='native', native_lanes='exact', "
        "autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)\n"
        "so, _ = vs.reset(seed=3); assert np.array_equal(so, vo)\n"
        "same = [vs.step(a) for a in vacts]; ends = 0\n"
        "for i in range(2):\n"
        "    en.reset(seed=3 + i)\n"
        "    for k, a in enumerate(vacts):\n"
        "        o, r, te, tr, _ = en.step(a[i]); got = same[k]\n"
        "        if te or tr:\n"
        "            assert np.array_equal(got[4]['final_obs'][i], o), (i, k); o, _ = en.reset(); ends += 1\n"
        "        assert np.array_equal(got[0][i], o) and (got[1][i], got[2][i], got[3][i]) == (r, te, tr), (i, k)\n"
        "assert ends >= 1, ends\n"
        # the default lane step (glibc's vector math where there are AVX2 and a C++ compiler): the same steps to
        # float rounding until the first episode end
        "import shutil\n"
        "vv = gym.make_vec('QuadTrack-v0', 2, backend='native')\n"
        "lanes_here = 'avx2' in open('/proc/cpuinfo').read() and shutil.which('c++') is not None\n"
        "assert vv.unwrapped.native_lanes == 'vector' or not lanes_here, vv.unwrapped.native_lanes\n"
        "wo, _ = vv.reset(seed=3); assert np.allclose(wo, vo, rtol=1e-5, atol=1e-5)\n"
        "for k, a in enumerate(vacts):\n"
        "    got, ref = vv.step(a), steps[k]\n"
        "    if (ref[2] | ref[3]).any(): break\n"
        "    assert np.allclose(got[0], ref[0], rtol=1e-4, atol=1e-4) and np.array_equal(got[2], ref[2]), k\n"
        "assert k >= 10, k\n"
        # the marine steps (other primitives: the AUV's fins, the ROV's rate-limited thrusters) build as lanes too
        "for eid in ('AUVDepth-v0', 'ROVStationKeep-v0'):\n"
        "    mv = gym.make_vec(eid, 3, backend='native')\n"
        "    assert mv.unwrapped.native_lanes == 'vector' or not lanes_here, (eid, mv.unwrapped.native_lanes)\n"
        "    mo, _ = mv.reset(seed=0); mo2 = mv.step(np.zeros((3,) + mv.single_action_space.shape, np.float32))[0]\n"
        "    assert np.all(np.isfinite(mo2)) and not np.array_equal(mo, mo2)\n"
        "print('ok')\n")
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=600)
    assert out.returncode == 0 and out.stdout.strip().endswith("ok"), out.stderr[-2000:]


def test_native_env_is_deterministic_and_diverges_cleanly():
    actions = np.random.default_rng(3).uniform(-1, 1, (60, 4)).astype(np.float32)
    a = _episodes(gym.make("QuadHover-v0", backend="native"), actions, seeds=(8,))
    b = _episodes(gym.make("QuadHover-v0", backend="native"), actions, seeds=(8,))
    for sa, sb in zip(a, b):
        np.testing.assert_array_equal(sa[0], sb[0])
    env = gym.make("QuadHover-v0", backend="native", wind_speed=1e4)
    env.reset(seed=1)
    for _ in range(200):
        obs, r, term, trunc, info = env.step(np.zeros(4, np.float32))
        assert np.all(np.isfinite(obs)) and np.isfinite(r)
        if term or trunc:
            break
    assert trunc and info["diverged"] and not term


def test_native_env_state_and_render_work():
    env = gym.make("AUVDepth-v0", backend="native", render_mode="rgb_array")
    env.reset(seed=0)
    env.reset(seed=1)  # the native reset
    env.step(np.zeros(env.action_space.shape, np.float32))
    st = env.unwrapped.state
    assert np.all(np.isfinite(np.asarray(st.obs))) and int(np.asarray(st.t)) == 1
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3


def test_native_backend_errors_are_clear(monkeypatch):
    with pytest.raises(ValueError, match="'native'.*'bogus'"):
        gym.make("QuadHover-v0", backend="bogus")
    monkeypatch.setenv("CC", "/nonexistent/cc")
    with pytest.raises(RuntimeError, match="C compiler"):
        gym.make("QuadHover-v0", backend="native")


# --- the native vector env ------------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", ["QuadHover-v0", "ROVStationKeep-v0"])
def test_native_vector_sub_env_is_the_native_single_env_bit_for_bit(env_id):
    """Sub-env i of ``make_vec(..., backend="native")`` reset with seed s is the native single env reset with
    s + i, NEXT_STEP autoreset included (the call after an episode end resets from the carried key)."""
    n, steps = 3, 200
    venv = gym.make_vec(env_id, num_envs=n, backend="native")
    shape = venv.single_action_space.shape
    acts = np.random.default_rng(5).uniform(-1, 1, (steps, n) + shape).astype(np.float32)
    obs, info = venv.reset(seed=11)
    vec = [(obs, np.zeros(n), np.zeros(n, bool), np.zeros(n, bool), info["state"])]
    for a in acts:
        o, r, te, tr, inf = venv.step(a)
        vec.append((o, r, te, tr, inf["state"]))
    ends = 0
    for i in range(n):
        env = gym.make(env_id, backend="native", max_episode_steps=venv.unwrapped.max_episode_steps)
        o, inf = env.reset(seed=11 + i)
        np.testing.assert_array_equal(vec[0][0][i], o)
        np.testing.assert_array_equal(vec[0][4][i], inf["state"])
        pending = False
        for k, a in enumerate(acts):
            if pending:
                o, inf = env.reset()
                r, te, tr, pending = 0.0, False, False, False
            else:
                o, r, te, tr, inf = env.step(a[i])
                pending = te or tr
                ends += pending
            got = vec[k + 1]
            np.testing.assert_array_equal(got[0][i], o)
            assert (got[1][i], got[2][i], got[3][i]) == (r, te, tr), (i, k)
            np.testing.assert_array_equal(got[4][i], inf["state"])
    assert ends >= 2  # the autoreset path was exercised


def test_native_vector_follows_the_jax_vector_env_and_its_time_limit():
    n = 3
    jx = gym.make_vec("AUVDepth-v0", num_envs=n, max_episode_steps=5)
    nv = gym.make_vec("AUVDepth-v0", num_envs=n, max_episode_steps=5, backend="native")
    oj, _ = jx.reset(seed=2)
    on, _ = nv.reset(seed=2)
    np.testing.assert_allclose(on, oj, rtol=1e-4, atol=1e-4)
    acts = np.random.default_rng(6).uniform(-1, 1, (12, n) + jx.single_action_space.shape).astype(np.float32)
    for k, a in enumerate(acts):
        sj, sn = jx.step(a), nv.step(a)
        np.testing.assert_allclose(sn[0], sj[0], rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(sn[1], sj[1], rtol=1e-4, atol=1e-4)
        for j in (2, 3):
            np.testing.assert_array_equal(sn[j], sj[j])
        assert set(sn[4]) == set(sj[4]) and all(np.asarray(sn[4][key]).dtype == np.asarray(sj[4][key]).dtype
                                                for key in sj[4])
        assert sn[3].all() == (k % 6 == 4)  # truncated at the 5th step, reset at the 6th


def test_native_vector_same_step_autoreset_follows_the_jax_vector_env():
    """SAME_STEP (the SB3 adapter's mode): the ending step resets at once, its last observation in final_obs."""
    from sixdof.wrappers.sb3 import make_sb3_vec_env

    mode = gym.vector.AutoresetMode.SAME_STEP
    n = 3
    jx = gym.make_vec("QuadHover-v0", num_envs=n, autoreset_mode=mode)
    nv = gym.make_vec("QuadHover-v0", num_envs=n, autoreset_mode=mode, backend="native")
    np.testing.assert_allclose(nv.reset(seed=4)[0], jx.reset(seed=4)[0], rtol=1e-4, atol=1e-4)
    acts = np.random.default_rng(7).uniform(-1, 1, (60, n, 4)).astype(np.float32)
    ends = 0
    for a in acts:
        sj, sn = jx.step(a), nv.step(a)
        np.testing.assert_allclose(sn[0], sj[0], rtol=1e-4, atol=1e-4)
        for j in (2, 3):
            np.testing.assert_array_equal(sn[j], sj[j])
        assert set(sn[4]) == set(sj[4])
        if "final_obs" in sj[4]:
            ends += 1
            np.testing.assert_array_equal(sn[4]["_final_obs"], sj[4]["_final_obs"])
            np.testing.assert_allclose(sn[4]["final_obs"], sj[4]["final_obs"], rtol=1e-4, atol=1e-4)
    assert ends >= 2
    sb3 = make_sb3_vec_env("QuadHover-v0", 2, seed=0, backend="native")
    obs = sb3.reset()
    obs, rew, dones, infos = sb3.step(np.zeros((2, 4), np.float32))
    assert obs.shape == (2, 25) and len(infos) == 2


def test_native_vector_divergence_state_render_and_errors():
    venv = gym.make_vec("QuadHover-v0", num_envs=2, backend="native", wind_speed=1e4, render_mode="rgb_array")
    venv.reset(seed=1)
    for _ in range(200):
        obs, r, term, trunc, info = venv.step(np.zeros((2, 4), np.float32))
        assert np.all(np.isfinite(obs)) and np.all(np.isfinite(r))
        if trunc.all():
            break
    assert trunc.all() and info["diverged"].all() and not term.any()
    st = venv.unwrapped.state
    assert np.asarray(st.t).shape == (2,)
    assert venv.render().ndim == 3
    with pytest.raises(ValueError, match=r"sub-envs \[1\]"):
        venv.step(np.array([[0.0] * 4, [np.nan] * 4]))
    with pytest.raises(RuntimeError, match="JAX-only"):
        venv.unwrapped.rollout(lambda p, o, k: o[:, :4], 3)
    with pytest.raises(RuntimeError, match="reset"):
        gym.make_vec("QuadHover-v0", num_envs=2, backend="native").step(np.zeros((2, 4), np.float32))
    with pytest.raises(ValueError, match="num_shards"):
        gym.make_vec("QuadHover-v0", num_envs=2, backend="native", num_shards=2)
    with pytest.raises(ValueError, match="'jax' or 'native'.*'numpy'"):
        gym.make_vec("QuadHover-v0", num_envs=2, backend="numpy")
