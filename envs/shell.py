"""The Gymnasium single-env shell around a functional :class:`~sixdof.envs.core.Task`, and what both shells share.

Both shells run the same pure functions. The JAX backend jits them (and vmaps them for the vector env);
the numpy backend calls them directly; the single env's opt-in "native" backend compiles the traced JAX step
and reset to C (:mod:`sixdof.envs.native`), the same computation without XLA's per-kernel overhead, stepping
on numpy arrays (equal to the JAX env to float rounding, not bit for bit: the C library's sin/exp differ from
XLA's in the last bits). Per env the JAX noise comes from a key started from the seed
(``PRNGKey(seed)``; sub-env ``i`` of a vector env reset with ``seed`` uses ``seed + i``, as Gymnasium does) and
the ``noise_stream`` (:mod:`sixdof.envs.noise`: "counter", the default, hashes the episode key with the step
count; "split" splits the key every step), so a single env reset with ``seed + i`` reproduces sub-env ``i``
exactly. The numpy backend draws from ``self.np_random`` instead.

Divergence: after every step the task's :meth:`~sixdof.envs.core.Task.diverged` check runs (plus a
finiteness check of the state, observation and reward). A diverged step keeps the last valid state and
observation, gives the task's ``divergence_reward``, and ends the episode with ``truncated=True`` and
``info["diverged"] = True``; no NaN or inf ever reaches an observation or reward.

The vector env is :class:`~sixdof.envs.vector_shell.SixDofVectorEnv` (re-exported here, with
:func:`make_rollout`, :class:`Rollout` and :class:`VectorCarry`); JAX's persistent compilation cache is
:mod:`sixdof.envs.compile_cache`.

Info: flags (``crashed``, ``out_of_bounds``, ``flipped``, ``success``, ``in_tolerance``, ``diverged`` ...; the
task's ``bool_info_keys`` or :data:`BOOL_INFO_KEYS`) are numpy booleans, the other metrics floats. Reset
options: ``{"params": ...}`` only; any other key raises a ValueError naming it.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Any, Callable, Mapping, NamedTuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sixdof.dynamics.backend import HAS_JAX, DeferredModule, jax_loaded, namespace
from sixdof.dynamics.effects import get_path, set_path
from sixdof.envs.compile_cache import compile_cache_dir, enable_compile_cache
from sixdof.envs.noise import check_noise_stream, reset_draws, step_draws
from sixdof.envs.packing import TreePacker

if TYPE_CHECKING:
    import jax
    import jax.numpy as jnp
else:
    jax, jnp = DeferredModule("jax", __name__, "jax"), DeferredModule("jax.numpy", __name__, "jnp")

#: Every env manual's section on ``reset(options=...)`` (the keys :func:`check_reset_options` allows)
RESET_OPTIONS_DOC = """
    Reset options (``env.reset(seed=..., options=...)``):
        "params": the parameters of the episode this reset starts, in any form ``params=`` takes (a full task
            params object, or vehicle parameters alone). A single env's later resets without it go back to the
            env's own ``params``; a vector env's sub-envs (their autoresets included) keep them until a reset
            passes "params" again. Any other key raises a ValueError naming it and the allowed keys.
"""

__all__ = ["ShellState", "SixDofEnv", "SixDofVectorEnv", "env_initializers", "randomize_params", "check_action", "get_param", "set_param",
           "enable_compile_cache", "compile_cache_dir", "make_rollout", "Rollout", "VectorCarry", "BOOL_INFO_KEYS"]


_NO_LIMIT = 2**31 - 1  # "no episode limit" as the vector step's int32 limit operand
_BATCH_KEYS: Any = None


def _seed_keys(seeds: list[int]) -> Any:
    """``jnp.stack([jax.random.PRNGKey(s) for s in seeds])`` in one vmapped call (the loop dispatched one op per
    seed: 12.5 s for 4096 sub-envs on the 2-core CPU, 0.07 s vmapped); the same keys. Seeds outside int32 go
    through the loop, so they keep PRNGKey's own handling of Python ints."""
    global _BATCH_KEYS
    if not all(0 <= s <= 2**31 - 1 for s in seeds):
        return jnp.stack([jax.random.PRNGKey(s) for s in seeds])
    if _BATCH_KEYS is None:
        _BATCH_KEYS = jax.jit(jax.vmap(jax.random.PRNGKey))
    return _BATCH_KEYS(jnp.asarray(np.asarray(seeds, dtype=np.int32)))


class ShellState(NamedTuple):
    """What the shells carry between steps (a pytree)."""

    task: Any  # the task's own state
    obs: Any  # last valid observation
    t: Any  # control steps since reset
    params: Any  # parameters of this episode (after domain randomisation)


# --------------------------------------------------------------------------------------------------
# Parameter randomisation (domain randomisation as kwargs)
# --------------------------------------------------------------------------------------------------


def get_param(obj: Any, path: str) -> Any:
    """The parameter at a dotted ``path`` of a nested params dataclass (e.g. "vehicle.mass"); the path reaches
    into mappings such as a vehicle's ``effects`` ("vehicle.effects.thrust_factor", "...thrust_factor[2]").

    Raises a ValueError naming the path when a part of it does not exist."""
    return get_path(obj, path)


def set_param(obj: Any, path: str, value: Any) -> Any:
    """A copy of ``obj`` with the parameter at the dotted ``path`` replaced (dataclasses re-validated)."""
    try:
        return set_path(obj, path, value)
    except ValueError as e:
        if repr(path) in str(e):
            raise
        raise ValueError(f"cannot set {path!r}: {e}") from None


def _uniform_count(params: Any, spec: Mapping[str, float]) -> int:
    return int(sum(np.size(get_param(params, path)) for path in spec))


def randomize_params(params: Any, spec: Mapping[str, float], uniform: Any) -> Any:
    """Scale each parameter named in ``spec`` (dotted path -> relative half-range r) by U(1 - r, 1 + r).

    Each element of an array parameter gets its own factor. ``uniform`` holds the U(0, 1) samples
    (``_uniform_count`` of them). Works with numpy and inside jit/vmap.
    """
    xp = namespace(uniform)
    i = 0
    for path, r in spec.items():
        value = get_param(params, path)
        n = int(np.size(value))
        u = uniform[i : i + n]
        i += n
        factor = 1.0 + float(r) * (2.0 * u - 1.0)
        factor = factor[0] if np.ndim(value) == 0 else xp.reshape(factor, np.shape(value))
        params = set_param(params, path, value * factor)
    return params


def _validate_spec(params: Any, spec: Mapping[str, float] | None) -> dict[str, float]:
    spec = dict(spec or {})
    for path, r in spec.items():
        get_param(params, path)
        if not (0.0 <= float(r) < 1.0):
            raise ValueError(f"randomize[{path!r}] must be a relative half-range in [0, 1), got {r}")
    return spec


# --------------------------------------------------------------------------------------------------
# Pure reset/step from a per-env key (shared by the single and the vector env; noise streams: envs/noise.py)
# --------------------------------------------------------------------------------------------------


def _select(cond: Any, a: Any, b: Any) -> Any:
    """Elementwise ``where(cond, a, b)`` over matching pytrees (cond is a scalar)."""
    if jax_loaded() and isinstance(cond, jax.Array):
        return jax.tree_util.tree_map(lambda x, y: jnp.where(cond, x, y), a, b)
    return a if bool(cond) else b


def _clean_info(xp: Any, diverged: Any, v: Any) -> Any:
    """An info value: 0 where the step diverged, non-finite values mapped as ``nan_to_num`` maps them (numpy
    scalars with plain float math: np.nan_to_num costs ~25 us per call, ten of them per step)."""
    if xp is np and np.ndim(v) == 0:
        if diverged:
            return np.float64(0.0)
        f = float(v)
        return np.float64(f) if math.isfinite(f) else np.float64(np.nan_to_num(f))
    return xp.where(diverged, 0.0, xp.nan_to_num(v))


class _Core:
    """Builds the pure reset/step functions of a task for one backend."""

    def __init__(self, task: Any, randomize: Mapping[str, float], divergence_reward: float,
                 noise_stream: str = "counter"):
        self.task = task
        self.randomize = dict(randomize)
        self.divergence_reward = float(divergence_reward)
        self.noise_stream = check_noise_stream(noise_stream)

    def sizes(self, params: Any) -> tuple[int, int, int, int]:
        rn, ru = self.task.reset_noise(params)
        sn, su = self.task.step_noise(params)
        return rn, ru + _uniform_count(params, self.randomize), sn, su

    # noise from a JAX key (sixdof.envs.noise: the counter stream or the split stream)
    def reset_key(self, key: Any, params: Any) -> tuple[Any, ShellState]:
        rn, ru, _, _ = self.sizes(params)
        key, normal, uniform = reset_draws(self.noise_stream, key, rn, ru)
        return key, self.reset_samples(params, normal, uniform)

    def step_key(self, key: Any, state: ShellState, action: Any,
                 keep_on_divergence: bool = True) -> tuple[Any, ShellState, Any]:
        _, _, sn, su = self.sizes(state.params)
        key, normal, uniform = step_draws(self.noise_stream, key, state.t, sn, su)
        new_state, out = self.step_samples(state, action, normal, uniform, keep_on_divergence)
        return key, new_state, out

    # backend-agnostic, given the samples
    def reset_samples(self, params: Any, normal: Any, uniform: Any) -> ShellState:
        n_dr = _uniform_count(params, self.randomize)
        if n_dr:
            params = randomize_params(params, self.randomize, uniform[len(uniform) - n_dr :])
            uniform = uniform[: len(uniform) - n_dr]
        task_state, obs = self.task.reset(params, normal, uniform)
        xp = namespace(obs, normal)
        return ShellState(task_state, obs, xp.zeros((), dtype=xp.int32), params)

    def step_samples(self, state: ShellState, action: Any, normal: Any, uniform: Any,
                     keep_on_divergence: bool = True) -> tuple[ShellState, dict]:
        """One step from the given samples. A step that diverges keeps the state before it (and its
        observation); ``keep_on_divergence=False`` returns the diverged task state instead (the vector env
        selects the kept states for the whole batch at once, only when a sub-env diverged: ``_keep_diverged``).
        The observation, truth and info are the kept ones either way."""
        task = self.task
        xp = namespace(action, normal, state.obs)
        res = task.step(state.task, action, state.params, normal, uniform)
        finite = xp.all(xp.isfinite(res.obs)) & xp.isfinite(res.reward)
        diverged = task.diverged(res.state, state.params) | ~finite
        task_state = _select(diverged, state.task, res.state) if keep_on_divergence else res.state
        obs = xp.where(diverged, state.obs, res.obs)
        reward = xp.where(diverged, self.divergence_reward, xp.where(finite, res.reward, 0.0))
        terminated = xp.logical_and(res.terminated, ~diverged)
        info = {k: _clean_info(xp, diverged, v) for k, v in res.info.items()}
        out = {
            "obs": obs,
            "reward": reward,
            "terminated": terminated,
            "diverged": diverged,
            "info": info,
            "truth": (task.truth(task_state) if keep_on_divergence
                      else xp.where(diverged, task.truth(state.task), task.truth(res.state))),
        }
        return ShellState(task_state, obs, state.t + 1, state.params), out


# Jitted functions shared by env instances of the same task configuration (compiling a task's step takes
# seconds; tests and users often create several identical envs). Keyed by the task's class and its
# ``config`` (the constructor arguments), the randomisation spec and the divergence reward; the step is
# keyed by the state's structure as well. Parameter *values* are arguments, never baked in.
_JIT_CACHE: dict[tuple, tuple[Any, Any]] = {}
_NATIVE_CACHE: dict[tuple, Any] = {}  # backend="native": the compiled step per task configuration and packing


def _cache_key(task: Any, core: "_Core") -> tuple | None:
    config = getattr(task, "config", None)
    if config is None:
        return None
    try:
        key = (type(task).__module__, type(task).__qualname__, repr(sorted(config.items())),
               repr(sorted(core.randomize.items())), core.divergence_reward, core.noise_stream)
        hash(key)
    except TypeError:
        return None
    return key


def check_action(action: Any, size: int, batch: int | None = None) -> np.ndarray:
    """Validate a normalised action: numeric, the right shape, finite; clipped to [-1, 1]."""
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"action must be a numeric array, got {action!r}") from None
    shape = (size,) if batch is None else (batch, size)
    if a.shape != shape:
        raise ValueError(f"action must have shape {shape}, got {a.shape}: {action!r}")
    if not np.isfinite(a).all():
        if batch is None:
            raise ValueError(f"action contains non-finite values: {a.tolist()}")
        bad = np.flatnonzero(~np.all(np.isfinite(a), axis=1))
        shown = ", ".join(f"{i}: {a[i].tolist()}" for i in bad[:8]) + (" ..." if len(bad) > 8 else "")
        raise ValueError(f"actions of sub-envs {bad.tolist()} contain non-finite values ({shown})")
    return np.minimum(np.maximum(a, -1.0), 1.0)  # = np.clip for finite a, without its Python-level wrappers


# info entries that are flags (0/1 in the task's float info); the shells return them as numpy booleans
BOOL_INFO_KEYS = ("crashed", "out_of_bounds", "flipped", "success", "in_tolerance", "diverged", "broached",
                  "too_deep", "target_changed")
RESET_OPTIONS = ("params",)


def bool_info_keys(task: Any) -> tuple[str, ...]:
    """The task's boolean info keys: ``task.bool_info_keys`` if it has one, else the known flag names it reports."""
    keys = getattr(task, "bool_info_keys", None)
    if keys is None:
        keys = [k for k in task.info_keys if k in BOOL_INFO_KEYS]
    return tuple(keys)


def check_reset_options(task: Any, options: Mapping[str, Any] | None) -> None:
    """Raise a ValueError naming reset options the shells do not know (and the allowed ones)."""
    if not options:
        return
    allowed = RESET_OPTIONS + tuple(getattr(task, "reset_options", ()))
    unknown = sorted(str(k) for k in options if k not in allowed)
    if unknown:
        raise ValueError(f"unknown reset option(s) {unknown}; allowed: {list(allowed)}")


def check_human_render() -> None:
    """Raise a clear error when ``render_mode="human"`` cannot open a window (no display and a
    non-interactive matplotlib backend)."""
    import os
    import sys

    import matplotlib

    backend = str(matplotlib.get_backend()).lower()
    try:
        from matplotlib.backends import BackendFilter, backend_registry

        non_interactive = set(backend_registry.list_builtin(BackendFilter.NON_INTERACTIVE))
    except ImportError:  # matplotlib < 3.9
        non_interactive = {"agg", "cairo", "pdf", "pgf", "ps", "svg", "template"}
    no_display = sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    if backend in non_interactive:
        raise RuntimeError(
            f"render_mode='human' needs a window, but matplotlib's backend is {backend!r} (non-interactive)"
            + (" and no DISPLAY/WAYLAND_DISPLAY is set" if no_display else "")
            + ". Use render_mode='rgb_array' (frames as uint8 arrays, e.g. with gymnasium.wrappers.RecordVideo) "
              "or run with a display and an interactive backend (MPLBACKEND=TkAgg or QtAgg)."
        )


def coerce_params(task: Any, params: Any) -> Any:
    """The task's full parameter set from ``params``: None (defaults), a full task params object, or just a
    vehicle params object (e.g. from :func:`sixdof.identify.load`), which replaces the default vehicle.

    Fields derived from the vehicle that the task marks with ``None`` defaults (e.g. the quad's motor model
    built from the vehicle's motor time constant) are rebuilt for the new vehicle.
    """
    default = task.default_params()
    if params is None:
        return default
    if isinstance(params, type(default)):
        return params
    vehicle = getattr(default, "vehicle", None)
    if vehicle is not None and isinstance(params, type(vehicle)):
        derived = {f.name: None for f in dataclasses.fields(default)
                   if f.default is None and f.name in getattr(task, "vehicle_derived", ())}
        return dataclasses.replace(default, vehicle=params, **derived)
    expected = type(default).__name__ + (f" or {type(vehicle).__name__}" if vehicle is not None else "")
    raise ValueError(f"params must be a {expected}, got {type(params).__name__}")


def _resolve_backend(backend: str, native: bool = False) -> str:
    """``native``: the single env also accepts ``"native"`` (the JAX step compiled to C, :mod:`.native`)."""
    names = ("jax", "numpy", "native") if native else ("jax", "numpy")
    if backend == "auto":
        return "jax" if HAS_JAX else "numpy"
    if backend not in names:
        raise ValueError(f"backend must be 'auto', {', '.join(repr(n) for n in names[:-1])} or {names[-1]!r}, got {backend!r}")
    if backend in ("jax", "native") and not HAS_JAX:
        raise ImportError(f"backend={backend!r} needs JAX: pip install 'sixdof[jax]'")
    if backend == "native":
        from sixdof.envs.native import c_compiler

        if c_compiler() is None:
            raise RuntimeError("backend='native' needs a C compiler: none of $CC, cc, gcc found on PATH "
                               "(install gcc, set $CC, or use backend='jax')")
    return backend


def _obs_space(task: Any, batch: int | None = None) -> spaces.Box:
    low = np.asarray(getattr(task, "obs_low", -np.inf), dtype=np.float32) * np.ones(task.obs_size, np.float32)
    high = np.asarray(getattr(task, "obs_high", np.inf), dtype=np.float32) * np.ones(task.obs_size, np.float32)
    if batch is not None:
        low, high = np.broadcast_to(low, (batch, task.obs_size)), np.broadcast_to(high, (batch, task.obs_size))
    return spaces.Box(low, high, dtype=np.float32)


class StepColumns(NamedTuple):
    """Where each output sits on the last axis of the single-env step's packed output (``SixDofEnv._make_step_fn``
    writes them in this order): obs, reward, terminated, diverged, info values (``task.info_keys`` order), truth."""

    n_obs: int
    reward: int
    terminated: int
    diverged: int
    info: int
    n_info: int
    truth: int


def step_columns(task: Any) -> StepColumns:
    n_obs, n_info = task.obs_size, len(task.info_keys)
    return StepColumns(n_obs, n_obs, n_obs + 1, n_obs + 2, n_obs + 3, n_info, n_obs + 3 + n_info)


def split_step_output(task: Any, packed: np.ndarray) -> tuple[np.ndarray, ...]:
    """The columns of the single-env step's packed output (last axis, :func:`step_columns`): obs, reward,
    terminated (bool), diverged (bool), info values, truth."""
    c = step_columns(task)
    return (packed[..., :c.n_obs], packed[..., c.reward], packed[..., c.terminated] > 0.5, packed[..., c.diverged] > 0.5,
            packed[..., c.info : c.info + c.n_info], packed[..., c.truth :])


def _to_obs(obs: Any, space: spaces.Box) -> np.ndarray:
    # = np.clip (the step never returns NaN: a diverged step keeps its last valid observation)
    return np.minimum(np.maximum(np.asarray(obs, dtype=np.float32), space.low), space.high)


# --------------------------------------------------------------------------------------------------
# Single environment
# --------------------------------------------------------------------------------------------------


def env_initializers(build_task: Callable[..., Any]) -> tuple[Callable[..., None], Callable[..., None]]:
    """The ``__init__`` of an id's single env class and of its vector env class: the shell's arguments by name
    (defaults as in :class:`SixDofEnv` / :class:`SixDofVectorEnv`), every other keyword to ``build_task``."""

    def init(self, params=None, randomize=None, backend="auto", render_mode=None, divergence_reward=-10.0,
             noise_stream="counter", **kwargs):
        SixDofEnv.__init__(self, build_task(**kwargs), params=params, randomize=randomize, backend=backend,
                           render_mode=render_mode, divergence_reward=divergence_reward, noise_stream=noise_stream)

    def vinit(self, num_envs=1, params=None, randomize=None, max_episode_steps=None, autoreset_mode=None,
              render_mode=None, divergence_reward=-10.0, backend="jax", num_shards=None, noise_stream="counter",
              native_lanes=None, **kwargs):
        from sixdof.envs.vector_shell import SixDofVectorEnv

        SixDofVectorEnv.__init__(self, build_task(**kwargs), num_envs, params=params, randomize=randomize,
                                 max_episode_steps=max_episode_steps, autoreset_mode=autoreset_mode,
                                 render_mode=render_mode, divergence_reward=divergence_reward, backend=backend,
                                 num_shards=num_shards, noise_stream=noise_stream, native_lanes=native_lanes)

    return init, vinit


class SixDofEnv(gym.Env):
    """Gymnasium env running a functional task (subclasses set the task and document it)."""

    metadata: dict[str, Any] = {"render_modes": ["human", "rgb_array"], "render_fps": 25}

    def __init__(
        self,
        task: Any,
        params: Any = None,
        randomize: Mapping[str, float] | None = None,
        backend: str = "auto",
        render_mode: str | None = None,
        divergence_reward: float = -10.0,
        noise_stream: str = "counter",
    ):
        self.task = task
        self.params = coerce_params(task, params)
        self.backend = _resolve_backend(backend, native=True)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}")
        if render_mode == "human":
            check_human_render()
        self.render_mode = render_mode
        self.action_space = spaces.Box(-1.0, 1.0, (task.action_size,), dtype=np.float32)
        self.observation_space: spaces.Box = _obs_space(task)
        self._bool_keys = frozenset(bool_info_keys(task))
        self._core = _Core(task, _validate_spec(self.params, randomize), divergence_reward, noise_stream)
        self._state: Any = None  # ShellState (numpy backend, or materialised lazily from the JAX flat vector)
        self._key: Any = None
        self._trajectory: list[np.ndarray] = []
        self._renderer: Any = None
        self._flat: Any = None  # JAX backend: the shell state packed into one array per dtype (fast dispatch)
        self._packer: Any = None
        self._cache_key = _cache_key(task, self._core)
        if self.backend in ("jax", "native"):
            enable_compile_cache()
            cached = _JIT_CACHE.get(self._cache_key) if self._cache_key is not None else None
            self._reset_fn = cached[0] if cached else jax.jit(self._reset_flat)
            self._step_fn: Any = None  # built on the first reset, when the state's structure is known
        self._native_reset: Any = None  # backend="native": the reset compiled to C (after the first reset)

    # The JAX path carries the whole shell state packed into one array per dtype (TreePacker: exact for the
    # int step counter, which ravel_pytree would have put into float32), so each step is a single jitted call
    # with a few array arguments (per-leaf dispatch of a ~100-leaf pytree would dominate the step).
    def _reset_flat(self, key: Any, params: Any):
        key, state = self._core.reset_key(key, params)
        return key, TreePacker(state, batch_ndim=0).pack(state), state

    def _make_step_fn(self, state: ShellState):
        packer = self._packer = TreePacker(state, batch_ndim=0)
        key = None
        if self._cache_key is not None:
            key = self._cache_key + ("packed", packer)
            cached = _JIT_CACHE.get(key)
            if cached is not None:
                self._step_fn = cached[1]
        if self._step_fn is None:
            self._step_fn = self._jit_step(packer, key)
        if self.backend == "native":
            self._step_fn = self._native_compiled(key, self._step_fn, self._key, self._flat,
                                                  np.zeros(self.task.action_size, np.float32))

    def _jit_step(self, packer: Any, key: tuple | None) -> Any:
        """The jitted step on the packed state (cached under ``key``)."""
        info_keys = tuple(self.task.info_keys)

        def step_flat(key, flat, action):
            key, new_state, out = self._core.step_key(key, packer.unpack(flat), action)
            new_flat = packer.pack(new_state)
            dtype = jnp.result_type(out["truth"])  # the state's float dtype
            packed = jnp.concatenate([
                jnp.asarray(out["obs"], dtype).ravel(),
                jnp.stack([jnp.asarray(out["reward"], dtype), jnp.asarray(out["terminated"], dtype),
                           jnp.asarray(out["diverged"], dtype)]),
                jnp.stack([jnp.asarray(out["info"][k], dtype) for k in info_keys]) if info_keys else jnp.zeros(0, dtype),
                jnp.asarray(out["truth"], dtype).ravel(),
            ])
            return key, new_flat, packed

        step_fn = jax.jit(step_flat)
        if key is not None:
            _JIT_CACHE[self._cache_key] = (self._reset_fn, None)  # type: ignore[index]  # key is set only with it
            _JIT_CACHE[key] = (self._reset_fn, step_fn)
        return step_fn

    def _native_setup(self, params: Any) -> None:
        """backend="native", first reset: the step and reset compiled to C from the traced shapes alone (no XLA
        compile); a reset that does not translate stays on JAX."""
        _, flat_shapes, state_shapes = jax.eval_shape(self._reset_flat, self._key, params)
        zeros = lambda s: np.zeros(s.shape, s.dtype)  # noqa: E731
        self._key = np.asarray(self._key)
        self._flat = jax.tree_util.tree_map(zeros, flat_shapes)
        self._make_step_fn(jax.tree_util.tree_map(zeros, state_shapes))
        self._native_reset = self._native_reset_fn(params)

    def _native_reset_fn(self, params: Any) -> Any:
        """The reset as compiled C returning (key, packed state, obs, truth); None when it does not translate
        (the JAX reset then stays in use)."""
        from sixdof.envs.jaxpr_c import UnsupportedPrimitive

        task = self.task

        def reset_out(k: Any, p: Any) -> Any:
            k, flat, state = self._reset_flat(k, p)
            return k, flat, state.obs, task.truth(state.task)

        key = None if self._cache_key is None else self._cache_key + ("native reset",)
        try:
            return self._native_compiled(key, reset_out, self._key, params)
        except UnsupportedPrimitive as e:
            gym.logger.warn(f"sixdof: backend='native' resets with JAX ({e})")
            return None

    def _native_compiled(self, key: tuple | None, fn: Any, *example: Any) -> Any:
        """``fn`` traced at ``example`` and compiled to C (:class:`~sixdof.envs.native.NativeFunction`), once
        per cache key; this env gets its own caller (buffers) of it."""
        from sixdof.envs.native import NativeFunction

        compiled = _NATIVE_CACHE.get(key) if key is not None else None
        if compiled is None:
            compiled = NativeFunction(fn, *example)  # UnsupportedPrimitive propagates (nothing cached)
            if key is not None:
                _NATIVE_CACHE[key] = compiled
        return compiled.spawn()

    # -- gymnasium API ---------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        check_reset_options(self.task, options)
        super().reset(seed=seed)
        params = self.params
        if options and "params" in options:
            params = coerce_params(self.task, options["params"])
        if self.backend in ("jax", "native"):
            if seed is not None:
                self._key = jax.random.PRNGKey(seed)
            elif self._key is None:
                self._key = jax.random.PRNGKey(int(self.np_random.integers(2**31 - 1)))
            if self.backend == "native" and self._step_fn is None:
                self._native_setup(params)
            if self._native_reset is not None:
                self._key, self._flat, obs, truth = self._native_reset(self._key, params)
                self._state = None
            else:
                self._key, self._flat, self._state = self._reset_fn(self._key, params)
                if self.backend == "native":  # the native step runs on numpy arrays
                    self._key, self._flat = np.asarray(self._key), jax.tree_util.tree_map(np.asarray, self._flat)
                if self._step_fn is None:
                    self._make_step_fn(self._state)
        else:
            rn, ru, _, _ = self._core.sizes(params)
            self._state = self._core.reset_samples(
                params, self.np_random.standard_normal(rn), self.np_random.uniform(size=ru)
            )
        if self._state is not None:
            obs, truth = self._state.obs, self.task.truth(self._state.task)
        self._trajectory = []
        if self.render_mode is not None:
            self._record()
        return _to_obs(obs, self.observation_space), {"state": np.asarray(truth, dtype=np.float64), "diverged": np.False_}

    def step(self, action: Any):
        if self._state is None and self._flat is None:
            raise RuntimeError("call reset() before step()")
        a = check_action(action, self.task.action_size)
        if self.backend in ("jax", "native"):
            self._key, self._flat, packed = self._step_fn(self._key, self._flat, a)
            self._state = None  # materialised lazily (see the ``state`` property)
            obs, reward, terminated, diverged_flag, values, truth = split_step_output(
                self.task, np.asarray(packed, dtype=np.float64))
            out: dict[str, Any] = {"obs": obs, "reward": reward, "terminated": terminated, "diverged": diverged_flag,
                   "info": dict(zip(self.task.info_keys, values)), "truth": truth}
        else:
            _, _, sn, su = self._core.sizes(self.params)
            self._state, out = self._core.step_samples(
                self._state, a, self.np_random.standard_normal(sn), self.np_random.uniform(size=su)
            )
        diverged = bool(out["diverged"])
        flags = self._bool_keys
        info: dict[str, Any] = {k: (np.bool_(float(v) > 0.5) if k in flags else float(v)) for k, v in out["info"].items()}
        info["state"] = np.asarray(out["truth"], dtype=np.float64)
        info["diverged"] = np.bool_(diverged)
        if self.render_mode is not None:
            self._record()
            if self.render_mode == "human":
                self.render()
        obs = _to_obs(out["obs"], self.observation_space)
        return obs, float(out["reward"]), bool(out["terminated"]), diverged, info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        from sixdof.envs.render import Renderer

        if self._renderer is None:
            self._renderer = Renderer(self.task.render_spec, human=self.render_mode == "human")
        st = self.state
        data = {k: np.asarray(v) for k, v in self.task.render_data(st.task, st.params).items()}
        return self._renderer.draw(data, np.asarray(self._trajectory))

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # -- helpers ---------------------------------------------------------------------------------
    def _record(self) -> None:
        st = self.state
        assert st is not None, "render before reset"
        data = self.task.render_data(st.task, st.params)
        self._trajectory.append(np.asarray(data["position"], dtype=np.float64))

    @property
    def state(self) -> ShellState | None:
        """The current shell state (task state, last observation, step count, episode parameters)."""
        if self._state is None and self._flat is not None:
            self._state = self._packer.unpack(self._flat)
        return self._state


_VECTOR_NAMES = ("SixDofVectorEnv", "VectorCarry", "Rollout", "make_rollout")


def __getattr__(name: str) -> Any:
    """The vector shell's public names, from :mod:`sixdof.envs.vector_shell` (imported on first use: it imports
    this module)."""
    if name in _VECTOR_NAMES:
        from sixdof.envs import vector_shell

        return getattr(vector_shell, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
