"""The ``backend="native"`` vector env's engine: every sub-env's compiled C step in one C loop over the batch.

``gym.make_vec(id, n, backend="native")`` builds a single native env (:mod:`sixdof.envs.native`: the JAX step
and reset traced and compiled to C) and runs its step and reset for all sub-envs in one call of a small C batch
runner, parallel over the CPU's cores with OpenMP when the compiler has it (``$OMP_NUM_THREADS`` caps the
threads). In float32 the step and the reset are also translated to SIMD lane code (:mod:`sixdof.envs.jaxpr_c_lanes`,
8 sub-envs per call, ``native_lanes``, see :func:`lane_function`). The state of the whole batch lives in numpy
arrays updated in place (the translated functions compute every output before writing one, and skip the
elements passed through unchanged, such as the parameters): one row per sub-env for the scalar step, and
:class:`Tiles` of 8 rows, element-major inside a tile, for the lane step, so that it moves one vector per element.
The resets of the running batch run once per tile that has ended rows, as lane code skipping the others; the
seeded resets and SAME_STEP's resets run one row at a time, on a copy of the row. One more C pass turns the
step's packed rows into the vector env's outputs (the observation clipped to its space, reward, flags, info
values and true state; the rows reset in this call take their reset observation), so a step costs two C calls
and no per-column numpy work. The first native vector env of a process tunes glibc's allocator so that the step's
fresh output arrays reuse freed memory instead of faulting in new pages (:func:`tune_malloc`).

Autoreset NEXT_STEP (Gymnasium's default): the call after an episode end resets that sub-env from its carried
key (as a single env's ``reset()`` does) and returns its first observation with reward 0; SAME_STEP: the ending
step resets it at once and puts the last observation in ``info["final_obs"]``. Sub-env i equals a native single
env reset with ``seed + i`` (then ``reset()`` at each episode end) bit for bit (``native_lanes`` "exact" or
"off"; "vector" to float rounding), and the JAX vector env to float rounding.
"""

from __future__ import annotations

import ctypes
import os
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import gymnasium as gym
import numpy as np

from sixdof.envs.native import NativeBuildError, NativeFunction, _build
from sixdof.envs.shell import step_columns

__all__ = ["NativeBatch", "NativeVectorEngine"]

_RUNNER = r"""
#include <stdint.h>
typedef void (*sd_fn)(void **, void **);
/* one compiled function over the rows. Argument k's layout is in[k] and, in lay_in[k * 4 + 0..3], (stride, col, n,
   tile): element e of row i is at in[k] + (i / tile) * stride + (i % tile) * 4 + e * col bytes. tile 1, col 0: a
   row-major batch (stride 0: shared by all rows); tile W: tiles of W rows, element-major inside a tile (4-byte
   elements, col = 4 W), which a scalar call reads through a contiguous copy of the row's n elements (outputs:
   written back after the call). */
typedef struct { sd_fn fn; int nin; void **in; const int64_t *lay_in; int nout; void **out; const int64_t *lay_out; }
  sd_call;

static inline char *sd_row(void *base, const int64_t *lay, int64_t i) {
  return (char *)base + (i / lay[3]) * lay[0] + (i % lay[3]) * 4;
}

static void sd_run(const sd_call *c, int64_t i) {
  void *pi[c->nin > 0 ? c->nin : 1], *po[c->nout > 0 ? c->nout : 1];
  int64_t need = 0, at = 0;
  for (int k = 0; k < c->nin; k++) need += c->lay_in[4 * k + 1] ? c->lay_in[4 * k + 2] : 0;
  for (int k = 0; k < c->nout; k++) need += c->lay_out[4 * k + 1] ? c->lay_out[4 * k + 2] : 0;
  uint32_t copy[need > 0 ? need : 1];
  for (int k = 0; k < c->nin; k++) {
    const int64_t *lay = c->lay_in + 4 * k;
    const char *row = sd_row(c->in[k], lay, i);
    if (lay[1]) {
      uint32_t *dst = copy + at; at += lay[2];
      for (int64_t e = 0; e < lay[2]; e++) dst[e] = *(const uint32_t *)(row + e * lay[1]);
      pi[k] = dst;
    } else pi[k] = (void *)row;
  }
  int64_t first_out = at;
  for (int k = 0; k < c->nout; k++) {
    const int64_t *lay = c->lay_out + 4 * k;
    if (lay[1]) { po[k] = copy + at; at += lay[2]; } else po[k] = sd_row(c->out[k], lay, i);
  }
  c->fn(pi, po);
  at = first_out;
  for (int k = 0; k < c->nout; k++) {
    const int64_t *lay = c->lay_out + 4 * k;
    if (lay[1]) {
      char *row = sd_row(c->out[k], lay, i);
      for (int64_t e = 0; e < lay[2]; e++) *(uint32_t *)(row + e * lay[1]) = copy[at + e];
      at += lay[2];
    }
  }
}

/* row i runs `masked` when mask[i] != 0 and `other` otherwise (mask 0: every row `other`); a null call skips */
void sd_batch(int n, const uint8_t *mask, const sd_call *other, const sd_call *masked) {
  #pragma omp parallel for schedule(static)
  for (int i = 0; i < n; i++) {
    const sd_call *c = (mask && mask[i]) ? masked : other;
    if (c) sd_run(c, i);
  }
}

/* the lane step over the tiles of w rows (envs.jaxpr_c_lanes: fn(nvalid, skip, in, element strides, out,
   element strides); every argument tiled by w); the rows with mask[i] are skipped by it and run `masked` instead
   (null: nothing): row by row, or with masked_lanes as a lane function too, once per tile that has such rows,
   skipping the others (its shared arguments: stride 0) */
typedef void (*sd_lane_fn)(int, const uint8_t *, void *const *, const int64_t *, void *const *, const int64_t *);
static void sd_lanes(const sd_call *c, int64_t b, int nv, const uint8_t *skip) {
  void *pi[c->nin > 0 ? c->nin : 1], *po[c->nout > 0 ? c->nout : 1];
  int64_t ci[c->nin > 0 ? c->nin : 1], co[c->nout > 0 ? c->nout : 1];
  for (int k = 0; k < c->nin; k++) { pi[k] = (char *)c->in[k] + b * c->lay_in[4 * k]; ci[k] = c->lay_in[4 * k + 1]; }
  for (int k = 0; k < c->nout; k++) {
    po[k] = (char *)c->out[k] + b * c->lay_out[4 * k];
    co[k] = c->lay_out[4 * k + 1];
  }
  ((sd_lane_fn)(void *)c->fn)(nv, skip, pi, ci, po, co);
}

void sd_batch_lanes(int n, int w, const uint8_t *mask, const sd_call *lanes, const sd_call *masked, int masked_lanes) {
  int nb = (n + w - 1) / w;
  #pragma omp parallel for schedule(static)
  for (int b = 0; b < nb; b++) {
    int64_t i0 = (int64_t)b * w;
    int nv = n - i0 < w ? (int)(n - i0) : w;
    sd_lanes(lanes, b, nv, mask ? mask + i0 : 0);
    if (mask && masked) {
      if (masked_lanes) {
        uint8_t keep[w];
        int any = 0;
        for (int l = 0; l < w; l++) { keep[l] = !(l < nv && mask[i0 + l]); any |= !keep[l]; }
        if (any) sd_lanes(masked, b, nv, keep);
      } else {
        for (int l = 0; l < nv; l++)
          if (mask[i0 + l]) sd_run(masked, i0 + l);
      }
    }
  }
}

static inline float sd_clip(float x, float lo, float hi) { return x < lo ? lo : (x > hi ? hi : x); }

/* The vector env's outputs from the packed step rows (element k of row i at packed[(i / ptile) * prow + i % ptile +
   k * pel]: row-major or tiles; reset_obs and reset_truth alike with o* and t*; values (n_info, n); the columns of
   envs.shell.step_columns: obs at 0, reward, terminated, diverged, n_info info values from info_at, n_truth truth
   values from truth_at); the rows with needs[i] take their reset observation and true state, reward 0, no flags, t
   = 0. t counts the steps since reset (in/out); truncated = diverged or t >= limit (limit < 0: none). */
#define SD_FINISH(NAME, T)                                                                                       \
void NAME(int n, int64_t prow, int64_t pel, int64_t ptile, int n_obs, int reward_at, int term_at, int div_at,    \
          int info_at, int n_info, int truth_at, int n_truth, const T *packed, const T *reset_obs,               \
          const T *reset_truth, int64_t orow, int64_t oel, int64_t otile, int64_t trow, int64_t tel,             \
          int64_t ttile,                                                                                         \
          const uint8_t *needs, int64_t *t, int64_t limit, const float *low, const float *high, float *obs,      \
          double *reward, uint8_t *term, uint8_t *trunc, uint8_t *div, double *values, double *truth) {          \
  _Pragma("omp parallel for schedule(static)")                                                                   \
  for (int i = 0; i < n; i++) {                                                                                  \
    float *o = obs + (int64_t)i * n_obs;                                                                         \
    double *v = values + i, *s = truth + (int64_t)i * n_truth; /* info value k at v[k * n] */                    \
    if (needs && needs[i]) {                                                                                     \
      const T *ro = reset_obs + (i / otile) * orow + i % otile;                                                  \
      const T *rs = reset_truth + (i / ttile) * trow + i % ttile;                                                \
      for (int k = 0; k < n_obs; k++) o[k] = sd_clip((float)ro[k * oel], low[k], high[k]);                       \
      reward[i] = 0.0; term[i] = 0; div[i] = 0; t[i] = 0;                                                        \
      for (int k = 0; k < n_info; k++) v[(int64_t)k * n] = 0.0;                                                  \
      for (int k = 0; k < n_truth; k++) s[k] = (double)rs[k * tel];                                              \
    } else {                                                                                                     \
      const T *row = packed + (i / ptile) * prow + i % ptile; /* element k at row[k * pel] */                    \
      for (int k = 0; k < n_obs; k++) o[k] = sd_clip((float)row[k * pel], low[k], high[k]);                      \
      reward[i] = (double)row[reward_at * pel];                                                                  \
      term[i] = row[term_at * pel] > 0.5; div[i] = row[div_at * pel] > 0.5;                                      \
      t[i] += 1;                                                                                                 \
      for (int k = 0; k < n_info; k++) v[(int64_t)k * n] = (double)row[(info_at + k) * pel];                     \
      for (int k = 0; k < n_truth; k++) s[k] = (double)row[(truth_at + k) * pel];                                \
    }                                                                                                            \
    trunc[i] = div[i] || (limit >= 0 && t[i] >= limit);                                                          \
  }                                                                                                              \
}
SD_FINISH(sd_finish_float32, float)
SD_FINISH(sd_finish_float64, double)
"""
_RUNNER_LIB: Any = None
RUNNER_THREADED: bool | None = None  # whether the batch runner was built with OpenMP


class _CCall(ctypes.Structure):
    _fields_ = [("fn", ctypes.c_void_p), ("nin", ctypes.c_int), ("in_", ctypes.c_void_p), ("lay_in", ctypes.c_void_p),
                ("nout", ctypes.c_int), ("out", ctypes.c_void_p), ("lay_out", ctypes.c_void_p)]


def _runner() -> Any:
    global _RUNNER_LIB, RUNNER_THREADED
    if _RUNNER_LIB is None:
        try:
            lib, RUNNER_THREADED = _build(_RUNNER, ("-fopenmp",)), True
        except NativeBuildError:  # a compiler without OpenMP: one thread
            lib, RUNNER_THREADED = _build(_RUNNER), False
        cdll = ctypes.CDLL(lib)
        cdll.sd_batch.argtypes = [ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        cdll.sd_batch.restype = None
        cdll.sd_batch_lanes.argtypes = [ctypes.c_int, ctypes.c_int] + [ctypes.c_void_p] * 3 + [ctypes.c_int]
        cdll.sd_batch_lanes.restype = None
        for name in ("sd_finish_float32", "sd_finish_float64"):
            fn = getattr(cdll, name)
            fn.argtypes = ([ctypes.c_int] + [ctypes.c_int64] * 3 + [ctypes.c_int] * 8 + [ctypes.c_void_p] * 3
                           + [ctypes.c_int64] * 6 + [ctypes.c_void_p] * 2 + [ctypes.c_int64] + [ctypes.c_void_p] * 9)
            fn.restype = None
        _RUNNER_LIB = cdll
    return _RUNNER_LIB


class Tiles:
    """``n`` rows of ``shape`` stored as tiles of ``width`` rows, element-major inside a tile (``store``:
    ``(tiles, prod(shape), width)``): one element of a tile's rows is one vector in memory, and a tile is one
    contiguous block, so the lane step reads and writes whole vectors in order (a row-major batch needed an
    8 x 8 transpose per 8 elements and a scalar store per lane for the others; a batch stored one column per
    sub-env put every element of a row in the same cache set at N = 4096 and ran slower than the rows). The
    rows past ``n`` in the last tile are padding: the lane step computes and writes them."""

    def __init__(self, n: int, shape: tuple[int, ...], dtype: Any, width: int):
        if np.dtype(dtype).itemsize != 4:
            raise ValueError(f"tiles take 4-byte elements, got {np.dtype(dtype)}")
        self.n, self.shape, self.width = int(n), tuple(shape), int(width)
        self.store = np.zeros((-(-self.n // self.width), int(np.prod(shape, dtype=np.int64)), self.width), dtype)
        self.dtype = self.store.dtype

    def rows(self) -> np.ndarray:
        """A copy of the rows, ``(n,) + shape``."""
        flat = self.store.transpose(0, 2, 1).reshape(-1, self.store.shape[1])[: self.n]
        return flat.reshape((self.n,) + self.shape)

    def __getitem__(self, i: int) -> np.ndarray:
        """Row ``i`` (a copy)."""
        if not -self.n <= i < self.n:
            raise IndexError(f"row {i} of {self.n}")
        i %= self.n
        return self.store[i // self.width, :, i % self.width].reshape(self.shape)

    def set_rows(self, rows: Any) -> None:
        """Every row from ``rows`` ``(n,) + shape``."""
        flat = np.reshape(rows, (self.n, self.store.shape[1]))
        whole, rest = divmod(self.n, self.width)
        if whole:
            self.store[:whole] = flat[: whole * self.width].reshape(whole, self.width, -1).transpose(0, 2, 1)
        if rest:
            self.store[whole, :, :rest] = flat[whole * self.width:].T

    def layout(self) -> tuple[int, int, int, int]:
        """(tile stride, element stride, elements per row, rows per tile) in bytes: ``sd_call``'s layout."""
        return self.store.strides[0], self.store.strides[1], self.store.shape[1], self.width


def _layout(a: np.ndarray | Tiles, shared: bool) -> tuple[int, int, int, int]:
    """``sd_call``'s layout of a batch argument: (stride, element stride (0: contiguous row), elements per
    row, rows per tile) in bytes."""
    if isinstance(a, Tiles):
        return a.layout()
    if shared:
        return 0, 0, int(a.size), 1
    if not a.flags.c_contiguous:
        raise ValueError(f"a row-major batch argument must be C-contiguous, got strides {a.strides}")
    return a.strides[0], 0, int(np.prod(a.shape[1:], dtype=np.int64)), 1


def _data(a: np.ndarray | Tiles) -> int:
    return (a.store if isinstance(a, Tiles) else a).ctypes.data


def _elements(a: np.ndarray | Tiles) -> tuple[int, int, int]:
    """(row or tile stride, element stride, rows per tile) of a batch argument in elements (``sd_finish``)."""
    stride, col, _, tile = _layout(a, False)
    size = a.dtype.itemsize
    return stride // size, max(col, size) // size, tile


def _rows(a: np.ndarray | Tiles) -> np.ndarray:
    return a.rows() if isinstance(a, Tiles) else a


def _set_rows(a: np.ndarray | Tiles, rows: Any) -> None:
    if isinstance(a, Tiles):
        a.set_rows(rows)
    else:
        a[...] = rows


class _Call:
    """One prepared row function: compiled function (a :class:`NativeFunction` or a lane function's address),
    argument arrays (rows per sub-env, row-major or :class:`Tiles`, or shared) and their layouts."""

    def __init__(self, fn: NativeFunction | int, ins: list[Any], shared: list[bool], outs: list[Any]):
        self.ins, self.outs = ins, outs  # kept alive: the C struct holds their addresses
        self._in = (ctypes.c_void_p * len(ins))(*[_data(a) for a in ins])
        self._out = (ctypes.c_void_p * len(outs))(*[_data(a) for a in outs])
        self._lay_in = np.array([_layout(a, sh) for a, sh in zip(ins, shared)], np.int64).reshape(-1)
        self._lay_out = np.array([_layout(a, False) for a in outs], np.int64).reshape(-1)
        address = fn if isinstance(fn, int) else fn.address
        self.struct = _CCall(address, len(ins), ctypes.addressof(self._in), self._lay_in.ctypes.data,
                             len(outs), ctypes.addressof(self._out), self._lay_out.ctypes.data)


LANE_WIDTH = 8  # sub-envs per lane call (256-bit float32 vectors)
LANE_MODES = ("vector", "exact", "off")
_LANE_FLAGS = ("-march=native",)  # -O1 (CFLAGS): -O2 ran 1.04x faster and built 7x slower (AUV: 27 s)
_LANE_LIBS: dict[tuple[Any, ...], Any] = {}  # (id of the jaxpr, mode, shared) -> loaded lane function


def check_lane_mode(mode: str) -> None:
    """Raise a ValueError naming ``mode`` unless it is one of :data:`LANE_MODES`."""
    if mode not in LANE_MODES:
        raise ValueError(f"native_lanes must be one of {', '.join(map(repr, LANE_MODES))}, got {mode!r}")


def lane_function(fn: NativeFunction, mode: str, warn: bool = False, shared: tuple[bool, ...] = (),
                  fall_back: bool = True) -> tuple[int, str]:
    """The address of ``fn`` (the step or the reset of a native env) as lane code
    (:mod:`sixdof.envs.jaxpr_c_lanes`; ``shared``: its inputs that are one array for all sub-envs) and the mode it
    was built in.

    ``mode`` "vector": SIMD over :data:`LANE_WIDTH` sub-envs with glibc's vector math (libmvec, AVX2), each
    sub-env equal to the scalar step to float rounding; "exact": SIMD with the C library's scalar functions lane
    by lane, bit-equal to the scalar step; where one cannot be built (no C++ compiler, no AVX2 or libmvec, a
    dtype without lanes such as float64) the next is tried (``warn``: with a warning naming why; not with
    ``fall_back=False``); "off" (or nothing builds): address 0, the scalar step.
    """
    check_lane_mode(mode)
    from sixdof.envs.jaxpr_c_lanes import UnsupportedPrimitive, translate_lanes

    for tried in LANE_MODES[LANE_MODES.index(mode):-1] if fall_back else [mode][: mode != "off"]:
        key = (id(fn._closed), tried, shared)
        if key not in _LANE_LIBS:
            vector = tried == "vector"
            try:
                source = translate_lanes(fn._closed, LANE_WIDTH, vector_libm=vector, shared=shared)
                lib = _build(source, _LANE_FLAGS, cxx=True, libs=("-lmvec",) if vector else ())
                _LANE_LIBS[key] = (fn._closed, ctypes.CDLL(lib).sixdof_lanes, "")  # jaxpr kept: its id stays
            except (NativeBuildError, UnsupportedPrimitive, OSError) as e:
                _LANE_LIBS[key] = (fn._closed, None, str(e).splitlines()[0])
        _, func, why = _LANE_LIBS[key]
        if func is not None:
            return int(ctypes.cast(func, ctypes.c_void_p).value or 0), tried
        if warn and tried == mode:
            gym.logger.warn(f"sixdof: native_lanes={tried!r} is unavailable here ({why}); falling back")
    return 0, "off"


def _run(n: int, mask: np.ndarray | None, other: _Call | None, masked: _Call | None, lane_width: int = 0,
         masked_lanes: bool = False) -> None:
    """Every row runs ``masked`` where ``mask`` (a contiguous bool array; None: nowhere), else ``other``; with
    ``lane_width``, ``other`` is a lane function run on tiles of that many rows (and ``masked`` too, with
    ``masked_lanes``, once per tile with masked rows)."""
    where = None if mask is None else mask.ctypes.data
    rest = None if masked is None else ctypes.addressof(masked.struct)
    if lane_width:
        assert other is not None
        _runner().sd_batch_lanes(n, lane_width, where, ctypes.addressof(other.struct), rest, int(masked_lanes))
    else:
        _runner().sd_batch(n, where, None if other is None else ctypes.addressof(other.struct), rest)


class NativeBatch:
    """The batch state and the compiled step/reset calls of a native vector env (see the module docstring).

    ``step_fn(key, flat, action) -> (key, flat, packed)`` and ``reset_fn(key, params) -> (key, flat, obs, truth)``
    are the single native env's compiled functions; ``params`` their shared parameter leaves.
    """

    def __init__(self, step_fn: NativeFunction, reset_fn: NativeFunction, num_envs: int, lanes: str = "off",
                 warn: bool = False):
        n = self.num_envs = int(num_envs)
        shared = [False] + [True] * (len(reset_fn._in_specs) - 1)
        # the step's and the resets' lane code compile at once (two compiler processes: the cold start of
        # ROVStationKeep-v0 took 7.9 s + 3.1 s for them one after the other); the resets run in the step's mode
        with ThreadPoolExecutor(2) as pool:
            reset_job = pool.submit(lane_function, reset_fn, lanes, shared=tuple(shared), fall_back=False)
            address, self.lanes = lane_function(step_fn, lanes, warn)
            reset_address, reset_mode = reset_job.result()
        if not address:
            reset_address = 0
        elif reset_mode != self.lanes:
            reset_address = lane_function(reset_fn, self.lanes, shared=tuple(shared), fall_back=False)[0]
        plain = lambda specs: [np.zeros((n,) + tuple(s), d) for s, d in specs]  # noqa: E731
        tiles = lambda specs: [Tiles(n, s, d, LANE_WIDTH) for s, d in specs]  # noqa: E731
        rows: Any = tiles if address else plain  # the lane step moves whole elements of 8 rows: tiles
        step_in, step_out = step_fn._in_specs, step_fn._out_specs
        reset_in, reset_out = reset_fn._in_specs, reset_fn._out_specs
        nstate = len(step_in) - 1  # key + packed state leaves; the action is last
        self._state = rows(step_in[:nstate])  # updated in place (the translated functions allow out[j] = in[j])
        self.actions = rows(step_in[nstate:])[0]
        self.packed = rows(step_out[nstate:])[0]
        self.seed_keys = np.zeros((n,) + tuple(reset_in[0][0]), reset_in[0][1])
        self.params = [np.zeros(tuple(s), d) for s, d in reset_in[1:]]
        self.lane_resets = bool(reset_address)  # the running batch's resets as lane code, once per tile with ended rows
        out_rows: Any = tiles if reset_address else plain
        self.reset_obs: np.ndarray | Tiles
        self.reset_truth: np.ndarray | Tiles
        self.reset_obs, self.reset_truth = out_rows(reset_out[nstate:])
        reset_outs = self._state + [self.reset_obs, self.reset_truth]
        self._step = _Call(step_fn, self._state + [self.actions], [False] * (nstate + 1), self._state + [self.packed])
        self._reset = _Call(reset_fn, [self._state[0]] + self.params, shared, reset_outs)  # from the carried key
        self._seed = _Call(reset_fn, [self.seed_keys] + self.params, shared, reset_outs)
        # the step call and its block width, chosen once: the lane step over blocks, or the scalar step per row
        self._stepper, self._step_width, self._resetter = self._step, 0, self._reset
        if address:
            self._stepper = _Call(address, self._step.ins, [False] * (nstate + 1), self._step.outs)
            self._step_width = LANE_WIDTH
        if reset_address:
            self._resetter = _Call(reset_address, self._reset.ins, shared, reset_outs)
        _runner()

    @property
    def state_rows(self) -> list[Any]:
        """The key (N, 2) and packed state leaves (N, ...) of every sub-env (:class:`Tiles` when the lane step
        runs: index a row or take ``rows()``)."""
        return self._state

    def set_params(self, leaves: list[Any]) -> None:
        for buf, leaf in zip(self.params, leaves):
            buf[...] = leaf

    def reset_all(self, keys: np.ndarray) -> None:
        """Every sub-env reset from its key (N, 2): obs/truth in ``reset_obs``/``reset_truth``."""
        self.seed_keys[...] = keys
        _run(self.num_envs, None, self._seed, None)

    def reset_done(self, done: np.ndarray) -> None:
        """SAME_STEP: the sub-envs ``done`` reset right after their step, from their new key (``reset_obs``)."""
        _run(self.num_envs, np.ascontiguousarray(done, dtype=bool), None, self._reset)

    def step(self, actions: np.ndarray, needs_reset: np.ndarray) -> None:
        """Sub-envs with ``needs_reset`` reset (``reset_obs``/``reset_truth``), the others step (``packed``)."""
        _set_rows(self.actions, actions)
        mask = np.ascontiguousarray(needs_reset, dtype=bool)
        _run(self.num_envs, mask if mask.any() else None, self._stepper, self._resetter, self._step_width,
             self.lane_resets)


MALLOC_TUNING_ENV = "SIXDOF_MALLOC_TUNING"  # "off": leave the C library's allocator as it is
_malloc_tuned: bool | None = None  # whether tune_malloc() changed the allocator (None: not tried yet)


def tune_malloc() -> bool:
    """Keep the memory of freed step outputs in the process (glibc: ``M_MMAP_THRESHOLD`` 32 MiB,
    ``M_TRIM_THRESHOLD`` 64 MiB), once per process; returns whether it did.

    Every vector step returns fresh arrays (observations, rewards, info values, the true state: about 1.3 MB at
    N = 4096). With glibc's defaults they come from fresh pages (mmap, or a heap trimmed after each step), and
    the page faults, taken by the threads of the output pass at once, cost as much as the step. With the tuning,
    one vector env per process at N = 4096 gave 0.86x-1.65x the steps/s without it (QuadHover-v0 1.5x-1.6x; the
    gain depends on what else the process allocates: README, ``benchmarks/native_vector.py --malloc``). Skipped when
    ``$SIXDOF_MALLOC_TUNING`` is "off", when any ``MALLOC_*`` variable is set (the user's own tuning), and where
    the C library has no ``mallopt`` (not glibc)."""
    global _malloc_tuned
    if _malloc_tuned is None:
        _malloc_tuned = False
        if os.environ.get(MALLOC_TUNING_ENV, "on") != "off" and not any(k.startswith("MALLOC_") for k in os.environ):
            mallopt = getattr(ctypes.CDLL(None), "mallopt", None)
            if mallopt is not None:
                mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
                _malloc_tuned = bool(mallopt(-3, 32 << 20)) and bool(mallopt(-1, 64 << 20))  # M_MMAP_, M_TRIM_THRESHOLD
    return _malloc_tuned


class NativeVectorEngine:
    """What a ``backend="native"`` :class:`~sixdof.envs.vector_shell.SixDofVectorEnv` runs: reset, step (with the
    autoreset), and the rows' shell state, on a :class:`NativeBatch` built from the compiled functions of
    ``single`` (a native :class:`~sixdof.envs.shell.SixDofEnv` already reset once)."""

    def __init__(self, single: Any, num_envs: int, autoreset_mode: gym.vector.AutoresetMode,
                 bool_keys: frozenset[str], obs_space: gym.spaces.Box, lanes: str | None = None):
        if single._native_reset is None:
            raise ValueError("backend='native': this task's reset does not translate to C; use backend='jax'")
        self.single, self.task, self.num_envs = single, single.task, int(num_envs)
        # lanes None: "vector", falling back quietly (float64 has no lanes); a mode asked for warns when it cannot
        self.batch = NativeBatch(single._step_fn, single._native_reset, self.num_envs, lanes or "vector",
                                 warn=lanes is not None)
        self.autoreset_mode, self.bool_keys = autoreset_mode, bool_keys
        self.low = np.ascontiguousarray(obs_space.low, np.float32)
        self.high = np.ascontiguousarray(obs_space.high, np.float32)
        self.columns = step_columns(self.task)
        self.t: np.ndarray | None = None  # steps since reset per sub-env (set by reset)
        self.needs = np.zeros(self.num_envs, bool)
        self._finish = getattr(_runner(), f"sd_finish_{self.batch.packed.dtype.name}")
        finish_in = (self.batch.packed, self.batch.reset_obs, self.batch.reset_truth)  # fixed buffers: once
        self._finish_layouts = [_elements(a) for a in finish_in]
        self._finish_data = [_data(a) for a in finish_in]
        tune_malloc()

    def set_params(self, params: Any) -> None:
        """The parameters every sub-env runs on (a params pytree of the task)."""
        import jax

        self.batch.set_params(jax.tree_util.tree_leaves(params))

    def _clip(self, obs: np.ndarray) -> np.ndarray:
        """Reset observations as float32, clipped to the observation space (as the output pass does)."""
        return np.minimum(np.maximum(obs.astype(np.float32), self.low), self.high)

    def row(self, i: int) -> Any:
        """Sub-env ``i``'s shell state (numpy), unpacked from its row of the batch."""
        if self.t is None:
            raise RuntimeError("call reset() first")
        return self.single._packer.unpack(tuple(leaf[i] for leaf in self.batch.state_rows[1:]))

    def reset(self, keys: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        batch = self.batch
        batch.reset_all(keys)
        self.t = np.zeros(self.num_envs, np.int64)
        self.needs[:] = False
        info = {"state": _rows(batch.reset_truth).astype(np.float64), "_state": np.ones(self.num_envs, dtype=bool)}
        return self._clip(_rows(batch.reset_obs)), info

    def step(self, actions: np.ndarray, limit: int | None) -> tuple[Any, ...]:
        batch, needs, t, n = self.batch, self.needs, self.t, self.num_envs
        if t is None:
            raise RuntimeError("call reset() before step()")
        batch.step(actions, needs)
        c, n_truth = self.columns, batch.reset_truth.shape[-1]
        obs = np.empty((n, c.n_obs), np.float32)
        reward, values, truth = np.empty(n), np.empty((c.n_info, n)), np.empty((n, n_truth))  # values: a row per key
        terminated, truncated, diverged = np.empty(n, bool), np.empty(n, bool), np.empty(n, bool)
        layouts, data = self._finish_layouts, self._finish_data
        self._finish(n, *layouts[0], c.n_obs, c.reward, c.terminated, c.diverged, c.info, c.n_info, c.truth, n_truth,
                     *data, *layouts[1], *layouts[2],
                     needs.ctypes.data if needs.any() else None, t.ctypes.data, -1 if limit is None else int(limit),
                     self.low.ctypes.data, self.high.ctypes.data,
                     *[a.ctypes.data for a in (obs, reward, terminated, truncated, diverged, values, truth)])
        mask = np.ones(n, dtype=bool)
        info: dict[str, Any] = {}
        done = terminated | truncated
        if self.autoreset_mode == gym.vector.AutoresetMode.SAME_STEP:
            info["final_obs"], info["_final_obs"] = obs.copy(), done  # every step, as the JAX vector env
            if done.any():
                batch.reset_done(done)
                obs[done] = self._clip(_rows(batch.reset_obs)[done])
                t[done] = 0
        else:
            self.needs = done
        for j, k in enumerate(self.task.info_keys):
            info[k] = values[j] > 0.5 if k in self.bool_keys else values[j]
            info["_" + k] = mask
        info.update({"state": truth, "_state": mask, "diverged": diverged, "_diverged": mask})
        return obs, reward, terminated, truncated, info
