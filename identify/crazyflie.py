"""Reader for Bitcraze Crazyflie uSD-card deck logs ("fixedFrequency" and event-triggered binary logs).

File layout (all little-endian)::

    byte 0          magic 0xBC
    uint16          version (1 or 2)
    uint16          number of event types
    per event type: uint16 id, NUL-terminated name, uint16 number of variables,
                    per variable a NUL-terminated "name(T)", T one Python struct format character
    records         uint16 event id, timestamp (v1: uint32 ms, v2: uint64 us), the event's variables packed
                    without padding; repeated to the end of the file less 4 bytes
    last 4 bytes    CRC32 (zlib) of every byte before them

Records are decoded with one numpy structured dtype per event type (``np.frombuffer``); when the file holds a
single event type (the usual fixedFrequency log) no Python loop over records runs at all.

Signal names: variables of the ``fixedFrequency`` event keep their firmware names (``motor.m1``,
``stateEstimate.z``); variables of other events are named ``<event>.<variable>``. Time is the firmware clock
(s since boot). All values are float64.

Unit handling (originals are kept; converted copies are added, see :data:`CONVERSIONS`):

* ``motor.mN`` / ``pwm.mN_pwm``: raw command 0..65535, unit "1"; added ``motor.mN_norm`` = raw / 65535.
* ``pm.vbatMV`` [mV]; added ``pm.vbat`` [V].
* ``stateEstimate.roll/pitch/yaw`` and ``controller.roll/pitch/yaw`` (desired attitude) [deg]; added
  ``<name>_rad`` [rad]. ``controller.rollRate/pitchRate/yawRate`` [deg/s]; added ``<name>_radps`` [rad/s].
* ``stateEstimate.ax/ay/az``, ``controller.accelz`` [g0] (the firmware logs accelerations in Gs; the
  state-estimate ones exclude gravity); added ``<name>_mps2`` [m/s^2].
* ``controller.r_roll/r_pitch/r_yaw``: gyro rates already in rad/s.

Frames: the Crazyflie world frame is x forward (take-off heading), y left, z up; ``stateEstimate.pitch`` uses
the legacy inverted sign (it is not logged in the CrazyPAD motor files).
"""

from __future__ import annotations

import functools
import re
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sixdof.identify.logs import FlightLog, LogFormatError, Signal

__all__ = [
    "MOTOR_USE",
    "CONTROLLER_USE",
    "CrazyflieEventType",
    "read_crazyflie_log",
    "parse_crazyflie_bytes",
    "parse_crazyflie_header",
    "parse_logging_config",
    "detect_kind",
    "encode_crazyflie_log",
]

MAGIC = 0xBC
COMMAND_FULL_SCALE = 65535.0

#: signals the "motor" use (motor-model / thrust calibration) needs
MOTOR_USE: tuple[str, ...] = (
    "motor.m1", "motor.m2", "motor.m3", "motor.m4", "pm.vbatMV",
    "stateEstimate.x", "stateEstimate.y", "stateEstimate.z",
    "stateEstimate.vx", "stateEstimate.vy", "stateEstimate.vz",
)
#: signals the "controller" use (controller-output / attitude calibration) needs
CONTROLLER_USE: tuple[str, ...] = (
    "stateEstimate.x", "stateEstimate.y", "stateEstimate.z",
    "controller.cmd_thrust", "controller.cmd_roll", "controller.cmd_pitch", "controller.cmd_yaw",
)

# struct format character -> numpy little-endian dtype
_TYPES = {
    "b": "i1", "B": "u1", "?": "?", "h": "<i2", "H": "<u2", "i": "<i4", "I": "<u4", "l": "<i4", "L": "<u4",
    "q": "<i8", "Q": "<u8", "e": "<f2", "f": "<f4", "d": "<f8",
}
_VAR_RE = re.compile(r"^(.+)\((.)\)$")

# name pattern -> unit of the logged value
_UNITS: list[tuple[re.Pattern[str], str]] = [
    (re.compile(r"^motor\.m\d$"), "1"),
    (re.compile(r"^pwm\.m\d_pwm$"), "1"),
    (re.compile(r"^pm\.vbatMV$"), "mV"),
    (re.compile(r"^pm\.vbat$"), "V"),
    (re.compile(r"^stateEstimate\.[xyz]$"), "m"),
    (re.compile(r"^stateEstimate\.v[xyz]$"), "m/s"),
    (re.compile(r"^stateEstimate\.a[xyz]$"), "g0"),
    (re.compile(r"^stateEstimate\.(roll|pitch|yaw)$"), "deg"),
    (re.compile(r"^stateEstimate\.q[wxyz]$"), "1"),
    (re.compile(r"^controller\.(cmd_thrust|cmd_roll|cmd_pitch|cmd_yaw|actuatorThrust|ctr_yaw)$"), "1"),
    (re.compile(r"^controller\.r_(roll|pitch|yaw)$"), "rad/s"),
    (re.compile(r"^controller\.accelz$"), "g0"),
    (re.compile(r"^controller\.(roll|pitch|yaw)$"), "deg"),
    (re.compile(r"^controller\.(rollRate|pitchRate|yawRate)$"), "deg/s"),
    (re.compile(r"^gyro\.[xyz]$"), "deg/s"),
    (re.compile(r"^acc\.[xyz]$"), "g0"),
    (re.compile(r"^activeMarkerModeChanged\.mode$"), "1"),
]

#: (pattern of an original name, suffix or new name, target unit, description) of the added converted signals
CONVERSIONS: list[tuple[re.Pattern[str], str, str]] = [
    (re.compile(r"^(motor\.m\d|pwm\.m\d_pwm)$"), "{name}_norm", "norm"),
    (re.compile(r"^pm\.vbatMV$"), "pm.vbat", "V"),
    (re.compile(r"^(stateEstimate|controller)\.(roll|pitch|yaw)$"), "{name}_rad", "rad"),
    (re.compile(r"^controller\.(rollRate|pitchRate|yawRate)$"), "{name}_radps", "rad/s"),
    (re.compile(r"^(stateEstimate\.a[xyz]|controller\.accelz)$"), "{name}_mps2", "m/s^2"),
]


def _unit_of(name: str) -> str:
    for pat, unit in _UNITS:
        if pat.match(name):
            return unit
    return "unknown"


@dataclass(frozen=True)
class CrazyflieEventType:
    """One event type of the header: id, name, variable names and struct types, and its record dtype."""

    id: int
    name: str
    variables: tuple[str, ...]
    types: tuple[str, ...]
    dtype: np.dtype

    @property
    def record_size(self) -> int:
        return int(self.dtype.itemsize)


@dataclass(frozen=True)
class CrazyflieHeader:
    version: int
    events: dict[int, CrazyflieEventType]
    data_offset: int  # byte where the first record starts

    @property
    def timestamp_dtype(self) -> str:
        return "<u4" if self.version == 1 else "<u8"

    @property
    def timestamp_scale(self) -> float:
        return 1e-3 if self.version == 1 else 1e-6


def _read_cstr(data: bytes, off: int, path: Any, what: str) -> tuple[str, int]:
    end = data.find(b"\0", off)
    if end < 0:
        raise LogFormatError(path, f"truncated header: unterminated {what} starting at byte {off}", off)
    try:
        return data[off:end].decode("ascii"), end + 1
    except UnicodeDecodeError:
        raise LogFormatError(path, f"corrupt header: non-ASCII {what} at byte {off}", off) from None


def parse_crazyflie_header(data: bytes, path: Any = None) -> CrazyflieHeader:
    """Parse the magic, version and event-type table; raise :class:`LogFormatError` on any problem."""
    if len(data) < 5:
        raise LogFormatError(path, f"file too short for a Crazyflie uSD log ({len(data)} bytes)", 0)
    if data[0] != MAGIC:
        raise LogFormatError(path, f"bad magic 0x{data[0]:02X} at byte 0 (expected 0x{MAGIC:02X})", 0)
    version, n_events = struct.unpack_from("<HH", data, 1)
    if version not in (1, 2):
        raise LogFormatError(path, f"unsupported version {version} (supported: 1, 2)", 1)
    ts_dtype = "<u4" if version == 1 else "<u8"
    off = 5
    events: dict[int, CrazyflieEventType] = {}
    for k in range(n_events):
        if off + 2 > len(data):
            raise LogFormatError(path, f"truncated header: event type {k} at byte {off}", off)
        (eid,) = struct.unpack_from("<H", data, off)
        ev_off = off
        off += 2
        name, off = _read_cstr(data, off, path, "event name")
        if off + 2 > len(data):
            raise LogFormatError(path, f"truncated header: variable count of event {name!r} at byte {off}", off)
        (n_vars,) = struct.unpack_from("<H", data, off)
        off += 2
        names: list[str] = []
        types: list[str] = []
        for _ in range(n_vars):
            v_off = off
            spec, off = _read_cstr(data, off, path, f"variable of event {name!r}")
            m = _VAR_RE.match(spec)
            if m is None:
                raise LogFormatError(path, f"corrupt header: variable {spec!r} at byte {v_off} is not 'name(T)'", v_off)
            vname, vtype = m.group(1), m.group(2)
            if vtype not in _TYPES:
                raise LogFormatError(
                    path, f"unsupported variable type {vtype!r} in {spec!r} at byte {v_off}", v_off
                )
            if vname in names:
                raise LogFormatError(path, f"corrupt header: variable {vname!r} twice in event {name!r}", v_off)
            names.append(vname)
            types.append(vtype)
        if eid in events:
            raise LogFormatError(path, f"corrupt header: event id {eid} defined twice (byte {ev_off})", ev_off)
        dtype = np.dtype(
            [("__id", "<u2"), ("__ts", ts_dtype)] + [(n, _TYPES[t]) for n, t in zip(names, types)]
        )
        events[eid] = CrazyflieEventType(eid, name, tuple(names), tuple(types), dtype)
    return CrazyflieHeader(version, events, off)


def _walk_records(data: bytes, hdr: CrazyflieHeader, start: int, end: int, path: Any):
    """Offsets of records in data[start:end] per event id. Returns (offsets, error) where error is
    (offset, message) for the first record that is truncated or has an unknown id, else None."""
    sizes = {eid: ev.record_size for eid, ev in hdr.events.items()}
    offsets: dict[int, list[int]] = {eid: [] for eid in sizes}
    off = start
    unpack = struct.Struct("<H").unpack_from
    while off < end:
        if end - off < 2:
            return offsets, (off, f"truncated record at byte {off}: {end - off} byte(s) left, not even an event id")
        (eid,) = unpack(data, off)
        size = sizes.get(eid)
        if size is None:
            return offsets, (off, f"unknown event id {eid} (0x{eid:04X}) at byte {off}; header defines "
                                  f"{sorted(sizes)}")
        if off + size > end:
            name = hdr.events[eid].name
            return offsets, (off, f"truncated record at byte {off}: event {name!r} (id {eid}) needs {size} bytes, "
                                  f"only {end - off} remain")
        offsets[eid].append(off)
        off += size
    return offsets, None


def _decode(data: bytes, hdr: CrazyflieHeader, start: int, end: int, path: Any):
    """Structured arrays per event id for records in data[start:end], or an error tuple."""
    # fast path: one event type, fixed size, ids all equal
    if end > start + 2:
        (first_id,) = struct.unpack_from("<H", data, start)
        ev = hdr.events.get(first_id)
        if ev is not None and (end - start) % ev.record_size == 0:
            n = (end - start) // ev.record_size
            arr = np.frombuffer(data, dtype=ev.dtype, count=n, offset=start)
            if np.all(arr["__id"] == first_id):
                out = {eid: np.zeros(0, dtype=e.dtype) for eid, e in hdr.events.items()}
                out[first_id] = arr
                return out, None
    offsets, err = _walk_records(data, hdr, start, end, path)
    out = {}
    buf = np.frombuffer(data, dtype=np.uint8)
    for eid, offs in offsets.items():
        ev = hdr.events[eid]
        if not offs:
            out[eid] = np.zeros(0, dtype=ev.dtype)
            continue
        idx = (np.asarray(offs, dtype=np.int64)[:, None] + np.arange(ev.record_size)[None, :]).ravel()
        out[eid] = np.frombuffer(buf[idx].tobytes(), dtype=ev.dtype)
    return out, err


def _signal_name(event: str, var: str) -> str:
    return var if event == "fixedFrequency" else f"{event}.{var}"


def detect_kind(names) -> str:
    """'motor' if all of :data:`MOTOR_USE` are present, 'controller' if :data:`CONTROLLER_USE` are
    (and no motor.* signal), else 'partial-motor', 'partial-controller' or 'unknown'."""
    names = set(names)
    if all(n in names for n in MOTOR_USE):
        return "motor"
    has_motor = any(n.startswith("motor.") for n in names)
    if all(n in names for n in CONTROLLER_USE) and not has_motor:
        return "controller"
    if has_motor:
        return "partial-motor"
    if any(n.startswith("controller.") for n in names):
        return "partial-controller"
    return "unknown"


# ------------------------------------------------------------------------------------ logging config
def parse_logging_config(path: str | Path) -> dict[str, Any]:
    """Parse a uSD-deck ``config.txt`` (the CrazyPAD ``logging_config_*.txt``).

    Returns {"version", "buffer_size", "file_name", "enable_on_startup", "events": {event: {"frequency",
    "mode", "variables": [...]}}} (frequency/mode only for fixedFrequency).
    """
    return dict(_parse_logging_config_cached(str(Path(path).resolve()), Path(path).stat().st_mtime_ns))


@functools.lru_cache(maxsize=32)
def _parse_logging_config_cached(path: str, _mtime: int) -> dict[str, Any]:
    lines = []
    for raw in Path(path).read_text(encoding="utf-8", errors="replace").splitlines():
        s = raw.split("#", 1)[0].strip()
        if s:
            lines.append(s)
    if len(lines) < 4:
        raise ValueError(f"{path}: logging config too short ({len(lines)} non-comment lines, need >= 4)")
    try:
        cfg: dict[str, Any] = {
            "version": int(lines[0]),
            "buffer_size": int(lines[1]),
            "file_name": lines[2],
            "enable_on_startup": int(lines[3]),
            "events": {},
        }
    except ValueError as exc:
        raise ValueError(f"{path}: malformed logging config header: {exc}") from None
    cur: dict[str, Any] | None = None
    pending_numbers = 0
    for s in lines[4:]:
        if s.startswith("on:"):
            cur = {"variables": []}
            name = s[3:]
            cfg["events"][name] = cur
            pending_numbers = 2 if name == "fixedFrequency" else 0
            continue
        if cur is None:
            raise ValueError(f"{path}: variable {s!r} before any 'on:<event>' line")
        if pending_numbers:
            key = "frequency" if pending_numbers == 2 else "mode"
            cur[key] = int(s)
            pending_numbers -= 1
            continue
        cur["variables"].append(s)
    return cfg


def _find_config(path: Path, drone: str | None, kind: str) -> Path | None:
    if drone is None:
        return None
    for parent in list(path.parents)[:4]:
        cand = parent / f"logging_config_{drone}_{kind}.txt"
        if cand.is_file():
            return cand
    return None


# -------------------------------------------------------------------------------------------- reader
def parse_crazyflie_bytes(
    data: bytes,
    path: str | Path | None = None,
    *,
    verify_crc: bool = True,
    allow_truncated: bool = False,
    convert_units: bool = True,
) -> FlightLog:
    """Decode a Crazyflie uSD log held in memory; see :func:`read_crazyflie_log`."""
    hdr = parse_crazyflie_header(data, path)
    warnings: list[str] = []
    start = hdr.data_offset
    body_end = len(data) - 4
    if body_end < start:
        raise LogFormatError(path, f"truncated file: {len(data)} bytes, header ends at byte {start} and the "
                                   "4-byte CRC is missing", len(data))
    stored = struct.unpack_from("<I", data, body_end)[0]
    computed = zlib.crc32(memoryview(data)[:body_end]) & 0xFFFFFFFF
    crc_ok = stored == computed
    records, err = _decode(data, hdr, start, body_end, path)
    truncated = False
    if err is not None:
        off, msg = err
        crc_note = "CRC32 also mismatches" if not crc_ok else "CRC32 matches"
        if not allow_truncated or not msg.startswith("truncated"):
            raise LogFormatError(path, f"{msg} ({crc_note}; file is {len(data)} bytes)", off)
        # the file was cut off: there is no CRC, records run to the end of the file
        records, err2 = _decode(data, hdr, start, len(data), path)
        if err2 is not None and not err2[1].startswith("truncated"):
            raise LogFormatError(path, err2[1], err2[0])
        dropped_at = err2[0] if err2 else None
        truncated = True
        warnings.append(
            f"file truncated: the partial final record at byte {dropped_at} was dropped; no CRC to check"
            if dropped_at is not None else "file truncated: no CRC at the end, CRC not checked"
        )
    elif verify_crc and not crc_ok:
        raise LogFormatError(path, f"CRC mismatch: stored 0x{stored:08X}, computed 0x{computed:08X} over bytes "
                                   f"0..{body_end - 1}", body_end)
    elif not crc_ok:
        warnings.append(f"CRC mismatch (stored 0x{stored:08X}, computed 0x{computed:08X}) ignored (verify_crc=False)")

    p = Path(path) if path is not None else None
    drone = None
    folder_kind = None
    condition = None
    if p is not None:
        m = re.match(r"^(E\d+)_", p.name)
        drone = m.group(1) if m else None
        parts = p.parts
        if len(parts) >= 3 and parts[-3] in ("motor", "controller"):
            folder_kind, condition = parts[-3], parts[-2]

    log = FlightLog(source=str(path) if path is not None else None,
                    vehicle=f"crazyflie:{drone}" if drone else "crazyflie")
    meta = log.metadata
    meta.update({
        "format": "crazyflie-usd",
        "version": hdr.version,
        "timestamp_unit": "ms" if hdr.version == 1 else "us",
        "header_size": hdr.data_offset,
        "event_types": {ev.id: {"name": ev.name, "variables": [f"{v}({t})" for v, t in zip(ev.variables, ev.types)],
                                "record_size": ev.record_size} for ev in hdr.events.values()},
        "record_counts": {},
        "rates": {},
        "crc": "ok" if crc_ok else ("not checked (truncated)" if truncated else "mismatch"),
        "truncated": truncated,
        "drone": drone,
        "condition": condition,
        "folder_kind": folder_kind,
        "conversions": [],
    })
    for w in warnings:
        log.warn(w)

    for eid, ev in hdr.events.items():
        arr = records[eid]
        meta["record_counts"][ev.name] = int(arr.shape[0])
        if arr.shape[0] == 0:
            continue
        t = arr["__ts"].astype(np.float64) * hdr.timestamp_scale
        d = np.diff(t)
        if d.size and not np.all(d > 0):
            # keep a record only if its timestamp exceeds every earlier one
            prev_max = np.maximum.accumulate(t)
            keep = np.concatenate([[True], t[1:] > prev_max[:-1]])
            log.warn(f"event {ev.name!r}: {int((~keep).sum())} record(s) with non-increasing timestamps dropped")
            arr, t = arr[keep], t[keep]
        meta["rates"][ev.name] = float((t.size - 1) / (t[-1] - t[0])) if t.size > 1 else float("nan")
        if ev.name == "fixedFrequency" and t.size > 1:
            dt = np.diff(t)
            meta["fixed_frequency"] = {"median_dt_s": float(np.median(dt)), "max_dt_s": float(dt.max()),
                                       "n_records": int(t.size), "t_start": float(t[0]), "t_end": float(t[-1])}
        for var in ev.variables:
            name = _signal_name(ev.name, var)
            vals = arr[var].astype(np.float64)
            unit = _unit_of(name)
            log.add(Signal(name, t, vals, unit))
            if convert_units:
                for pat, fmt, target in CONVERSIONS:
                    if not pat.match(name):
                        continue
                    new = fmt.format(name=name)
                    if target == "norm":
                        conv = vals / COMMAND_FULL_SCALE
                        log.add(Signal(new, t, conv, "1"))
                        meta["conversions"].append(f"{name} [raw 0..65535] -> {new} [1] (/65535)")
                    else:
                        log.add(Signal(new, t, log.signals[name].to(target).values, target))
                        meta["conversions"].append(f"{name} [{unit}] -> {new} [{target}]")
                    break

    names = [n for n in log.names()]
    kind = detect_kind(names)
    meta["kind"] = kind
    if folder_kind is not None and kind != folder_kind:
        use = MOTOR_USE if folder_kind == "motor" else CONTROLLER_USE
        miss = [n for n in use if n not in log.signals]
        log.warn(f"file is filed under {folder_kind}/ but its records are {kind}-type; missing for the "
                 f"{folder_kind} use: {', '.join(miss) if miss else 'nothing'}")
    if kind == "motor" and "stateEstimate.yaw" not in log.signals:
        log.warn("stateEstimate.yaw not logged in this file")
    _quality_checks(log)
    # compare with the logging configuration shipped next to the data, if any
    if p is not None and folder_kind is not None:
        cfg_path = _find_config(p, drone, folder_kind)
        if cfg_path is not None:
            try:
                cfg = parse_logging_config(cfg_path)
            except ValueError as exc:
                log.warn(f"logging config {cfg_path} unreadable: {exc}")
            else:
                ff = cfg["events"].get("fixedFrequency", {})
                cfg_vars = ff.get("variables", [])
                ev_ff = next((e for e in hdr.events.values() if e.name == "fixedFrequency"), None)
                file_vars = list(ev_ff.variables) if ev_ff else []
                miss = [v for v in cfg_vars if v not in file_vars]
                extra = [v for v in file_vars if v not in cfg_vars]
                meta["logging_config"] = {"path": str(cfg_path), "frequency_hz": ff.get("frequency"),
                                          "mode": ff.get("mode"), "missing_in_file": miss, "extra_in_file": extra}
                if miss or extra:
                    log.warn(f"variables differ from {cfg_path.name}: missing {miss or 'none'}, extra {extra or 'none'}")
    return log


#: plausibility bounds of the position estimate for an indoor flight [m]
POSITION_BOUNDS = {"stateEstimate.x": (-10.0, 10.0), "stateEstimate.y": (-10.0, 10.0), "stateEstimate.z": (-0.5, 5.0)}


def _longest_run(mask: np.ndarray, t: np.ndarray) -> float:
    """Longest duration [s] of consecutive True samples."""
    if not mask.any():
        return 0.0
    m = np.concatenate([[0], mask.astype(np.int8), [0]])
    d = np.diff(m)
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1
    return float(np.max(t[ends] - t[starts]))


def _quality_checks(log: FlightLog) -> None:
    """Flag flights a calibration must not use blindly: diverged position estimate, inverted vehicle."""
    q: dict[str, Any] = {"plausible": True}
    for name, (lo, hi) in POSITION_BOUNDS.items():
        s = log.signals.get(name)
        if s is None or not len(s):
            continue
        vmin, vmax = float(np.min(s.values)), float(np.max(s.values))
        if vmin < lo or vmax > hi:
            q["plausible"] = False
            q.setdefault("position_out_of_bounds", {})[name] = (vmin, vmax)
    if "position_out_of_bounds" in q:
        spans = ", ".join(f"{n} in [{a:.2f}, {b:.2f}] m" for n, (a, b) in q["position_out_of_bounds"].items())
        log.warn(f"implausible position estimate ({spans}): estimator diverged or the vehicle crashed")
    acc = log.signals.get("controller.accelz")  # body-z specific force [g0]: about +1 upright, -1 inverted
    if acc is not None and len(acc):
        inv = _longest_run(acc.values < -0.5, acc.t)
        if inv > 0.2:
            q["plausible"] = False
            q["inverted_s"] = inv
            log.warn(f"vehicle inverted for {inv:.1f} s (controller.accelz < -0.5 g): flipped / crashed")
    roll = log.signals.get("stateEstimate.roll")
    if roll is not None and len(roll):
        inv = _longest_run(np.abs(roll.values) > 90.0, roll.t)
        if inv > 0.2:
            q["plausible"] = False
            q["inverted_s"] = max(inv, q.get("inverted_s", 0.0))
            log.warn(f"vehicle inverted for {inv:.1f} s (|stateEstimate.roll| > 90 deg): flipped / crashed")
    log.metadata["quality"] = q


def read_crazyflie_log(
    path: str | Path,
    *,
    verify_crc: bool = True,
    allow_truncated: bool = False,
    convert_units: bool = True,
) -> FlightLog:
    """Read a Crazyflie uSD-card log (``.bin``) into a :class:`FlightLog`.

    ``verify_crc``: a CRC32 mismatch raises :class:`LogFormatError` (else it is only a warning).
    ``allow_truncated``: a file whose final record is cut off (no CRC) is accepted, the partial record is
    dropped and a warning is put in ``metadata["warnings"]``; by default it raises :class:`LogFormatError`
    naming the byte offset of the partial record. (A file cut exactly at a record boundary + 4 bytes cannot
    be told from a complete one except by its CRC.)
    ``convert_units``: add the converted signals listed in the module docstring.

    ``metadata``: format, version, event_types, record_counts, rates [Hz] per event, kind ('motor',
    'controller', 'partial-motor', ...), drone ('E8'), condition and folder_kind (from the CrazyPAD folder
    layout), crc, conversions, logging_config comparison, quality ({"plausible": bool, ...}: position
    estimate within :data:`POSITION_BOUNDS`, vehicle not inverted), warnings.
    """
    p = Path(path)
    data = p.read_bytes()
    return parse_crazyflie_bytes(data, p, verify_crc=verify_crc, allow_truncated=allow_truncated,
                                 convert_units=convert_units)


# -------------------------------------------------------------------------------------------- writer
def encode_crazyflie_log(
    events: list[tuple[int, str, list[tuple[str, str]]]],
    records: list[tuple[int, int, tuple]],
    version: int = 2,
) -> bytes:
    """Build a uSD log in memory (for tests and simulators).

    ``events``: [(id, name, [(var_name, struct_char), ...])]; ``records``: [(event_id, timestamp, values)]
    with the timestamp in ms (version 1) or us (version 2). The CRC32 is appended.
    """
    out = bytearray([MAGIC])
    out += struct.pack("<HH", version, len(events))
    fmts = {}
    for eid, name, vars_ in events:
        out += struct.pack("<H", eid) + name.encode("ascii") + b"\0" + struct.pack("<H", len(vars_))
        for vname, vtype in vars_:
            out += f"{vname}({vtype})".encode("ascii") + b"\0"
        fmts[eid] = "<H" + ("I" if version == 1 else "Q") + "".join(t for _, t in vars_)
    for eid, ts, vals in records:
        out += struct.pack(fmts[eid], eid, ts, *vals)
    out += struct.pack("<I", zlib.crc32(bytes(out)) & 0xFFFFFFFF)
    return bytes(out)
