"""Battery: state of charge and terminal voltage under load (Thevenin model without the RC branch).

Pure numpy/JAX functions of explicit state (``soc`` in [0, 1]) and parameters::

    E(soc)  = v_empty + soc (v_full - v_empty)            open-circuit voltage [V] (linear LiPo approximation)
    V       = E(soc) - R_int I                            terminal voltage [V]
    P_el    = P_mech / efficiency = V I                   ->  I = (E - sqrt(E^2 - 4 R_int P_el)) / (2 R_int)
    soc_dot = -I / (3600 capacity)

The load is the motors' shaft power (a quadcopter: sum_i k_Q w_i^3, W); ``efficiency`` lumps motor, ESC and
wiring losses. A load beyond the maximum transferable power E^2 / (4 R_int) is clipped to it (V = E / 2).
"""

from __future__ import annotations

from typing import Any

from sixdof.dynamics.backend import Array, namespace
from sixdof.dynamics.params import params_dataclass, require_positive

__all__ = [
    "BatteryParams",
    "crazyflie_battery",
    "iris_battery",
    "open_circuit_voltage",
    "battery_current",
    "battery_voltage",
    "battery_step",
]


@params_dataclass
class BatteryParams:
    """Battery pack (SI units). Defaults: the Crazyflie 2.x 1S LiPo (see :func:`crazyflie_battery`)."""

    capacity: float = 0.25  # A h, 250 mAh 1S LiPo [Bitcraze Crazyflie 2.1 datasheet]
    v_full: float = 4.2  # V, open-circuit voltage at soc = 1 (LiPo cell charge end voltage)
    v_empty: float = 3.5  # V, open-circuit voltage at soc = 0 (linear approximation of the LiPo discharge curve)
    r_internal: float = 0.16  # ohm, cell + connector + motor-driver resistance: ~0.3 V sag at the ~1.9 A hover current
    efficiency: float = 0.33  # -, shaft power / electrical power; CF hover 2.4 W shaft -> ~7 W electrical, ~1.9 A,
    #                           i.e. the datasheet's ~7 min flight time on 250 mAh [Bitcraze datasheet]

    def validate(self) -> None:
        require_positive("capacity", self.capacity, "A h")
        require_positive("v_empty", self.v_empty, "V")
        require_positive("r_internal", self.r_internal, "ohm")
        if not float(self.v_full) > float(self.v_empty):
            raise ValueError(f"parameter v_full ({float(self.v_full):g} V) must exceed v_empty ({float(self.v_empty):g} V)")
        e = float(self.efficiency)
        if not 0.0 < e <= 1.0:
            raise ValueError(f"parameter efficiency must be in (0, 1], got {e:g}")


def crazyflie_battery(**overrides: Any) -> BatteryParams:
    """Crazyflie 2.x stock 250 mAh 1S LiPo (the :class:`BatteryParams` defaults)."""
    import dataclasses

    return dataclasses.replace(BatteryParams(), **overrides)


def iris_battery(**overrides: Any) -> BatteryParams:
    """3DR Iris 3S 5100 mAh LiPo (3DR Iris operation manual); 3 x the cell voltages, ~0.5 V sag at hover.

    ``efficiency`` 0.5 (brushless motors + ESC): the ~155 W RotorS-model shaft power at hover draws ~26 A,
    about 12 min from the pack (3DR quotes 10-15 min)."""
    import dataclasses

    base = BatteryParams(capacity=5.1, v_full=12.6, v_empty=10.5, r_internal=0.02, efficiency=0.5)
    return dataclasses.replace(base, **overrides)


def open_circuit_voltage(soc: Array, params: BatteryParams) -> Array:
    """E(soc) [V], soc clipped to [0, 1]."""
    xp = namespace(soc, params)
    s = xp.clip(soc, 0.0, 1.0)
    return params.v_empty + s * (params.v_full - params.v_empty)


def battery_voltage(soc: Array, current: Array, params: BatteryParams) -> Array:
    """Terminal voltage E(soc) - R_int I [V] at discharge ``current`` I [A]."""
    return open_circuit_voltage(soc, params) - params.r_internal * current


def battery_current(soc: Array, power_W: Array, params: BatteryParams) -> Array:
    """Discharge current [A] delivering the shaft power ``power_W`` [W] (electrical power power_W / efficiency)."""
    xp = namespace(soc, power_W, params)
    E = open_circuit_voltage(soc, params)
    R = params.r_internal
    p_el = xp.maximum(power_W, 0.0) / params.efficiency
    disc = xp.maximum(E * E - 4.0 * R * p_el, 0.0)
    return (E - xp.sqrt(disc)) / (2.0 * R)


def battery_step(soc: Array, power_W: Array, params: BatteryParams, dt: Array) -> tuple[Array, Array]:
    """Advance the state of charge by ``dt`` [s] under the shaft power ``power_W`` [W] held constant.

    Returns ``(soc, voltage)``: the new soc (>= 0) and the terminal voltage [V] during the step (from the
    soc at its start)."""
    xp = namespace(soc, power_W, params, dt)
    current = battery_current(soc, power_W, params)
    v = battery_voltage(soc, current, params)
    soc_new = xp.maximum(soc - current * dt / (3600.0 * params.capacity), 0.0)
    return soc_new, v
