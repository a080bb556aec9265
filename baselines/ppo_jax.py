"""JAX-native PPO (``--algo ppo-jax``): rollouts, advantages and updates in one jitted call per iteration.

Usage::

    python -m sixdof.baselines.train --algo ppo-jax --env QuadHover-v0 --seed 0 [--timesteps 20000000]
        [--hyperparams num_envs:1024 learning_rate:3e-4] [--max-wall-time 300]

The trainer runs on the native JAX vector env (:class:`~sixdof.envs.vector_shell.SixDofVectorEnv`, ``SAME_STEP``
autoreset) through :func:`~sixdof.envs.vector_shell.make_rollout`: one iteration is a ``lax.scan`` over
``num_steps`` steps of ``num_envs`` envs with a Gaussian MLP policy, generalised advantage estimation
(Schulman et al. 2016) with bootstrapping on truncation (time limit) and none on termination or
divergence, then ``update_epochs`` x ``num_minibatches`` clipped-surrogate PPO updates (Schulman et al.
2017) with optax Adam, all inside one ``jax.jit`` (no host transfer but a few scalars per iteration).
Observations are normalised with running mean/variance statistics (updated after each iteration, as
SB3's VecNormalize). The env reward gets an optional tracking term ``error_cost / (1 + (e / error_scale)^2)`` on
the error ``e`` that the benchmark scores (:data:`~sixdof.baselines.scenarios.ENV_METRICS`): quadratic near
the target like the RMSE, with gradient left far from it (the slope peaks at e = error_scale / sqrt 3), and
positive, so ending an episode early never pays. ``waypoint_bonus`` adds a reward per increase of
``info["waypoint_index"]`` (waypoint tasks: without it a QuadWaypoint policy learns to hover next to the first
waypoint, where the tracking error stays small, rather than reach it). The sum is scaled by ``reward_scale``.

Why our own PPO: the env is already a pure JAX function, so a ~300-line trainer on optax keeps rollouts and
updates in one compiled program; the maintained JAX RL libraries either bring their own env API (brax,
gymnax-based PureJaxRL scripts are not a library) or pull in a larger stack than optax.

Every ``eval_every`` iterations the deterministic policy runs ``n_eval_envs`` seeded episodes (seed
``eval_seed + k``, on device) and the tracking RMSE of :data:`~sixdof.baselines.scenarios.ENV_METRICS`
and the success rate (:func:`sixdof.baselines.evaluate.episode_metrics`, the benchmark's definition) are
recorded next to the PID's on the same episodes. The run directory gets ``curve.csv`` (iteration, env
steps, wall seconds, mean reward, eval RMSE, PID RMSE, eval success, PID success), ``curve.png``,
``policy.zip`` (final) and ``best_policy.zip``: the lowest eval RMSE among the evals whose success rate is
at least the PID's minus ``success_margin`` (0.1 = 10 points; an eval below that bar is kept only while no
eval has met it, and ``summary.json`` says ``best_meets_success: false`` then; ``success_margin: 1`` ranks
by RMSE alone). Both zips with ``sixdof_meta.json`` (algo ``ppo-jax``, the observation
statistics, the net) and ``actor.npz``; :func:`sixdof.baselines.train.load_policy` loads them into a
numpy :class:`~sixdof.baselines.mlp_policy.MLPPolicy` (no JAX needed to act).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Any, Mapping, NamedTuple, cast

import numpy as np

__all__ = ["PPOJaxConfig", "MLPPolicy", "train_ppo_jax", "save_mlp_policy", "load_mlp_policy", "config_keys",
           "make_config", "gae_advantages", "waypoint_progress", "success_rate", "eval_rank",
           "plot_curves"]

from sixdof.baselines.mlp_policy import MLPPolicy, ObsStats, load_mlp_policy, save_mlp_policy
from sixdof.baselines.mlp_policy import _mlp, _normalize  # noqa: F401  (shared with the trainer)


@dataclasses.dataclass(frozen=True)
class PPOJaxConfig:
    """Hyperparameters of :func:`train_ppo_jax` (YAML ``baselines/hyperparams/ppo-jax.yaml`` keys)."""

    n_timesteps: int = 20_000_000  # env steps in total (rounded up to whole iterations: num_envs x num_steps)
    num_envs: int = 1024
    num_steps: int = 32  # rollout length per iteration
    update_epochs: int = 4
    num_minibatches: int = 16
    learning_rate: float = 3e-4
    lr_schedule: str = "linear"  # "linear" (to 0 at the end) or "constant"
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_eps: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    hidden: tuple[int, ...] = (64, 64)
    log_std_init: float = -1.0
    action_bias: Any = 0.0  # initial mean action: a number or one per action (e.g. the hover command)
    reward_scale: float = 1.0
    error_cost: float = 0.0  # extra reward c / (1 + (e / error_scale)^2) on the tracking error e: in (0, c]
    error_scale: float = 1.0  # in the error's unit (ENV_METRICS), e.g. m
    waypoint_bonus: float = 0.0  # extra reward per increase of info["waypoint_index"] (waypoint tasks; 0: off)
    obs_clip: float = 10.0
    train_episode_steps: int = 0  # > 0: training episodes truncated after this many steps (more starts per
    #                               sample, bootstrapped at the cut, so the objective is unchanged); 0: the env's
    eval_every: int = 10  # iterations between evaluations (0: only at the end)
    n_eval_envs: int = 16
    eval_seed: int = 100_000
    success_margin: float = 0.1  # best_policy: lowest eval RMSE among evals whose success rate is >= the PID's
    #                              minus this (a fraction; 1: RMSE only); see train_ppo_jax
    env_kwargs: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    def validate(self) -> None:
        for name in ("n_timesteps", "num_envs", "num_steps", "update_epochs", "num_minibatches", "n_eval_envs"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if (int(self.num_envs) * int(self.num_steps)) % int(self.num_minibatches):
            raise ValueError(f"num_envs x num_steps ({self.num_envs} x {self.num_steps}) must be divisible by "
                             f"num_minibatches ({self.num_minibatches})")
        if self.lr_schedule not in ("linear", "constant"):
            raise ValueError(f"lr_schedule must be 'linear' or 'constant', got {self.lr_schedule!r}")
        if not math.isfinite(float(self.success_margin)):
            raise ValueError(f"success_margin must be finite, got {self.success_margin}")
        for name in ("learning_rate", "reward_scale", "obs_clip", "error_scale"):
            if not float(getattr(self, name)) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not (0 < float(self.gamma) <= 1 and 0 <= float(self.gae_lambda) <= 1):
            raise ValueError(f"gamma must be in (0, 1] and gae_lambda in [0, 1], got {self.gamma}, {self.gae_lambda}")


def config_keys() -> tuple[str, ...]:
    """The accepted hyperparameter keys."""
    return tuple(f.name for f in dataclasses.fields(PPOJaxConfig))


def make_config(hp: Mapping[str, Any]) -> PPOJaxConfig:
    """A validated :class:`PPOJaxConfig` from a YAML entry plus overrides (unknown keys raise ValueError)."""
    unknown = sorted(set(hp) - set(config_keys()))
    if unknown:
        raise ValueError(f"unknown ppo-jax hyperparameter(s) {unknown}; accepted: {', '.join(config_keys())}")
    kw = dict(hp)
    if "hidden" in kw:
        kw["hidden"] = tuple(int(h) for h in kw["hidden"])
    if isinstance(kw.get("action_bias"), (list, tuple)):
        kw["action_bias"] = tuple(float(b) for b in kw["action_bias"])
    for name, f in PPOJaxConfig.__dataclass_fields__.items():
        if name in kw and f.type in ("int", "float"):
            kw[name] = int(float(kw[name])) if f.type == "int" else float(kw[name])
    cfg = PPOJaxConfig(**kw)
    cfg.validate()
    return cfg


# --------------------------------------------------------------------------------------------------
# Network initialisation (the layers are plain pytrees; the forward pass is in mlp_policy)
# --------------------------------------------------------------------------------------------------


def _mlp_init(key: Any, sizes: list[int], last_scale: float) -> list[dict[str, Any]]:
    import jax
    import jax.numpy as jnp

    layers = []
    keys = jax.random.split(key, len(sizes) - 1)
    for i, (m, n) in enumerate(zip(sizes[:-1], sizes[1:])):
        scale = last_scale if i == len(sizes) - 2 else math.sqrt(2.0)
        w = jax.nn.initializers.orthogonal(scale)(keys[i], (m, n), jnp.float32)
        layers.append({"w": w, "b": jnp.zeros(n, jnp.float32)})
    return layers


# --------------------------------------------------------------------------------------------------
# Trainer
# --------------------------------------------------------------------------------------------------


class TrainState(NamedTuple):
    params: Any  # {"actor": layers, "critic": layers, "log_std": (A,)}
    opt_state: Any
    stats: ObsStats


def _update_stats(stats: ObsStats, batch: Any, jnp: Any) -> ObsStats:
    """Parallel (Chan et al.) update of running mean/variance with a (B, D) batch."""
    b_mean, b_var, n = jnp.mean(batch, axis=0), jnp.var(batch, axis=0), batch.shape[0]
    total = stats.count + n
    delta = b_mean - stats.mean
    mean = stats.mean + delta * n / total
    m2 = stats.var * stats.count + b_var * n + delta**2 * stats.count * n / total
    return ObsStats(mean, m2 / total, total)


def waypoint_progress(waypoint_index: Any, done: Any) -> Any:
    """(K, N) waypoints reached at each step of a rollout: the increase of ``info["waypoint_index"]`` over the
    previous step of the same episode (counted from 0 after an episode end; none at the rollout's first step)."""
    import jax.numpy as jnp

    prev = jnp.concatenate([waypoint_index[:1], jnp.where(done[:-1], 0.0, waypoint_index[:-1])], axis=0)
    return jnp.maximum(waypoint_index - prev, 0.0)


def gae_advantages(rewards: Any, values: Any, next_values: Any, done: Any, gamma: float, lam: float) -> Any:
    """Generalised advantage estimates (Schulman et al. 2016, eq. 16) over a (K, N) rollout.

    ``next_values[t]`` is the value of the state after step ``t`` (0 where the episode really ended; the
    value of the final observation where it was truncated); ``done[t]`` cuts the recursion between episodes:
    A_t = delta_t + gamma lam (1 - done_t) A_{t+1}, delta_t = r_t + gamma V'_t - V_t.
    """
    import jax
    import jax.numpy as jnp

    delta = rewards + gamma * next_values - values

    def step(a_next, x):
        d, dn = x
        a = d + gamma * lam * (1.0 - dn) * a_next
        return a, a

    _, adv = jax.lax.scan(step, jnp.zeros_like(values[0]), (delta, jnp.asarray(done, values.dtype)), reverse=True)
    return adv


def _build(cfg: PPOJaxConfig, venv: Any, eval_venv: Any, error_key: str, n_iterations: int) -> tuple[Any, Any, Any]:
    """(init_fn(key) -> TrainState, iteration_fn(ts, carry, key) -> (ts, carry, metrics),
    eval_fn(ts, carry) -> {"rmse": scalar, and the (K, N) rollout arrays :func:`_eval_episode_data` needs})."""
    import jax
    import jax.numpy as jnp
    import optax

    from sixdof.envs.vector_shell import make_rollout

    obs_size = int(venv.single_observation_space.shape[0])
    act_size = int(venv.single_action_space.shape[0])
    clip = float(cfg.obs_clip)
    n_updates = n_iterations * cfg.update_epochs * cfg.num_minibatches
    lr: Any = (optax.linear_schedule(cfg.learning_rate, 0.0, n_updates) if cfg.lr_schedule == "linear"
               else cfg.learning_rate)
    opt = optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(lr, eps=1e-5))

    def init(key):
        ka, kc = jax.random.split(key)
        actor = _mlp_init(ka, [obs_size, *cfg.hidden, act_size], 0.01)
        actor[-1]["b"] = jnp.broadcast_to(jnp.asarray(cfg.action_bias, jnp.float32), (act_size,)) * 1.0
        params = {"actor": actor, "critic": _mlp_init(kc, [obs_size, *cfg.hidden, 1], 1.0),
                  "log_std": jnp.full(act_size, cfg.log_std_init, jnp.float32)}
        stats = ObsStats(jnp.zeros(obs_size), jnp.ones(obs_size), jnp.asarray(1e-4))
        return TrainState(params, opt.init(params), stats)

    def value(params, obs_n):
        return _mlp(params["critic"], obs_n, jnp)[..., 0]

    def log_prob(params, obs_n, u):
        mean = _mlp(params["actor"], obs_n, jnp)
        log_std = params["log_std"]
        z = (u - mean) / jnp.exp(log_std)
        return jnp.sum(-0.5 * z * z - log_std - 0.5 * math.log(2 * math.pi), axis=-1)

    def sample_policy(pp, obs, key):
        params, stats = pp
        obs_n = _normalize(obs, stats, clip, jnp)
        mean = _mlp(params["actor"], obs_n, jnp)
        u = mean + jnp.exp(params["log_std"]) * jax.random.normal(key, mean.shape)
        return u, (u, log_prob(params, obs_n, u), value(params, obs_n))

    def greedy_policy(pp, obs, key):
        params, stats = pp
        return _mlp(params["actor"], _normalize(obs, stats, clip, jnp), jnp)

    rollout = make_rollout(venv, sample_policy, cfg.num_steps)
    eval_steps = int(eval_venv.max_episode_steps or 500)
    eval_rollout = make_rollout(eval_venv, greedy_policy, eval_steps)

    def loss_fn(params, mb):
        obs_n, u, logp_old, adv, ret = mb
        ratio = jnp.exp(log_prob(params, obs_n, u) - logp_old)
        adv = (adv - jnp.mean(adv)) / (jnp.std(adv) + 1e-8)
        pg = -jnp.mean(jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - cfg.clip_eps, 1 + cfg.clip_eps) * adv))
        v_loss = 0.5 * jnp.mean((value(params, obs_n) - ret) ** 2)
        entropy = jnp.sum(params["log_std"] + 0.5 * math.log(2 * math.pi * math.e))
        return pg + cfg.vf_coef * v_loss - cfg.ent_coef * entropy, (pg, v_loss)

    grad_fn = jax.grad(loss_fn, has_aux=True)

    def iteration(ts: TrainState, carry, key):
        k_roll, k_perm = jax.random.split(key)
        carry, ro = rollout(carry, (ts.params, ts.stats), k_roll)
        u, logp, v = ro.aux
        norm = lambda o: _normalize(o, ts.stats, clip, jnp)
        done = ro.terminated | ro.truncated
        stop = ro.terminated | ro.info["diverged"]  # no bootstrap: a real end (or a diverged state)
        v_final = value(ts.params, norm(jnp.nan_to_num(ro.info["final_obs"])))
        v_seq = jnp.concatenate([v[1:], value(ts.params, norm(ro.next_obs))[None]], axis=0)
        v_next = jnp.where(stop, 0.0, jnp.where(done, v_final, v_seq))
        e2 = (jnp.nan_to_num(ro.info[error_key], nan=1e3) / cfg.error_scale) ** 2
        r = jnp.nan_to_num(ro.rewards) + cfg.error_cost / (1.0 + e2)
        if cfg.waypoint_bonus:  # static: compiled only when set
            r = r + cfg.waypoint_bonus * waypoint_progress(ro.info["waypoint_index"], done)
        r = r * cfg.reward_scale
        adv = gae_advantages(r, v, v_next, done, cfg.gamma, cfg.gae_lambda)
        ret = adv + v
        batch = (norm(ro.obs), u, logp, adv, ret)
        batch = jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[2:]), batch)
        n = batch[0].shape[0]

        def epoch(state, k):
            perm = jax.random.permutation(k, n).reshape(cfg.num_minibatches, -1)

            def minibatch(st, idx):
                params, opt_state = st
                grads, (pg, vl) = grad_fn(params, jax.tree_util.tree_map(lambda x: x[idx], batch))
                updates, opt_state = opt.update(grads, opt_state, params)
                return (optax.apply_updates(params, updates), opt_state), (pg, vl)

            return jax.lax.scan(minibatch, state, perm)

        (params, opt_state), (pg, vl) = jax.lax.scan(epoch, (ts.params, ts.opt_state),
                                                     jax.random.split(k_perm, cfg.update_epochs))
        stats = _update_stats(ts.stats, ro.obs.reshape(-1, obs_size), jnp)
        metrics = {"reward": jnp.mean(ro.rewards), "episodes": jnp.sum(done), "policy_loss": jnp.mean(pg),
                   "value_loss": jnp.mean(vl), "error": jnp.mean(ro.info[error_key])}
        return TrainState(params, opt_state, stats), carry, metrics

    def evaluate(ts: TrainState, carry):
        """RMSE of the tracking error over each env's first episode (the last error held after it ends)."""
        _, ro = eval_rollout(carry, (ts.params, ts.stats), jax.random.PRNGKey(0))
        err = jnp.abs(ro.info[error_key])
        done = ro.terminated | ro.truncated
        ended_before = jnp.cumsum(done, axis=0) - done > 0  # (K, N): an earlier step ended the episode

        def hold(last, x):
            e, gone = x
            cur = jnp.where(gone, last, e)
            return cur, cur

        _, held = jax.lax.scan(hold, err[0], (err, ended_before))
        out = {"rmse": jnp.mean(jnp.sqrt(jnp.mean(held**2, axis=0))), "error": err, "action": ro.actions,
               "reward": ro.rewards, "terminated": ro.terminated, "truncated": ro.truncated,
               "diverged": ro.info["diverged"]}
        out.update({k: ro.info[k] for k in ("success", "power", "energy") if k in ro.info})
        return out

    return jax.jit(init), jax.jit(iteration), jax.jit(evaluate)


def _eval_episode_data(out: Mapping[str, Any], dt: float, seed: int) -> Any:
    """The greedy eval rollout (``eval_fn``'s arrays, on the host) as an
    :class:`~sixdof.baselines.evaluate.EpisodeData`, with the episode bookkeeping of
    :func:`~sixdof.baselines.evaluate.run_episodes` (each env's first episode; ``failed``: a termination that
    is not a success, or a divergence), so :func:`~sixdof.baselines.evaluate.episode_metrics` scores it as
    the benchmark does. Positions and targets are not recorded (zeros): the settling time and overshoot of
    those metrics are meaningless here; success, RMSE and effort are not."""
    from sixdof.baselines.evaluate import EpisodeData

    err = np.asarray(out["error"], np.float64)
    K, n = err.shape
    term, trunc = np.asarray(out["terminated"], bool), np.asarray(out["truncated"], bool)
    div = np.asarray(out["diverged"], bool)
    succ_flag = np.asarray(out["success"], np.float64) if "success" in out else None
    ended = term | trunc
    first = np.where(ended.any(axis=0), np.argmax(ended, axis=0), K)  # (n,) step of the first end (or K)
    done_at = np.minimum(first + 1, K)
    valid = np.arange(K)[:, None] <= first[None, :]
    cols = np.arange(n)
    at = np.minimum(first, K - 1)
    succ_end = succ_flag[at, cols] > 0.5 if succ_flag is not None else np.zeros(n, bool)
    failed = (first < K) & ((term[at, cols] & ~succ_end) | div[at, cols])
    zeros3 = np.zeros((K, n, 3))
    get = lambda k: np.asarray(out[k], np.float64) if k in out else None  # noqa: E731
    return EpisodeData(dt=float(dt), seeds=[int(seed) + k for k in range(n)],
                       action=np.asarray(out["action"], np.float64).reshape(K, n, -1),
                       reward=np.asarray(out["reward"], np.float64), error=err, signed=err[:, :, None],
                       position=zeros3, target=zeros3, power=get("power"), energy=get("energy"),
                       success_flag=succ_flag, valid=valid, done_at=done_at, failed=failed)


def success_rate(data: Any, env_id: str, steps: int) -> float:
    """Fraction of the episodes of ``data`` that succeed by :func:`sixdof.baselines.evaluate.episode_metrics`
    (the benchmark's definition: no failure and within tolerance over the last ``success_window``, or the
    task's own ``success`` flag)."""
    from sixdof.baselines.evaluate import episode_metrics

    n = int(np.asarray(data.done_at).shape[0])
    return float(np.mean([episode_metrics(data, i, env_id, steps)["success"] for i in range(n)]))


def eval_rank(rmse: float, success: float, pid_success: float, success_margin: float) -> tuple[bool, float]:
    """The key by which ``best_policy.zip`` is chosen (the largest wins): (success >= PID success - margin,
    -RMSE). An eval that meets the success bar beats every one that does not, then the lower RMSE wins; a
    non-finite RMSE ranks last. ``success`` NaN (a curve without success columns) counts as meeting it."""
    ok = not (success < pid_success - success_margin - 1e-9)
    return (ok, -rmse if math.isfinite(rmse) else -math.inf)


def _pid_eval(env_id: str, n: int, seed: int, steps: int, env_kwargs: Mapping[str, Any]) -> tuple[float, float]:
    """The tuned PID's mean RMSE and success rate on the evaluation episodes (same seeds and protocol as the
    in-training eval)."""
    import gymnasium as gym

    from sixdof.baselines.agent import make_pid
    from sixdof.baselines.evaluate import episode_metrics, run_episodes

    venv = gym.make_vec(env_id, num_envs=n, max_episode_steps=steps, **dict(env_kwargs))
    data = run_episodes(venv, make_pid(venv), env_id, seed, steps)
    venv.close()
    rmse = float(np.mean([episode_metrics(data, i, env_id, steps)["rmse"] for i in range(n)]))
    return rmse, success_rate(data, env_id, steps)


def plot_curves(curves: Mapping[str, list[dict[str, float]]], path: str | Path, title: str) -> None:
    """Greedy eval RMSE over env steps and over wall seconds, one line per run (label -> ``curve.csv`` rows),
    with the PID as a dashed line; log y axis."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    pid = math.nan
    for label, rows in curves.items():
        ev = [r for r in rows if np.isfinite(r["eval_rmse"])]
        pid = ev[0]["pid_rmse"] if ev else pid
        for ax, key in zip(axes, ("env_steps", "wall_s")):
            ax.plot([r[key] for r in ev], [r["eval_rmse"] for r in ev], "-", lw=1.3, label=label)
    for ax, xl in zip(axes, ("env steps", "wall time [s] (this machine)")):
        ax.axhline(pid, color="k", ls="--", lw=1, label="tuned PID")
        ax.set_xlabel(xl)
        ax.set_ylabel("tracking RMSE (greedy policy, seeded episodes)")
        ax.set_yscale("log")
        ax.grid(alpha=0.3, which="both")
    axes[0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def train_ppo_jax(env_id: str, hyperparams: Mapping[str, Any], run_dir: str | Path, seed: int = 0,
                  timesteps: int | None = None, max_wall_time: float | None = None, verbose: int = 1,
                  command: str | None = None) -> dict[str, Any]:
    """Train PPO on the native JAX vector env of ``env_id``; write the run directory (see the module docstring).

    ``hyperparams``: :class:`PPOJaxConfig` keys (YAML entry plus overrides); ``timesteps`` overrides
    ``n_timesteps`` and is rounded up to whole iterations (printed). ``max_wall_time`` [s] stops early.
    Returns a summary dict (timesteps, wall time, best eval RMSE and success rate, the PID's, whether the best
    meets the success bar of :func:`eval_rank`, the first eval that matched the PID's RMSE while meeting that
    bar (``beat_pid_at``), paths).
    """
    import gymnasium as gym
    import jax

    from sixdof.baselines.scenarios import ENV_METRICS

    import sixdof  # noqa: F401  (registers the ids)

    hp = dict(hyperparams)
    if timesteps is not None:
        hp["n_timesteps"] = int(timesteps)
    cfg = make_config(hp)
    run = Path(run_dir)
    run.mkdir(parents=True, exist_ok=True)
    error_key = str(ENV_METRICS.get(env_id, {}).get("error_key", "position_error"))
    per_iter = cfg.num_envs * cfg.num_steps
    n_iter = max(1, -(-int(cfg.n_timesteps) // per_iter))
    if verbose and n_iter * per_iter != int(cfg.n_timesteps):
        print(f"ppo-jax: {cfg.n_timesteps} timesteps rounded up to {n_iter} iterations x {per_iter} "
              f"(num_envs {cfg.num_envs} x num_steps {cfg.num_steps}) = {n_iter * per_iter}")
    kw = dict(cfg.env_kwargs)
    if cfg.train_episode_steps > 0:
        kw["max_episode_steps"] = int(cfg.train_episode_steps)
    venv = gym.make_vec(env_id, num_envs=cfg.num_envs, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP, **kw)
    kw.pop("max_episode_steps", None)
    from sixdof.baselines.evaluate import observation_kwargs, write_csv

    # evaluate on the nominal env (the benchmark's), keeping only what changes the policy's observation
    eval_kw = observation_kwargs(kw)
    eval_venv = gym.make_vec(env_id, num_envs=cfg.n_eval_envs, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP,
                             **eval_kw)
    steps = int(cast(Any, eval_venv.unwrapped).max_episode_steps or 500)  # the native sixdof vector env
    t_start = time.perf_counter()
    pid, pid_success = _pid_eval(env_id, cfg.n_eval_envs, cfg.eval_seed, steps, {})
    venv.reset(seed=seed)
    eval_venv.reset(seed=cfg.eval_seed)
    carry, eval_carry = cast(Any, venv.unwrapped).carry, cast(Any, eval_venv.unwrapped).carry
    init, iteration, evaluate = _build(cfg, venv.unwrapped, eval_venv.unwrapped, error_key, n_iter)
    key = jax.random.PRNGKey(seed)
    key, k0 = jax.random.split(key)
    ts = init(k0)
    meta = {"env_id": env_id, "seed": seed, "config": {k: (list(v) if isinstance(v, tuple) else v)
                                                        for k, v in dataclasses.asdict(cfg).items()},
            "env_kwargs": json.loads(json.dumps(dict(cfg.env_kwargs), default=str)), "command": command or ""}
    dt = float(cast(Any, eval_venv.unwrapped).params.dt)

    def run_eval(state: TrainState) -> tuple[float, float]:
        out = jax.device_get(evaluate(state, eval_carry))
        return float(out["rmse"]), success_rate(_eval_episode_data(out, dt, cfg.eval_seed), env_id, steps)

    rows: list[dict[str, float]] = []
    best: tuple[bool, float, float] = (False, -math.inf, math.nan)  # (eval_rank..., success) of best_policy.zip
    beat_at: dict[str, float] | None = None
    t_train = time.perf_counter()
    rmse0, succ0 = run_eval(ts)  # the untrained policy: the curve's start
    rows.append({"iteration": 0, "env_steps": 0, "wall_s": time.perf_counter() - t_train, "reward": math.nan,
                 "eval_rmse": rmse0, "pid_rmse": pid, "eval_success": succ0, "pid_success": pid_success})
    for it in range(1, n_iter + 1):
        key, k = jax.random.split(key)
        ts, carry, m = iteration(ts, carry, k)
        last = it == n_iter or (max_wall_time is not None and time.perf_counter() - t_train > max_wall_time)
        row = {"iteration": it, "env_steps": it * per_iter, "wall_s": time.perf_counter() - t_train,
               "reward": float(m["reward"]), "eval_rmse": math.nan, "pid_rmse": pid, "eval_success": math.nan,
               "pid_success": pid_success}
        if (cfg.eval_every and it % cfg.eval_every == 0) or last:
            rmse, succ = run_eval(ts)
            row.update(eval_rmse=rmse, eval_success=succ, wall_s=time.perf_counter() - t_train)
            rank = eval_rank(rmse, succ, pid_success, cfg.success_margin)
            ok = rank[0]
            if math.isfinite(rmse) and rank > best[:2]:
                best = (*rank, succ)
                host_best = jax.device_get(ts)
                save_mlp_policy(run / "best_policy.zip", host_best.params["actor"], host_best.stats, cfg.obs_clip,
                                dict(meta, timesteps=it * per_iter, eval_rmse=rmse, eval_success=succ,
                                     pid_success=pid_success))
            if beat_at is None and rmse <= pid and ok:
                beat_at = {"env_steps": it * per_iter, "wall_s": row["wall_s"]}
            if verbose:
                print(f"it {it:5d}  steps {it * per_iter:>10d}  {row['wall_s']:7.1f} s  reward/step {row['reward']:.3f}  "
                      f"eval RMSE {rmse:.4f} success {100 * succ:.0f} %  (PID {pid:.4f}, {100 * pid_success:.0f} %)"
                      + ("" if ok else "  [below the PID's success - margin: not a best_policy]"), flush=True)
        rows.append(row)
        if last:
            break
    wall = time.perf_counter() - t_train
    host = jax.device_get(ts)
    save_mlp_policy(run / "policy.zip", host.params["actor"], host.stats, cfg.obs_clip,
                    dict(meta, timesteps=rows[-1]["env_steps"], eval_rmse=rows[-1]["eval_rmse"],
                         eval_success=rows[-1]["eval_success"], pid_success=pid_success))
    write_csv(run / "curve.csv", rows)
    plot_curves({"PPO-JAX (greedy)": rows}, run / "curve.png", f"ppo-jax on {env_id} (seed {seed}, {cfg.num_envs} envs)")
    summary = {"algo": "ppo-jax", "env_id": env_id, "seed": seed, "timesteps": int(rows[-1]["env_steps"]),
               "wall_time_s": wall, "setup_s": t_train - t_start, "best_eval_rmse": -best[1], "pid_rmse": pid,
               "best_eval_success": best[2], "pid_success": pid_success, "success_margin": float(cfg.success_margin),
               "best_meets_success": bool(best[0]), "beat_pid_at": beat_at, "policy": str(run / "policy.zip"), "best_policy": str(run / "best_policy.zip")}
    (run / "summary.json").write_text(json.dumps(summary, indent=1))
    venv.close()
    eval_venv.close()
    return summary
