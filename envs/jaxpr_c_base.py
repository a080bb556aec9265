"""Shared pieces of the jaxpr -> C translator (:mod:`sixdof.envs.jaxpr_c`): C types and literals, the C
helper functions every translated function includes, the value representation and the scalar emitter."""

from __future__ import annotations

import math
import re
from typing import Any, Callable, Sequence

import numpy as np

__all__ = ["C_TYPES", "LANE_TYPES", "UnsupportedPrimitive", "Emitter"]

C_TYPES = {"float32": "float", "float64": "double", "int32": "int32_t", "uint32": "uint32_t", "int64": "int64_t",
           "uint64": "uint64_t", "int8": "int8_t", "uint8": "uint8_t", "int16": "int16_t", "uint16": "uint16_t",
           "bool": "uint8_t"}
#: lane mode (:mod:`sixdof.envs.jaxpr_c_lanes`): each value is a GCC vector of one element per sub-env; bool is a
#: 32-bit 0/1 lane so that it selects between 32-bit values. Only 32-bit dtypes have lanes.
LANE_TYPES = {"float32": "vf", "uint32": "vu", "int32": "vi", "bool": "vb"}
_BITS = {"int32": 32, "uint32": 32, "int64": 64, "uint64": 64, "int8": 8, "uint8": 8, "int16": 16, "uint16": 16}
_LIBM = {"sqrt": "sqrt", "exp": "exp", "log": "log", "sin": "sin", "cos": "cos", "tan": "tan", "asin": "asin",
         "acos": "acos", "atan": "atan", "sinh": "sinh", "cosh": "cosh", "tanh": "tanh", "expm1": "expm1",
         "log1p": "log1p", "floor": "floor", "ceil": "ceil", "erf": "erf", "erfc": "erfc", "cbrt": "cbrt",
         "exp2": "exp2", "asinh": "asinh", "acosh": "acosh", "atanh": "atanh"}
_COMPARE = {"eq": "==", "ne": "!=", "lt": "<", "le": "<=", "gt": ">", "ge": ">="}
_ARITH = {"add": "+", "sub": "-", "mul": "*"}
_INLINE = ("jit", "pjit", "closed_call", "core_call", "custom_jvp_call", "custom_vjp_call", "custom_vjp_call_jaxpr",
           "remat", "checkpoint", "custom_lin")

_PRELUDE = """#include <stdint.h>
#include <string.h>
#include <math.h>
static inline float sd_u2f(uint32_t u) { float f; memcpy(&f, &u, 4); return f; }
static inline uint32_t sd_f2u(float f) { uint32_t u; memcpy(&u, &f, 4); return u; }
static inline double sd_u2d(uint64_t u) { double f; memcpy(&f, &u, 8); return f; }
static inline uint64_t sd_d2u(double f) { uint64_t u; memcpy(&u, &f, 8); return u; }
static inline int32_t sd_i2f32(uint32_t u) { int32_t i; memcpy(&i, &u, 4); return i; }
/* Threefry-2x32, 20 rounds (Salmon et al. 2011, "Parallel random numbers: as easy as 1, 2, 3"; Random123), as
   JAX's threefry2x32 primitive: out = hash of the counter pair (x1, x2) under the key (k1, k2). */
static inline uint32_t sd_rotl(uint32_t v, int r) { return (v << r) | (v >> (32 - r)); }
static inline void sd_threefry2x32(uint32_t k1, uint32_t k2, uint32_t x1, uint32_t x2, uint32_t *out) {
  static const int rot[2][4] = {{13, 15, 26, 6}, {17, 29, 16, 24}};
  uint32_t ks[3] = {k1, k2, k1 ^ k2 ^ 0x1BD11BDAu};
  uint32_t a = x1 + ks[0], b = x2 + ks[1];
  for (int i = 0; i < 5; i++) {
    for (int j = 0; j < 4; j++) { a += b; b = sd_rotl(b, rot[i % 2][j]); b ^= a; }
    a += ks[(i + 1) % 3];
    b += ks[(i + 2) % 3] + (uint32_t)(i + 1);
  }
  out[0] = a; out[1] = b;
}
/* erfinv: Giles (2010), "Approximating the erfinv function", single-precision polynomials in w = -log(1 - x^2)
   (as XLA's f32 erf_inv; evaluated in double, then rounded); in double, that estimate refined by two Newton
   steps on erf (quadratic: ~1e-7 -> 1e-14 -> rounding). |x| = 1 gives +-inf, |x| > 1 NaN. */
static inline double sd_erfinv_giles(double x) {
  double w = -log1p(-x * x), p;
  if (w < 5.0) {
    w = w - 2.5;
    p = 2.81022636e-08; p = 3.43273939e-07 + p * w; p = -3.5233877e-06 + p * w; p = -4.39150654e-06 + p * w;
    p = 0.00021858087 + p * w; p = -0.00125372503 + p * w; p = -0.00417768164 + p * w; p = 0.246640727 + p * w;
    p = 1.50140941 + p * w;
  } else {
    w = sqrt(w) - 3.0;
    p = -0.000200214257; p = 0.000100950558 + p * w; p = 0.00134934322 + p * w; p = -0.00367342844 + p * w;
    p = 0.00573950773 + p * w; p = -0.0076224613 + p * w; p = 0.00943887047 + p * w; p = 1.00167406 + p * w;
    p = 2.83297682 + p * w;
  }
  return p * x;
}
static inline float sd_erfinvf(float x) {
  if (fabsf(x) >= 1.0f) return fabsf(x) == 1.0f ? x * INFINITY : NAN;
  return (float)sd_erfinv_giles((double)x);
}
static inline double sd_erfinv(double x) {
  if (fabs(x) >= 1.0) return fabs(x) == 1.0 ? x * INFINITY : NAN;
  double r = sd_erfinv_giles(x);
  for (int i = 0; i < 2; i++) r -= (erf(r) - x) / (1.1283791670955126 * exp(-r * r));
  return r;
}
"""


class UnsupportedPrimitive(NotImplementedError):
    """The traced function uses a primitive (or a form of one) that :func:`translate` has no C rule for."""


def _key_shape(aval: Any) -> tuple[int, ...]:
    """The trailing shape of a typed PRNG key's data (``(2,)`` for threefry), () for other dtypes."""
    impl = getattr(aval.dtype, "_impl", None)
    return tuple(impl.key_shape) if impl is not None else ()


def _dt(aval: Any) -> str:
    """The dtype name; "key" for typed PRNG keys (held as their uint32 data, shape + key_shape)."""
    if getattr(aval.dtype, "_impl", None) is not None:
        return "key"
    return str(np.dtype(aval.dtype))


def _shape(aval: Any) -> tuple[int, ...]:
    return tuple(aval.shape) + _key_shape(aval)


def _is_float(dt: str) -> bool:
    return dt in ("float32", "float64")


def _pick(dt: str, op: str) -> Callable[[str, str], str]:
    """max (op ">") or min ("<") of two C scalars; for floats NaN-propagating, as XLA's maximum/minimum."""
    if _is_float(dt):
        return lambda a, b: f"(({a} != {a} || {a} {op} {b}) ? {a} : {b})"
    return lambda a, b: f"({a} {op} {b} ? {a} : {b})"


def _literal(value: Any, dt: str) -> str:
    """A C literal for one scalar of dtype ``dt`` (exact: hex floats)."""
    if dt == "bool":
        return "1" if bool(value) else "0"
    if _is_float(dt):
        v = float(np.asarray(value, dtype=dt))
        suffix = "f" if dt == "float32" else ""
        cast = "(float)" if dt == "float32" else "(double)"
        if math.isnan(v):
            return f"{cast}NAN"
        if math.isinf(v):
            return f"{cast}INFINITY" if v > 0 else f"(-{cast}INFINITY)"
        return f"{v.hex()}{suffix}" if v >= 0 else f"(-{(-v).hex()}{suffix})"
    v = int(np.asarray(value, dtype=dt))
    ctype = C_TYPES[dt]
    if dt.startswith("u"):
        return f"(({ctype}){v}u{'ll' if _BITS[dt] == 64 else ''})"
    if v == -(2 ** (_BITS[dt] - 1)):
        return f"(({ctype})({v + 1}{'ll' if _BITS[dt] == 64 else ''} - 1))"
    return f"(({ctype}){v}{'ll' if _BITS[dt] == 64 else ''})"


class _Value:
    """An array value during translation: an object array of C scalar expressions and its dtype."""

    __slots__ = ("exprs", "dtype")

    def __init__(self, exprs: np.ndarray, dtype: str):
        self.exprs = exprs
        self.dtype = dtype


class _Uint32Aval:
    """A stand-in aval (shape, uint32) for rules called on a key's data."""

    def __init__(self, shape: tuple[int, ...]):
        self.shape, self.dtype = shape, np.dtype(np.uint32)



class Emitter:
    """Emits C statements for scalar expressions; the translator and its rule groups derive from it."""

    def __init__(self, lanes: int = 0) -> None:
        self.lanes = int(lanes)  # 0: scalar C; W: C++ on W-lane vectors (LANE_TYPES)
        self.lines: list[str] = []
        self.count = 0
        self._eqn: Any = None  # the equation being translated (rules that need its input avals)

    # -- emission ------------------------------------------------------------------------------------------
    def ctype(self, dt: str) -> str:
        """The C type of a value of dtype ``dt`` (a lane vector type in lane mode; literals keep C_TYPES)."""
        if not self.lanes:
            return C_TYPES[dt]
        if dt not in LANE_TYPES:
            raise UnsupportedPrimitive(f"lane code has no {dt} values (only {', '.join(LANE_TYPES)})")
        return LANE_TYPES[dt]

    def scalar(self, dt: str, expr: str) -> str:
        if _is_name_or_literal(expr):
            return expr
        name = f"v{self.count}"
        self.count += 1
        t = self.ctype(dt)
        # lane mode: sd_<type>() passes a vector through and broadcasts a scalar (a literal-only expression)
        self.lines.append(f"  const {t} {name} = {f'sd_{t}({expr})' if self.lanes else expr};")
        return name

    def elementwise(self, dt: str, fn: Callable[..., str], *operands: _Value) -> _Value:
        arrays = np.broadcast_arrays(*[o.exprs for o in operands])
        shape = arrays[0].shape
        out = np.empty(shape, dtype=object)
        for idx in np.ndindex(shape):
            out[idx] = self.scalar(dt, fn(*[a[idx] for a in arrays]))
        return _Value(out, dt)

    def run(self, jaxpr: Any, consts: Sequence[Any], args: Sequence[_Value]) -> list[_Value]:
        """Evaluate ``jaxpr`` on C values (the translator implements it)."""
        raise NotImplementedError

_NAME = re.compile(r"^[a-z]+\d+(_\d+)?(\[\d+\])?$")


def _is_name_or_literal(expr: str) -> bool:
    if _NAME.match(expr):
        return True
    return expr.startswith("0x") and " " not in expr or expr.startswith("((") and expr.count("(") == 2 and " " not in expr
