"""Cascaded PID for the quadcopter envs (``QuadHover-v0``, ``QuadWaypoint-v0``, ``QuadTrack-v0``).

Loops (outer to inner; ENU world, FLU body; all read the env's sensor-based observation, never ground truth)::

    position error e_p (obs 0-2)      --P-->    velocity set-point v_sp (relative to the reference velocity)
    velocity error e_v (obs 3-5)      --PID-->  acceleration a_cmd (world) + reference-acceleration feedforward
    thrust vector F = m (a_cmd + g e_z)  ->  collective thrust T = F . b3, desired attitude R_d (b3_d = F/|F|,
                                             heading held at its value at reset)
    attitude R (obs 6-14), geometric error e_R = 1/2 vee(R_d^T R - R^T R_d)   --P-->  body-rate set-point
    gyro (obs 15-17)                  --PID-->  angular acceleration -> torque tau = J alpha + w x J w
    mixer (allocation inverse, :func:`sixdof.dynamics.mixer.mixer_matrix`) with torque-priority desaturation
                                       -> a_i = 2 (w_i / w_max)^2 - 1   (control="rotor_speeds")
    (control="ctbr": a_0 = T / (2 k_T w_max^2) - 1, a_1..3 = rate set-point / max_rate_cmd, and the env's own
     body-rate loop replaces the inner PID and the mixer)

The attitude error is that of the geometric controller of Lee, Leok & McClamroch, "Geometric tracking
control of a quadrotor UAV on SE(3)", CDC 2010; the cascade follows the PX4 / Crazyflie firmware structure
(position P, velocity PID, attitude P, rate PID). Nominal model knowledge used: mass, gravity, inertia, k_T,
k_Q, rotor geometry and w_max of ``params.vehicle``, the motor time constant and the control period.

Analytic defaults (:meth:`QuadPID.analytic_gains`), by bandwidth separation with the modulus optimum
("Betragsoptimum", Kessler 1955; Åström & Hägglund, *Advanced PID Control*, 2006, Sec. 6): a loop around an
integrator with small lags summing to T_s gets K = 1 / (2 T_s) (damping 0.7); the closed loop then acts as
a lag 2 T_s for the next loop out::

    T_s     = motor_tau + dt                 (motor lag + one sample of computation/ZOH delay)
    rate:     kp = 1 / (2 T_s),  ki = kp / (8 T_s)             [1/s, 1/s^2]
    attitude: kp = 1 / (3 T_s)                                 [1/s]   (rate loop ~ lag 2 T_s)
    velocity: kp = 1 / (8 T_s),  ki = kp / (16 T_s)  (xy)      [1/s, 1/s^2]  (attitude loop ~ lag 4 T_s)
              kp = 1 / (4 T_s),  ki = kp / (8 T_s)   (z)       (thrust acts after the motor lag only)
    position: kp = velocity kp / 2                             [1/s]

Tuned gains (``gains/<id>.json``, :mod:`sixdof.baselines.tuning`) rescale these by a few bandwidth factors.

Nominal-scenario tolerances (tested over seeds in ``tests/test_pid_agents.py``, default env kwargs with
sensor noise, wind and turbulence):

* QuadHover-v0: position error < 0.1 m for all t >= 3 s; no crash.
* QuadWaypoint-v0: all 4 waypoints reached (``success``) within 8 s (the episode allows 15 s); no crash.
* QuadTrack-v0: RMS position error < 0.05 m over t in [4 s, 10 s]; no crash.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sixdof.baselines.agent import PIDAgent
from sixdof.baselines.pid import PID
from sixdof.dynamics.mixer import allocation_matrix, mixer_matrix

__all__ = ["QuadPID"]


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis (np.cross is slow for small arrays)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _normalize(v: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), eps)


class QuadPID(PIDAgent):
    """Cascaded position/velocity/attitude/rate PID with mixer for the Crazyflie (or any) quadcopter task.

    Args:
        params: nominal :class:`~sixdof.envs.quad.QuadTaskParams` (kept; later env changes are not seen).
        gains: overrides of :meth:`analytic_gains` keys.

    Tolerances of the nominal scenarios: see the module docstring.
    """

    # tuning knobs (see sixdof.baselines.tuning): group -> {gain: exponent}
    SCALE_GROUPS = {
        "rate": {"rate_kp_rp": 1.0, "rate_ki_rp": 2.0, "rate_kp_yaw": 1.0, "rate_ki_yaw": 2.0},
        "attitude": {"att_kp_rp": 1.0, "att_kp_yaw": 1.0},
        "velocity": {"vel_kp_xy": 1.0, "vel_ki_xy": 2.0, "vel_kp_z": 1.0, "vel_ki_z": 2.0},
        "position": {"pos_kp_xy": 1.0, "pos_kp_z": 1.0},
    }

    # per-episode memories (None until the first observation after a reset; then float64 arrays)
    _yaw_sp: Any
    _vref_prev: Any
    _new: Any

    @classmethod
    def analytic_gains(cls, params: Any) -> dict[str, float]:
        v = params.vehicle
        ts = float(params.motor.tau[0] if np.ndim(params.motor.tau) else params.motor.tau) + float(params.dt)
        rate_kp = 1.0 / (2.0 * ts)
        vel_kp_xy = 1.0 / (8.0 * ts)
        vel_kp_z = 1.0 / (4.0 * ts)
        return {
            "rate_kp_rp": rate_kp, "rate_ki_rp": rate_kp / (8.0 * ts), "rate_kd_rp": 0.0,
            "rate_kp_yaw": 0.5 * rate_kp, "rate_ki_yaw": 0.5 * rate_kp / (8.0 * ts),
            "rate_tf": 2.0 * float(params.dt),  # s, derivative filter (used only if rate_kd_rp > 0)
            "att_kp_rp": 1.0 / (3.0 * ts), "att_kp_yaw": 0.5 / (3.0 * ts),
            "vel_kp_xy": vel_kp_xy, "vel_ki_xy": vel_kp_xy / (16.0 * ts), "vel_kd_xy": 0.0,
            "vel_kp_z": vel_kp_z, "vel_ki_z": vel_kp_z / (8.0 * ts), "vel_kd_z": 0.0,
            "vel_tf": 5.0 * float(params.dt),  # s
            "pos_kp_xy": vel_kp_xy / 2.0, "pos_kp_z": vel_kp_z / 2.0,
            "v_max_xy": 1.5 * float(v.arm_length / 0.046) ** 0.5,  # m/s, horizontal speed limit
            "v_max_z": 1.0,  # m/s
            "tilt_max": 0.5,  # rad, per-axis horizontal acceleration limit g tan(tilt_max)
            "rate_max_rp": 8.0, "rate_max_yaw": 3.0,  # rad/s, body-rate set-point limits
            "acc_ff": 1.0,  # 1: feed the reference acceleration (difference of obs 22-24) forward
        }

    def _build(self) -> None:
        p, g, v = self.params, self.gains, self.params.vehicle
        dt = self.dt
        self.control = p.control
        self.mass = float(v.mass)
        self.grav = float(v.gravity)
        self.J = np.asarray(v.inertia, dtype=np.float64)
        self.w_max = float(v.w_max)
        self.w2_min, self.w2_max = float(v.w_min) ** 2, float(v.w_max) ** 2
        self.k_T = float(v.k_T)
        # ISA density at the nominal target height (the env's thrust scales with it)
        from sixdof.dynamics.atmosphere import density_ratio

        sigma = float(density_ratio(float(v.ground_altitude) + float(p.target_height))) if v.isa_density else 1.0
        self.sigma = sigma
        A = np.asarray(allocation_matrix(v), dtype=np.float64) * sigma
        self.M = np.asarray(mixer_matrix(v), dtype=np.float64) / sigma  # w^2 = M [T, tau]
        self.T_max = float(np.sum(A[0]) * self.w2_max)
        # torque available around hover with the collective held: per-rotor w^2 margin
        w2_h = self.mass * self.grav / float(np.sum(A[0]))
        dw2 = min(w2_h - self.w2_min, self.w2_max - w2_h)
        tau_max = np.sum(np.abs(A[1:]), axis=1) * dw2
        alpha_max = tau_max / np.diag(self.J)
        # loops
        kv = lambda xy, z: np.array([xy, xy, z])  # noqa: E731
        self.pos_kp = kv(g["pos_kp_xy"], g["pos_kp_z"])
        a_xy = self.grav * np.tan(g["tilt_max"])
        a_up = 0.9 * self.T_max / self.mass - self.grav
        self.vel_pid = PID(kv(g["vel_kp_xy"], g["vel_kp_z"]), kv(g["vel_ki_xy"], g["vel_ki_z"]),
                           kv(g["vel_kd_xy"], g["vel_kd_z"]), dt, tf=g["vel_tf"],
                           u_min=np.array([-a_xy, -a_xy, -0.7 * self.grav]), u_max=np.array([a_xy, a_xy, a_up]),
                           anti_windup="clamp")
        self.att_kp = kv(g["att_kp_rp"], g["att_kp_yaw"])
        self.rate_max = kv(g["rate_max_rp"], g["rate_max_yaw"])
        if self.control == "ctbr":
            self.rate_max = np.minimum(self.rate_max, float(p.max_rate_cmd))
        self.rate_pid = PID(kv(g["rate_kp_rp"], g["rate_kp_yaw"]), kv(g["rate_ki_rp"], g["rate_ki_yaw"]),
                            kv(g["rate_kd_rp"], 0.0), dt, tf=g["rate_tf"], u_min=-alpha_max, u_max=alpha_max,
                            anti_windup="clamp")
        self.v_max = np.array([g["v_max_xy"], g["v_max_z"]])
        self.acc_ff = bool(g["acc_ff"] > 0.5)
        self.max_rate_cmd = float(p.max_rate_cmd)

    def reset(self, mask: Any = None) -> None:
        """Bumpless restart: integrators and filters cleared, derivative memories primed with the next
        measurement (no derivative kick), heading set-point re-captured from the next observation."""
        self.vel_pid.reset(mask=mask)
        self.rate_pid.reset(mask=mask)
        if mask is None:
            self._yaw_sp = None
            self._vref_prev = None
            self._new = None
        else:
            m = np.asarray(mask, dtype=bool)
            self._new = m if getattr(self, "_new", None) is None else (self._new | m)

    def _act(self, obs: np.ndarray) -> np.ndarray:
        g = self.gains
        ep, ev = obs[..., 0:3], obs[..., 3:6]
        R = obs[..., 6:15].reshape(obs.shape[:-1] + (3, 3))
        gyro, vref = obs[..., 15:18], obs[..., 22:25]
        yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
        if self._yaw_sp is None:
            self._yaw_sp = yaw * 1.0
            self._vref_prev = vref * 1.0
        if self._new is not None:  # sub-envs restarted (batched)
            self._yaw_sp = np.where(self._new, yaw, self._yaw_sp)
            self._vref_prev = np.where(self._new[..., None], vref, self._vref_prev)
            self._new = None
        # position -> velocity set-point (relative to the reference velocity)
        v_sp = -self.pos_kp * ep
        h = np.linalg.norm(v_sp[..., :2], axis=-1, keepdims=True)
        v_sp = np.concatenate([v_sp[..., :2] * np.minimum(1.0, self.v_max[0] / np.maximum(h, 1e-9)),
                               np.clip(v_sp[..., 2:], -self.v_max[1], self.v_max[1])], axis=-1)
        # velocity -> acceleration (world)
        a_ff = (vref - self._vref_prev) / self.dt if self.acc_ff else 0.0 * vref
        self._vref_prev = vref * 1.0
        a_cmd = self.vel_pid.update(v_sp, ev, ff=a_ff)
        F = self.mass * (a_cmd + np.array([0.0, 0.0, self.grav]))
        b3 = R[..., :, 2]
        T = np.clip(np.sum(F * b3, axis=-1), 0.0, 0.9 * self.T_max)
        # desired attitude
        b3d = _normalize(F)
        b1c = np.stack([np.cos(self._yaw_sp), np.sin(self._yaw_sp), 0.0 * self._yaw_sp], axis=-1)
        b2d = _normalize(_cross(b3d, b1c))
        b1d = _cross(b2d, b3d)
        Rd = np.stack([b1d, b2d, b3d], axis=-1)
        E = np.swapaxes(Rd, -1, -2) @ R - np.swapaxes(R, -1, -2) @ Rd
        e_R = 0.5 * np.stack([E[..., 2, 1], E[..., 0, 2], E[..., 1, 0]], axis=-1)
        w_sp = np.clip(-self.att_kp * e_R, -self.rate_max, self.rate_max)
        if self.control == "ctbr":
            a0 = T / (2.0 * self.k_T * self.w2_max) - 1.0
            return np.concatenate([a0[..., None], w_sp / self.max_rate_cmd], axis=-1)
        # body rate -> angular acceleration -> torque
        alpha = self.rate_pid.update(w_sp, gyro)
        Jw = gyro @ self.J.T
        tau = alpha @ self.J.T + _cross(gyro, Jw)
        return self._mix(T, tau)

    def _mix(self, T: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Rotor commands with torque priority: torques scaled into the feasible span, then the collective
        shifted (thrust sacrificed) so every w^2 lies in [w_min^2, w_max^2]."""
        w2_T = T[..., None] * self.M[:, 0]
        d = tau @ self.M[:, 1:].T
        span = np.max(d, axis=-1, keepdims=True) - np.min(d, axis=-1, keepdims=True)
        room = self.w2_max - self.w2_min
        d = d * np.minimum(1.0, room / np.maximum(span, 1e-12))
        w2 = w2_T + d
        hi = np.max(w2, axis=-1, keepdims=True) - self.w2_max
        lo = self.w2_min - np.min(w2, axis=-1, keepdims=True)
        w2 = w2 - np.maximum(hi, 0.0) + np.maximum(lo, 0.0)
        w2 = np.clip(w2, self.w2_min, self.w2_max)
        return 2.0 * w2 / self.w2_max - 1.0
