"""Train PPO / SAC / TD3 (Stable-Baselines3) on a sixdof env from YAML hyperparameters (rl-zoo3 style).

Usage::

    python -m sixdof.baselines.train --algo ppo --env QuadHover-v0 --timesteps 1000000 --seed 0 \\
        [--hyperparams learning_rate:3e-4 n_steps:256 "policy_kwargs:{net_arch: [64, 64]}"] \\
        [--env-kwargs wind_speed=2.0 vehicle=iris] [--log-dir runs] [--resume runs/ppo/QuadHover-v0_s0]

Hyperparameters come from ``baselines/hyperparams/<algo>.yaml``, keyed by env id (``default`` is the
fallback), then the ``--hyperparams key:value`` overrides (values parsed as YAML). Besides the SB3
constructor arguments the keys are (as in rl-zoo3): ``n_timesteps``, ``n_envs``, ``policy``,
``normalize`` (bool or VecNormalize kwargs), ``residual_scale`` (> 0: the policy learns a residual on
the env's PID, ``a = clip(a_pid + residual_scale a_rl, -1, 1)``), ``env_kwargs`` (passed to ``gymnasium.make``/``make_vec``,
e.g. ``randomize``), ``noise_type``/``noise_std`` (off-policy action noise), ``train_episode_steps`` (> 0:
training episodes are truncated after this many steps, ``TimeLimit.truncated`` so PPO bootstraps at the cut;
evaluation keeps the env's full episode), ``action_bias`` (the initial mean action: a number, one per action,
or ``hover``: :func:`hover_action`), ``best_by`` (``reward``, the default, or ``rmse``: ``best_policy.zip``
is the lowest greedy tracking RMSE), and ``vec_env``:
``native`` (the batched JAX env through :class:`~sixdof.wrappers.sb3.SB3VecEnvAdapter`), ``dummy``
or ``subproc`` (SB3's per-env vectorisation). Schedules: ``lin_3e-4`` decays linearly to 0.

A run directory ``<log-dir>/<algo>/<env>_s<seed>`` receives ``config.yaml`` (the effective settings),
TensorBoard logs (``tb/``), checkpoints with VecNormalize statistics and the replay buffer
(``checkpoints/``), evaluation results (``evaluations.npz``), ``best_model.zip``, ``model.zip``,
``summary.json`` (timesteps, wall time; the PID's RMSE, the best greedy RMSE and ``beat_pid_at``, the first
evaluation at or below the PID), ``curve.csv`` (env steps, wall s, greedy tracking RMSE of the policy and of the
tuned PID on the same 16 seeded episodes of the nominal env, as ppo-jax) and two self-contained policies, ``policy.zip`` (final) and
``best_policy.zip`` (best evaluation): SB3 zips with the observation-normalisation statistics and the
run's metadata embedded as ``sixdof_meta.json`` (:func:`load_policy` reads them).

The run directory also gets ``run.json`` and ``README.txt``: the policy to load (``best_policy.zip`` when
evaluations ran, else ``policy.zip``) and the exact ``evaluate`` / ``enjoy`` commands for it, which the CLI
prints at the end. ``--timesteps`` is rounded up to whole rollouts (PPO: n_steps x n_envs; SAC/TD3:
train_freq x n_envs), and the CLI prints the count it will run and why. ``--env-kwargs`` takes
``KEY=VALUE`` pairs (:func:`parse_env_kwargs`, the same syntax as ``evaluate`` and ``enjoy``). A user
error (unknown env id, env kwarg or hyperparameter, a bad value) is one line on stderr and exit status 2.

``--resume PATH`` (a run directory, a checkpoint zip or a model zip) continues a run up to
``--timesteps`` in total, restoring the VecNormalize statistics and, for SAC/TD3, the replay buffer.
``--measure-vec-env`` times raw env stepping for native / dummy / subproc vectorisation instead.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import re
import shlex
import sys
import time
import zipfile
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence, cast

import gymnasium as gym
import numpy as np
import yaml

import sixdof  # noqa: F401  (registers the env ids)

__all__ = [
    "ALGOS",
    "HYPERPARAMS_DIR",
    "TrainResult",
    "LearnedPolicy",
    "load_hyperparams",
    "parse_overrides",
    "make_vec_env",
    "train",
    "save_policy",
    "load_policy",
    "residual_vec_env",
    "hover_action",
    "resolve_action_bias",
    "set_action_bias",
    "measure_vec_env_throughput",
    "planned_timesteps",
    "write_run_readme",
    "parse_env_kwargs",
    "parse_cli_value",
    "check_env_id",
    "check_env_kwargs",
    "env_kwarg_names",
    "CLIError",
    "OneLineParser",
    "run_cli",
    "ENV_KWARGS_HELP",
    "main",
]

HYPERPARAMS_DIR = Path(__file__).resolve().parent / "hyperparams"
ALGOS = ("ppo", "sac", "td3", "ppo-jax")  # ppo-jax: sixdof.baselines.ppo_jax (JAX-native, no SB3)
VEC_ENVS = ("native", "dummy", "subproc")
# keys of the YAML that are not SB3 constructor arguments
_SPECIAL = ("n_timesteps", "n_envs", "policy", "normalize", "env_kwargs", "vec_env", "noise_type", "noise_std",
            "n_eval_envs", "residual_scale", "action_bias", "train_episode_steps", "best_by", "eval_freq", "save_freq")
RMSE_EVAL_EPISODES = 16  # greedy tracking-RMSE evaluation: episodes (as ppo-jax's n_eval_envs) ...
RMSE_EVAL_SEED = 100_000  # ... and their seeds (as ppo-jax's eval_seed), so both compare to the same PID figure
META_NAME = "sixdof_meta.json"


def _algo_class(algo: str):
    from stable_baselines3 import PPO, SAC, TD3

    classes = {"ppo": PPO, "sac": SAC, "td3": TD3}
    if algo not in classes:
        raise ValueError(f"algo must be one of {sorted(classes)}, got {algo!r}")
    return classes[algo]


# --------------------------------------------------------------------------------------------------
# Hyperparameters
# --------------------------------------------------------------------------------------------------


def _parse_value(text: str) -> Any:
    """A command-line value: YAML (numbers, bools, lists, {flow: maps}); '3e-4' counts as a float."""
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f"cannot parse value {text!r}: {exc}") from None
    if isinstance(value, str):
        try:
            return float(value) if re.fullmatch(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?", value) else value
        except ValueError:
            return value
    return value


def parse_overrides(items: Sequence[str] | None) -> dict[str, Any]:
    """``["learning_rate:3e-4", "n_steps:256"]`` -> ``{"learning_rate": 3e-4, "n_steps": 256}``."""
    out: dict[str, Any] = {}
    for item in items or ():
        key, sep, value = item.partition(":")
        if not sep or not key.strip():
            raise ValueError(f"override must look like key:value, got {item!r}")
        out[key.strip()] = _parse_value(value.strip())
    return out


def load_hyperparams(algo: str, env_id: str, overrides: Mapping[str, Any] | None = None,
                     path: str | Path | None = None) -> dict[str, Any]:
    """The hyperparameters of ``algo`` for ``env_id`` (its YAML entry, else ``default``), then ``overrides``."""
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {list(ALGOS)}, got {algo!r}")
    path = Path(path) if path is not None else HYPERPARAMS_DIR / f"{algo}.yaml"
    with open(path) as f:
        table = yaml.safe_load(f) or {}
    if env_id in table:
        hp = dict(table[env_id])
    elif "default" in table:
        hp = dict(table["default"])
    else:
        raise ValueError(f"{path} has no entry for {env_id!r} and no 'default' entry")
    for key, value in (overrides or {}).items():
        if key == "env_kwargs" and isinstance(value, Mapping):
            hp["env_kwargs"] = {**(hp.get("env_kwargs") or {}), **value}
        else:
            hp[key] = value
    if hp.get("vec_env", "native") not in VEC_ENVS:
        raise ValueError(f"vec_env must be one of {VEC_ENVS}, got {hp.get('vec_env')!r}")
    return hp


def _schedule(value: Any) -> Any:
    if isinstance(value, str) and value.startswith("lin_"):
        v0 = float(value[4:])
        return lambda progress_remaining: progress_remaining * v0
    return value


def _policy_kwargs(value: Any) -> dict[str, Any]:
    import torch.nn as nn

    if value is None:
        return {}
    if isinstance(value, str):  # rl-zoo3 style "dict(net_arch=[64, 64])"
        value = eval(value, {"__builtins__": {}}, {"dict": dict, "nn": nn})  # noqa: S307 - local config file
    kw = dict(value)
    acts = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "leaky_relu": nn.LeakyReLU, "gelu": nn.GELU}
    if isinstance(kw.get("activation_fn"), str):
        kw["activation_fn"] = acts[kw["activation_fn"].lower()]
    return kw


# --------------------------------------------------------------------------------------------------
# Command-line helpers shared by train / evaluate / enjoy
# --------------------------------------------------------------------------------------------------

#: the ``--env-kwargs`` syntax, for the --help texts of train / evaluate / enjoy
ENV_KWARGS_HELP = ("env constructor kwargs as KEY=VALUE pairs (KEY:VALUE also accepted), VALUE read as JSON, else a "
                   "Python literal, else YAML flow ({vehicle.mass: 0.2}), else a plain string; or one JSON object. "
                   "params=PATH loads calibrated parameters (sixdof.identify.load). "
                   "E.g. --env-kwargs vehicle=iris wind_speed=2.0 'randomize={vehicle.mass: 0.2}'")
# gymnasium.make / make_vec arguments that are not the env's own
_GYM_KWARGS = ("max_episode_steps", "disable_env_checker", "autoreset", "apply_api_compatibility", "num_envs",
               "vectorization_mode", "vector_kwargs", "wrappers", "autoreset_mode")


class CLIError(Exception):
    """A user error on the command line: the CLIs print ``prog: error: <message>`` (one line) and exit 2."""


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a usage error is one line on stderr (``prog: error: ... (see --help)``), exit status 2."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {_one_line(message)} (see --help)\n")


def _one_line(text: Any) -> str:
    return " ".join(str(text).split())


def run_cli(prog: str, fn: Callable[[], Any]) -> Any:
    """Run ``fn()``; a :class:`CLIError` becomes one line ``prog: error: ...`` on stderr and ``SystemExit(2)``."""
    try:
        return fn()
    except CLIError as exc:
        sys.stderr.write(f"{prog}: error: {_one_line(exc)}\n")
        sys.stderr.flush()
        raise SystemExit(2) from None


def parse_cli_value(text: str) -> Any:
    """A command-line value: JSON, else a Python literal, else YAML flow (``{a.b: 0.2}``), else the plain string."""
    import ast

    text = text.strip()
    if not text:
        raise ValueError("empty value")
    try:
        return json.loads(text)
    except ValueError:
        pass
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
        pass
    if text[0] in "{[":
        try:
            return yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ValueError(f"cannot parse {text!r}: {_one_line(exc)}") from None
    return text


def parse_env_kwargs(items: Sequence[str] | str | None) -> dict[str, Any]:
    """``--env-kwargs`` (train, evaluate and enjoy): ``["vehicle=iris", "wind_speed=2"]`` -> ``{"vehicle": "iris",
    "wind_speed": 2}`` (see :data:`ENV_KWARGS_HELP`); an item that is a JSON object is merged as a whole.
    ``params=PATH`` (a string) is loaded with :func:`sixdof.identify.load`. Raises :class:`CLIError`."""
    if isinstance(items, str):
        items = [items]
    out: dict[str, Any] = {}
    for item in items or ():
        text = item.strip()
        if text.startswith("{"):
            try:
                obj = json.loads(text)
            except ValueError as exc:
                raise CLIError(f"--env-kwargs {item!r}: not a JSON object ({exc})") from None
            if not isinstance(obj, dict):
                raise CLIError(f"--env-kwargs {item!r}: not a JSON object")
            out.update(obj)
            continue
        m = re.fullmatch(r"([A-Za-z_]\w*)\s*[=:](.*)", text, flags=re.S)
        if not m:
            raise CLIError(f"--env-kwargs {item!r}: expected KEY=VALUE (e.g. wind_speed=2.0 or vehicle=iris)")
        key, value = m.group(1), m.group(2)
        try:
            out[key] = parse_cli_value(value)
        except ValueError as exc:
            raise CLIError(f"--env-kwargs {key}: {exc}") from None
    if isinstance(out.get("params"), (str, Path)):
        path = out["params"]
        try:
            from sixdof.identify import load as load_calibrated

            out["params"] = load_calibrated(path)
        except (OSError, ValueError, KeyError) as exc:
            raise CLIError(f"--env-kwargs params={path}: {exc}") from None
    return out


def known_env_ids() -> tuple[str, ...]:
    from sixdof.envs.registration import ENV_IDS

    return ENV_IDS


def check_env_id(env_id: str, sixdof_only: bool = True) -> str:
    """``env_id`` if it is a sixdof id (or, with ``sixdof_only=False``, any registered gymnasium id), else
    :class:`CLIError` naming the known ids."""
    ids = known_env_ids()
    if env_id in ids or (not sixdof_only and env_id in gym.registry):
        return env_id
    import difflib

    close = difflib.get_close_matches(env_id, ids, n=1)
    hint = f" (did you mean {close[0]}?)" if close else ""
    raise CLIError(f"unknown env id {env_id!r}{hint}; known ids: {', '.join(ids)}")


def env_kwarg_names(env_id: str) -> list[str]:
    """The keyword arguments ``gymnasium.make(env_id, ...)`` accepts: the env's own (params, randomize, backend,
    ...), its task's constructor arguments and the task-parameter fields (overrides), sorted."""
    import dataclasses as dc
    import inspect

    env = gym.make(env_id, backend="numpy")
    try:
        u = env.unwrapped
        names: set[str] = set()
        for cls in (type(u), type(getattr(u, "task", None))):
            for name, prm in inspect.signature(cls).parameters.items():
                if name != "self" and prm.kind not in (prm.VAR_KEYWORD, prm.VAR_POSITIONAL):
                    names.add(name)
        params = getattr(u, "params", None)
        if params is not None and dc.is_dataclass(params):
            names |= {f.name for f in dc.fields(params)}
    finally:
        env.close()
    names.discard("mode")  # fixed by the id
    return sorted(names)


def check_env_kwargs(env_id: str, env_kwargs: Mapping[str, Any] | None, label: str = "--env-kwargs",
                     exclude: Sequence[str] = ()) -> dict[str, Any]:
    """Build (numpy backend) and reset ``env_id`` with ``env_kwargs``; an unknown key (or one in ``exclude``: set
    by the command itself) or a value the env rejects raises :class:`CLIError` naming it (and the accepted
    keys). Returns the kwargs."""
    import difflib

    kw = dict(env_kwargs or {})
    if not kw:
        return kw
    names = [n for n in env_kwarg_names(env_id) if n not in exclude]
    unknown = [k for k in kw if k not in names or k in _GYM_KWARGS]
    if unknown:
        k = unknown[0]
        close = difflib.get_close_matches(k, names, n=1)
        hint = f" (did you mean {close[0]}?)" if close else ""
        raise CLIError(f"{label}: unknown key {k!r} for {env_id}{hint}; accepted keys: {', '.join(names)}")

    def build(kwargs: Mapping[str, Any]) -> None:
        kwargs = dict(kwargs)
        kwargs.setdefault("backend", "numpy")
        env = gym.make(env_id, **kwargs)
        try:
            env.reset(seed=0)
        finally:
            env.close()

    errors = (TypeError, ValueError, KeyError, AttributeError, IndexError)
    try:
        build(kw)
    except errors as exc:
        for k, v in kw.items():  # name the culprit
            try:
                build({k: v})
            except errors as one:
                raise CLIError(f"{label}: bad value {k}={v!r} for {env_id}: {_one_line(one)}") from None
        raise CLIError(f"{label}: {env_id} rejects {kw!r}: {_one_line(exc)}") from None
    return kw


def planned_timesteps(algo: str, hp: Mapping[str, Any], total: int, done: int = 0) -> tuple[int, str | None]:
    """The timesteps SB3's ``learn`` will actually run to reach ``total`` from ``done`` (it stops after whole
    PPO rollouts of n_steps x n_envs steps, or whole SAC/TD3 collection rounds of train_freq x n_envs steps),
    and the rounding unit in words (None when the count is exact or cannot be predicted)."""
    n_envs = int(hp.get("n_envs", 1))
    remaining = max(int(total) - int(done), 0)
    if algo == "ppo":
        n_steps = int(hp.get("n_steps", 2048))
        unit, words = n_steps * n_envs, f"whole rollouts of n_steps x n_envs = {n_steps} x {n_envs} = {n_steps * n_envs}"
    else:
        tf = hp.get("train_freq", 1)
        freq, kind = (tf, "step") if isinstance(tf, (int, float)) else (tf[0], str(tf[1]))
        if not kind.startswith("step"):
            return int(total), "whole episodes (train_freq in episodes)"
        unit = int(freq) * n_envs
        words = f"whole collection rounds of train_freq x n_envs = {int(freq)} x {n_envs} = {unit}"
    planned = int(done) + -(-remaining // unit) * unit
    return planned, (words if planned != int(total) else None)


# --------------------------------------------------------------------------------------------------
# Vector envs
# --------------------------------------------------------------------------------------------------


def make_vec_env(env_id: str, n_envs: int, vec_env: str = "native", seed: int | None = 0,
                 env_kwargs: Mapping[str, Any] | None = None) -> Any:
    """An SB3 VecEnv with episode statistics (VecMonitor / Monitor): ``native`` = the batched JAX env
    through :func:`~sixdof.wrappers.sb3.make_sb3_vec_env`, ``dummy`` / ``subproc`` = SB3's
    DummyVecEnv / SubprocVecEnv over single envs. Sub-env i is seeded ``seed + i``."""
    from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    env_kwargs = dict(env_kwargs or {})
    if vec_env == "native":
        from sixdof.wrappers.sb3 import make_sb3_vec_env

        return VecMonitor(make_sb3_vec_env(env_id, int(n_envs), seed=seed, **env_kwargs))
    if vec_env not in ("dummy", "subproc"):
        raise ValueError(f"vec_env must be one of {VEC_ENVS}, got {vec_env!r}")
    cls = DummyVecEnv if vec_env == "dummy" else SubprocVecEnv
    kwargs = {"start_method": "forkserver"} if vec_env == "subproc" else {}
    return sb3_make_vec_env(env_id, n_envs=int(n_envs), seed=seed, env_kwargs=env_kwargs, vec_env_cls=cls,
                            vec_env_kwargs=kwargs)


def _residual_base(env_id: str) -> Any:
    """The PID a residual policy corrects: :func:`sixdof.baselines.agent.make_pid` for the env id's nominal
    parameters (default env kwargs), batched over sub-envs."""
    from sixdof.baselines.agent import make_pid

    return make_pid(env_id)


def residual_vec_env(venv: Any, env_id: str, scale: float) -> Any:
    """Wrap an SB3 VecEnv so the agent's action is a residual on the PID: ``a = clip(a_pid + scale a_rl)``.

    The PID runs batched on the raw observations (wrap *inside* VecNormalize) and is reset for every sub-env
    whose episode ended (SB3 autoreset), so each episode starts bumpless as in :func:`LearnedPolicy.act`.
    """
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class ResidualPIDVecEnv(VecEnvWrapper):
        def __init__(self, inner: Any):
            super().__init__(inner)
            self.pid = _residual_base(env_id)
            self.scale = float(scale)
            self._obs = None

        def reset(self):
            self._obs = self.venv.reset()
            self.pid.reset()
            return self._obs

        def step_async(self, actions):
            a = np.asarray(self.pid.act(self._obs), dtype=np.float64) + self.scale * np.asarray(actions, np.float64)
            self.venv.step_async(np.clip(a, -1.0, 1.0).astype(np.float32))

        def step_wait(self):
            obs, rew, dones, infos = self.venv.step_wait()
            if np.any(dones):
                self.pid.reset(mask=np.asarray(dones, dtype=bool))
            self._obs = obs
            return obs, rew, dones, infos

    return ResidualPIDVecEnv(venv)


def hover_action(env_id: str, env_kwargs: Mapping[str, Any] | None = None) -> np.ndarray:
    """The normalised action that holds a quadcopter env's vehicle in hover at the target height (nominal
    parameters of ``gym.make(env_id, **env_kwargs)``): ``rotor_speeds`` control: ``a_i = 2 (w_h / w_max)^2 - 1``
    with the hover rotor speed ``w_h`` at the target altitude; ``ctbr``: collective ``2 m g / (4 k_T sigma w_max^2)
    - 1``, zero body rates. Raises ValueError for an env without a hover command (not a quadcopter task)."""
    from sixdof.dynamics import quadcopter as qd

    kw = {k: v for k, v in dict(env_kwargs or {}).items() if k not in _GYM_KWARGS}
    kw["backend"] = "numpy"
    env = gym.make(env_id, **kw)
    try:
        u = env.unwrapped
        p = getattr(u, "params", None)
        v = getattr(p, "vehicle", None)
        if p is None or not isinstance(v, qd.QuadParams) or getattr(p, "control", None) not in ("rotor_speeds", "ctbr"):
            raise ValueError(f"action_bias 'hover': {env_id} has no hover command (only the quadcopter envs, "
                             "QuadHover/QuadWaypoint/QuadTrack); give a number or one number per action instead")
        n_act = int(np.prod(cast(Any, env.action_space).shape))
        alt = float(v.ground_altitude) + float(p.target_height)
        w_h = float(qd.hover_rotor_speed(v, alt))
        if p.control == "rotor_speeds":
            return np.full(n_act, 2.0 * (w_h / float(v.w_max)) ** 2 - 1.0)
        out = np.zeros(n_act)
        out[0] = 2.0 * (w_h / float(v.w_max)) ** 2 - 1.0  # T = 4 k_T sigma w_h^2 = m g as a fraction of 4 k_T sigma w_max^2
        return out
    finally:
        env.close()


def resolve_action_bias(value: Any, env_id: str, n_actions: int,
                        env_kwargs: Mapping[str, Any] | None = None) -> np.ndarray | None:
    """The YAML ``action_bias`` as ``(n_actions,)`` actions in [-1, 1]: ``None`` (or absent) -> None, ``"hover"`` ->
    :func:`hover_action`, a number (all actions) or a list of ``n_actions`` numbers. Raises ValueError."""
    if value is None:
        return None
    if isinstance(value, str):
        if value.strip().lower() != "hover":
            raise ValueError(f"action_bias must be 'hover', a number or a list of {n_actions} numbers, got {value!r}")
        bias = hover_action(env_id, env_kwargs)
    else:
        try:
            bias = np.broadcast_to(np.asarray(value, dtype=np.float64), (n_actions,)).copy()
        except (TypeError, ValueError):
            raise ValueError(f"action_bias must be 'hover', a number or a list of {n_actions} numbers, "
                             f"got {value!r}") from None
    if bias.shape != (n_actions,) or not np.all(np.abs(bias) < 1.0):
        raise ValueError(f"action_bias must give {n_actions} actions in (-1, 1), got {bias.tolist()}")
    return bias


def set_action_bias(model: Any, bias: Any) -> None:
    """Make the freshly built SB3 ``model``'s deterministic action equal ``bias`` (n_actions,) at initialisation:
    the bias of the last actor layer (PPO's ``action_net``: its weights start at gain 0.01 so the mean is ~ the
    bias; SAC / TD3 squash with tanh, so their last layer gets ``atanh(bias)``). Raises ValueError otherwise."""
    import torch

    policy = model.policy
    bias_t = torch.as_tensor(np.asarray(bias, dtype=np.float64), dtype=torch.float32)
    if hasattr(policy, "action_net"):  # PPO (Gaussian, actions clipped to the box by the env)
        layers = [policy.action_net]
        value = bias_t
    elif hasattr(policy, "actor") and hasattr(policy.actor, "mu"):  # SAC (Linear mu, tanh squash) / TD3 (..., Tanh)
        mu = policy.actor.mu
        linear = [m for m in (mu if isinstance(mu, torch.nn.Sequential) else [mu]) if isinstance(m, torch.nn.Linear)]
        layers = linear[-1:]
        if hasattr(policy, "actor_target"):  # TD3 keeps a target actor: same start
            tmu = policy.actor_target.mu
            layers += [m for m in (tmu if isinstance(tmu, torch.nn.Sequential) else [tmu])
                       if isinstance(m, torch.nn.Linear)][-1:]
        value = torch.atanh(bias_t)
    else:
        raise ValueError(f"action_bias: no action layer found on {type(policy).__name__}")
    with torch.no_grad():
        for layer in layers:
            layer.bias.copy_(value)
            if not hasattr(policy, "action_net"):
                layer.weight.mul_(0.01)  # as PPO's action_net init: the start is the bias, whatever the state


class _RMSEEval:
    """Greedy tracking RMSE (and success rate) of an SB3 model and of the tuned PID on the same seeded episodes
    of the nominal env (:func:`sixdof.baselines.evaluate.run_episodes` / ``episode_metrics``, the benchmark's
    protocol; the PID's figures are those of ppo-jax's curve.csv for the same episodes)."""

    def __init__(self, env_id: str, env_kwargs: Mapping[str, Any], meta: Mapping[str, Any],
                 n: int = RMSE_EVAL_EPISODES, seed: int = RMSE_EVAL_SEED):
        from sixdof.baselines.agent import make_pid
        from sixdof.baselines.evaluate import observation_kwargs

        self.env_id, self.n, self.seed, self.meta = env_id, int(n), int(seed), dict(meta)
        kw = observation_kwargs({k: v for k, v in env_kwargs.items() if k not in _GYM_KWARGS})
        self.venv = gym.make_vec(env_id, num_envs=self.n, **kw)
        self.steps = int(cast(Any, self.venv.unwrapped).max_episode_steps or 500)
        pid_venv = gym.make_vec(env_id, num_envs=self.n, max_episode_steps=self.steps)
        self.pid_rmse, self.pid_success = self._score(pid_venv, make_pid(pid_venv))
        pid_venv.close()

    def _score(self, venv: Any, agent: Any) -> tuple[float, float]:
        from sixdof.baselines.evaluate import episode_metrics, run_episodes

        data = run_episodes(venv, agent, self.env_id, self.seed, self.steps)
        m = [episode_metrics(data, i, self.env_id, self.steps) for i in range(self.n)]
        return float(np.mean([x["rmse"] for x in m])), float(np.mean([x["success"] for x in m]))

    def __call__(self, model: Any) -> tuple[float, float]:
        """(mean RMSE, success rate) of ``model``'s deterministic policy with its current VecNormalize statistics."""
        meta = dict(self.meta)
        vn = model.get_vec_normalize_env()
        if vn is not None and getattr(vn, "norm_obs", False):
            meta["obs_normalization"] = {"mean": np.asarray(vn.obs_rms.mean).tolist(),
                                         "var": np.asarray(vn.obs_rms.var).tolist(),
                                         "clip_obs": float(vn.clip_obs), "epsilon": float(vn.epsilon)}
        return self._score(self.venv, LearnedPolicy(model, meta))

    def close(self) -> None:
        self.venv.close()


def measure_vec_env_throughput(env_id: str, n_envs: int = 16, kinds: Sequence[str] = VEC_ENVS,
                               seconds: float = 5.0, env_kwargs: Mapping[str, Any] | None = None,
                               seed: int = 0) -> dict[str, float]:
    """Env steps per second (summed over sub-envs) of each vectorisation with random actions (after a
    warm-up that includes the JIT compilation)."""
    out: dict[str, float] = {}
    for kind in kinds:
        venv = make_vec_env(env_id, n_envs, kind, seed=seed, env_kwargs=env_kwargs)
        rng = np.random.default_rng(seed)
        venv.reset()
        shape = (n_envs,) + venv.action_space.shape
        for _ in range(5):
            venv.step(rng.uniform(-1, 1, shape).astype(np.float32))
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            venv.step(rng.uniform(-1, 1, shape).astype(np.float32))
            n += 1
        out[kind] = n * n_envs / (time.perf_counter() - t0)
        venv.close()
    return out


# --------------------------------------------------------------------------------------------------
# Self-contained policies (SB3 zip + embedded normalisation statistics)
# --------------------------------------------------------------------------------------------------


def save_policy(model: Any, path: str | Path, vec_normalize: Any = None, meta: Mapping[str, Any] | None = None) -> Path:
    """Save ``model`` as an SB3 zip (without optimiser-free stripping) and embed ``sixdof_meta.json``:
    the run metadata and, if given, the VecNormalize observation statistics (mean, var, clip, epsilon)."""
    path = Path(path)
    if path.suffix != ".zip":
        path = path.with_suffix(".zip")
    path.parent.mkdir(parents=True, exist_ok=True)
    # the last rollout's observations (n_envs x obs: 400 KiB at 2048 envs) are training state, not policy
    model.save(path, exclude=["_last_obs", "_last_original_obs", "_last_episode_starts"])
    info = dict(meta or {})
    if vec_normalize is not None and getattr(vec_normalize, "norm_obs", False):
        rms = vec_normalize.obs_rms
        info["obs_normalization"] = {"mean": np.asarray(rms.mean).tolist(), "var": np.asarray(rms.var).tolist(),
                                     "clip_obs": float(vec_normalize.clip_obs), "epsilon": float(vec_normalize.epsilon)}
    with zipfile.ZipFile(path, "a") as archive:
        archive.writestr(META_NAME, json.dumps(info, indent=1))
    return path


class LearnedPolicy:
    """A trained SB3 policy with the :mod:`sixdof.baselines` agent interface: ``reset()``, ``act(obs)``.

    Observations are normalised with the statistics embedded by :func:`save_policy`; actions are
    deterministic and lie in [-1, 1].
    """

    def __init__(self, model: Any, meta: Mapping[str, Any] | None = None, name: str | None = None):
        self.model = model
        self.meta = dict(meta or {})
        norm = self.meta.get("obs_normalization")
        if norm:
            self._mean: np.ndarray | None = np.asarray(norm["mean"], dtype=np.float64)
            self._scale = 1.0 / np.sqrt(np.asarray(norm["var"], dtype=np.float64) + norm["epsilon"])
            self._clip = float(norm["clip_obs"])
        else:
            self._mean = None
        res = self.meta.get("residual")
        self.residual_scale = float(res["scale"]) if res else 0.0
        self._pid = _residual_base(self.meta["env_id"]) if res else None
        self.name = name or f"{self.meta.get('algo', 'learned').upper()}" + ("+PID" if res else "")

    @property
    def env_id(self) -> str | None:
        return self.meta.get("env_id")

    @property
    def observation_shape(self) -> tuple[int, ...]:
        return tuple(self.model.observation_space.shape)

    def reset(self) -> None:
        """Resets the base PID of a residual policy (the MLP itself has no state)."""
        if self._pid is not None:
            self._pid.reset()

    def normalize(self, obs: Any) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        if self._mean is None:
            return obs.astype(np.float32)
        return np.clip((obs - self._mean) * self._scale, -self._clip, self._clip).astype(np.float32)

    def act(self, obs: Any) -> np.ndarray:
        action, _ = self.model.predict(self.normalize(obs), deterministic=True)
        action = np.asarray(action, dtype=np.float64)
        if self._pid is not None:  # residual on the PID (see residual_vec_env)
            action = np.asarray(self._pid.act(obs), dtype=np.float64) + self.residual_scale * action
        return np.clip(action, -1.0, 1.0)


def load_policy(path: str | Path, device: str = "cpu") -> LearnedPolicy:
    """Load a policy written by :func:`save_policy` (or a plain SB3 zip: no normalisation)."""
    path = Path(path)
    with zipfile.ZipFile(path) as archive:
        meta = json.loads(archive.read(META_NAME)) if META_NAME in archive.namelist() else {}
        data = json.loads(archive.read("data")) if "data" in archive.namelist() else {}
    algo = meta.get("algo")
    if algo == "ppo-jax":
        from sixdof.baselines.mlp_policy import load_mlp_policy

        return load_mlp_policy(path)  # type: ignore[return-value]  # same agent interface (reset, act, meta)
    if algo is None:  # guess from the policy class stored by SB3
        text = json.dumps(data.get("policy_class", {}))
        algo = "sac" if "sac" in text.lower() else "td3" if "td3" in text.lower() else "ppo"
    model = _algo_class(algo).load(path, device=device)
    return LearnedPolicy(model, meta)


# --------------------------------------------------------------------------------------------------
# Training
# --------------------------------------------------------------------------------------------------


@dataclasses.dataclass
class TrainResult:
    """What :func:`train` produced."""

    run_dir: Path
    model_path: Path  # final SB3 model
    policy_path: Path  # final self-contained policy
    best_policy_path: Path | None  # best evaluated self-contained policy (None without evaluations)
    timesteps: int  # total timesteps of the model (including a resumed part)
    wall_time_s: float  # wall time of this call's learn()
    requested_timesteps: int = 0  # --timesteps (or the YAML n_timesteps) before rounding to whole rollouts
    load_path: Path | None = None  # the policy to load (best_policy.zip if evaluated, else policy.zip)
    evaluate_command: str = ""  # the command that benchmarks load_path against the PID


def _find_resume(resume: str | Path) -> tuple[Path, Path | None, Path | None, Path]:
    """(model zip, vecnormalize pkl, replay buffer pkl, run dir) for a run dir or a zip."""
    p = Path(resume)
    if p.is_dir():
        ckpts = sorted((p / "checkpoints").glob("rl_model_*_steps.zip"),
                       key=lambda q: int(re.findall(r"_(\d+)_steps", q.name)[-1]))
        candidates = ([p / "model.zip"] if (p / "model.zip").exists() else []) + ckpts[-1:]
        if not candidates:
            raise FileNotFoundError(f"no model.zip or checkpoint in {p}")
        # the newest of the final model and the last checkpoint
        p = max(candidates, key=lambda q: q.stat().st_mtime)
    if not p.exists():
        raise FileNotFoundError(f"--resume: {p} does not exist")
    m = re.search(r"rl_model_(\d+)_steps\.zip$", p.name)
    if m:
        steps = m.group(1)
        vn, rb = p.parent / f"rl_model_vecnormalize_{steps}_steps.pkl", p.parent / f"rl_model_replay_buffer_{steps}_steps.pkl"
        run_dir = p.parent.parent if p.parent.name == "checkpoints" else p.parent
    else:
        vn, rb = p.parent / "vecnormalize.pkl", p.parent / "replay_buffer.pkl"
        run_dir = p.parent
    return p, vn if vn.exists() else None, rb if rb.exists() else None, run_dir


def _new_run_dir(log_dir: Path, algo: str, env_id: str, seed: int) -> Path:
    base = log_dir / algo / f"{env_id}_s{seed}"
    run, i = base, 1
    while run.exists():
        run = Path(f"{base}_{i}")
        i += 1
    return run


def train(
    algo: str,
    env_id: str,
    timesteps: int | None = None,
    seed: int = 0,
    hyperparams: Mapping[str, Any] | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    log_dir: str | Path = "runs",
    run_dir: str | Path | None = None,
    resume: str | Path | None = None,
    eval_freq: int | None = None,
    n_eval_episodes: int = 8,
    save_freq: int | None = None,
    progress_bar: bool = True,
    tensorboard: bool = True,
    verbose: int = 1,
    device: str = "cpu",
    command: str | None = None,
    max_wall_time: float | None = None,
    env_kwargs_cli: Sequence[str] | None = None,
) -> TrainResult:
    """Train (or resume) ``algo`` on ``env_id``; see the module docstring for the files written.

    ``hyperparams`` are overrides on top of the YAML entry; ``env_kwargs`` are merged into its
    ``env_kwargs``; ``timesteps`` (total, including a resumed part) defaults to the YAML ``n_timesteps``.
    ``eval_freq`` / ``save_freq`` count env steps over all sub-envs (0 disables). ``max_wall_time`` [s]
    stops learning early (the outputs are written as after a normal end). SB3 stops after whole rollouts, so
    the run may exceed ``timesteps``: the planned count and the rounding are printed
    (:func:`planned_timesteps`) and recorded in ``summary.json``. At the end the run directory gets ``run.json``
    and ``README.txt`` naming the policy to load and the evaluate / enjoy commands for it (``env_kwargs_cli``:
    the command-line spelling of ``env_kwargs`` for those commands).
    """
    if algo == "ppo-jax":
        return _train_ppo_jax(env_id, timesteps, seed, hyperparams, env_kwargs, log_dir, run_dir, resume, verbose,
                              command, max_wall_time, env_kwargs_cli)
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback, EvalCallback
    from stable_baselines3.common.noise import NormalActionNoise
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecNormalize

    cls = _algo_class(algo)
    overrides = dict(hyperparams or {})
    if env_kwargs:
        overrides["env_kwargs"] = {**(overrides.get("env_kwargs") or {}), **dict(env_kwargs)}
    hp = load_hyperparams(algo, env_id, overrides)
    total = int(float(timesteps if timesteps is not None else hp.get("n_timesteps", 100000)))
    n_envs = int(hp.get("n_envs", 1))
    vec_kind = hp.get("vec_env", "native")
    ekw = dict(hp.get("env_kwargs") or {})
    normalize = hp.get("normalize", False)
    norm_kwargs = dict(normalize) if isinstance(normalize, Mapping) else {}
    normalize = bool(normalize)
    n_eval_envs = int(hp.get("n_eval_envs", min(n_eval_episodes, 8)))
    if eval_freq is None:  # the YAML entry's, else every 20000 env steps
        eval_freq = int(float(hp.get("eval_freq", 20000)))
    if save_freq is None:
        save_freq = int(float(hp.get("save_freq", 50000)))
    train_episode_steps = int(hp.get("train_episode_steps", 0) or 0)
    best_by = str(hp.get("best_by", "reward"))
    if best_by not in ("reward", "rmse"):
        raise CLIError(f"--hyperparams: best_by must be 'reward' or 'rmse', got {best_by!r}")
    if train_episode_steps < 0:
        raise CLIError(f"--hyperparams: train_episode_steps must be >= 0, got {train_episode_steps}")
    train_kw = dict(ekw, max_episode_steps=train_episode_steps) if train_episode_steps > 0 else ekw

    if resume is not None:
        model_zip, vn_path, rb_path, run = _find_resume(resume)
    else:
        run = Path(run_dir) if run_dir is not None else _new_run_dir(Path(log_dir), algo, env_id, seed)
    run.mkdir(parents=True, exist_ok=True)
    set_random_seed(seed)

    # environments (a resumed run gets fresh env seeds so it does not replay the first episodes)
    env_seed = seed if resume is None else seed + 7919 * (1 + len(list(run.glob("resume_*.json"))))
    venv = make_vec_env(env_id, n_envs, vec_kind, seed=env_seed, env_kwargs=train_kw)  # short episodes if asked
    from sixdof.baselines.scenarios import ENV_METRICS

    rmse_eval_on = eval_freq > 0 and env_id in ENV_METRICS
    eval_env = None  # the return evaluation (EvalCallback: evaluations.npz, best_model.zip)
    if eval_freq > 0 and n_eval_episodes > 0:
        eval_env = make_vec_env(env_id, n_eval_envs, vec_kind, seed=seed + 100000, env_kwargs=ekw)
    residual = float(hp.get("residual_scale", 0.0) or 0.0)
    if residual > 0:
        venv = residual_vec_env(venv, env_id, residual)
        if eval_env is not None:
            eval_env = residual_vec_env(eval_env, env_id, residual)
    if normalize:
        if resume is not None and vn_path is not None:
            venv = VecNormalize.load(str(vn_path), venv)
            venv.training = True
        else:
            venv = VecNormalize(venv, gamma=float(hp.get("gamma", 0.99)), **norm_kwargs)
        if eval_env is not None:
            eval_env = VecNormalize(eval_env, training=False, norm_reward=False,
                                    **{k: v for k, v in norm_kwargs.items() if k != "norm_reward"})

    # model
    kwargs = {k: v for k, v in hp.items() if k not in _SPECIAL}
    for k in ("learning_rate", "clip_range"):
        if k in kwargs:
            kwargs[k] = _schedule(kwargs[k])
    kwargs["policy_kwargs"] = _policy_kwargs(kwargs.get("policy_kwargs"))
    if hp.get("noise_type") and algo in ("sac", "td3"):
        n_act = venv.action_space.shape[0]
        if hp["noise_type"] != "normal":
            raise ValueError(f"noise_type must be 'normal', got {hp['noise_type']!r}")
        kwargs["action_noise"] = NormalActionNoise(np.zeros(n_act), float(hp.get("noise_std", 0.1)) * np.ones(n_act))
    tb = str(run / "tb") if tensorboard else None
    if resume is not None:
        custom = {k: kwargs[k] for k in ("learning_rate", "clip_range") if k in kwargs}
        model = cls.load(model_zip, env=venv, device=device, tensorboard_log=tb, custom_objects=custom or None)
        if rb_path is not None and hasattr(model, "load_replay_buffer"):
            model.load_replay_buffer(rb_path)
        done = int(model.num_timesteps)
    else:
        model = cls(hp.get("policy", "MlpPolicy"), venv, seed=seed, verbose=verbose, tensorboard_log=tb,
                    device=device, **kwargs)
        done = 0
        try:
            bias = resolve_action_bias(hp.get("action_bias"), env_id, int(np.prod(venv.action_space.shape)), ekw)
            if bias is not None and residual > 0:
                raise ValueError("action_bias does not combine with residual_scale (a residual starts at the PID)")
            if bias is not None:
                set_action_bias(model, bias)
        except ValueError as exc:
            venv.close()
            raise CLIError(f"--hyperparams: {exc}") from None
    remaining = max(total - done, 0)
    planned, rounding = planned_timesteps(algo, hp, total, done)
    src = "--timesteps" if timesteps is not None else "n_timesteps (YAML)"
    if remaining <= 0:
        print(f"training 0 steps: the model already has {done} >= {src} {total}", flush=True)
    elif rounding is not None:
        print(f"training {planned - done} steps: {src} {total}" + (f" (from {done})" if done else "")
              + f" rounded up to {rounding}", flush=True)
    else:
        print(f"training {planned - done} steps" + (f" ({done} -> {planned})" if done else ""), flush=True)

    # settings as used (for the record)
    config = {"algo": algo, "env_id": env_id, "seed": seed, "timesteps": total, "hyperparams": hp,
              "command": command, "resumed_from": str(resume) if resume is not None else None}
    name = "config.yaml" if resume is None else f"resume_{done}.json"
    with open(run / name, "w") as f:
        (yaml.safe_dump if resume is None else json.dump)(json.loads(json.dumps(config, default=str)), f)

    # callbacks
    meta = {"algo": algo, "env_id": env_id, "env_kwargs": json.loads(json.dumps(ekw, default=str)), "seed": seed,
            "command": command}
    if residual > 0:
        meta["residual"] = {"scale": residual, "base": "sixdof.baselines.agent.make_pid(env_id)"}

    class _SaveBestPolicy(BaseCallback):
        def _on_step(self) -> bool:
            if best_by != "reward":
                return True
            parent: Any = self.parent  # the EvalCallback that calls this on a new best
            m = dict(meta, timesteps=int(self.model.num_timesteps), best_mean_reward=float(parent.best_mean_reward))
            save_policy(self.model, run / "best_policy.zip", self.model.get_vec_normalize_env(), m)
            return True

    # greedy tracking RMSE against the PID (curve.csv, summary.json), every eval_freq env steps and at the end
    from sixdof.baselines.evaluate import write_csv

    rmse_eval = _RMSEEval(env_id, ekw, meta) if rmse_eval_on else None
    eval_every = int(eval_freq)
    curve_path = run / "curve.csv"
    prev_summary = json.loads((run / "summary.json").read_text()) if (run / "summary.json").exists() else {}
    curve: list[dict[str, float]] = []
    if resume is not None and curve_path.exists():
        import csv

        with open(curve_path) as f:
            curve = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]
    wall_offset = float(prev_summary.get("wall_time_s", 0.0))
    rmse_state: dict[str, Any] = {"best": float(prev_summary.get("best_eval_rmse", math.inf) or math.inf),
                                  "beat": prev_summary.get("beat_pid_at"), "last": -1}

    class _RMSECallback(BaseCallback):
        def _evaluate(self) -> None:
            assert rmse_eval is not None
            steps_now = int(self.model.num_timesteps)
            if steps_now == rmse_state["last"]:
                return
            rmse_state["last"] = steps_now
            rmse, success = rmse_eval(self.model)
            wall_now = wall_offset + time.perf_counter() - t0
            curve.append({"env_steps": steps_now, "wall_s": wall_now, "eval_rmse": rmse, "pid_rmse": rmse_eval.pid_rmse,
                          "eval_success": success, "pid_success": rmse_eval.pid_success})
            write_csv(curve_path, curve)
            if rmse < rmse_state["best"]:
                rmse_state["best"] = rmse
                if best_by == "rmse":
                    save_policy(self.model, run / "best_policy.zip", self.model.get_vec_normalize_env(),
                                dict(meta, timesteps=steps_now, eval_rmse=rmse, pid_rmse=rmse_eval.pid_rmse))
            if rmse_state["beat"] is None and rmse <= rmse_eval.pid_rmse:
                rmse_state["beat"] = {"env_steps": steps_now, "wall_s": wall_now}
            if self.verbose:
                print(f"steps {steps_now:>10d}  {wall_now:7.1f} s  greedy RMSE {rmse:.4f}  (PID {rmse_eval.pid_rmse:.4f})"
                      + ("  <= PID" if rmse <= rmse_eval.pid_rmse else ""), flush=True)

        def _on_training_start(self) -> None:
            self._next = int(self.model.num_timesteps) + eval_every
            self._evaluate()  # the untrained (or resumed) policy: the curve's start

        def _on_step(self) -> bool:
            if self.model.num_timesteps >= self._next:
                while self._next <= self.model.num_timesteps:
                    self._next += eval_every
                self._evaluate()
            return True

        def _on_training_end(self) -> None:
            self._evaluate()

    callbacks: list[Any] = []
    if save_freq > 0:
        callbacks.append(CheckpointCallback(max(save_freq // n_envs, 1), str(run / "checkpoints"), name_prefix="rl_model",
                                            save_replay_buffer=algo != "ppo", save_vecnormalize=normalize))
    if eval_env is not None:
        callbacks.append(EvalCallback(eval_env, callback_on_new_best=_SaveBestPolicy(), n_eval_episodes=n_eval_episodes,
                                      eval_freq=max(eval_freq // n_envs, 1), log_path=str(run), best_model_save_path=str(run),
                                      deterministic=True, verbose=verbose, warn=False))

    class _WallClock(BaseCallback):
        def _on_step(self) -> bool:
            return time.perf_counter() - t0 < float(cast(float, max_wall_time))  # only added when not None

    if rmse_eval is not None:
        callbacks.append(_RMSECallback(verbose=verbose))
    if max_wall_time is not None:
        callbacks.append(_WallClock())
    t0 = time.perf_counter()
    if remaining > 0:
        model.learn(remaining, callback=CallbackList(callbacks), progress_bar=progress_bar, tb_log_name="tb",
                    reset_num_timesteps=resume is None)
    wall = time.perf_counter() - t0

    # final outputs
    model_path = run / "model.zip"
    model.save(model_path)
    vn = model.get_vec_normalize_env()
    if vn is not None:
        vn.save(str(run / "vecnormalize.pkl"))
    if algo != "ppo" and hasattr(model, "save_replay_buffer"):
        model.save_replay_buffer(run / "replay_buffer.pkl")
    steps = int(model.num_timesteps)
    policy_path = save_policy(model, run / "policy.zip", vn, dict(meta, timesteps=steps))
    best = run / "best_policy.zip"
    summary_path = run / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {"segments": []}
    summary["segments"].append({"from_timesteps": done, "to_timesteps": steps, "wall_time_s": wall,
                                "stopped_by_wall_clock": bool(max_wall_time is not None and wall >= max_wall_time)})
    summary["segments"][-1].update(requested_timesteps=total, planned_timesteps=planned, rounding=rounding)
    summary.update(algo=algo, env_id=env_id, seed=seed, timesteps=steps, n_envs=n_envs, vec_env=vec_kind,
                   wall_time_s=sum(s["wall_time_s"] for s in summary["segments"]), command=command)
    if rmse_eval is not None:
        summary.update(best_eval_rmse=rmse_state["best"] if math.isfinite(rmse_state["best"]) else None,
                       pid_rmse=rmse_eval.pid_rmse, pid_success=rmse_eval.pid_success, beat_pid_at=rmse_state["beat"],
                       best_by=best_by,
                       eval_episodes_rmse=rmse_eval.n, eval_seed_rmse=rmse_eval.seed, curve=str(curve_path))
        rmse_eval.close()
    summary_path.write_text(json.dumps(summary, indent=1))
    venv.close()
    if eval_env is not None:
        eval_env.close()
    best_path = best if best.exists() else None
    load_path, eval_cmd = write_run_readme(run, env_id, algo, seed, steps, policy_path, best_path, command,
                                           env_kwargs_cli if env_kwargs_cli is not None else _kwargs_cli(env_kwargs))
    return TrainResult(run, model_path, policy_path, best_path, steps, wall, total, load_path, eval_cmd)


def _train_ppo_jax(env_id: str, timesteps: int | None, seed: int, hyperparams: Mapping[str, Any] | None,
                   env_kwargs: Mapping[str, Any] | None, log_dir: str | Path, run_dir: str | Path | None,
                   resume: str | Path | None, verbose: int, command: str | None, max_wall_time: float | None,
                   env_kwargs_cli: Sequence[str] | None) -> TrainResult:
    """:func:`train` for ``algo="ppo-jax"`` (:func:`sixdof.baselines.ppo_jax.train_ppo_jax`)."""
    from sixdof.baselines.ppo_jax import train_ppo_jax

    if resume is not None:
        raise CLIError("--resume is not supported for ppo-jax (a run is minutes long; start a new one)")
    overrides = dict(hyperparams or {})
    if env_kwargs:
        overrides["env_kwargs"] = {**(overrides.get("env_kwargs") or {}), **dict(env_kwargs)}
    hp = load_hyperparams("ppo-jax", env_id, overrides)
    run = Path(run_dir) if run_dir is not None else _new_run_dir(Path(log_dir), "ppo-jax", env_id, seed)
    config = {"algo": "ppo-jax", "env_id": env_id, "seed": seed, "timesteps": timesteps, "hyperparams": hp,
              "command": command}
    run.mkdir(parents=True, exist_ok=True)
    with open(run / "config.yaml", "w") as f:
        yaml.safe_dump(json.loads(json.dumps(config, default=str)), f)
    try:
        summary = train_ppo_jax(env_id, hp, run, seed=seed, timesteps=timesteps, max_wall_time=max_wall_time,
                                verbose=verbose, command=command)
    except ValueError as exc:
        raise CLIError(f"--hyperparams: {exc}") from None
    policy, best = Path(summary["policy"]), Path(summary["best_policy"])
    best_path = best if best.exists() else None
    load_path, eval_cmd = write_run_readme(run, env_id, "ppo-jax", seed, summary["timesteps"], policy, best_path,
                                           command, env_kwargs_cli if env_kwargs_cli is not None else _kwargs_cli(env_kwargs))
    return TrainResult(run, policy, policy, best_path, summary["timesteps"], summary["wall_time_s"],
                       int(float(hp.get("n_timesteps", 0) if timesteps is None else timesteps)), load_path, eval_cmd)


def _kwargs_cli(env_kwargs: Mapping[str, Any] | None) -> list[str]:
    """``{"vehicle": "iris"}`` -> ``["vehicle=iris"]`` (JSON values; plain strings bare)."""
    out = []
    for k, v in (env_kwargs or {}).items():
        out.append(f"{k}={v}" if isinstance(v, str) else f"{k}={json.dumps(v, default=str)}")
    return out


def write_run_readme(run: Path, env_id: str, algo: str, seed: int, timesteps: int, policy: Path, best: Path | None,
                     command: str | None, env_kwargs_cli: Sequence[str] = ()) -> tuple[Path, str]:
    """Write ``run.json`` and ``README.txt`` into ``run``: which file to load and the commands that use it.
    Returns (the policy to load, the evaluate command)."""
    load = best if best is not None else policy
    q = shlex.quote
    env_kwargs_cli = [a for a in env_kwargs_cli if not re.match(r"\s*(backend|render_mode)\s*[=:]", a)]
    kw = (" --env-kwargs " + " ".join(q(a) for a in env_kwargs_cli)) if env_kwargs_cli else ""
    evaluate_cmd = f"python -m sixdof.baselines.evaluate --env {q(env_id)} --policy {q(str(load))}{kw}"
    enjoy_cmd = (f"python -m sixdof.baselines.enjoy --env {q(env_id)} --policy {q(str(load))}{kw} "
                 f"--out {q(str(run / 'policy.gif'))}")
    info = {
        "env_id": env_id, "algo": algo, "seed": seed, "timesteps": timesteps,
        "load": load.name, "policy": policy.name, "best_policy": best.name if best is not None else None,
        "model": "model.zip", "evaluate_command": evaluate_cmd, "enjoy_command": enjoy_cmd, "train_command": command,
    }
    (run / "run.json").write_text(json.dumps(info, indent=1) + "\n")
    which = ("best_policy.zip (the best evaluation during training; policy.zip is the final one)" if best is not None
             else "policy.zip (the final policy; no evaluation ran, so there is no best_policy.zip)")
    lines = [
        f"{algo.upper()} on {env_id}, seed {seed}, {timesteps} timesteps.",
        "",
        f"Load: {which}.",
        ("Both are self-contained zips (sixdof_meta.json + actor.npz, numpy inference) with the observation "
         "normalisation embedded:" if algo == "ppo-jax" else
         "Both are self-contained SB3 zips with the observation normalisation embedded:"),
        "    from sixdof.baselines.train import load_policy",
        f"    policy = load_policy({str(load)!r}); action = policy.act(obs)",
        ("(curve.csv / curve.png: the learning curve against the PID.)" if algo == "ppo-jax" else
         "(curve.csv: the greedy RMSE against the PID's; model.zip is the bare SB3 model; it needs vecnormalize.pkl "
         "and is for --resume.)"),
        "",
        "Benchmark it against the PID:",
        f"    {evaluate_cmd}",
        "Watch it (GIF):",
        f"    {enjoy_cmd}",
        "",
        "Made by:",
        f"    {command or '(the Python API: sixdof.baselines.train.train)'}",
        "",
    ]
    (run / "README.txt").write_text("\n".join(lines))
    return load, evaluate_cmd


# --------------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------------


def _parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="python -m sixdof.baselines.train", description=__doc__.split("\n\n")[0],
                      formatter_class=argparse.RawDescriptionHelpFormatter,
                      epilog="env ids: " + ", ".join(known_env_ids()))
    p.add_argument("--algo", choices=ALGOS, default="ppo")
    p.add_argument("--env", default="QuadHover-v0", help="env id (default QuadHover-v0)")
    p.add_argument("--timesteps", "-n", type=float, default=None,
                   help="total timesteps (default: YAML n_timesteps); SB3 runs whole rollouts, so it is rounded up "
                        "to a multiple of n_steps x n_envs (PPO) / train_freq x n_envs (SAC, TD3), and says so")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--hyperparams", "-params", nargs="*", default=[], metavar="KEY:VALUE",
                   help="overrides of the YAML entry, e.g. learning_rate:3e-4 n_steps:256 vec_env:dummy")
    p.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY=VALUE", help=ENV_KWARGS_HELP)
    p.add_argument("--log-dir", "-f", default="runs", help="root of the run directories (default runs/)")
    p.add_argument("--run-dir", default=None, help="exact run directory (default <log-dir>/<algo>/<env>_s<seed>[_k])")
    p.add_argument("--resume", default=None, metavar="PATH", help="run directory, checkpoint zip or model zip to continue")
    p.add_argument("--eval-freq", type=int, default=None,
                   help="evaluate every N env steps (0: never; default: the YAML eval_freq, else 20000)")
    p.add_argument("--eval-episodes", type=int, default=8)
    p.add_argument("--save-freq", type=int, default=None,
                   help="checkpoint every N env steps (0: never; default: the YAML save_freq, else 50000)")
    p.add_argument("--export", default=None, metavar="ZIP", help="also copy the best (else final) policy to this path")
    p.add_argument("--no-progress-bar", action="store_true")
    p.add_argument("--no-tensorboard", action="store_true")
    p.add_argument("--max-wall-time", type=float, default=None, metavar="S",
                   help="stop learning after S seconds of wall time (outputs are still written)")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's choice)")
    p.add_argument("--verbose", type=int, default=1)
    p.add_argument("--measure-vec-env", action="store_true",
                   help="only time native/dummy/subproc env stepping for --env (n_envs from --n-envs)")
    p.add_argument("--n-envs", type=int, default=16, help="sub-envs for --measure-vec-env")
    p.add_argument("--seconds", type=float, default=5.0, help="timing length per kind for --measure-vec-env")
    return p


def _check_hyperparams(algo: str, overrides: Mapping[str, Any]) -> None:
    """Unknown ``--hyperparams`` keys (neither special nor an argument of the SB3 class) -> :class:`CLIError`."""
    import difflib
    import inspect

    if algo == "ppo-jax":
        from sixdof.baselines.ppo_jax import config_keys

        accepted = sorted(config_keys())
    else:
        sig = inspect.signature(_algo_class(algo).__init__).parameters
        set_by_train = ("self", "env", "kwargs", "seed", "verbose", "device", "tensorboard_log", "_init_setup_model")
        accepted = sorted(set(_SPECIAL) | {k for k in sig if k not in set_by_train})
    for k in overrides:
        if k not in accepted:
            close = difflib.get_close_matches(k, accepted, n=1)
            hint = f" (did you mean {close[0]}?)" if close else ""
            raise CLIError(f"--hyperparams: unknown key {k!r} for {algo}{hint}; accepted keys: {', '.join(accepted)}")


def _main(argv: list[str]) -> TrainResult | dict[str, float]:
    args = _parser().parse_args(argv)
    check_env_id(args.env, sixdof_only=False)
    env_kwargs = parse_env_kwargs(args.env_kwargs)
    check_env_kwargs(args.env, env_kwargs, exclude=("render_mode",))
    if args.measure_vec_env:
        res = measure_vec_env_throughput(args.env, args.n_envs, seconds=args.seconds, env_kwargs=env_kwargs, seed=args.seed)
        for kind, sps in res.items():
            print(f"{args.env} n_envs={args.n_envs} {kind:8s} {sps:10.0f} env steps/s")
        return res
    try:
        overrides = parse_overrides(args.hyperparams)
        hp = load_hyperparams(args.algo, args.env, overrides)
    except ValueError as exc:
        raise CLIError(f"--hyperparams: {exc}") from None
    _check_hyperparams(args.algo, overrides)
    if env_kwargs.get("backend", "jax") not in ("jax", "native") and hp.get("vec_env", "native") == "native":
        raise CLIError(f"--env-kwargs backend={env_kwargs['backend']!r}: the native vector env (vec_env: native) "
                       "runs on backend 'jax' or 'native'; use --hyperparams vec_env:dummy for another backend")
    yaml_kwargs = {k: v for k, v in (hp.get("env_kwargs") or {}).items() if k not in env_kwargs}
    if yaml_kwargs:  # the YAML entry's env_kwargs, with the command line's on top
        check_env_kwargs(args.env, {**yaml_kwargs, **env_kwargs}, label=f"env_kwargs of the {args.algo} YAML entry")
    if args.timesteps is not None and (args.timesteps < 0 or args.timesteps != int(args.timesteps)):
        raise CLIError(f"--timesteps must be a non-negative whole number, got {args.timesteps:g}")
    if args.resume is not None and not Path(args.resume).exists():
        raise CLIError(f"--resume: {args.resume} does not exist")
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    command = "python -m sixdof.baselines.train " + " ".join(shlex.quote(a) for a in argv)
    result = train(args.algo, args.env, timesteps=None if args.timesteps is None else int(args.timesteps),
                   seed=args.seed, hyperparams=overrides, env_kwargs=env_kwargs,
                   log_dir=args.log_dir, run_dir=args.run_dir, resume=args.resume, eval_freq=args.eval_freq,
                   n_eval_episodes=args.eval_episodes, save_freq=args.save_freq,
                   progress_bar=not args.no_progress_bar, tensorboard=not args.no_tensorboard, verbose=args.verbose,
                   command=command, max_wall_time=args.max_wall_time, env_kwargs_cli=args.env_kwargs)
    if args.export:
        import shutil

        src = result.load_path or result.best_policy_path or result.policy_path
        Path(args.export).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, args.export)
        print(f"exported {src} -> {args.export}")
    print(f"run: {result.run_dir}  timesteps: {result.timesteps}  wall time: {result.wall_time_s:.1f} s")
    print(f"load: {result.load_path}  (see {result.run_dir / 'README.txt'})")
    print(f"evaluate: {result.evaluate_command}")
    return result


def main(argv: Sequence[str] | None = None) -> TrainResult | dict[str, float]:
    """The CLI (see the module docstring); a user error is one line on stderr and exit status 2."""
    argv = list(sys.argv[1:] if argv is None else argv)
    return run_cli("python -m sixdof.baselines.train", lambda: _main(argv))


if __name__ == "__main__":
    main()
