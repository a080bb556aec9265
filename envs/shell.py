"""Gymnasium shells around a functional :class:`~sixdof.envs.core.Task`: one env and a native vector env.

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

Speed: the vector env's autoreset resets only the sub-envs that ended (a fixed-size gather -> vmapped reset
-> scatter, :meth:`SixDofVectorEnv.reset_capacity` of them per step; a full batch reset only when more ended
at once). :meth:`SixDofVectorEnv.rollout` / :func:`make_rollout` run K steps with a JAX policy in one jitted
``lax.scan`` on the device (equal to K calls of ``step``). Between Python-level steps the vector env carries its
parameters, and up to :attr:`SixDofVectorEnv.PACK_STATE_MAX_ENVS` sub-envs also its state, packed into one
array per dtype (:class:`~sixdof.envs.packing.TreePacker`), because a jitted call pays per array argument;
observations are clipped to the observation space inside the jitted step.

Compile cache: the first JAX shell of a process turns on JAX's persistent compilation cache
(:func:`enable_compile_cache`), so a task's jitted reset/step compiles once per machine, not once per process:
directory ``$SIXDOF_JAX_CACHE`` (default ``~/.cache/sixdof/jax``; ``SIXDOF_JAX_CACHE=off`` disables), compiles
over 0.5 s are stored. A ``jax_compilation_cache_dir`` the user set (config or ``$JAX_COMPILATION_CACHE_DIR``)
is left alone.

Info: flags (``crashed``, ``out_of_bounds``, ``flipped``, ``success``, ``in_tolerance``, ``diverged`` ...; the
task's ``bool_info_keys`` or :data:`BOOL_INFO_KEYS`) are numpy booleans, the other metrics floats. Reset
options: ``{"params": ...}`` only; any other key raises a ValueError naming it.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, Mapping, NamedTuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sixdof.dynamics.backend import HAS_JAX, namespace
from sixdof.dynamics.effects import get_path, set_path
from sixdof.envs.noise import check_noise_stream, reset_draws, step_draws, step_draws_batch
from sixdof.envs.sharding import batch_mesh, batch_sharding, resolve_shards, shard_batched

if HAS_JAX:
    import jax
    import jax.numpy as jnp

    from sixdof.envs.packing import TreePacker

__all__ = ["ShellState", "SixDofEnv", "SixDofVectorEnv", "env_initializers", "randomize_params", "check_action", "get_param", "set_param",
           "enable_compile_cache", "compile_cache_dir", "make_rollout", "Rollout", "VectorCarry", "BOOL_INFO_KEYS"]


# --------------------------------------------------------------------------------------------------
# JAX persistent compilation cache (on by default for users)
# --------------------------------------------------------------------------------------------------

_COMPILE_CACHE_DONE = False
_NO_LIMIT = 2**31 - 1  # "no episode limit" as the vector step's int32 limit operand
COMPILE_CACHE_MIN_SECONDS = 0.5  # compiles shorter than this are not written to disk


def compile_cache_dir() -> str | None:
    """The directory sixdof would use for JAX's persistent compilation cache (None when disabled).

    ``$SIXDOF_JAX_CACHE`` (``off``/``0``/``false``/``none``/empty disables), else ``~/.cache/sixdof/jax``
    (``$XDG_CACHE_HOME/sixdof/jax`` when that is set)."""
    import os

    value = os.environ.get("SIXDOF_JAX_CACHE")
    if value is not None:
        if value.strip().lower() in ("", "off", "0", "false", "no", "none"):
            return None
        return os.path.abspath(os.path.expanduser(value))
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "sixdof", "jax")


def enable_compile_cache() -> str | None:
    """Turn on JAX's persistent compilation cache for sixdof's jitted shells (once per process).

    Leaves JAX alone when the user already set ``jax_compilation_cache_dir`` (or ``$JAX_COMPILATION_CACHE_DIR``)
    or when :func:`compile_cache_dir` is disabled. Returns the cache directory in effect (None: none)."""
    global _COMPILE_CACHE_DONE
    if not HAS_JAX:
        return None
    current = getattr(jax.config, "jax_compilation_cache_dir")  # noqa: B009 (not in jax.config stubs)
    if _COMPILE_CACHE_DONE or current:
        _COMPILE_CACHE_DONE = True
        return current or None
    _COMPILE_CACHE_DONE = True
    path = compile_cache_dir()
    if path is None:
        return None
    import os

    try:
        os.makedirs(path, exist_ok=True)
    except OSError as e:  # read-only home etc.: run without the cache
        gym.logger.warn(f"sixdof: JAX compilation cache disabled, cannot create {path}: {e}")
        return None
    jax.config.update("jax_compilation_cache_dir", path)
    if getattr(jax.config, "jax_persistent_cache_min_compile_time_secs") == 1.0:  # noqa: B009  # JAX's default: not set by the user
        jax.config.update("jax_persistent_cache_min_compile_time_secs", COMPILE_CACHE_MIN_SECONDS)
    return path


_BATCH_KEYS: Any = None


# XLA:CPU hands reductions and fused dots to YNNPACK library kernels by default. In the vector step those are
# reductions over a sub-env's 4-6 components and the quad's 4x4 allocation products A w^2, where XLA's own loops
# were faster: QuadHover-v0 at N = 4096 ran 1.13x the steps/s with only the individual dots left to YNNPACK
# (1.06x with none), ROVStationKeep-v0 0.99x (in-process A/B, 15 interleaved rounds; ``python -m
# sixdof.benchmarks.envs --xla-options``). A jaxlib without the option (older than this one) compiles with its
# defaults.
_VECTOR_CPU_OPTIONS = {"xla_cpu_experimental_ynn_fusion_type": "LIBRARY_FUSION_TYPE_INDIVIDUAL_DOT"}
_VECTOR_OPTIONS: dict[str, str] | None = None


def vector_compiler_options() -> dict[str, str]:
    """The XLA compiler options of the vector env's jitted step and rollouts: :data:`_VECTOR_CPU_OPTIONS` on a
    CPU backend whose XLA accepts them (checked once per process on a tiny compile), else none."""
    global _VECTOR_OPTIONS
    if _VECTOR_OPTIONS is None:
        _VECTOR_OPTIONS = {}
        if jax.default_backend() == "cpu":
            try:
                jax.jit(lambda x: jnp.sum(x, axis=-1), compiler_options=_VECTOR_CPU_OPTIONS).lower(
                    jnp.zeros((8, 4))).compile()
                _VECTOR_OPTIONS = dict(_VECTOR_CPU_OPTIONS)
            except Exception:  # an XLA that does not know the option: its defaults
                pass
    return _VECTOR_OPTIONS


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
    if HAS_JAX and isinstance(cond, jax.Array):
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


def split_step_output(task: Any, packed: np.ndarray) -> tuple[np.ndarray, ...]:
    """The columns of the single-env step's packed output (last axis; see ``SixDofEnv._make_step_fn``):
    obs, reward, terminated (bool), diverged (bool), info values (in ``task.info_keys`` order), truth."""
    n_obs, n_info = task.obs_size, len(task.info_keys)
    return (packed[..., :n_obs], packed[..., n_obs], packed[..., n_obs + 1] > 0.5, packed[..., n_obs + 2] > 0.5,
            packed[..., n_obs + 3 : n_obs + 3 + n_info], packed[..., n_obs + 3 + n_info :])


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
              **kwargs):
        SixDofVectorEnv.__init__(self, build_task(**kwargs), num_envs, params=params, randomize=randomize,
                                 max_episode_steps=max_episode_steps, autoreset_mode=autoreset_mode,
                                 render_mode=render_mode, divergence_reward=divergence_reward, backend=backend,
                                 num_shards=num_shards, noise_stream=noise_stream)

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


class VectorCarry(NamedTuple):
    """Everything a native vector env carries between steps (a pytree, on the device)."""

    keys: Any  # (N, 2) per-sub-env JAX keys
    state: Any  # batched ShellState (its params None when the env has no randomisation: ``params`` apply)
    needs_reset: Any  # (N,) bool: NEXT_STEP autoreset pending
    params: Any  # the env's nominal parameters (per-episode randomised ones are in state.params)


class Rollout(NamedTuple):
    """``num_steps`` steps of a native vector env stacked on a leading time axis (JAX arrays on the device)."""

    obs: Any  # (K, N, obs_size) float32: the observation each action was chosen from
    actions: Any  # (K, N, action_size): the actions as applied (clipped to [-1, 1])
    rewards: Any  # (K, N)
    terminated: Any  # (K, N) bool
    truncated: Any  # (K, N) bool
    info: Any  # dict of (K, N) arrays: the task's info keys (flags as bool), "diverged", "state" (K, N, truth);
    #            SAME_STEP autoreset adds "final_obs" (K, N, obs_size)
    next_obs: Any  # (N, obs_size) float32: the observation after the last step (obs[0] of the next rollout)
    aux: Any = None  # (K, N, ...) pytree: what the policy returned besides the actions (see make_rollout)


def make_rollout(venv: "SixDofVectorEnv", policy_apply: Callable[[Any, Any, Any], Any], num_steps: int) -> Callable:
    """A jitted ``lax.scan`` over ``num_steps`` steps of ``venv`` with autoreset inside, for on-device trainers.

    ``policy_apply(policy_params, obs, key) -> actions`` must be a pure JAX function of the (N, obs_size)
    float32 observations (exactly what :meth:`SixDofVectorEnv.step` returns) giving (N, action_size)
    normalised actions (clipped to [-1, 1]; a non-finite action makes that sub-env diverge, it never raises
    on the device). It may instead return ``(actions, aux)``: ``aux`` (any pytree of (N, ...) arrays, e.g. the
    unclipped sample, its log-probability and a value estimate) is stacked into ``Rollout.aux``.
    Returns ``fn(carry, policy_params, key) -> (carry, Rollout)`` with ``carry`` a
    :class:`VectorCarry` (``venv.carry`` after a reset) and ``key`` a JAX key split into one key per step
    (``fn(carry, policy_params, key, constants)`` also takes the parameters' derived constants when the caller
    holds them; by default they are computed from ``carry.params`` once per call).
    The result equals ``num_steps`` calls of ``venv.step`` with the same actions.
    """
    num_steps = int(num_steps)
    if num_steps < 1:
        raise ValueError(f"num_steps must be >= 1, got {num_steps}")
    space: Any = venv.single_observation_space  # a Box
    low, high = np.asarray(space.low), np.asarray(space.high)
    layout = venv._packed_layout()
    bool_keys = venv._bool_keys
    act_dtype = jnp.result_type(float)

    def to_obs(obs):
        return jnp.clip(obs.astype(jnp.float32), low, high)

    limit = venv._limit_operand()

    def run(carry, policy_params, key, constants=None):
        if constants is None:  # once per call, not in every scanned step
            constants = venv._step_constants(VectorCarry(*carry).params)

        def body(c, k):
            keys, state, needs, params = c
            obs = to_obs(state.obs)
            out = policy_apply(policy_params, obs, k)
            out, aux = out if isinstance(out, tuple) else (out, None)
            actions = jnp.clip(jnp.asarray(out, act_dtype), -1.0, 1.0)
            keys, state, needs, packed = venv._device_step(keys, state, needs, actions, params, limit, constants)
            return VectorCarry(keys, state, needs, params), (obs, actions, packed, aux)

        carry, (obs, actions, packed, aux) = jax.lax.scan(body, VectorCarry(*carry), jax.random.split(key, num_steps))
        cols, i = {}, 0
        for name, width in layout:
            cols[name] = packed[..., i : i + width]
            i += width
        info = {}
        for k in venv.task.info_keys:
            c = cols["info:" + k][..., 0]
            info[k] = c > 0.5 if k in bool_keys else c
        info["diverged"] = cols["diverged"][..., 0] > 0.5
        info["state"] = cols["truth"]
        if "final_obs" in cols:
            info["final_obs"] = cols["final_obs"].astype(jnp.float32)  # clipped inside the device step
        batch = Rollout(obs, actions, cols["reward"][..., 0], cols["terminated"][..., 0] > 0.5,
                        cols["truncated"][..., 0] > 0.5, info, to_obs(carry.state.obs), aux)
        return carry, batch

    return jax.jit(run)  # no compiler options: trainers call it inside their own jit


# --------------------------------------------------------------------------------------------------
# Native vector environment (JAX, jitted and vmapped)
# --------------------------------------------------------------------------------------------------


class SixDofVectorEnv(gym.vector.VectorEnv):
    """Batched env: every sub-env steps in one jitted, vmapped call.

    Autoreset follows ``autoreset_mode`` (``metadata["autoreset_mode"]``): ``NEXT_STEP`` (Gymnasium's
    default: the step after an episode end resets that sub-env and returns its first observation) or
    ``SAME_STEP`` (reset within the ending step; the last observation is in ``info["final_obs"]``).
    Episodes are truncated after ``max_episode_steps`` (inside the batched call) and on divergence.
    ``num_shards``: split the batch over that many local devices (:mod:`sixdof.envs.sharding`; default 1: on
    the 2-core CPU two host devices were slower than one). On a CPU, JAX has one device unless
    :func:`sixdof.envs.sharding.use_cpu_devices` was called before its first computation.

    ``backend="native"``: no JAX at run time; the single native env's compiled C step and reset run over the
    batch in one C loop on the CPU cores (:mod:`sixdof.envs.native_vector`; no sharding; ``carry``/``rollout``
    are JAX-only). Sub-env i then equals ``gym.make(id, backend="native")``
    reset with seed + i bit for bit.
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 25, "autoreset_mode": None}

    def __init__(
        self,
        task: Any,
        num_envs: int,
        params: Any = None,
        randomize: Mapping[str, float] | None = None,
        max_episode_steps: int | None = None,
        autoreset_mode: Any = None,
        render_mode: str | None = None,
        divergence_reward: float = -10.0,
        backend: str = "jax",
        num_shards: int | None = None,
        noise_stream: str = "counter",
    ):
        if not HAS_JAX:
            raise ImportError("native vector envs need JAX: pip install 'sixdof[jax]'")
        if backend not in ("jax", "native"):
            raise ValueError(f"the native vector env runs on backend 'jax' or 'native', got {backend!r}; use "
                             "gymnasium.make_vec(..., vectorization_mode='sync') for numpy")
        if int(num_envs) < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        enable_compile_cache()
        mode = gym.vector.AutoresetMode(autoreset_mode or gym.vector.AutoresetMode.NEXT_STEP)
        if mode == gym.vector.AutoresetMode.DISABLED:
            raise ValueError("autoreset_mode DISABLED is not supported; use NEXT_STEP or SAME_STEP")
        self.task = task
        self.num_envs = int(num_envs)
        self.params = coerce_params(task, params)
        self.max_episode_steps = max_episode_steps
        self.autoreset_mode = mode
        self.metadata = dict(self.metadata, autoreset_mode=mode)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"the vector env renders sub-env 0 as 'rgb_array' only (or None), got render_mode={render_mode!r}")
        self.render_mode = render_mode
        self._bool_keys = frozenset(bool_info_keys(task))
        self.single_action_space = spaces.Box(-1.0, 1.0, (task.action_size,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (self.num_envs, task.action_size), dtype=np.float32)
        self.single_observation_space: spaces.Box = _obs_space(task)
        self.observation_space: spaces.Box = _obs_space(task, self.num_envs)
        self._core = _Core(task, _validate_spec(self.params, randomize), divergence_reward, noise_stream)
        self.backend = backend
        self._native: Any = None
        self._renderer: Any = None
        if backend == "native":
            self._init_native(randomize, divergence_reward, noise_stream, num_shards)
            return
        self._keys: Any = None
        self._packed_state: Any = None  # the batched ShellState packed per dtype (see envs/packing.py)
        self._state_cache: Any = None  # its unpacked pytree, built on demand (``state`` / ``carry``)
        self._state_packer: Any = None
        self._params_packer: Any = None
        self._params_packed: Any = None
        self._packed_step_fn: Any = None
        self._needs_reset: Any = None
        self._truth_size = int(jax.eval_shape(
            lambda k: task.truth(self._core.reset_key(k, self.params)[1].task), jax.random.PRNGKey(0)).shape[0])
        self.num_shards = resolve_shards(self.num_envs, num_shards)
        # Without randomisation every sub-env runs on the nominal parameters: the carry then holds no per-env
        # copy of them (state.params is None; ~87 leaves, 158 values per QuadHover sub-env) and the step reads
        # the nominal ones, which it is passed anyway.
        self._shared_params = not self._core.randomize
        vreset = jax.vmap(self._reset_one, in_axes=(0, None))
        self._device_step: Any = self._batched_step  # the step as traced inside jit (make_rollout scans it)
        self._batch_sharding: Any = None
        if self.num_shards > 1:  # every shard steps (and resets) its own sub-envs on its own device
            mesh = batch_mesh(self.num_shards)
            self._batch_sharding = batch_sharding(mesh)
            vreset = shard_batched(vreset, mesh, (True, False), 2)
            batched_in = (True, True, True, True, False, False, False)  # keys, state, flags, actions | params ...
            self._device_step = shard_batched(self._batched_step, mesh, batched_in, 4)
        key = _cache_key(task, self._core)
        if key is not None:  # the episode limit is an operand of the step: envs differing only in it share a compile
            key = ("vector", mode.value, self.num_shards) + key
        cached = _JIT_CACHE.get(key) if key is not None else None
        if cached is None:
            # the jitted functions depend only on what the key holds (task config, randomisation, autoreset
            # mode, shards); shapes (num_envs) are handled by jit's own per-shape cache
            cached = (jax.jit(vreset), None)  # the step is jitted on packed arguments (``_packed_step``)
            if key is not None:
                _JIT_CACHE[key] = cached
        self._reset_fn: Any = cached[0]
        self._cache_key = key

    # The carry between Python-level steps is packed: a jitted call pays ~3-4 us per array argument, and the
    # shell state plus the parameters are ~200 leaves (0.7 ms a step, whatever N). The packed step unpacks
    # them inside the jit (free slices) and packs the new state on the way out.
    # At large N packing the state costs more than it saves: the pack is a copy of the whole batched state
    # (341 values per QuadHover sub-env) every step, against a fixed ~0.5 ms of dispatch. Measured on the
    # 2-core CPU (QuadHover, steps/s, packed / unpacked): N = 1 2.7k / 1.2k, N = 4096 430k / 560k.
    PACK_STATE_MAX_ENVS = 512

    @property
    def _state(self) -> Any:
        if self._state_cache is None and self._packed_state is not None:
            self._state_cache = self._state_packer.unpack(self._packed_state)
        return self._state_cache

    @_state.setter
    def _state(self, state: Any) -> None:
        if state is None:
            self._packed_state = self._state_cache = None
            return
        packer = TreePacker(state, batch_ndim=1, enabled=self.num_envs <= self.PACK_STATE_MAX_ENVS)
        if packer != self._state_packer:
            self._state_packer, self._packed_step_fn = packer, None
        self._packed_state = packer.pack(state)
        self._state_cache = state

    def _set_params_dev(self, params: Any) -> None:
        """The parameters the jitted step is passed, packed together with their derived constants
        (:meth:`_step_constants`, computed here once per parameter set, not in every step)."""
        operand = (params, self._step_constants(params))
        packer = TreePacker(operand, batch_ndim=0)
        if packer != self._params_packer:
            self._params_packer, self._packed_step_fn = packer, None
        self._params_dev, self._constants_dev = operand
        self._params_packed = packer.pack(operand)

    def _packed_step(self) -> Any:
        """The jitted step on packed state and parameters (cached per task configuration and packing)."""
        if self._packed_step_fn is not None:
            return self._packed_step_fn
        sp, pp = self._state_packer, self._params_packer
        key = None if self._cache_key is None else self._cache_key + ("packed", sp, pp)
        fn = _JIT_CACHE.get(key, (None, None))[1] if key is not None else None
        if fn is None:
            device_step = self._device_step

            def packed_step(keys, state, needs_reset, actions, params, limit):
                params, constants = pp.unpack(params)
                keys, st, needs_reset, out = device_step(keys, sp.unpack(state), needs_reset, actions, params, limit,
                                                         constants)
                return keys, sp.pack(st), needs_reset, out

            fn = jax.jit(packed_step, compiler_options=vector_compiler_options() or None)
            if key is not None:
                _JIT_CACHE[key] = (None, fn)
        self._packed_step_fn = fn
        return fn

    def _packed_layout(self) -> list[tuple[str, int]]:
        layout = [("obs", self.task.obs_size), ("reward", 1), ("terminated", 1), ("truncated", 1), ("diverged", 1)]
        layout += [("info:" + k, 1) for k in self.task.info_keys]
        layout += [("truth", self._truth_size)]
        if self.autoreset_mode == gym.vector.AutoresetMode.SAME_STEP:
            layout += [("final_obs", self.task.obs_size)]
        return layout

    def _reset_where(self, mask, keys_src, keys_dst, state_dst, params):
        """``keys_dst``/``state_dst`` with the sub-envs in ``mask`` replaced by a reset drawn from their key in
        ``keys_src`` (exactly what a full vmapped reset gives those sub-envs).

        Only the sub-envs that ended are reset: up to ``reset_capacity`` of them go through a fixed-size
        gather -> vmapped reset -> scatter; a step where more ended falls back to one full reset, and a step
        where none ended costs nothing (``lax.switch`` on the count).
        """
        n = mask.shape[0]
        m = self.reset_capacity(n)
        vreset = jax.vmap(self._reset_one, in_axes=(0, None))

        def none(ops):
            return ops

        def full(ops):
            kd, sd = ops
            kr, sr = vreset(keys_src, params)
            sel = lambda a, b: jnp.where(jnp.reshape(mask, mask.shape + (1,) * (b.ndim - 1)), a, b).astype(b.dtype)
            return jax.tree_util.tree_map(sel, kr, kd), jax.tree_util.tree_map(sel, sr, sd)

        def some(ops):
            kd, sd = ops
            idx = jnp.nonzero(mask, size=m, fill_value=n)[0]  # padded with n: dropped by the scatter
            kr, sr = vreset(keys_src[jnp.minimum(idx, n - 1)], params)
            put = lambda b, a: b.at[idx].set(a.astype(b.dtype), mode="drop")
            return jax.tree_util.tree_map(put, kd, kr), jax.tree_util.tree_map(put, sd, sr)

        count = jnp.sum(mask.astype(jnp.int32))
        if m >= n:
            return jax.lax.cond(count > 0, full, none, (keys_dst, state_dst))
        branch = jnp.where(count == 0, 0, jnp.where(count <= m, 1, 2))
        return jax.lax.switch(branch, (none, some, full), (keys_dst, state_dst))

    def _shared_constants(self, params: Any) -> dict[str, Any]:
        """``{constants_field: task.constants(params)}`` for a task that caches parameter-derived terms in its
        state (see the Task protocol), else ``{}``."""
        field = getattr(self.task, "constants_field", None)
        return {field: self.task.constants(params, jnp)} if field else {}

    def _strip_shared(self, state: ShellState) -> ShellState:
        """The carried form of a sub-env's state without randomisation: no params, no parameter-derived
        constants (the task's ``constants_field``); :meth:`_with_shared` restores them."""
        field = getattr(self.task, "constants_field", None)
        task_state = state.task._replace(**{field: None}) if field else state.task
        return state._replace(task=task_state, params=None)

    def _step_constants(self, params: Any) -> Any:
        """What the step needs besides ``params`` when the carry holds neither them nor their derived constants
        (no randomisation): :meth:`_shared_constants` (e.g. the marine vehicles' M^-1, a 6x6 inverse), so that
        the jitted step is passed them instead of rebuilding them (a LAPACK LU in every vector step); None
        with randomisation (each sub-env carries its own)."""
        return self._shared_constants(params) if self._shared_params else None

    def _with_shared(self, state: ShellState, params: Any, constants: dict[str, Any]) -> ShellState:
        """``state`` as the task sees it: the nominal ``params`` and their ``constants``
        (:meth:`_step_constants`: the values the reset computed)."""
        return state._replace(task=state.task._replace(**constants), params=params)

    def _reset_one(self, key: Any, params: Any) -> tuple[Any, ShellState]:
        """One sub-env's reset (vmapped by the callers); without randomisation the state carries no params."""
        key, state = self._core.reset_key(key, params)
        return key, (self._strip_shared(state) if self._shared_params else state)

    def _step_one(self, params: Any, constants: Any) -> Callable:
        """One sub-env's step ``(state, action, normal, uniform) -> (state, out)`` from its drawn samples
        (vmapped by the caller), on the nominal ``params`` and their ``constants`` when the state carries none."""
        core = self._core
        if not self._shared_params:
            return lambda state, action, normal, uniform: core.step_samples(state, action, normal, uniform,
                                                                             keep_on_divergence=False)

        def step(state, action, normal, uniform):
            new_state, out = core.step_samples(self._with_shared(state, params, constants), action, normal, uniform,
                                               keep_on_divergence=False)
            return self._strip_shared(new_state), out

        return step

    @staticmethod
    def _keep_diverged(diverged: Any, before: Any, after: Any) -> Any:
        """The batched state after a step with the sub-envs that diverged kept at their state before it (what
        the single env's step does per env), as one select over the batch, run only when a sub-env diverged
        (a per-sub-env select in every step cost up to 8 % of the ROV step at N = 4096)."""
        def select(mask: Any, ops: Any) -> Any:
            return jax.tree_util.tree_map(
                lambda x, y: jnp.where(jnp.reshape(mask, mask.shape + (1,) * (y.ndim - 1)), x, y), *ops)

        # both branches are the same select (so the same dtypes and weak types); in the second the mask is a
        # constant False, which XLA folds to ``after``
        return jax.lax.cond(jnp.any(diverged), lambda ops: select(diverged, ops),
                            lambda ops: select(jnp.zeros(diverged.shape, bool), ops), (before, after))

    @staticmethod
    def reset_capacity(num_envs: int) -> int:
        """How many sub-envs one step resets through the cheap gather/scatter path (more fall back to a full
        reset of the batch): 1/16 of the batch, at least 8."""
        return min(int(num_envs), max(8, -(-int(num_envs) // 16)))

    def _limit_operand(self) -> Any:
        """``max_episode_steps`` as the int32 operand of the jitted step (no limit: the largest int32)."""
        limit = self.max_episode_steps
        return jnp.asarray(_NO_LIMIT if limit is None else int(limit), dtype=jnp.int32)

    def _batched_step(self, keys, state, needs_reset, actions, params, limit, constants):
        """One jitted call for the whole batch: step all sub-envs, then reset the ones that need it.

        Resets touch only the sub-envs that ended (see :meth:`_reset_where`), so a batch whose episodes are
        all running pays nothing for them. The outputs are packed into one (N, K) array (one device transfer).
        ``limit`` (int32 scalar, :meth:`_limit_operand`) is the episode limit: an operand, not a constant, so
        vector envs that differ only in ``max_episode_steps`` share one compiled step. ``constants`` are
        :meth:`_step_constants` of ``params``, computed by the caller once per parameter set.
        """
        _, _, sn, su = self._core.sizes(params)
        # drawn for the whole batch at once, component-major ((sn, N), (su, N)): see noise.step_draws_batch
        keys2, normal, uniform = step_draws_batch(self._core.noise_stream, keys, state.t, sn, su)
        st2, out = jax.vmap(self._step_one(params, constants), in_axes=(0, 0, 1, 1))(state, actions, normal, uniform)
        st2 = st2._replace(task=self._keep_diverged(out["diverged"], state.task, st2.task))
        truncated = out["diverged"] | (st2.t >= limit)
        terminated = out["terminated"]
        obs = out["obs"]
        truth = out["truth"]
        reward = out["reward"]
        info = out["info"]
        diverged = out["diverged"]

        if self.autoreset_mode == gym.vector.AutoresetMode.NEXT_STEP:
            # sub-envs flagged last step are reset now (from their pre-step key) instead of stepped
            # (reward 0, not done)
            nr = needs_reset
            col = nr[:, None]
            keys_out, st_out = self._reset_where(nr, keys, keys2, st2, params)
            obs = jnp.where(col, st_out.obs, obs)
            truth = jnp.where(col, jax.vmap(self.task.truth)(st_out.task), truth)
            reward = jnp.where(nr, 0.0, reward)
            terminated = terminated & ~nr
            truncated = truncated & ~nr
            diverged = diverged & ~nr
            info = {k: jnp.where(nr, 0.0, v) for k, v in info.items()}
            final_obs = None
            next_needs = terminated | truncated
        else:  # SAME_STEP: reset right away; the last observation goes to info["final_obs"]
            done = terminated | truncated
            final_obs = obs
            keys_out, st_out = self._reset_where(done, keys2, keys2, st2, params)
            obs = jnp.where(done[:, None], st_out.obs, obs)
            next_needs = jnp.zeros_like(done)
        dtype = obs.dtype
        space = self.single_observation_space  # the observations leave clipped to it (as float32 values)
        low, high = np.asarray(space.low), np.asarray(space.high)
        obs = jnp.clip(obs.astype(jnp.float32), low, high)
        final_obs = None if final_obs is None else jnp.clip(final_obs.astype(jnp.float32), low, high)
        cols = {
            "obs": obs, "reward": reward[:, None], "terminated": terminated[:, None], "truncated": truncated[:, None],
            "diverged": diverged[:, None], "truth": truth, "final_obs": final_obs,
        }
        for k, v in info.items():
            cols["info:" + k] = v[:, None]
        packed = jnp.concatenate([jnp.asarray(cols[name], dtype) for name, _ in self._packed_layout()], axis=1)
        return keys_out, st_out, next_needs, packed

    def _init_native(self, randomize: Any, divergence_reward: float, noise_stream: str, num_shards: Any) -> None:
        """backend="native": a single native env's compiled step and reset run over the batch in C
        (:class:`~sixdof.envs.native_vector.NativeVectorEngine`); no sharding."""
        from sixdof.envs.native_vector import NativeVectorEngine

        if num_shards not in (None, 1):
            raise ValueError(f"backend='native' does not shard (it threads over the CPU cores), got num_shards={num_shards}")
        self.num_shards = 1
        single = SixDofEnv(self.task, params=self.params, randomize=randomize, backend="native",
                           divergence_reward=divergence_reward, noise_stream=noise_stream)
        single.reset(seed=0)  # compiles (or loads) the step and reset
        self._native = NativeVectorEngine(single, self.num_envs, self.autoreset_mode, self._bool_keys,
                                          self.single_observation_space)
        self._native.set_params(jax.tree_util.tree_leaves(self.params))

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
        check_reset_options(self.task, options)
        super().reset(seed=seed if seed is None or isinstance(seed, int) else int(list(seed)[0]))
        if seed is None:
            seeds = [int(s) for s in self.np_random.integers(2**31 - 1, size=self.num_envs)]
        elif isinstance(seed, int):
            seeds = [seed + i for i in range(self.num_envs)]
        else:
            seeds = [int(s) for s in seed]
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed list must have {self.num_envs} entries, got {len(seeds)}")
        if options and "params" in options:
            self.params = coerce_params(self.task, options["params"])
            if self._native is not None:
                self._native.set_params(jax.tree_util.tree_leaves(self.params))
        if self._native is not None:
            return self._native.reset(np.asarray(_seed_keys(seeds)))
        self._set_params_dev(jax.device_put(self.params))  # one transfer, not one per step
        self._limit_dev = self._limit_operand()
        keys = _seed_keys(seeds)
        if self._batch_sharding is not None:
            keys = jax.device_put(keys, self._batch_sharding)
        self._keys, self._state = self._reset_fn(keys, self._params_dev)
        self._needs_reset = jnp.zeros(self.num_envs, dtype=bool)
        if self._batch_sharding is not None:
            self._needs_reset = jax.device_put(self._needs_reset, self._batch_sharding)
        obs = _to_obs(self._state.obs, self.observation_space)
        truth = np.asarray(jax.vmap(self.task.truth)(self._state.task))
        return obs, {"state": truth, "_state": np.ones(self.num_envs, dtype=bool)}

    def step(self, actions: Any):
        if self._native is not None:
            return self._native.step(check_action(actions, self.task.action_size, self.num_envs), self.max_episode_steps)
        if self._packed_state is None:
            raise RuntimeError("call reset() before step()")
        a = check_action(actions, self.task.action_size, self.num_envs)
        # the numpy actions go to the jitted call as they are: jnp.asarray first dispatches its own XLA copy
        # (lax.stage), 83 against 22 us per call at (4096, 4) float32 (/tmp microbenchmark); QuadHover-v0
        # in-process A/B: 1.07x at N = 1, 1.08x at N = 64, 0.99x at N = 1024, 1.03x at N = 4096
        a_dev = a if self._batch_sharding is None else jax.device_put(a, self._batch_sharding)
        self._keys, self._packed_state, self._needs_reset, packed = self._packed_step()(
            self._keys, self._packed_state, self._needs_reset, a_dev, self._params_packed, self._limit_dev
        )
        self._state_cache = None
        packed = np.asarray(packed)
        cols: dict[str, np.ndarray] = {}
        i = 0
        for name, width in self._packed_layout():
            cols[name] = packed[:, i : i + width]
            i += width
        mask = np.ones(self.num_envs, dtype=bool)
        info: dict[str, Any] = {}
        for k in self.task.info_keys:
            col = cols["info:" + k][:, 0]
            info[k] = col > 0.5 if k in self._bool_keys else col.astype(np.float64)
            info["_" + k] = mask
        info["state"] = cols["truth"].astype(np.float64)
        info["_state"] = mask
        info["diverged"] = cols["diverged"][:, 0] > 0.5
        info["_diverged"] = mask
        terminated = cols["terminated"][:, 0] > 0.5
        truncated = cols["truncated"][:, 0] > 0.5
        if "final_obs" in cols:  # clipped to the observation space inside the jitted step
            info["final_obs"] = cols["final_obs"].astype(np.float32)
            info["_final_obs"] = terminated | truncated
        obs = cols["obs"].astype(np.float32)
        return obs, cols["reward"][:, 0].astype(np.float64), terminated, truncated, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from sixdof.envs.render import Renderer

        if self._renderer is None:
            self._renderer = Renderer(self.task.render_spec, human=False)
        st = self._native.row(0) if self._native is not None else jax.tree_util.tree_map(lambda x: x[0], self.state)
        data = {k: np.asarray(v) for k, v in self.task.render_data(st.task, st.params).items()}
        return self._renderer.draw(data, np.asarray(data["position"])[None])

    def close_extras(self, **kwargs: Any) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    @property
    def state(self) -> Any:
        """The batched shell state (leading axis = sub-env), ``params`` and the task's parameter-derived
        constants included (without randomisation the nominal ones, broadcast over the sub-envs: the carry
        itself then holds neither). backend="native": numpy arrays, unpacked row by row."""
        if self._native is not None:
            rows = [self._native.row(i) for i in range(self.num_envs)]
            return jax.tree_util.tree_map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *rows)
        st = self._state
        if st is None or not self._shared_params:
            return st
        n = self.num_envs
        full = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n,) + jnp.shape(x)),
                                      (self._constants_dev, self._params_dev))
        return st._replace(task=st.task._replace(**full[0]), params=full[1])

    @property
    def carry(self) -> VectorCarry:
        """The env's device state as one pytree (input of the functions from :func:`make_rollout`)."""
        if self._native is not None:
            raise RuntimeError("carry, rollout and make_rollout are JAX-only; this vector env has backend='native'")
        if self._packed_state is None:
            raise RuntimeError("call reset() before using the carry")
        return VectorCarry(self._keys, self._state, self._needs_reset, self._params_dev)

    @carry.setter
    def carry(self, value: VectorCarry) -> None:
        if self._native is not None:
            raise RuntimeError("carry, rollout and make_rollout are JAX-only; this vector env has backend='native'")
        keys, state, needs_reset, params = VectorCarry(*value)
        self._keys, self._state, self._needs_reset = keys, state, needs_reset
        self._set_params_dev(params)

    def rollout(self, policy_fn: Callable[[Any, Any, Any], Any], num_steps: int, policy_params: Any = None,
                key: Any = None) -> Rollout:
        """Run ``num_steps`` steps on the device in one jitted ``lax.scan`` (autoreset inside) and advance the env.

        ``policy_fn(policy_params, obs, key) -> actions`` is a pure JAX function (see :func:`make_rollout`);
        ``key`` (a JAX key, default ``PRNGKey(0)``) is split into one key per step. Equals ``num_steps``
        calls of :meth:`step` with the policy's actions; returns a :class:`Rollout` of JAX arrays (K, N, ...).
        The jitted function is cached per (policy_fn, num_steps): pass the same function object each time.
        """
        if self._native is not None:
            raise RuntimeError("carry, rollout and make_rollout are JAX-only; this vector env has backend='native'")
        if self._packed_state is None:
            raise RuntimeError("call reset() before rollout()")
        cache = self.__dict__.setdefault("_rollout_fns", {})
        sp, pp = self._state_packer, self._params_packer
        fn = cache.get((policy_fn, int(num_steps), sp, pp))
        if fn is None:  # the rollout on the packed carry (the pytree carry would cost an unpack/pack per call)
            run = make_rollout(self, policy_fn, num_steps)

            def packed_run(keys, state, needs_reset, params, policy_params, key):
                params, constants = pp.unpack(params)
                carry, batch = run(VectorCarry(keys, sp.unpack(state), needs_reset, params), policy_params, key,
                                   constants)
                return carry.keys, sp.pack(carry.state), carry.needs_reset, batch

            fn = cache[(policy_fn, int(num_steps), sp, pp)] = jax.jit(packed_run,
                                                                    compiler_options=vector_compiler_options() or None)
        if key is None:
            key = jax.random.PRNGKey(0)
        self._keys, self._packed_state, self._needs_reset, batch = fn(
            self._keys, self._packed_state, self._needs_reset, self._params_packed, policy_params, key)
        self._state_cache = None
        return batch
