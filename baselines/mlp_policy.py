"""The policy a ppo-jax run saves: a tanh MLP with observation normalisation, acting in numpy.

A zip holds ``sixdof_meta.json`` (algo ``ppo-jax``, env id, env kwargs, config, the observation statistics,
command) and ``actor.npz`` (the layers); :func:`sixdof.baselines.train.load_policy` returns an
:class:`MLPPolicy` for it. No JAX is needed to load or act.
"""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path
from typing import Any, Mapping, NamedTuple

import numpy as np

__all__ = ["ObsStats", "MLPPolicy", "save_mlp_policy", "load_mlp_policy", "mlp_forward", "normalize_obs"]

META_NAME = "sixdof_meta.json"
ACTOR_NAME = "actor.npz"


def _mlp(layers: list[dict[str, Any]], x: Any, xp: Any) -> Any:
    for layer in layers[:-1]:
        x = xp.tanh(x @ layer["w"] + layer["b"])
    return x @ layers[-1]["w"] + layers[-1]["b"]


class ObsStats(NamedTuple):
    mean: Any
    var: Any
    count: Any


def _normalize(obs: Any, stats: ObsStats, clip: float, xp: Any) -> Any:
    return xp.clip((obs - stats.mean) / xp.sqrt(stats.var + 1e-8), -clip, clip)


class MLPPolicy:
    """A policy trained by :func:`train_ppo_jax`, acting in numpy: ``reset()``, ``act(obs)`` (batched or single).

    The observation is normalised with the training statistics, the actor MLP (tanh hidden layers) gives
    the mean action, clipped to [-1, 1] (deterministic).
    """

    def __init__(self, layers: list[dict[str, np.ndarray]], mean: np.ndarray, var: np.ndarray, clip: float,
                 meta: Mapping[str, Any] | None = None, name: str | None = None):
        self.layers = [{k: np.asarray(v, dtype=np.float64) for k, v in layer.items()} for layer in layers]
        self.stats = ObsStats(np.asarray(mean, np.float64), np.asarray(var, np.float64), 0)
        self.clip = float(clip)
        self.meta = dict(meta or {})
        self.name = name or "PPO-JAX"
        self.residual_scale = 0.0

    @property
    def env_id(self) -> str | None:
        return self.meta.get("env_id")

    @property
    def observation_shape(self) -> tuple[int, ...]:
        return (int(self.layers[0]["w"].shape[0]),)

    def reset(self) -> None:
        """No state to reset (the MLP is memoryless)."""

    def act(self, obs: Any) -> np.ndarray:
        x = _normalize(np.asarray(obs, dtype=np.float64), self.stats, self.clip, np)
        return np.clip(_mlp(self.layers, x, np), -1.0, 1.0)


def save_mlp_policy(path: str | Path, layers: Any, stats: ObsStats, clip: float, meta: Mapping[str, Any]) -> Path:
    """Write a policy zip: ``sixdof_meta.json`` (with the observation statistics) and ``actor.npz``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays: dict[str, Any] = {f"{i}_{k}": np.asarray(v, dtype=np.float32)
                              for i, layer in enumerate(layers) for k, v in layer.items()}
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    full = dict(meta, algo="ppo-jax", n_layers=len(layers),
                obs_normalization={"mean": np.asarray(stats.mean, np.float64).tolist(),
                                   "var": np.asarray(stats.var, np.float64).tolist(), "clip_obs": float(clip)})
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        archive.writestr(META_NAME, json.dumps(full, indent=1))
        archive.writestr(ACTOR_NAME, buf.getvalue())
    return path


def load_mlp_policy(path: str | Path) -> MLPPolicy:
    """Load a zip written by :func:`save_mlp_policy`."""
    with zipfile.ZipFile(path) as archive:
        meta = json.loads(archive.read(META_NAME))
        data = np.load(io.BytesIO(archive.read(ACTOR_NAME)))
        layers = [{"w": data[f"{i}_w"], "b": data[f"{i}_b"]} for i in range(int(meta["n_layers"]))]
    norm = meta["obs_normalization"]
    return MLPPolicy(layers, np.asarray(norm["mean"]), np.asarray(norm["var"]), norm["clip_obs"], meta)


mlp_forward = _mlp
normalize_obs = _normalize
