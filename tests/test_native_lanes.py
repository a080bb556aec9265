"""Lane code (:mod:`sixdof.envs.jaxpr_c_lanes`): the jaxpr translated to C++ on 8-lane vectors, run over blocks
of rows, against the scalar translation of the same jaxpr (row by row) and against XLA."""

from __future__ import annotations

import os
import shutil

import numpy as np
import pytest

jax = pytest.importorskip("jax")
import jax.numpy as jnp  # noqa: E402

from sixdof.envs import native_vector  # noqa: E402
from sixdof.envs.jaxpr_c_lanes import UnsupportedPrimitive, translate_lanes  # noqa: E402
from sixdof.envs.native import NativeFunction, _build  # noqa: E402

pytestmark = pytest.mark.skipif(shutil.which("c++") is None and shutil.which("g++") is None, reason="no C++ compiler")
AVX2 = os.path.exists("/proc/cpuinfo") and "avx2" in open("/proc/cpuinfo").read()


def _kernel(x, u, i, b, key):
    """Every kind of rule lane code rewrites: selects, comparisons, value conversions (saturating, NaN), shifts
    past the width, integer division by zero, bit casts, bools, the C library, exact rounding, Threefry."""
    f32 = jnp.float32
    y = jnp.where(x > 0.5, jnp.sin(x) * 3.0, -jnp.exp(x / 4.0))
    z = jnp.maximum(x, y) - jnp.minimum(x, 0.25) + jnp.sign(x) * jnp.abs(x)
    w = jnp.sqrt(jnp.abs(x)) + jnp.floor(x * 3.0) + jnp.ceil(x) + jnp.round(x * 2.0) + jnp.log1p(jnp.abs(x))
    p = jnp.power(jnp.abs(x) + 0.5, 1.7) + jnp.arctan2(x, y + 2.0) + jnp.tanh(x) + jax.lax.erf_inv(jnp.clip(x / 9.0, -0.9, 0.9))
    big = x * 3e9  # beyond int32: saturates; NaN -> 0
    as_int = big.astype(jnp.int32) + jnp.where(jnp.isfinite(x), 0, 7).astype(jnp.int32)
    as_uint = jnp.abs(big).astype(jnp.uint32)
    shifted = (u << (i & 63).astype(jnp.uint32)) ^ (u >> jnp.uint32(9)) ^ jax.lax.shift_right_logical(u, jnp.uint32(40))
    sra = jax.lax.shift_right_arithmetic(i, jnp.int32(3)) + jax.lax.shift_right_arithmetic(i, jnp.int32(35))
    div = jax.lax.div(i, i % 5) + jax.lax.rem(i, (i & 3))  # divisors 0 in some lanes
    bits = jax.lax.bitcast_convert_type(x, jnp.uint32) ^ jax.lax.bitcast_convert_type(i, jnp.uint32)
    back = jax.lax.bitcast_convert_type((u >> jnp.uint32(9)) | jnp.uint32(0x3F800000), f32) - 1.0
    flag = (b & (x < 0.0)) | ~b
    noise = jax.random.normal(jax.random.wrap_key_data(key), (3,), f32)
    mixed = jnp.where(flag, u.astype(f32) * 1e-9, i.astype(f32)) + flag.astype(f32) + as_uint.astype(f32) * 1e-9
    return (jnp.stack([y, z, w, p, back, mixed]).astype(f32), jnp.stack([as_int, sra, div]), jnp.stack([shifted, bits]),
            flag, x, noise, jnp.float32(2.5))


def _example():
    return (jax.ShapeDtypeStruct((), jnp.float32), jax.ShapeDtypeStruct((), jnp.uint32),
            jax.ShapeDtypeStruct((), jnp.int32), jax.ShapeDtypeStruct((), jnp.bool_),
            jax.ShapeDtypeStruct((2,), jnp.uint32))


def _rows(n: int):
    rng = np.random.default_rng(0)
    x = rng.normal(0, 2, n).astype(np.float32)
    x[:4] = [np.nan, np.inf, -np.inf, -0.0]
    return [x, rng.integers(0, 2**32, n, dtype=np.uint64).astype(np.uint32),
            rng.integers(-2**31, 2**31, n, dtype=np.int64).astype(np.int32), rng.random(n) < 0.5,
            rng.integers(0, 2**32, (n, 2), dtype=np.uint64).astype(np.uint32)]


def _tiles(rows: np.ndarray) -> native_vector.Tiles:
    t = native_vector.Tiles(len(rows), rows.shape[1:], rows.dtype, native_vector.LANE_WIDTH)
    t.set_rows(rows)
    return t


def _run_lanes(address: int, ins, out_specs, n, mask=None, fill=0):
    """The lane function over ``n`` rows: inputs and outputs as tiles of 8 rows (bool as int32 0/1 elements:
    a 4-byte lane in memory), the outputs returned as rows."""
    as4 = lambda a: a.astype(np.int32) if a.dtype == np.bool_ else a  # noqa: E731
    outs = [_tiles(np.full((n,) + tuple(s), fill, d if d != np.bool_ else np.int32)) for s, d in out_specs]
    call = native_vector._Call(address, [_tiles(as4(a)) for a in ins], [False] * len(ins), outs)
    native_vector._run(n, mask, call, None, native_vector.LANE_WIDTH)
    return [t.rows().astype(d) for t, (s, d) in zip(outs, out_specs)]


def _float32(fn, *example):
    """``fn`` traced and translated in float32 (this process runs with x64 on)."""
    with jax.enable_x64(False):
        return NativeFunction(fn, *example)


def _lane_address(fn, vector: bool) -> tuple[int, NativeFunction]:
    import ctypes

    nf = _float32(fn, *_example())
    lib = _build(translate_lanes(nf._closed, 8, vector_libm=vector), ("-march=native",), cxx=True,
                 libs=("-lmvec",) if vector else ())
    return int(ctypes.cast(ctypes.CDLL(lib).sixdof_lanes, ctypes.c_void_p).value or 0), nf


def test_exact_lane_code_equals_the_scalar_translation_bit_for_bit_in_every_row():
    n = 21  # two full blocks of 8 and a partial one
    address, nf = _lane_address(_kernel, vector=False)
    ins = _rows(n)
    got = _run_lanes(address, ins, nf._out_specs, n)
    for r in range(n):
        ref = nf(*[a[r] for a in ins])
        for g, e in zip(got, jax.tree_util.tree_leaves(ref)):
            assert g[r].tobytes() == np.asarray(e).tobytes(), (r, g[r], e)
    # XLA agrees to float rounding (the exact lane code is the scalar C: the C library's last bits)
    with jax.enable_x64(False):
        xla = jax.jit(jax.vmap(_kernel))(*ins)
    np.testing.assert_allclose(got[0], np.asarray(xla[0]), rtol=2e-5, atol=2e-5)
    for k in (1, 2, 3, 4):
        np.testing.assert_array_equal(got[k], np.asarray(xla[k]))


@pytest.mark.skipif(not AVX2, reason="glibc's vector math (libmvec AVX2) needs AVX2")
def test_vector_libm_lane_code_follows_the_scalar_translation_to_float_rounding():
    n = 21
    exact, nf = _lane_address(_kernel, vector=False)
    vector, _ = _lane_address(_kernel, vector=True)
    assert vector != exact
    ins = _rows(n)
    a, b = _run_lanes(exact, ins, nf._out_specs, n), _run_lanes(vector, ins, nf._out_specs, n)
    np.testing.assert_allclose(b[0], a[0], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(b[5], a[5], rtol=1e-5, atol=1e-6)
    for k in (1, 2, 3, 4, 6):  # no vector-math function reaches the integer, bool and passed-through outputs
        np.testing.assert_array_equal(b[k], a[k])


def test_skipped_rows_are_untouched_and_outputs_may_be_their_own_inputs():
    """Rows with the mask set are not written; an output that is its input (the state in place) keeps the
    elements passed through and takes the new ones, as the scalar function with separate buffers."""

    def step(s, a):  # s[1] and s[3] pass through, the others change
        return jnp.stack([s[0] * a + 1.0, s[1], jnp.cos(s[2]) - s[1], s[3]]), s[0] + a

    example = (jax.ShapeDtypeStruct((4,), jnp.float32), jax.ShapeDtypeStruct((), jnp.float32))
    nf = _float32(step, *example)
    import ctypes

    lib = _build(translate_lanes(nf._closed, 8), ("-march=native",), cxx=True)
    address = int(ctypes.cast(ctypes.CDLL(lib).sixdof_lanes, ctypes.c_void_p).value or 0)
    n = 11
    rng = np.random.default_rng(1)
    state, act = rng.normal(size=(n, 4)).astype(np.float32), rng.normal(size=n).astype(np.float32)
    tiles, extra = _tiles(state), _tiles(np.full(n, -7.0, np.float32))
    mask = np.zeros(n, bool)
    mask[[2, 9]] = True
    call = native_vector._Call(address, [tiles, _tiles(act)], [False, False], [tiles, extra])  # in place
    native_vector._run(n, mask, call, None, native_vector.LANE_WIDTH)
    got, got_extra = tiles.rows(), extra.rows()
    for r in range(n):
        if mask[r]:
            np.testing.assert_array_equal(got[r], state[r])
            assert got_extra[r] == -7.0
        else:
            s_ref, e_ref = nf(state[r], act[r])
            np.testing.assert_array_equal(got[r], s_ref)
            assert got_extra[r] == e_ref


def test_tiles_hold_rows_element_major_inside_each_tile():
    """Tiles of 8 rows: element k of rows 8b..8b+7 is one contiguous vector (store[b, k, :]); rows round-trip,
    the last tile's padding is not a row, and only 4-byte dtypes are taken."""
    rows = np.arange(11 * 3, dtype=np.float32).reshape(11, 3)
    t = native_vector.Tiles(11, (3,), np.float32, 8)
    t.set_rows(rows)
    assert t.store.shape == (2, 3, 8)
    np.testing.assert_array_equal(t.store[1, 2, :3], rows[8:, 2])
    np.testing.assert_array_equal(t.store[0, :, 5], rows[5])
    np.testing.assert_array_equal(t.rows(), rows)
    np.testing.assert_array_equal(t[9], rows[9])
    np.testing.assert_array_equal(t[-1], rows[10])
    with pytest.raises(IndexError, match="row 11 of 11"):
        t[11]
    with pytest.raises(ValueError, match="float64"):
        native_vector.Tiles(4, (2,), np.float64, 8)


def test_scalar_calls_read_and_write_tiled_rows_through_a_copy():
    """The resets of a tiled batch: the scalar function runs row by row on a gathered copy of each row, its
    outputs scattered back, in place, next to row-major and shared arguments."""

    def reset(s, shared):
        return s * 2.0 + shared[1], jnp.sum(s) + shared[0]

    example = (jax.ShapeDtypeStruct((5,), jnp.float32), jax.ShapeDtypeStruct((2,), jnp.float32))
    nf = _float32(reset, *example)
    n = 13
    state = np.random.default_rng(2).normal(size=(n, 5)).astype(np.float32)
    shared, total = np.array([0.5, -1.0], np.float32), np.zeros(n, np.float32)
    tiles = _tiles(state)
    mask = np.zeros(n, bool)
    mask[[0, 7, 8, 12]] = True
    call = native_vector._Call(nf, [tiles, shared], [False, True], [tiles, total])
    native_vector._run(n, mask, None, call)
    got = tiles.rows()
    for r in range(n):
        if mask[r]:
            s_ref, t_ref = nf(state[r], shared)
            np.testing.assert_array_equal(got[r], s_ref)
            assert total[r] == t_ref
        else:
            np.testing.assert_array_equal(got[r], state[r])
            assert total[r] == 0.0


def test_shared_inputs_are_broadcast_to_every_lane():
    """Lane code with ``shared`` inputs (the resets' parameters: one array for all rows) equals the scalar
    function row by row, and the lanes skipped keep their outputs."""
    import ctypes

    def reset(key, gain, offset):
        return key ^ jnp.uint32(7), gain @ jnp.stack([jnp.float32(1.0), key[0].astype(jnp.float32)]) + offset

    example = (jax.ShapeDtypeStruct((2,), jnp.uint32), jax.ShapeDtypeStruct((3, 2), jnp.float32),
               jax.ShapeDtypeStruct((), jnp.float32))
    nf = _float32(reset, *example)
    lib = _build(translate_lanes(nf._closed, 8, shared=(False, True, True)), ("-march=native",), cxx=True)
    address = int(ctypes.cast(ctypes.CDLL(lib).sixdof_lanes, ctypes.c_void_p).value or 0)
    n = 10
    keys = np.arange(2 * n, dtype=np.uint32).reshape(n, 2)
    gain, offset = np.arange(6, dtype=np.float32).reshape(3, 2) / 4, np.array(0.5, np.float32)
    tiles, out = _tiles(keys), _tiles(np.full((n, 3), -1.0, np.float32))
    skip = np.zeros(n, bool)
    skip[4] = True
    call = native_vector._Call(address, [tiles, gain, offset], [False, True, True], [tiles, out])
    native_vector._run(n, skip, call, None, native_vector.LANE_WIDTH)
    got_keys, got = tiles.rows(), out.rows()
    for r in range(n):
        if skip[r]:
            np.testing.assert_array_equal(got_keys[r], keys[r])
            np.testing.assert_array_equal(got[r], -1.0)
        else:
            k_ref, v_ref = nf(keys[r], gain, offset)
            np.testing.assert_array_equal(got_keys[r], k_ref)
            np.testing.assert_array_equal(got[r], v_ref)


def test_lane_code_refuses_dtypes_without_lanes():
    closed = jax.make_jaxpr(lambda x: x * 2.0)(jax.ShapeDtypeStruct((3,), jnp.float64))
    with pytest.raises(UnsupportedPrimitive, match="float64"):
        translate_lanes(closed, 8)


def test_native_vector_env_lane_modes_and_their_errors():
    """float64 (this process) has no lanes: the default quietly runs the scalar step, a mode asked for warns;
    a bad mode and native_lanes on the JAX backend are refused by name."""
    import gymnasium as gym

    import sixdof  # noqa: F401

    assert gym.make_vec("QuadHover-v0", 2, backend="native").unwrapped.native_lanes == "off"
    with pytest.warns(UserWarning, match="native_lanes='exact' is unavailable.*float64"):
        venv = gym.make_vec("QuadHover-v0", 2, backend="native", native_lanes="exact")
    assert venv.unwrapped.native_lanes == "off"
    with pytest.raises(ValueError, match="native_lanes must be one of .*got 'fast'"):
        gym.make_vec("QuadHover-v0", 2, backend="native", native_lanes="fast")
    with pytest.raises(ValueError, match="native_lanes='vector' applies to backend='native'"):
        gym.make_vec("QuadHover-v0", 2, native_lanes="vector")
