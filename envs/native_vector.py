"""The ``backend="native"`` vector env's engine: every sub-env's compiled C step in one C loop over the batch.

``gym.make_vec(id, n, backend="native")`` builds a single native env (:mod:`sixdof.envs.native`: the JAX step
and reset traced and compiled to C) and runs its step and reset for all sub-envs in one call of a small C batch
runner, parallel over the CPU's cores with OpenMP when the compiler has it (``$OMP_NUM_THREADS`` caps the
threads). The state of the whole batch lives in numpy arrays, one row per sub-env, double-buffered so a step
copies no state. Autoreset NEXT_STEP (Gymnasium's default): the call after an episode end resets that sub-env
from its carried key (as a single env's ``reset()`` does) and returns its first observation with reward 0;
SAME_STEP: the ending step resets it at once and puts the last observation in ``info["final_obs"]``.
Sub-env i equals a native single env reset with ``seed + i`` (then ``reset()`` at each episode end) bit for bit,
and the JAX vector env to float rounding.
"""

from __future__ import annotations

import ctypes
from typing import Any

import numpy as np

from sixdof.envs.native import NativeBuildError, NativeFunction, _build

__all__ = ["NativeBatch"]

_RUNNER = r"""
#include <stdint.h>
typedef void (*sd_fn)(void **, void **);
/* fn on every row i with (mask[i] != 0) == want (all rows when mask is 0): argument k of row i at
   in[k] + i * in_stride[k] bytes (stride 0: shared by all rows). */
void sd_batch(sd_fn fn, int n, const uint8_t *mask, int want, int nin, void **in, const int64_t *in_stride,
              int nout, void **out, const int64_t *out_stride) {
  #pragma omp parallel for schedule(static)
  for (int i = 0; i < n; i++) {
    if (mask && ((mask[i] != 0) != want)) continue;
    void *pi[nin > 0 ? nin : 1], *po[nout > 0 ? nout : 1];
    for (int k = 0; k < nin; k++) pi[k] = (char *)in[k] + (int64_t)i * in_stride[k];
    for (int k = 0; k < nout; k++) po[k] = (char *)out[k] + (int64_t)i * out_stride[k];
    fn(pi, po);
  }
}
"""
_RUNNER_FN: Any = None
RUNNER_THREADED: bool | None = None  # whether the batch runner was built with OpenMP


def _runner() -> Any:
    global _RUNNER_FN, RUNNER_THREADED
    if _RUNNER_FN is None:
        try:
            lib, RUNNER_THREADED = _build(_RUNNER, ("-fopenmp",)), True
        except NativeBuildError:  # a compiler without OpenMP: one thread
            lib, RUNNER_THREADED = _build(_RUNNER), False
        fn = ctypes.CDLL(lib).sd_batch
        fn.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p, ctypes.c_int, ctypes.c_int, ctypes.c_void_p,
                       ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p]
        fn.restype = None
        _RUNNER_FN = fn
    return _RUNNER_FN


class _Call:
    """One prepared batch call: function, argument arrays (rows per sub-env, or shared) and their strides."""

    def __init__(self, fn: NativeFunction, ins: list[np.ndarray], shared: list[bool], outs: list[np.ndarray]):
        self.fn, self.ins, self.outs = fn, ins, outs
        self._in = (ctypes.c_void_p * len(ins))(*[a.ctypes.data for a in ins])
        self._out = (ctypes.c_void_p * len(outs))(*[a.ctypes.data for a in outs])
        self._in_stride = np.array([0 if sh else a.strides[0] for a, sh in zip(ins, shared)], np.int64)
        self._out_stride = np.array([a.strides[0] for a in outs], np.int64)

    def __call__(self, n: int, mask: np.ndarray | None, want: int) -> None:
        _runner()(self.fn.address, n, None if mask is None else mask.ctypes.data, want, len(self.ins), self._in,
                  self._in_stride.ctypes.data, len(self.outs), self._out, self._out_stride.ctypes.data)


class NativeBatch:
    """The batch state and the compiled step/reset calls of a native vector env (see the module docstring).

    ``step_fn(key, flat, action) -> (key, flat, packed)`` and ``reset_fn(key, params) -> (key, flat, obs, truth)``
    are the single native env's compiled functions; ``params`` their shared parameter leaves.
    """

    def __init__(self, step_fn: NativeFunction, reset_fn: NativeFunction, num_envs: int):
        n = self.num_envs = int(num_envs)
        rows = lambda specs: [np.zeros((n,) + tuple(s), d) for s, d in specs]  # noqa: E731
        step_in, step_out = step_fn._in_specs, step_fn._out_specs
        reset_in, reset_out = reset_fn._in_specs, reset_fn._out_specs
        nstate = len(step_in) - 1  # key + packed state leaves; the action is last
        self._bufs = [rows(step_in[:nstate]), rows(step_in[:nstate])]  # current / next, swapped every call
        self.actions = rows(step_in[nstate:])[0]
        self.packed = rows(step_out[nstate:])[0]
        self.seed_keys = rows(reset_in[:1])[0]
        self.params = [np.zeros(tuple(s), d) for s, d in reset_in[1:]]
        self.reset_obs, self.reset_truth = rows(reset_out[nstate:])
        self._step_fn, self._reset_fn = step_fn, reset_fn
        shared = [False] * (nstate + 1)
        self._calls = {}
        for cur in (0, 1):
            nxt = 1 - cur
            state_in, state_out = self._bufs[cur], self._bufs[nxt]
            self._calls[("step", cur)] = _Call(step_fn, state_in + [self.actions], shared, state_out + [self.packed])
            self._calls[("reset", cur)] = _Call(reset_fn, [state_in[0]] + self.params, [False] + [True] * len(self.params),
                                               state_out + [self.reset_obs, self.reset_truth])
            self._calls[("seed", cur)] = _Call(reset_fn, [self.seed_keys] + self.params, [False] + [True] * len(self.params),
                                              state_out + [self.reset_obs, self.reset_truth])
        self._cur = 0
        _runner()

    @property
    def state_rows(self) -> list[np.ndarray]:
        """The current key (N, 2) and packed state leaves (N, ...)."""
        return self._bufs[self._cur]

    def set_params(self, leaves: list[Any]) -> None:
        for buf, leaf in zip(self.params, leaves):
            buf[...] = leaf

    def reset_all(self, keys: np.ndarray) -> None:
        """Every sub-env reset from its key (N, 2): obs/truth in ``reset_obs``/``reset_truth``."""
        self.seed_keys[...] = keys
        self._calls[("seed", self._cur)](self.num_envs, None, 1)
        self._cur = 1 - self._cur

    def reset_done(self, done: np.ndarray) -> None:
        """SAME_STEP: the sub-envs ``done`` reset right after their step, from their new key (``reset_obs``)."""
        mask = np.ascontiguousarray(done, dtype=np.uint8)
        self._calls[("reset", self._cur)](self.num_envs, mask, 1)
        for cur, nxt in zip(self._bufs[self._cur], self._bufs[1 - self._cur]):
            cur[done] = nxt[done]  # only those rows were written: keep the others where they are

    def step(self, actions: np.ndarray, needs_reset: np.ndarray) -> None:
        """Sub-envs with ``needs_reset`` reset (``reset_obs``/``reset_truth``), the others step (``packed``)."""
        self.actions[...] = actions
        mask = np.ascontiguousarray(needs_reset, dtype=np.uint8)
        if mask.any():
            self._calls[("reset", self._cur)](self.num_envs, mask, 1)
            self._calls[("step", self._cur)](self.num_envs, mask, 0)
        else:
            self._calls[("step", self._cur)](self.num_envs, None, 0)
        self._cur = 1 - self._cur
