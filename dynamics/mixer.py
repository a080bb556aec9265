"""Quadcopter rotor geometry, control allocation ("mixer") and the Crazyflie stock-firmware mixer.

Frames: FLU body (x forward, y left, z up), rotors in the body x-y plane through the CG, thrust along +z_b.

Allocation (Mahony, Kumar & Corke, IEEE RAM 2012, written for arbitrary rotor positions in the body plane)::

    [T, tau_x, tau_y, tau_z]^T = A @ (w^2),    A = [[ k_T      ...],      (thrust, N)
                                                    [ k_T y_i  ...],      (roll torque = sum y_i F_i, N m)
                                                    [-k_T x_i  ...],      (pitch torque = -sum x_i F_i, N m)
                                                    [-s_i k_Q  ...]]      (yaw: rotor drag reaction, N m)

with rotor position (x_i, y_i) [m], rotor speed w_i >= 0 [rad/s] and spin direction ``s_i = +1`` for a rotor
turning counter-clockwise seen from above (its angular velocity is +z_b) and ``-1`` for clockwise. The
aerodynamic drag torque on a CCW rotor is -z, so the motor reaction on the body is ``-s_i k_Q w_i^2 z_b``
(the RotorS convention, ``turningDirection`` ccw -> -moment). Speeding up the CW rotors therefore yaws the
vehicle CCW (+z). The mixer is A^{-1}; A is evaluated at sea-level density and scaled by sigma = rho/rho0.

Layouts: ``"x"`` rotors on the diagonals at ``arm_length`` from the CG, named ``FR, BR, BL, FL``;
``"+"`` rotors on the axes, named ``F, R, B, L``; ``"custom"`` uses the (4, 2) array ``rotor_xy`` [m].
``rotor_order`` lists which named position is motor 1..4.

Crazyflie 2.x stock firmware (X layout, ``power_distribution_quadrotor.c`` legacy mode, also the older
``power_distribution_stock.c``)::

    r = roll / 2,  p = pitch / 2
    m1 = T - r + p + y     M1 front-right (CCW)
    m2 = T - r - p - y     M2 back-right  (CW)
    m3 = T + r - p + y     M3 back-left   (CCW)
    m4 = T + r + p - y     M4 front-left  (CW)

Physical meaning of the firmware signs, in FLU (see :data:`CRAZYFLIE_FIRMWARE_TORQUE_SIGNS`):

* roll ``+r`` raises the left motors M3, M4 -> tau_x > 0: right-wing-down, the FLU right-hand roll.
* pitch ``+p`` raises the front motors M1, M4 -> tau_y < 0: nose UP. FLU right-hand pitch about +y (left) is
  nose DOWN, so the firmware pitch is the negative of FLU pitch; its PID rate loop accordingly feeds
  ``-gyro.y`` as the pitch rate (controller_pid.c, ``attitudeControllerCorrectRatePID(gyro.x, -gyro.y, gyro.z,
  ...)``) and its Euler pitch is the "legacy" inverted one.
* yaw ``+y`` raises M1 and M3. These spin CCW seen from above, M2/M4 CW (firmware SITL model sim_cf
  ``crazyflie.xacro``: front_right and back_left ``ccw``; crazyswarm's emulator: yaw-torque signs
  ``[-, +, -, +]`` for M1..M4), so their reaction torque is clockwise: ``+y`` gives tau_z < 0. The firmware
  PID compensates with ``control->yaw = -control->yaw`` before the mixer, so a positive yaw-rate error
  (CCW, +z, the FLU/ENU yaw) ends in +tau_z.

Hence ``tau_FLU ∝ (+r, -p, -y)`` for thrust proportional to the motor command (w^2 ∝ PWM ratio, a
linearisation of Förster's quadratic PWM->thrust map).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from sixdof.dynamics.atmosphere import density_ratio
from sixdof.dynamics.backend import Array, check_array, namespace, stack

__all__ = [
    "LAYOUTS",
    "LAYOUT_DIRECTIONS",
    "DEFAULT_ROTOR_ORDER",
    "CRAZYFLIE_FIRMWARE_TORQUE_SIGNS",
    "resolved_rotor_order",
    "rotor_positions",
    "allocation_matrix",
    "mixer_matrix",
    "rotor_speeds_from_wrench",
    "crazyflie_firmware_mixer",
    "check_layout",
]

_S = math.sqrt(0.5)
LAYOUTS = ("x", "+", "custom")
#: Unit vectors (x, y) in FLU from the CG to each named rotor position.
LAYOUT_DIRECTIONS: dict[str, dict[str, tuple[float, float]]] = {
    "x": {"FR": (_S, -_S), "BR": (-_S, -_S), "BL": (-_S, _S), "FL": (_S, _S)},
    "+": {"F": (1.0, 0.0), "R": (0.0, -1.0), "B": (-1.0, 0.0), "L": (0.0, 1.0)},
}
#: Default motor order per layout (x: the Crazyflie M1..M4 order).
DEFAULT_ROTOR_ORDER: dict[str, tuple[str, ...]] = {"x": ("FR", "BR", "BL", "FL"), "+": ("F", "R", "B", "L")}
#: Signs mapping the firmware mixer inputs (roll, pitch, yaw) to FLU body torques (tau_x, tau_y, tau_z).
CRAZYFLIE_FIRMWARE_TORQUE_SIGNS = (1.0, -1.0, -1.0)


def resolved_rotor_order(layout: str, rotor_order: tuple[str, ...]) -> tuple[str, ...]:
    """``rotor_order`` or, when empty, the layout's default order."""
    if rotor_order:
        return tuple(rotor_order)
    return DEFAULT_ROTOR_ORDER.get(layout, ())


def check_layout(layout: str, rotor_order: tuple[str, ...], spin: tuple[float, ...], rotor_xy: Any) -> None:
    """Raise ValueError naming ``layout``/``rotor_order``/``spin``/``rotor_xy`` if inconsistent."""
    if layout not in LAYOUTS:
        raise ValueError(f"parameter layout must be one of {LAYOUTS}, got {layout!r}")
    if len(spin) != 4 or any(float(s) not in (1.0, -1.0) for s in spin):
        raise ValueError(f"parameter spin must be 4 entries of +1 (CCW from above) or -1 (CW), got {spin!r}")
    if layout == "custom":
        xy = np.asarray(rotor_xy, dtype=np.float64)
        if xy.shape != (4, 2) or not np.all(np.isfinite(xy)):
            raise ValueError(
                f"parameter rotor_xy must be a finite (4, 2) array [m] for layout 'custom', got {xy.tolist()}"
            )
        return
    names = set(LAYOUT_DIRECTIONS[layout])
    order = resolved_rotor_order(layout, rotor_order)
    if len(order) != 4 or set(order) != names:
        raise ValueError(
            f"parameter rotor_order for layout {layout!r} must be a permutation of {sorted(names)}, got {rotor_order!r}"
        )


def rotor_positions(params: Any) -> tuple[Array, Array]:
    """Rotor positions ``(x, y)`` in FLU body axes [m], each of shape (4,), in motor order."""
    xp = namespace(params)
    if params.layout == "custom":
        xy = xp.asarray(params.rotor_xy)
        return xy[:, 0], xy[:, 1]
    table = LAYOUT_DIRECTIONS[params.layout]
    order = resolved_rotor_order(params.layout, params.rotor_order)
    ux = np.array([table[n][0] for n in order])
    uy = np.array([table[n][1] for n in order])
    return params.arm_length * xp.asarray(ux), params.arm_length * xp.asarray(uy)


def allocation_matrix(params: Any) -> Array:
    """4x4 allocation A at sea-level density: ``[T, tau_x, tau_y, tau_z] = A @ w^2`` (N, N m; w in rad/s)."""
    xp = namespace(params)
    x, y = rotor_positions(params)
    spin = xp.asarray(np.asarray(params.spin, dtype=np.float64))
    k_T = params.k_T
    return stack(xp, [k_T * xp.ones_like(x), k_T * y, -k_T * x, -params.k_Q * spin])


def mixer_matrix(params: Any) -> Array:
    """Inverse allocation ``A^{-1}``: ``w^2 = A^{-1} [T, tau_x, tau_y, tau_z]`` at sea level."""
    xp = namespace(params)
    return xp.linalg.inv(allocation_matrix(params))


def rotor_speeds_from_wrench(thrust: Array, torque: Array, params: Any, altitude: Array = 0.0) -> Array:
    """Rotor speeds w (4,) [rad/s] producing body ``thrust`` [N] and ``torque`` (3,) [N m, FLU].

    Solves ``sigma(altitude) A w^2 = [T, tau]`` and clips w^2 to ``[w_min^2, w_max^2]`` (so an infeasible
    wrench is saturated per rotor, not scaled). ``altitude`` is the ISA altitude [m above MSL].
    """
    thrust = check_array("thrust", thrust, ())
    torque = check_array("torque", torque, (3,))
    altitude = check_array("altitude", altitude, ())
    xp = namespace(thrust, torque, params, altitude)
    wrench = xp.concatenate([xp.reshape(xp.asarray(thrust), (1,)), xp.asarray(torque)])
    w2 = xp.linalg.solve(allocation_matrix(params), wrench) / density_ratio(altitude)
    w2 = xp.clip(w2, params.w_min**2, params.w_max**2)
    return xp.sqrt(w2)


def crazyflie_firmware_mixer(thrust: Array, roll: Array, pitch: Array, yaw: Array) -> Array:
    """Motor commands (m1, m2, m3, m4) of the Crazyflie 2.x stock firmware X mixer (legacy power distribution).

    Inputs are the firmware ``control_t`` fields (thrust, roll, pitch, yaw in PWM-ratio units); the firmware
    halves roll and pitch (``r = roll / 2``, ``p = pitch / 2``). Its int16 truncation and uint16 saturation are
    not reproduced. Effect in FLU: ``+roll -> +tau_x``, ``+pitch -> -tau_y`` (nose up), ``+yaw -> -tau_z``.
    """
    xp = namespace(thrust, roll, pitch, yaw)
    r = 0.5 * xp.asarray(roll, dtype=float)
    p = 0.5 * xp.asarray(pitch, dtype=float)
    t = xp.asarray(thrust, dtype=float)
    y = xp.asarray(yaw, dtype=float)
    return stack(xp, [t - r + p + y, t - r - p - y, t + r - p + y, t + r + p - y])
