"""The Gymnasium vector shell of a functional :class:`~sixdof.envs.core.Task`: :class:`SixDofVectorEnv`.

It vmaps the single env's pure functions (:mod:`sixdof.envs.shell`) over the sub-envs and jits the batch step;
``backend="native"`` runs the single env's compiled C step over the batch instead
(:mod:`sixdof.envs.native_vector`). Sub-env ``i`` reset with ``seed`` is the single env reset with ``seed + i``.

Speed: the autoreset resets only the sub-envs that ended (a fixed-size gather -> vmapped reset -> scatter,
:meth:`SixDofVectorEnv.reset_capacity` of them per step; a full batch reset only when more ended at once).
:meth:`SixDofVectorEnv.rollout` / :func:`make_rollout` run K steps with a JAX policy in one jitted ``lax.scan``
on the device (equal to K calls of ``step``). Between Python-level steps the env carries its parameters, and up
to :attr:`SixDofVectorEnv.PACK_STATE_MAX_ENVS` sub-envs also its state, packed into one array per dtype
(:class:`~sixdof.envs.packing.TreePacker`), because a jitted call pays per array argument; observations are
clipped to the observation space inside the jitted step.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Callable, Mapping, NamedTuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sixdof.dynamics.backend import HAS_JAX, DeferredModule
from sixdof.envs.compile_cache import enable_compile_cache, vector_compiler_options
from sixdof.envs.noise import step_draws_batch
from sixdof.envs.packing import TreePacker
from sixdof.envs.sharding import batch_mesh, batch_sharding, resolve_shards, shard_batched
from sixdof.envs.shell import (
    _JIT_CACHE,
    _NO_LIMIT,
    ShellState,
    SixDofEnv,
    _cache_key,
    _Core,
    _obs_space,
    _seed_keys,
    _to_obs,
    _validate_spec,
    bool_info_keys,
    check_action,
    check_reset_options,
    coerce_params,
)

if TYPE_CHECKING:
    import jax
    import jax.numpy as jnp
else:
    jax, jnp = DeferredModule("jax", __name__, "jax"), DeferredModule("jax.numpy", __name__, "jnp")

__all__ = ["SixDofVectorEnv", "VectorCarry", "Rollout", "make_rollout"]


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
    are JAX-only). In float32 the step runs as SIMD lane code, 8 sub-envs per call (``native_lanes``, the mode
    in the attribute of that name after construction): "vector" (the default) with glibc's vector math
    (libmvec), sub-env i equal to ``gym.make(id, backend="native")`` reset with seed + i to float rounding;
    "exact", the C library lane by lane, bit for bit; "off", one sub-env per call, bit for bit. A mode that
    cannot be built here (no C++ compiler, no AVX2, float64) falls back to the next, with a warning when it
    was asked for.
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
        native_lanes: str | None = None,
    ):
        if not HAS_JAX:
            raise ImportError("native vector envs need JAX: pip install 'sixdof[jax]'")
        if backend not in ("jax", "native"):
            raise ValueError(f"the native vector env runs on backend 'jax' or 'native', got {backend!r}; use "
                             "gymnasium.make_vec(..., vectorization_mode='sync') for numpy")
        if int(num_envs) < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        if native_lanes is not None and backend != "native":
            raise ValueError(f"native_lanes={native_lanes!r} applies to backend='native' only "
                             f"(got backend={backend!r})")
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
        self.native_lanes: str | None = None  # backend="native": the lane mode the step runs in
        self._renderer: Any = None
        if backend == "native":
            self._init_native(randomize, divergence_reward, noise_stream, num_shards, native_lanes)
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

    def _init_native(self, randomize: Any, divergence_reward: float, noise_stream: str, num_shards: Any,
                     lanes: str | None) -> None:
        """backend="native": a single native env's compiled step and reset run over the batch in C
        (:class:`~sixdof.envs.native_vector.NativeVectorEngine`), the step as SIMD lane code unless ``lanes`` is
        "off" (None: "vector" where it builds; ``native_lanes`` attribute: the mode it runs in); no sharding."""
        from sixdof.envs.native_vector import NativeVectorEngine, check_lane_mode

        if lanes is not None:
            check_lane_mode(lanes)  # before the single env compiles

        if num_shards not in (None, 1):
            raise ValueError(f"backend='native' does not shard (it threads over the CPU cores), got num_shards={num_shards}")
        self.num_shards = 1
        single = SixDofEnv(self.task, params=self.params, randomize=randomize, backend="native",
                           divergence_reward=divergence_reward, noise_stream=noise_stream)
        single.reset(seed=0)  # compiles (or loads) the step and reset
        self._native = NativeVectorEngine(single, self.num_envs, self.autoreset_mode, self._bool_keys,
                                          self.single_observation_space, lanes)
        self.native_lanes = self._native.batch.lanes
        self._native.set_params(self.params)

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
                self._native.set_params(self.params)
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

    def _require_jax(self) -> None:
        if self._native is not None:
            raise RuntimeError("carry, rollout and make_rollout are JAX-only; this vector env has backend='native'")

    @property
    def carry(self) -> VectorCarry:
        """The env's device state as one pytree (input of the functions from :func:`make_rollout`)."""
        self._require_jax()
        if self._packed_state is None:
            raise RuntimeError("call reset() before using the carry")
        return VectorCarry(self._keys, self._state, self._needs_reset, self._params_dev)

    @carry.setter
    def carry(self, value: VectorCarry) -> None:
        self._require_jax()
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
        self._require_jax()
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
