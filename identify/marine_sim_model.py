"""Simulation-error (multiple-shooting) marine model of the calibration loop: short windows simulated open
loop by the vehicle's one step function, compared with the measured states. No numerical differentiation.

Why: the equation-error :class:`~sixdof.identify.marine_model.MarineModel` compares the model's ``nu_dot``
with a differentiated noisy velocity; on rates (dp/dr) that is mostly noise, and a structurally different
plant is absorbed by parameters pinned at their bounds. Here every ``window`` seconds of a log start from the
measured state (low-pass smoothed), the vehicle step (:func:`sixdof.dynamics.auv.auv_step` /
:func:`sixdof.dynamics.rov.rov_step`, RK4, every effect inside) is run with the logged controls, and the
prediction is the simulated output at each fit sample: body velocity u, v, w [m/s] (as the DVL sees it, with
``velocity_bias``), rates p, q, r [rad/s], roll and pitch [rad] and depth z [m, NED down]. Short windows keep
the simulation near the data (an error cannot build up over minutes), long enough that slow effects
(buoyancy, current, damping) show in depth and velocity. The ``sensor_delay`` effect shifts the controls.

Same parameter layout and effect library as :class:`MarineModel` (the parameters are paths into the vehicle's
dynamics parameters, mapped by :func:`sixdof.identify.mapping.params_from_theta`), so a calibration from
either loads the same way (:func:`sixdof.identify.load`).
"""

from __future__ import annotations

import weakref
from typing import Any, Sequence

import numpy as np

from sixdof.identify.marine_model import MarineModel, delayed_rows
from sixdof.identify.model_data import ModelData, lowpass

__all__ = ["MarineSimModel", "marine_sim_data", "sim_data_from", "SIM_CHANNELS", "SIM_UNITS"]

SIM_CHANNELS = ("u", "v", "w", "p", "q", "r", "roll", "pitch", "depth")
SIM_UNITS = {"u": "m/s", "v": "m/s", "w": "m/s", "p": "rad/s", "q": "rad/s", "r": "rad/s", "roll": "rad",
             "pitch": "rad", "depth": "m"}


def _outputs(X: np.ndarray) -> np.ndarray:
    """The measured channels (N, 9) of 13-states X (N, 13): nu (6), roll, pitch (zyx Euler), depth z."""
    from sixdof.dynamics.rotations import quat_to_euler

    eul = np.asarray(quat_to_euler(X[:, 3:7].T))  # (3, N)
    return np.column_stack([X[:, 7:13], eul[0], eul[1], X[:, 2]])


def _window_mean_controls(U: np.ndarray, dt: float, t0: np.ndarray, h: float, S: int) -> np.ndarray:
    """Mean of the zero-order-held controls U (n, m) at native step dt over each sim step [t0 + i h,
    t0 + (i + 1) h), i < S, for every fit sample start t0 (K,): (K, S, m)."""
    n, m = U.shape
    tn = np.arange(n + 1) * dt
    C = np.concatenate([np.zeros((1, m)), np.cumsum(U * dt, axis=0)], axis=0)  # integral of the ZOH control
    edges = t0[:, None] + h * np.arange(S + 1)[None, :]
    edges = np.clip(edges, 0.0, tn[-1])
    Ce = np.stack([np.interp(edges.ravel(), tn, C[:, j]).reshape(edges.shape) for j in range(m)], axis=-1)
    width = np.maximum(np.diff(edges, axis=1), 1e-12)[..., None]
    out = np.diff(Ce, axis=1) / width
    # past the end of the log: hold the last control
    return np.where(np.diff(edges, axis=1)[..., None] > 1e-12, out, U[-1][None, None, :])


def marine_sim_data(X: np.ndarray, U: np.ndarray, dt: float, vehicle: str, *, window: float = 5.0,
                    rate: float = 10.0, sim_dt: float = 0.05, smooth_hz: float | None = 2.0,
                    source: str | None = None) -> ModelData:
    """:class:`ModelData` of :class:`MarineSimModel` from measured 13-states ``X`` (N, 13; NED/FRD) and controls
    ``U`` (N, m) at step ``dt`` [s] (one contiguous stretch).

    Fit samples every ``1/rate`` s; windows of ``window`` s (the tail shorter than a window is dropped), each a
    segment whose first sample is the simulation's initial state (not scored). The initial states are the
    measured ones low-pass filtered at ``smooth_hz`` [Hz] (zero phase; None: as measured); the controls of each fit interval are
    the means of the logged (zero-order-held) controls over ``round(1 / (rate sim_dt))`` equal sim steps."""
    from sixdof.dynamics.backend import check_array

    X = np.asarray(check_array("X", X), dtype=float)
    U = np.asarray(check_array("U", U), dtype=float)
    if X.ndim != 2 or X.shape[1] != 13:
        raise ValueError(f"X must be (N, 13), got {X.shape}")
    if U.ndim != 2 or U.shape[0] != X.shape[0]:
        raise ValueError(f"U must be (N, m) with N = {X.shape[0]} samples like X, got {U.shape}")
    for name, v in (("dt", dt), ("window", window), ("rate", rate), ("sim_dt", sim_dt)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be positive and finite, got {v!r}")
    if 1.0 / rate < dt * (1 - 1e-9):
        raise ValueError(f"rate {rate:g} Hz is above the log's own rate {1.0 / dt:g} Hz")
    n = X.shape[0]
    T = 1.0 / rate
    S = max(1, int(round(T / sim_dt)))
    L = int(round(window * rate))
    if L < 3:
        raise ValueError(f"window {window:g} s holds fewer than 3 fit samples at {rate:g} Hz")
    t_native = np.arange(n) * dt
    K = int(np.floor(t_native[-1] / T)) + 1  # fit samples inside the log
    J = K // L
    if J < 1:
        raise ValueError(f"log of {t_native[-1]:.1f} s is shorter than one {window:g} s window")
    K = J * L
    t_fit = np.arange(K) * T
    Xs = np.array(X, copy=True)
    # smoothed state for the window starts (velocities and depth; the quaternion as measured, renormalised)
    if smooth_hz is not None:
        Xs[:, 7:13] = lowpass(X[:, 7:13], [(0, n)], 1.0 / dt, smooth_hz)
        Xs[:, 0:3] = lowpass(X[:, 0:3], [(0, n)], 1.0 / dt, smooth_hz)
    Xf = np.stack([np.interp(t_fit, t_native, Xs[:, j]) for j in range(13)], axis=1)
    Xraw = np.stack([np.interp(t_fit, t_native, X[:, j]) for j in range(13)], axis=1)
    Xf[:, 3:7] = Xraw[:, 3:7] / np.linalg.norm(Xraw[:, 3:7], axis=1, keepdims=True)
    Uw = _window_mean_controls(U, dt, t_fit, T / S, S)  # (K, S, m)
    y = _outputs(Xraw)
    segs = [(j * L, (j + 1) * L) for j in range(J)]
    use = np.ones(K, dtype=bool)
    use[::L] = False  # the initial state of each window is given, not predicted
    regs = {f"u{i + 1}": Uw[:, 0, i] for i in range(U.shape[1])}
    for j, nm in enumerate(("u", "v", "w", "p", "q", "r")):
        regs[f"nu_{nm}"] = Xraw[:, 7 + j]
    return ModelData(y, {"x": Xf, "u": Uw, "t_rel": t_fit}, segs, rate, None, SIM_CHANNELS, dict(SIM_UNITS), t_fit,
                     regs, [{"file": source, "t0": 0.0, "t1": float(t_fit[-1]), "duration_s": float(K * T)}],
                     meta={"model": vehicle, "source": source, "warnings": [], "fit": "simulation",
                           "window_s": float(window), "sim_substeps": S, "window_samples": L},
                     use=use)


def sim_data_from(md: ModelData, **kw: Any) -> ModelData:
    """The :class:`MarineSimModel` data of a marine log already prepared for the equation-error model
    (:func:`sixdof.identify.marine_logs.marine_log_data` / ``marine_data``: bad data cut into segments):
    :func:`marine_sim_data` per segment (``kw`` passed on), concatenated; the file groups, sources, warnings
    and bad-data record are kept. Segments shorter than one window are dropped (raises
    :class:`~sixdof.identify.model_data.UnusableDataError` when none is left)."""
    from sixdof.identify.model_data import UnusableDataError, concat_data

    vehicle = md.meta.get("model", "auv")
    parts, groups = [], []
    for k, (a, b) in enumerate(md.segments):
        src = md.sources[k] if k < len(md.sources) else {}
        try:
            p = marine_sim_data(md.inputs["x"][a:b], md.inputs["u"][a:b], 1.0 / md.fs, vehicle,
                                source=src.get("file"), **kw)
        except ValueError:
            continue  # shorter than one window
        t0 = float(md.t[a])
        p.t = p.t + t0
        p.inputs["t_rel"] = p.inputs["t_rel"] + t0
        p.sources = [{**src, "t0": float(md.t[a]), "t1": float(md.t[b - 1])}]
        parts.append(p)
        groups.append(int(md.groups[a]))
    if not parts:
        raise UnusableDataError(md.meta.get("source"), "no stretch as long as one simulation window "
                                f"({kw.get('window', 5.0):g} s)")
    out = concat_data(parts)
    out.groups = np.concatenate([np.full(p.n, g) for p, g in zip(parts, groups)])
    meta = {k: v for k, v in md.meta.items() if k != "parts"}
    meta.update({k: parts[0].meta[k] for k in ("fit", "window_s", "sim_substeps", "window_samples")})
    out.meta = meta
    return out


class MarineSimModel(MarineModel):
    """Fossen 6-DoF marine model fitted by simulation error over short windows (multiple shooting with the
    window starts at the measured state); see the module docstring. Channels u, v, w [m/s], p, q, r [rad/s],
    roll, pitch [rad], depth [m]. Parameters and effects: those of :class:`MarineModel`."""

    kind = "marine"
    fit = "simulation"
    channels = SIM_CHANNELS
    units = dict(SIM_UNITS)

    #: the vehicle coefficients a calibration fits jointly from the start (step 1 of the loop): control
    #: effectiveness, hull lift and Munk moment, damping, added mass and the control-to-response delay, the
    #: terms where a real vehicle (or another simulator) differs structurally from the nominal model. A
    #: diagnosis keeps them at the calibrated values and adds effects as changes.
    STRUCTURAL = {"auv": ("fin_effectiveness_rudder", "fin_effectiveness_stern", "thrust_factor_1", "hull_lift_scale",
                          "munk_moment_scale", "damping_linear_scale", "damping_quadratic_scale", "added_mass_scale",
                          "sensor_delay"),
                  "rov": ("damping_linear_scale", "damping_quadratic_scale", "added_mass_scale", "sensor_delay")}

    def __init__(self, vehicle: str = "auv", params: Any = None):
        super().__init__(vehicle, params)
        self.nominal_free = list(self.STRUCTURAL[self.vehicle])
        self._sim: dict[tuple[int, int, float], Any] = {}
        self._warmed: set[tuple[int, int]] = set()  # (id of a compiled function, chunk size) already run
        self._chunk_cache: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
        self._last: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
        self._last_jac: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # data -> {theta bytes: {i: column}}

    #: loop settings the CLI uses for the marine vehicles (each least-squares iteration costs one simulation
    #: per free parameter; the fits start warm from the current estimate and stop at a relative cost change of
    #: 1e-4, far below what any selection test resolves; a cross-validation fold is one Gauss-Newton step
    #: from the fit, which costs one simulation instead of a refit: :func:`sixdof.identify.loop.cross_validate`).
    #: Calibration on two 300 s logs: about 630 simulations of 120 windows (3300 with refitted folds and
    #: ``fit_ftol`` 1e-8)
    LOOP_SETTINGS: dict[str, Any] = {"max_nfev": 15, "cv_nfev": 4, "screen_top": 3, "cv_method": "gauss_newton",
                                     "fit_ftol": 1e-4}

    #: windows are simulated in batches of this many (the last one padded to 1/8, 1/4, 1/2 or all of it), so
    #: logs of any length share a few compiled functions
    CHUNK_WINDOWS = 64
    SCAN_UNROLL = 1

    def _build_sim(self, L: int, S: int, h: float):
        import jax.numpy as jnp

        from sixdof.identify.quad_model import enable_x64

        jax = enable_x64()
        from sixdof.dynamics.marine_effects import measured_velocity, sensor_delay
        from sixdof.dynamics.rotations import quat_to_euler

        auv = self.vehicle == "auv"
        step_fn = self._mod.auv_step if auv else self._mod.rov_step
        const_fn = self._mod.auv_constants if auv else self._mod.rov_constants
        guard = {"finite_guard": True} if auv else {}

        def shift(Uf, d):
            # controls delayed by d [s] on the flat sim grid (linear interpolation; the first value held)
            return delayed_rows(Uf, d / h)

        def outputs(x, bias):
            eul = quat_to_euler(x[3:7])  # roll, pitch, yaw [rad]
            return jnp.concatenate([x[7:13] + bias, eul[:2], x[2:3]])

        def pred(theta, X0, Uw, Uprev):
            # X0 (J, 13) window starts as measured; Uw (J, L, S, m) sim-step controls; Uprev (D, m) the controls
            # before the chunk (for the delay shift)
            p = self.vehicle_params(theta)
            c = const_fn(p, jnp)
            bias = measured_velocity(jnp.zeros(6, dtype=X0.dtype), p)
            m = Uw.shape[-1]
            Uflat = jnp.concatenate([Uprev, Uw.reshape(-1, m)], axis=0)
            Uf = shift(Uflat, sensor_delay(p))[Uprev.shape[0]:].reshape(Uw.shape)
            x0 = jnp.concatenate([X0[:, :7], X0[:, 7:13] - bias[None, :]], axis=1)

            def window(x0w, Uww):
                def interval(x, u_s):
                    for k in range(S):
                        x = step_fn(x, u_s[k], p, h, consts=c, check=False, **guard)
                    return x, outputs(x, bias)

                _, ys = jax.lax.scan(interval, x0w, Uww[:-1], unroll=self.SCAN_UNROLL)
                return jnp.concatenate([outputs(x0w, bias)[None, :], ys], axis=0)

            return jax.vmap(window)(x0, Uf).reshape(-1, len(SIM_CHANNELS))

        return jax.jit(pred)

    def _chunks(self, data: ModelData) -> tuple[Any, list[tuple[Any, Any, Any, int]]]:
        """The compiled functions and the per-chunk arguments (X0, Uw, Uprev, number of real samples)."""
        from sixdof.dynamics.marine_effects import SENSOR_DELAY_MAX

        L = int(data.meta.get("window_samples", 0))
        S = int(data.meta.get("sim_substeps", 0))
        if data.meta.get("fit") != "simulation" or L < 2 or S < 1 or data.n % L:
            raise ValueError("MarineSimModel needs ModelData from marine_sim_data (simulation windows); got data "
                             f"with fit={data.meta.get('fit')!r}")
        h = 1.0 / (data.fs * S)
        key = (L, S, round(h, 12))
        if key not in self._sim:
            self._sim[key] = self._build_sim(L, S, h)
        cache = self._chunk_cache.get(data)
        if cache is None or cache[0] != key:
            J = data.n // L
            B = self.CHUNK_WINDOWS
            D = int(np.ceil(SENSOR_DELAY_MAX / h)) + 2
            m = data.inputs["u"].shape[-1]
            Uall = data.inputs["u"].reshape(-1, m)  # (J L S, m) flat sim-step controls
            X0all = data.inputs["x"][::L]
            Uwall = data.inputs["u"].reshape(J, L, S, m)
            chunks = []
            for j0 in range(0, J, B):
                j1 = min(J, j0 + B)
                X0 = X0all[j0:j1]
                Uw = Uwall[j0:j1]
                # the last chunk padded (copies of its last window, outputs dropped) to the next of B/8, B/4,
                # B/2, B windows: few compiled sizes, little wasted simulation
                size = next(b for b in (B // 8, B // 4, B // 2, B) if b >= j1 - j0)
                if j1 - j0 < size:
                    X0 = np.concatenate([X0, np.repeat(X0[-1:], size - (j1 - j0), axis=0)])
                    Uw = np.concatenate([Uw, np.repeat(Uw[-1:], size - (j1 - j0), axis=0)])
                a = j0 * L * S
                Uprev = Uall[max(0, a - D):a]
                if Uprev.shape[0] < D:  # before the log: hold its first control
                    first = Uall[a] if a == 0 else Uprev[0]
                    Uprev = np.concatenate([np.repeat(first[None, :], D - Uprev.shape[0], axis=0), Uprev])
                chunks.append((X0, Uw, Uprev, (j1 - j0) * L))
            cache = (key, chunks)
            self._chunk_cache[data] = cache
        return self._sim[key], cache[1]

    #: simulations run on this many threads (one compiled chunk each at a time; None: the CPU count, at most 8).
    #: Measured on the 2-core machine: 12 simulations of 120 windows took 36-42 ms each on 2 threads against
    #: 50-59 ms one after the other and 54-68 ms all dispatched at once (JAX's asynchronous dispatch queues them
    #: but did not run them side by side)
    SIM_THREADS: int | None = None
    _pool: Any = None

    @classmethod
    def _executor(cls) -> Any:
        import os
        from concurrent.futures import ThreadPoolExecutor

        n = cls.SIM_THREADS or min(8, os.cpu_count() or 1)
        key = (n, os.getpid())  # a forked child gets a pool of its own (the parent's threads are not in it)
        if MarineSimModel._pool is None or MarineSimModel._pool[0] != key:
            MarineSimModel._pool = (key, ThreadPoolExecutor(n, thread_name_prefix="marine-sim"))
        return MarineSimModel._pool[1]

    def _simulate(self, thetas: Sequence[np.ndarray], data: ModelData, strict: bool = True) -> list[Any]:
        """Predictions (N, C) for several parameter vectors, every (vector, chunk) simulation a task of a
        thread pool (:attr:`SIM_THREADS`; XLA releases the GIL, so they run side by side on the CPU cores). A
        diverged simulation raises FloatingPointError (``strict``) or gives None."""
        import jax.numpy as jnp

        f, chunks = self._chunks(data)

        def run(job: tuple[int, int]) -> np.ndarray:
            k, c = job
            X0, Uw, Up, n = chunks[c]
            return np.asarray(f(jnp.asarray(thetas[k]), X0, Uw, Up))[:n]

        jobs = [(k, c) for k in range(len(thetas)) for c in range(len(chunks))]
        done: dict[tuple[int, int], np.ndarray] = {}
        for c, (X0, *_rest) in enumerate(chunks):  # a chunk size not yet compiled: compile it once, here
            if (id(f), X0.shape[0]) not in self._warmed and jobs:
                done[(0, c)] = run((0, c))
                self._warmed.add((id(f), X0.shape[0]))
        todo = [j for j in jobs if j not in done]
        for j, y in zip(todo, self._executor().map(run, todo) if len(todo) > 1 else map(run, todo)):
            done[j] = y
        res = [done[j] for j in jobs]
        out: list[Any] = []
        for k in range(len(thetas)):
            y = np.concatenate(res[k * len(chunks):(k + 1) * len(chunks)])
            if not np.all(np.isfinite(y)):
                if strict:
                    raise FloatingPointError("the marine simulation diverged for these parameters")
                y = None
            out.append(y)
        return out

    def predict(self, theta: np.ndarray, data: ModelData) -> np.ndarray:
        th = np.asarray(theta, dtype=float)
        last = self._last.get(data)
        if last is not None and np.array_equal(last[0], th):
            return last[1].copy()
        y = self._simulate([th], data)[0]
        self._last[data] = (th.copy(), y)
        return y.copy()

    def predict_filtered(self, theta: np.ndarray, data: ModelData) -> np.ndarray:
        return self.predict(theta, data)  # outputs are states: nothing is differentiated or filtered

    def predict_filtered_many(self, thetas: Sequence[np.ndarray], data: ModelData) -> list[np.ndarray | None]:
        """:meth:`predict_filtered` of several parameter vectors, simulated concurrently; None for a diverged
        one (the loop's Gauss-Newton cross-validation evaluates its fold steps with it)."""
        return self._simulate([np.asarray(th, dtype=float) for th in thetas], data, strict=False)

    #: parameter vectors whose Jacobian columns are kept (per data set): the loop asks again for columns at a
    #: fit's estimate (its cross-validation, the next iteration's score test with more columns)
    JACOBIAN_CACHE = 6

    def jacobian(self, theta: np.ndarray, data: ModelData, names: Sequence[str]) -> np.ndarray:
        """d(prediction)/d(theta[names]) (N, C, p) by forward differences: one simulation per column (all
        dispatched at once), the base one reused from the last :meth:`predict`. On the CPU this is cheaper
        than forward-mode AD through the simulation (a JVP batch of 8 tangents cost ~9.5 simulations,
        measured on 120 windows of 5 s). Columns are cached per parameter vector (the last
        :attr:`JACOBIAN_CACHE` vectors): a column depends only on theta and its own parameter, so a repeated
        request (e.g. a cross-validation at a fit's estimate, whose last step computed them) or a request with
        more columns (the score test) simulates only the missing ones."""
        th = np.asarray(theta, dtype=float)
        idx = [int(i) for i in self.index(names)]
        key = th.tobytes()
        store = self._last_jac.get(data)
        if store is None:
            store = {}
            self._last_jac[data] = store
        cols = store.pop(key, None)
        if cols is None:
            cols = {}
        store[key] = cols  # most recently used last
        while len(store) > self.JACOBIAN_CACHE:
            store.pop(next(iter(store)))
        missing = [i for i in dict.fromkeys(idx) if i not in cols]
        if missing:
            base = self.predict(th, data)
            steps = self.difference_steps(th, missing)
            ys = self._simulate([t for t, _ in steps], data)
            for i, y, (_, h) in zip(missing, ys, steps):
                cols[i] = (y - base) / h
        if not idx:
            return np.zeros(self.predict(th, data).shape + (0,))
        return np.stack([cols[i] for i in idx], axis=-1)
