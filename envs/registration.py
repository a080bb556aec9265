"""Gymnasium registration of every sixdof environment id (single and native vector entry points)."""

from __future__ import annotations

import gymnasium as gym

__all__ = ["ENV_IDS", "register_envs", "earlier_integration"]

# id -> (module:class stem, max_episode_steps)
_ENVS: dict[str, tuple[str, str, int]] = {
    "AUVDepth-v0": ("sixdof.envs.auv", "AUVDepth", 600),
    "AUVHeading-v0": ("sixdof.envs.auv", "AUVHeading", 600),
    "AUVWaypoint-v0": ("sixdof.envs.auv", "AUVWaypoint", 1500),
    "ROVStationKeep-v0": ("sixdof.envs.rov", "ROVStationKeep", 1000),
    "QuadHover-v0": ("sixdof.envs.quad", "QuadHover", 500),
    "QuadWaypoint-v0": ("sixdof.envs.quad", "QuadWaypoint", 1500),
    "QuadTrack-v0": ("sixdof.envs.quad", "QuadTrack", 1000),
}
ENV_IDS: tuple[str, ...] = tuple(_ENVS)

# env options that give the integration of sixdof before the actuator lags fed the RK4 stages at their own
# times: the end-of-substep actuator output held over each substep, and that version's substep counts
_EARLIER_INTEGRATION = {"sixdof.envs.quad": 2, "sixdof.envs.auv": 5, "sixdof.envs.rov": 5}


def earlier_integration(env_id: str) -> dict:
    """``gymnasium.make(env_id, **earlier_integration(env_id))`` integrates as sixdof did before the stage
    sampling (``actuator_sampling="end"`` and 2 / 5 / 5 substeps for the quad / AUV / ROV ids): it reproduces
    the trajectories pinned in tests/data, 1st order in the substep where the default is 4th (quad) or 2nd."""
    if env_id not in _ENVS:
        raise ValueError(f"unknown env id {env_id!r}; the sixdof ids are {', '.join(ENV_IDS)}")
    return {"actuator_sampling": "end", "substeps": _EARLIER_INTEGRATION[_ENVS[env_id][0]]}


def register_envs() -> None:
    """Register all ids (idempotent)."""
    for env_id, (module, stem, steps) in _ENVS.items():
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point=f"{module}:{stem}Env",
            vector_entry_point=f"{module}:{stem}VectorEnv",
            max_episode_steps=steps,
        )
