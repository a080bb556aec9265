"""Shared machinery of the cascaded PID agents: gain sets, gain files, ``make_pid``.

Every agent is constructed from the *nominal* task parameters (``env.unwrapped.params``, i.e.
``task.default_params()`` or what the user passed as ``params=``) and keeps them: when the env's parameters
change later (domain randomisation, a parameter-mismatch scenario), the agent still uses its nominal model and
gains, as a real controller would.

Gains are dicts of floats (JSON files in ``sixdof/baselines/gains/<env id>.json``, written by
:mod:`sixdof.baselines.tuning`). A gain file also records the vehicle and control mode it was tuned for; if the
env differs (e.g. ``vehicle="iris"``), or the file is missing, :func:`make_pid` falls back to the agent's
documented analytic defaults (``Agent.analytic_gains(params)``).
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any, Mapping, cast

import numpy as np

__all__ = ["PIDAgent", "GAINS_DIR", "env_id_of", "gains_path", "load_gains", "make_pid", "agent_class", "scaled_gains"]

GAINS_DIR = Path(__file__).resolve().parent / "gains"


class PIDAgent:
    """Base class: ``reset(mask=None)``, ``act(obs) -> action`` (np.float32 in [-1, 1]), ``predict`` (SB3-style).

    Subclasses define ``analytic_gains(params)``, ``SCALE_GROUPS`` (tuning knobs: group -> {gain: exponent})
    and ``_act(obs)`` (float64 observations with any leading batch dimensions).
    """

    SCALE_GROUPS: dict[str, dict[str, float]] = {}

    @classmethod
    def tuning_groups(cls, params: Any) -> list[str]:
        """The ``SCALE_GROUPS`` that :mod:`sixdof.baselines.tuning` searches for these parameters."""
        return list(cls.SCALE_GROUPS)

    def __init__(self, params: Any, gains: Mapping[str, float] | None = None):
        self.params = params
        self.dt = float(params.dt)
        base = {k: float(v) for k, v in self.analytic_gains(params).items()}
        if gains is not None:
            unknown = set(gains) - set(base)
            if unknown:
                raise ValueError(f"unknown gains {sorted(unknown)} for {type(self).__name__}; known: {sorted(base)}")
            base.update({k: float(v) for k, v in gains.items()})
        self.gains = base
        self._build()
        self.reset()

    # -- to be provided by subclasses -----------------------------------------------------------
    @classmethod
    def analytic_gains(cls, params: Any) -> dict[str, float]:  # pragma: no cover - abstract
        raise NotImplementedError

    def _build(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def reset(self, mask: Any = None) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _act(self, obs: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    # -- public API -----------------------------------------------------------------------------
    @classmethod
    def from_env(cls, env: Any, gains: Mapping[str, float] | None = None) -> "PIDAgent":
        """Agent for ``env`` with its nominal parameters (``env.unwrapped.params``)."""
        return cls(env.unwrapped.params, gains)

    def act(self, obs: Any) -> np.ndarray:
        """Normalised action (np.float32 in [-1, 1]) for one observation or a batch (leading dims)."""
        o = np.asarray(obs, dtype=np.float64)
        a = self._act(o)
        return np.clip(np.nan_to_num(a), -1.0, 1.0).astype(np.float32)

    __call__ = act

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True):
        """Stable-Baselines3-style ``predict``: resets the sub-envs flagged in ``episode_start``."""
        if episode_start is not None:
            es = np.asarray(episode_start, dtype=bool)
            if es.ndim == 0:
                if bool(es):
                    self.reset()
            elif es.any():
                self.reset(mask=es)
        return self.act(obs), None


def scaled_gains(base: Mapping[str, float], groups: Mapping[str, Mapping[str, float]],
                 scales: Mapping[str, float]) -> dict[str, float]:
    """``gain * prod_g scale_g ** exponent_g`` for the tuning knobs ``scales`` (group name -> factor)."""
    out = dict(base)
    for g, s in scales.items():
        if g not in groups:
            raise ValueError(f"unknown scale group {g!r}; known: {sorted(groups)}")
        for k, e in groups[g].items():
            out[k] = out[k] * float(s) ** float(e)
    return out


# --------------------------------------------------------------------------------------------------
# Env ids, agent classes, gain files
# --------------------------------------------------------------------------------------------------

def _registry() -> dict[str, tuple[str, str]]:
    """env id -> (module, class) of its agent."""
    return {
        "QuadHover-v0": ("sixdof.baselines.quad_pid", "QuadPID"),
        "QuadWaypoint-v0": ("sixdof.baselines.quad_pid", "QuadPID"),
        "QuadTrack-v0": ("sixdof.baselines.quad_pid", "QuadPID"),
        "AUVDepth-v0": ("sixdof.baselines.auv_pid", "AUVPID"),
        "AUVHeading-v0": ("sixdof.baselines.auv_pid", "AUVPID"),
        "AUVWaypoint-v0": ("sixdof.baselines.auv_pid", "AUVPID"),
        "ROVStationKeep-v0": ("sixdof.baselines.rov_pid", "ROVPID"),
    }


def agent_class(env_id: str) -> type[PIDAgent]:
    import importlib

    reg = _registry()
    if env_id not in reg:
        raise ValueError(f"no PID baseline for env id {env_id!r}; known: {sorted(reg)}")
    mod, name = reg[env_id]
    return getattr(importlib.import_module(mod), name)


def env_id_of(env: Any) -> str:
    """The registered id of ``env`` (from its spec, or from the env class name for directly built envs)."""
    spec = getattr(env, "spec", None)
    if spec is not None and getattr(spec, "id", None):
        return spec.id
    u = getattr(env, "unwrapped", env)
    spec = getattr(u, "spec", None)
    if spec is not None and getattr(spec, "id", None):
        return spec.id
    from sixdof.envs.registration import _ENVS

    name = type(u).__name__
    for env_id, (_, stem, _) in _ENVS.items():
        if name in (stem + "Env", stem + "VectorEnv"):
            return env_id
    raise ValueError(f"cannot tell the env id of {type(u).__name__}; pass an id string or a registered env")


def gains_path(env_id: str) -> Path:
    return GAINS_DIR / f"{env_id}.json"


def load_gains(env_id: str, params: Any = None, path: str | Path | None = None) -> dict[str, float] | None:
    """Tuned gains of ``env_id`` (``None`` if there is no file, or it was tuned for another vehicle/control)."""
    p = Path(path) if path is not None else gains_path(env_id)
    if not p.is_file():
        return None
    data = json.loads(p.read_text())
    if params is not None:
        tag = vehicle_tag(params)
        if data.get("vehicle_tag", tag) != tag:
            warnings.warn(f"{p.name} was tuned for {data.get('vehicle_tag')!r}, the env is {tag!r}: "
                          "using the analytic default gains", stacklevel=3)
            return None
    return {k: float(v) for k, v in data["gains"].items()}


def vehicle_tag(params: Any) -> str:
    """Identifies what a gain set was tuned for: vehicle name, control mode and control period."""
    parts = []
    for attr in ("vehicle", "rov", "auv"):
        v = getattr(params, attr, None)
        if v is not None and hasattr(v, "name"):
            parts.append(str(v.name))
            break
    ctrl = getattr(params, "control", None)
    if ctrl is not None:
        parts.append(str(ctrl))
    parts.append(f"dt={float(params.dt):g}")
    return "/".join(parts)


def make_pid(env: Any, gains: Mapping[str, float] | str | Path | None = None, params: Any = None, **env_kwargs: Any):
    """The tuned cascaded PID agent for a registered env (an env object or an id string).

    Args:
        env: a sixdof env (wrapped or not, single or native vector) or an env id (``"QuadHover-v0"``; the env's
            nominal parameters are then those of ``gymnasium.make(id, **env_kwargs)``).
        gains: a dict overriding gains, or a path to a gain file; default: ``gains/<id>.json``, falling back to
            the analytic defaults.
        params: the nominal parameters the agent assumes (default ``env.unwrapped.params``).
    """
    if isinstance(env, str):
        env_id = env
        agent_class(env_id)  # unknown ids fail here, before an env is built
        if params is None:
            import gymnasium as gym

            import sixdof  # noqa: F401  (registers the ids)

            e = gym.make(env_id, **env_kwargs)
            params = cast(Any, e.unwrapped).params  # the sixdof env behind gymnasium's generic Env type
            e.close()
    else:
        env_id = env_id_of(env)
        if params is None:
            params = getattr(env, "unwrapped", env).params
    cls = agent_class(env_id)
    if isinstance(gains, (str, Path)):
        g = load_gains(env_id, params, gains)
        if g is None:
            raise ValueError(f"gain file {gains} not found or tuned for another vehicle")
        gains = g
    elif gains is None:
        gains = load_gains(env_id, params)
    return cls(params, gains)
