"""Base class of the grey-box prediction models: full parameter layout, effect library, prediction."""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from sixdof.identify.model_data import Effect, ModelData, ParamSpec

__all__ = ["GreyBoxModel"]


class GreyBoxModel:
    """Base class: a full parameter layout, an effect library and a vectorised prediction function.

    Subclasses set ``vehicle`` ("quad", "auv", "rov"), ``body_frame``, ``channels``, ``units``, fill
    ``self.specs`` (list of :class:`ParamSpec`, the full layout), ``self.effects`` (dict key -> Effect),
    ``self.nominal_free`` (names fitted in step 1) and implement :meth:`predict` (raw, unfiltered, (N, C)).
    """

    vehicle: str = ""
    kind: str = ""
    body_frame: str = ""
    channels: tuple[str, ...] = ()
    units: dict[str, str] = {}

    def __init__(self) -> None:
        self.specs: list[ParamSpec] = []
        self.effects: dict[str, Effect] = {}
        self.nominal_free: list[str] = []

    # -- layout
    @property
    def names(self) -> list[str]:
        return [s.name for s in self.specs]

    def index(self, names: Sequence[str]) -> np.ndarray:
        pos = {s.name: i for i, s in enumerate(self.specs)}
        try:
            return np.array([pos[n] for n in names], dtype=int)
        except KeyError as exc:
            raise ValueError(f"unknown parameter {exc.args[0]!r}; known: {self.names}") from None

    def spec(self, name: str) -> ParamSpec:
        return self.specs[int(self.index([name])[0])]

    def neutral(self) -> np.ndarray:
        return np.array([s.neutral for s in self.specs], dtype=float)

    def bounds(self, names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
        idx = self.index(names)
        return (np.array([self.specs[i].lower for i in idx]), np.array([self.specs[i].upper for i in idx]))

    def scales(self, names: Sequence[str]) -> np.ndarray:
        return np.array([self.specs[i].scale for i in self.index(names)])

    def theta_dict(self, theta: np.ndarray) -> dict[str, float]:
        return {s.name: float(v) for s, v in zip(self.specs, theta)}

    def theta_from(self, values: dict[str, float] | None = None, base: np.ndarray | None = None) -> np.ndarray:
        th = self.neutral() if base is None else np.array(base, dtype=float)
        for k, v in (values or {}).items():
            th[self.index([k])[0]] = float(v)
        return th

    def candidates(self, data: ModelData, exclude: Sequence[str] = ()) -> list[Effect]:
        """Effects applicable to ``data`` (their ``needs`` present), except the keys in ``exclude``."""
        out = []
        for e in self.effects.values():
            if e.key in exclude:
                continue
            if any(n not in data.inputs or not data.meta.get(f"has_{n}", True) for n in e.needs):
                continue
            out.append(e)
        return out

    # -- evaluation
    def predict(self, theta: np.ndarray, data: ModelData) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def predict_filtered(self, theta: np.ndarray, data: ModelData) -> np.ndarray:
        return data.filt(self.predict(theta, data))

    def difference_steps(self, theta: np.ndarray, idx: Any) -> list[tuple[np.ndarray, float]]:
        """(perturbed theta, step h) per parameter index for forward differences: h = 1e-6 x max(|theta_i|,
        typical scale), negative when a positive step would leave the upper bound."""
        out = []
        for i in idx:
            s = self.specs[i]
            h = 1e-6 * max(abs(theta[i]), s.scale) if s.scale > 0 else 1e-7
            if theta[i] + h > s.upper:
                h = -h
            th = np.array(theta, dtype=float)
            th[i] += h
            out.append((th, h))
        return out

    def jacobian(self, theta: np.ndarray, data: ModelData, names: Sequence[str]) -> np.ndarray:
        """d(filtered prediction)/d(theta[names]) (N, C, p) by forward differences of ``predict``."""
        idx = self.index(names)
        base = self.predict(theta, data)
        cols = [(self.predict(th, data) - base) / h for th, h in self.difference_steps(theta, idx)]
        if not cols:
            return np.zeros(base.shape + (0,))
        J = np.stack(cols, axis=-1)  # (N, C, p)
        return data.filt(J)

    def param_record(self, name: str, value: float, stderr: float | None) -> dict[str, Any]:
        s = self.spec(name)
        return {"name": name, "value": float(value), "unit": s.unit, "stderr": None if stderr is None else float(stderr),
                "nominal": float(s.neutral), "description": s.description}

    def describe(self) -> dict[str, Any]:
        return {"vehicle": self.vehicle, "kind": self.kind, "body_frame": self.body_frame,
                "channels": list(self.channels), "units": dict(self.units)}


