"""The JAX envs' noise draws from a per-env key: the counter stream (default) and the split stream.

Both give standard normals and uniforms in [0, 1) in the default float dtype (float32, or float64 under
``jax_enable_x64``), from Threefry-2x32 with 20 rounds, the counter-based hash under ``jax.random`` (Salmon et
al. 2011, "Parallel random numbers: as easy as 1, 2, 3", SC11).

``"counter"`` (default): an episode's key stays fixed and every draw is the hash of a distinct counter.
  - step ``t`` of the episode (the shell's step count, 0 first) hashes the 2 x 32-bit counters ``(j, t)``,
    ``j = 0, 1, ...``;
  - the reset first derives the episode key, ``hash(key, (2**31, 0))``, then hashes ``(2**30 + j, 0)`` with it.
  Every hash gives two 32-bit words and both are used, so a step of ``n`` float32 draws costs ``ceil(n / 2)``
  hashes and no key split: the QuadHover-v0 vector env ran 1.20x (N = 4096) and 1.26x (N = 1024) the steps/s
  it ran with the split stream (one interleaved run of ``python -m sixdof.benchmarks.envs --noise``).
``"split"``: ``jax.random.split(key, 3)`` per step and per reset, then ``jax.random.normal`` / ``uniform``
  (one word per hash; sixdof's stream before the counter stream, which the trajectories pinned in
  ``tests/data`` were recorded with).

The vector env draws a step for all its sub-envs at once (:func:`step_draws_batch`, component-major); a
sub-env draws exactly what a single env with its key draws, as it does under ``vmap`` over the keys.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from sixdof.dynamics.backend import DeferredModule

if TYPE_CHECKING:  # imported at first use: the numpy backend draws from np_random and needs only check_noise_stream
    import jax
    import jax.numpy as jnp
    from jax import lax
else:
    jax, jnp = DeferredModule("jax", __name__, "jax"), DeferredModule("jax.numpy", __name__, "jnp")
    lax = DeferredModule("jax.lax", __name__, "lax")

__all__ = ["NOISE_STREAMS", "check_noise_stream", "reset_draws", "step_draws", "step_draws_batch"]

NOISE_STREAMS = ("counter", "split")
_RESET_OFFSET = 2**30  # first word of the reset draws' counters (a step's never reaches it)
_NEXT_KEY = 2**31  # first word of the counter that derives the next episode's key


def check_noise_stream(name: Any) -> str:
    """``name`` if it is one of :data:`NOISE_STREAMS`, else a ValueError naming it."""
    if name not in NOISE_STREAMS:
        raise ValueError(f"noise_stream must be one of {NOISE_STREAMS}, got {name!r}")
    return str(name)


def _float_dtype() -> Any:
    return jax.dtypes.canonicalize_dtype(jnp.float64)


# Threefry-2x32 (Salmon et al. 2011, Table 4 and Sec. 3.1): rotation constants of the 8 rounds of a cycle, and
# the key-schedule parity constant C240
_THREEFRY_ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))
_THREEFRY_PARITY = 0x1BD11BDA


def _hash(key: Any, first: Any, second: Any) -> Any:
    """Both words of Threefry-2x32(key, (first[i], second[i])) for every i: (2 m,) uint32, the m first words
    of the outputs then the m second words.

    The 20 rounds and 5 key injections written out, bit for bit what ``jax.extend.random.threefry_2x32``
    returns (tests/test_noise.py, with Random123's known answer). On the CPU, JAX lowers its Threefry
    primitive as a rolled 5-trip loop (to save compile time); under ``vmap`` that loop copies its carried words
    every trip and keeps XLA from fusing the hash with the float conversion. Written out, the QuadHover-v0
    vector env ran 1.16x (N = 4096) and 1.08x (N = 1024) the steps/s (in-process A/B, 13 rounds)."""
    k0, k1 = key[0].astype(jnp.uint32), key[1].astype(jnp.uint32)
    ks = (k0, k1, k0 ^ k1 ^ np.uint32(_THREEFRY_PARITY))
    x0, x1 = first + ks[0], second + ks[1]
    for i in range(5):  # 5 x 4 rounds, a key injection after each 4
        for r in _THREEFRY_ROTATIONS[i % 2]:
            x0 = x0 + x1
            x1 = x0 ^ ((x1 << np.uint32(r)) | (x1 >> np.uint32(32 - r)))
        x0 = x0 + ks[(i + 1) % 3]
        x1 = x1 + ks[(i + 2) % 3] + np.uint32(i + 1)
    return jnp.concatenate([x0, x1])


def _units(key: Any, offset: int, counter: Any, n: int, dtype: Any) -> Any:
    """``n`` uniforms in [0, 1) of ``dtype`` from the counters ``(offset + j, counter)``: float32 from 23 bits of
    one word, float64 from 52 bits of a word pair (as jax.random.uniform builds its floats).

    One env: ``key`` (2,) and ``counter`` a scalar give (n,). A batch laid out component-major: ``key`` (2, 1, N)
    and ``counter`` (1, N) give (n, N), column i what ``key[:, 0, i]`` and ``counter[0, i]`` give alone."""
    batch = jnp.shape(counter)[1:]  # () for one env's scalar counter
    if n == 0:
        return jnp.zeros((0,) + batch, dtype)
    wide = np.dtype(dtype).itemsize == 8
    m = n if wide else -(-n // 2)
    first = jnp.reshape(lax.iota(jnp.uint32, m) + jnp.uint32(offset), (m,) + (1,) * len(batch))
    second = jnp.broadcast_to(jnp.asarray(counter, dtype=jnp.uint32), (m,) + batch)
    words = _hash(key, first, second)
    if wide:
        bits = (words[:m].astype(jnp.uint64) << np.uint64(32)) | words[m:].astype(jnp.uint64)
        one = np.uint64(np.float64(1.0).view(np.uint64))
        f = lax.bitcast_convert_type((bits >> np.uint64(12)) | one, jnp.float64)
    else:
        one32 = np.uint32(np.float32(1.0).view(np.uint32))
        f = lax.bitcast_convert_type((words[:n] >> np.uint32(9)) | one32, jnp.float32)
    return (f - 1.0).astype(dtype)


# Giles (2010), "Approximating the erfinv function", single precision: erfinv(x) = x p(w), w = -log((1-x)(1+x)),
# p a polynomial in w - 2.5 (w < 5) or in sqrt(w) - 3 (w >= 5); highest power first.
_GILES_CENTRAL = (2.81022636e-08, 3.43273939e-07, -3.5233877e-06, -4.39150654e-06, 0.00021858087, -0.00125372503,
                  -0.00417768164, 0.246640727, 1.50140941)
_GILES_TAIL = (-0.000200214257, 0.000100950558, 0.00134934322, -0.00367342844, 0.00573950773, -0.0076224613,
               0.00943887047, 1.00167406, 2.83297682)


def _erf_inv_float32(x: Any) -> Any:
    """erfinv on float32 by Giles' single-precision approximation, with log((1-x)(1+x)) as Giles writes it.
    XLA's erf_inv is the same polynomials on log1p(-x^2), which costs more than the log and loses digits near
    |x| -> 1 (x^2 rounds). Here: at most 2.4e-7 relative error against scipy's erfinv, XLA's 5.7e-6 (test); the
    transform took 0.63x lax.erf_inv's time on 119k float32 values (4096 sub-envs x 29 normals), and the
    QuadHover-v0 vector step ran 1.09x (N = 4096) and 1.04x (N = 1024) in an in-process A/B (13 rounds)."""
    w = -jnp.log((np.float32(1.0) - x) * (np.float32(1.0) + x))
    central, tail = w - np.float32(2.5), jnp.sqrt(w) - np.float32(3.0)
    p: Any = np.float32(_GILES_CENTRAL[0])
    q: Any = np.float32(_GILES_TAIL[0])
    for a, b in zip(_GILES_CENTRAL[1:], _GILES_TAIL[1:]):
        p, q = np.float32(a) + p * central, np.float32(b) + q * tail
    return jnp.where(w < np.float32(5.0), p, q) * x


def _normals(u: Any) -> Any:
    """Standard normals from uniforms in [0, 1): sqrt(2) erfinv(v), v uniform on (-1, 1) (jax.random.normal's
    transform; erfinv in float32 by :func:`_erf_inv_float32`)."""
    dtype = u.dtype
    lo = np.nextafter(np.array(-1.0, dtype), np.array(np.inf, dtype))
    v = jnp.maximum(lo, u * (np.array(1.0, dtype) - lo) + lo)
    erf_inv = _erf_inv_float32(v) if dtype == np.float32 else lax.erf_inv(v)
    return np.array(np.sqrt(2.0), dtype) * erf_inv


def _counter_draws(key: Any, offset: int, counter: Any, n_normal: int, n_uniform: int) -> tuple[Any, Any]:
    u = _units(key, offset, counter, n_normal + n_uniform, _float_dtype())
    return _normals(u[:n_normal]), u[n_normal:]


def _split_draws(key: Any, n_normal: int, n_uniform: int) -> tuple[Any, Any, Any]:
    """The split stream's draws, for a step and a reset alike: split the key in three, draw from two."""
    key, kn, ku = jax.random.split(key, 3)
    return key, jax.random.normal(kn, (n_normal,)), jax.random.uniform(ku, (n_uniform,))


def reset_draws(stream: str, key: Any, n_normal: int, n_uniform: int) -> tuple[Any, Any, Any]:
    """``(episode key, normals (n_normal,), uniforms (n_uniform,))`` of a reset from ``key`` (uint32 (2,), a
    ``PRNGKey``); the episode key is what the steps of that episode get."""
    if stream == "split":
        return _split_draws(key, n_normal, n_uniform)
    words = _hash(key, jnp.full((1,), _NEXT_KEY, dtype=jnp.uint32), jnp.zeros((1,), dtype=jnp.uint32))
    key = words.astype(key.dtype)
    normal, uniform = _counter_draws(key, _RESET_OFFSET, 0, n_normal, n_uniform)
    return key, normal, uniform


def step_draws(stream: str, key: Any, t: Any, n_normal: int, n_uniform: int) -> tuple[Any, Any, Any]:
    """``(key after the step, normals, uniforms)`` of step ``t`` (int, the step count in the episode) of an
    episode keyed ``key``. The counter stream keeps the key; the split stream splits it."""
    if stream == "split":
        return _split_draws(key, n_normal, n_uniform)
    normal, uniform = _counter_draws(key, 0, jnp.asarray(t).astype(jnp.uint32), n_normal, n_uniform)
    return key, normal, uniform


def step_draws_batch(stream: str, keys: Any, t: Any, n_normal: int, n_uniform: int) -> tuple[Any, Any, Any]:
    """:func:`step_draws` for a batch, laid out component-major: ``keys`` (N, 2) and ``t`` (N,) give
    ``(keys after the step (N, 2), normals (n_normal, N), uniforms (n_uniform, N))``; column i is what
    ``step_draws(stream, keys[i], t[i], ...)`` gives, bit for bit (test).

    The vector env draws this way, outside its vmap over the sub-envs: vmapped, the draws are (N, n) with n
    (~30) the minor axis, which XLA:CPU vectorises poorly; on (n, N) every kernel runs along the sub-envs
    (/tmp microbenchmark, 4096 x 29 float32: the erfinv 200 us against 528 us on (N, n)). In-process A/B
    against the draws inside the vmap (13-15 rounds, steps/s): QuadHover-v0 1.12x and 1.02x at N = 4096, 1.11x
    and 1.02x at N = 1024, 0.92x and 1.07x at N = 64; ROVStationKeep-v0 1.00x / 1.07x and AUVDepth-v0 1.01x /
    0.93x (N = 4096 / 1024, one run each)."""
    if stream == "split":
        keys, normal, uniform = jax.vmap(lambda k: _split_draws(k, n_normal, n_uniform))(keys)
        return keys, normal.T, uniform.T
    rows = jnp.transpose(keys)[:, None, :]
    counter = jnp.asarray(t).astype(jnp.uint32)[None, :]
    normal, uniform = _counter_draws(rows, 0, counter, n_normal, n_uniform)
    return keys, normal, uniform
