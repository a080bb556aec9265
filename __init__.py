"""sixdof: Gymnasium environments for underwater vehicles and quadcopters on verified 6-DoF physics."""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["__version__"]

from typing import Callable, Optional

_register_envs: Optional[Callable[[], None]]
try:  # registering environments must not fail the import of the physics core
    from sixdof.envs.registration import register_envs as _register_envs
except ImportError:  # pragma: no cover - envs not built yet
    _register_envs = None
if _register_envs is not None:
    _register_envs()
