"""Translate a traced JAX function (its jaxpr) into one straight-line C function on scalars.

This is a compiler, not a model: it takes the jaxpr that :func:`jax.make_jaxpr` traces from the env's own jitted
step (the same functions of :mod:`sixdof.dynamics` the JAX and numpy backends run) and writes each array value
as C scalars, so a step on a handful of 3-vectors becomes a few thousand scalar statements with no kernel
launches and no allocation. Layout ops (slice, reshape, transpose, broadcast, concatenate, squeeze, stack, iota)
cost nothing at run time: they only re-index the scalars at translation time. ``scan`` with a static length is
unrolled; ``cond`` evaluates every branch and selects (the traced code is pure). A primitive without a rule
raises :class:`UnsupportedPrimitive` naming it.

Arithmetic follows IEEE single/double precision in program order (compile with ``-ffp-contract=off``, no
fast-math); transcendental functions come from the C library, so results agree with XLA's to a few ulps, not
bit for bit. Integer ops wrap as in XLA (uint32 hashing is exact); float -> int conversion saturates, NaN -> 0.

Entry point: :func:`translate` gives the C source of ``void NAME(void **in, void **out)``, reading the flattened
input leaves from ``in[i]`` and writing the flattened output leaves to ``out[j]`` (C arrays, row-major).
"""

from __future__ import annotations

import math
import re
from typing import Any, Callable, Sequence

import numpy as np

__all__ = ["translate", "UnsupportedPrimitive", "C_TYPES"]

C_TYPES = {"float32": "float", "float64": "double", "int32": "int32_t", "uint32": "uint32_t", "int64": "int64_t",
           "uint64": "uint64_t", "int8": "int8_t", "uint8": "uint8_t", "int16": "int16_t", "uint16": "uint16_t",
           "bool": "uint8_t"}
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


class _Translator:
    def __init__(self) -> None:
        self.lines: list[str] = []
        self.count = 0
        self._eqn: Any = None  # the equation being translated (rules that need its input avals)

    # -- emission ------------------------------------------------------------------------------------------
    def scalar(self, dt: str, expr: str) -> str:
        if _is_name_or_literal(expr):
            return expr
        name = f"v{self.count}"
        self.count += 1
        self.lines.append(f"  const {C_TYPES[dt]} {name} = {expr};")
        return name

    def elementwise(self, dt: str, fn: Callable[..., str], *operands: _Value) -> _Value:
        arrays = np.broadcast_arrays(*[o.exprs for o in operands])
        shape = arrays[0].shape
        out = np.empty(shape, dtype=object)
        for idx in np.ndindex(shape):
            out[idx] = self.scalar(dt, fn(*[a[idx] for a in arrays]))
        return _Value(out, dt)

    # -- jaxpr evaluation ----------------------------------------------------------------------------------
    def run(self, jaxpr: Any, consts: Sequence[Any], args: Sequence[_Value]) -> list[_Value]:
        env: dict[Any, _Value] = {}

        def read(v: Any) -> _Value:
            if hasattr(v, "val"):  # a Literal
                return self.constant(v.val, _dt(v.aval))
            return env[v]

        for var, c in zip(jaxpr.constvars, consts):
            env[var] = self.constant(c, str(np.asarray(c).dtype))
        for var, a in zip(jaxpr.invars, args):
            env[var] = a
        for eqn in jaxpr.eqns:
            ins = [read(v) for v in eqn.invars]
            outs = self.apply(eqn, ins)
            for var, val in zip(eqn.outvars, outs):
                if type(var).__name__ != "DropVar":
                    env[var] = val
        return [read(v) for v in jaxpr.outvars]

    def constant(self, value: Any, dt: str) -> _Value:
        arr = np.asarray(value)
        out = np.empty(arr.shape, dtype=object)
        for idx in np.ndindex(arr.shape):
            out[idx] = _literal(arr[idx], dt)
        return _Value(out, dt)

    def apply(self, eqn: Any, ins: list[_Value]) -> list[_Value]:
        name = eqn.primitive.name
        p = eqn.params
        out_avals = [v.aval for v in eqn.outvars]
        odt = _dt(out_avals[0]) if out_avals else "float32"
        if name in _INLINE:
            closed = p.get("jaxpr") or p.get("call_jaxpr") or p.get("fun_jaxpr")
            if closed is None:
                raise UnsupportedPrimitive(f"{name}: no inner jaxpr")
            inner = getattr(closed, "jaxpr", closed)
            return self.run(inner, getattr(closed, "consts", ()), ins[len(ins) - len(inner.invars):])
        rule = getattr(self, "p_" + name, None)
        self._eqn = eqn
        if rule is not None:
            res = rule(ins, p, out_avals)
            return res if isinstance(res, list) else [res]
        if name in _ARITH:
            op = _ARITH[name]
            return [self.elementwise(odt, lambda a, b: f"({a} {op} {b})", *ins)]
        if name in _COMPARE:
            op = _COMPARE[name]
            return [self.elementwise("bool", lambda a, b: f"({a} {op} {b})", *ins)]
        if name in _LIBM:
            fn = _LIBM[name] + ("f" if odt == "float32" else "")
            return [self.elementwise(odt, lambda a: f"{fn}({a})", *ins)]
        raise UnsupportedPrimitive(f"no C rule for primitive {name!r} ({eqn})")

    # -- elementwise rules ---------------------------------------------------------------------------------
    def p_div(self, ins, p, avals):
        dt = _dt(avals[0])
        if _is_float(dt):
            return self.elementwise(dt, lambda a, b: f"({a} / {b})", *ins)
        return self.elementwise(dt, lambda a, b: f"({b} != 0 ? {a} / {b} : ({C_TYPES[dt]})-1)", *ins)

    def p_rem(self, ins, p, avals):
        dt = _dt(avals[0])
        if _is_float(dt):
            return self._libm2("fmod", ins, avals)
        return self.elementwise(dt, lambda a, b: f"({b} != 0 ? {a} % {b} : {a})", *ins)

    def p_pow(self, ins, p, avals):
        return self._libm2("pow", ins, avals)

    def p_atan2(self, ins, p, avals):
        return self._libm2("atan2", ins, avals)

    def _libm2(self, name: str, ins, avals):
        dt = _dt(avals[0])
        fn = name + ("f" if dt == "float32" else "")
        return self.elementwise(dt, lambda a, b: f"{fn}({a}, {b})", *ins)

    def p_neg(self, ins, p, avals):
        return self.elementwise(_dt(avals[0]), lambda a: f"(-{a})", *ins)

    def p_abs(self, ins, p, avals):
        dt = _dt(avals[0])
        if _is_float(dt):
            fn = "fabsf" if dt == "float32" else "fabs"
            return self.elementwise(dt, lambda a: f"{fn}({a})", *ins)
        return self.elementwise(dt, lambda a: f"({a} < 0 ? -{a} : {a})", *ins)

    def p_sign(self, ins, p, avals):
        dt = _dt(avals[0])
        one = _literal(1, dt)
        return self.elementwise(dt, lambda a: f"({a} > 0 ? {one} : ({a} < 0 ? -{one} : {a}))", *ins)

    def p_max(self, ins, p, avals):
        return self.elementwise(_dt(avals[0]), _pick(_dt(avals[0]), ">"), *ins)

    def p_min(self, ins, p, avals):
        return self.elementwise(_dt(avals[0]), _pick(_dt(avals[0]), "<"), *ins)

    def p_clamp(self, ins, p, avals):
        lo, x, hi = ins
        return self.p_min([self.p_max([x, lo], p, avals), hi], p, avals)

    def p_rsqrt(self, ins, p, avals):
        dt = _dt(avals[0])
        fn = "sqrtf" if dt == "float32" else "sqrt"
        return self.elementwise(dt, lambda a: f"({_literal(1, dt)} / {fn}({a}))", *ins)

    def p_logistic(self, ins, p, avals):
        dt = _dt(avals[0])
        fn = "expf" if dt == "float32" else "exp"
        one = _literal(1, dt)
        return self.elementwise(dt, lambda a: f"({one} / ({one} + {fn}(-{a})))", *ins)

    def p_square(self, ins, p, avals):
        return self.elementwise(_dt(avals[0]), lambda a: f"({a} * {a})", *ins)

    def p_round(self, ins, p, avals):
        dt = _dt(avals[0])
        method = int(getattr(p.get("rounding_method", 0), "value", p.get("rounding_method", 0)))
        fn = ("rint" if method == 1 else "round") + ("f" if dt == "float32" else "")
        return self.elementwise(dt, lambda a: f"{fn}({a})", *ins)

    def p_erf_inv(self, ins, p, avals):
        dt = _dt(avals[0])
        fn = "sd_erfinvf" if dt == "float32" else "sd_erfinv"
        return self.elementwise(dt, lambda a: f"{fn}({a})", *ins)

    def p_is_finite(self, ins, p, avals):
        return self.elementwise("bool", lambda a: f"(isfinite({a}) ? 1 : 0)", *ins)

    def p_integer_pow(self, ins, p, avals):
        dt = _dt(avals[0])
        y = int(p["y"])
        (x,) = ins

        def power(a: str) -> str:  # binary exponentiation, as lax.integer_pow
            if y == 0:
                return _literal(1, dt)
            acc: str | None = None
            base, n = a, abs(y)
            while n:
                if n & 1:
                    acc = base if acc is None else self.scalar(dt, f"({acc} * {base})")
                n >>= 1
                if n:
                    base = self.scalar(dt, f"({base} * {base})")
            assert acc is not None
            return acc if y > 0 else f"({_literal(1, dt)} / {acc})"

        return self.elementwise(dt, power, x)

    def p_not(self, ins, p, avals):
        dt = _dt(avals[0])
        return self.elementwise(dt, (lambda a: f"(!{a})") if dt == "bool" else (lambda a: f"(({C_TYPES[dt]})~{a})"), *ins)

    def _bitwise(self, op: str, ins, avals):
        dt = _dt(avals[0])
        return self.elementwise(dt, lambda a, b: f"(({C_TYPES[dt]})({a} {op} {b}))", *ins)

    def p_and(self, ins, p, avals):
        return self._bitwise("&", ins, avals)

    def p_or(self, ins, p, avals):
        return self._bitwise("|", ins, avals)

    def p_xor(self, ins, p, avals):
        return self._bitwise("^", ins, avals)

    def p_shift_left(self, ins, p, avals):
        dt = _dt(avals[0])
        t, bits = C_TYPES[dt], _BITS[dt]
        u = "u" + t if not dt.startswith("u") else t
        return self.elementwise(dt, lambda a, b: f"(({u}){b} < {bits}u ? ({t})(({u}){a} << {b}) : ({t})0)", *ins)

    def p_shift_right_logical(self, ins, p, avals):
        dt = _dt(avals[0])
        t, bits = C_TYPES[dt], _BITS[dt]
        u = "u" + t if not dt.startswith("u") else t
        return self.elementwise(dt, lambda a, b: f"(({u}){b} < {bits}u ? ({t})(({u}){a} >> {b}) : ({t})0)", *ins)

    def p_shift_right_arithmetic(self, ins, p, avals):
        dt = _dt(avals[0])
        bits = _BITS[dt]
        return self.elementwise(dt, lambda a, b: f"({a} >> ((uint32_t){b} < {bits}u ? {b} : {bits - 1}))", *ins)

    def p_select_n(self, ins, p, avals):
        dt = _dt(avals[0])
        pred, cases = ins[0], ins[1:]
        if dt == "key":  # select whole keys: the predicate broadcast over the key data
            extra = _key_shape(avals[0])
            pred = _Value(pred.exprs.reshape(pred.exprs.shape + (1,) * len(extra)), pred.dtype)
            res = self.p_select_n([pred, *[_Value(c.exprs, "uint32") for c in cases]], p,
                                  [_Uint32Aval(_shape(avals[0]))])
            return _Value(res.exprs, "key")

        def pick(c: str, *xs: str) -> str:
            expr = xs[-1]
            for i in range(len(xs) - 2, -1, -1):
                expr = f"({c} == {i} ? {xs[i]} : {expr})" if pred.dtype != "bool" else f"({c} ? {xs[1]} : {xs[0]})"
            return expr

        return self.elementwise(dt, pick, pred, *cases)

    def p_convert_element_type(self, ins, p, avals):
        src, dst = ins[0].dtype, _dt(avals[0])
        t = C_TYPES[dst]
        if src == dst:
            return _Value(ins[0].exprs, dst)
        if dst == "bool":
            return self.elementwise(dst, lambda a: f"({a} != 0)", *ins)
        if _is_float(src) and not _is_float(dst):
            bits = _BITS[dst]
            lo = 0 if dst.startswith("u") else -(2 ** (bits - 1))
            hi = 2 ** bits - 1 if dst.startswith("u") else 2 ** (bits - 1) - 1
            return self.elementwise(dst, lambda a: (f"({a} != {a} ? ({t})0 : ({a} <= {float(lo)!r} ? {_literal(lo, dst)} : "
                                                    f"({a} >= {float(hi)!r} ? {_literal(hi, dst)} : ({t}){a})))"), *ins)
        return self.elementwise(dst, lambda a: f"(({t}){a})", *ins)

    def p_bitcast_convert_type(self, ins, p, avals):
        src, dst = ins[0].dtype, _dt(avals[0])
        fns = {("uint32", "float32"): "sd_u2f", ("float32", "uint32"): "sd_f2u", ("uint64", "float64"): "sd_u2d",
               ("float64", "uint64"): "sd_d2u", ("uint32", "int32"): "sd_i2f32", ("int32", "uint32"): "(uint32_t)"}
        if (src, dst) not in fns:
            raise UnsupportedPrimitive(f"bitcast_convert_type {src} -> {dst}")
        fn = fns[(src, dst)]
        return self.elementwise(dst, lambda a: f"{fn}({a})", *ins)

    # -- PRNG: typed keys are their uint32 data; the impl's own functions are traced per key ----------------
    def p_random_wrap(self, ins, p, avals):
        return _Value(ins[0].exprs, "key")

    def p_random_unwrap(self, ins, p, avals):
        return _Value(ins[0].exprs, "uint32")

    def p_threefry2x32(self, ins, p, avals):
        arrays = np.broadcast_arrays(*[i.exprs for i in ins])
        out1, out2 = np.empty(arrays[0].shape, dtype=object), np.empty(arrays[0].shape, dtype=object)
        for idx in np.ndindex(arrays[0].shape):
            name = f"t{self.count}"
            self.count += 1
            self.lines.append(f"  uint32_t {name}[2]; sd_threefry2x32({', '.join(a[idx] for a in arrays)}, {name});")
            out1[idx], out2[idx] = f"{name}[0]", f"{name}[1]"
        return [_Value(out1, "uint32"), _Value(out2, "uint32")]

    def p_iota_2x32_shape(self, ins, p, avals):
        """The row-major position of each element as a 64-bit count split in (high, low) uint32 words."""
        shape = tuple(p["shape"])
        hi, lo = np.empty(shape, dtype=object), np.empty(shape, dtype=object)
        for flat, idx in enumerate(np.ndindex(shape)):
            hi[idx], lo[idx] = _literal(flat >> 32, "uint32"), _literal(flat & 0xFFFFFFFF, "uint32")
        return [_Value(hi, "uint32"), _Value(lo, "uint32")]

    def _per_key(self, fn: Callable, keys: _Value, key_aval: Any, others: Sequence[_Value] = ()) -> _Value:
        """``fn(key_data, *others)`` traced once for one key and applied to every key of ``keys``."""
        import jax

        impl_shape = _key_shape(key_aval)
        batch = keys.exprs.shape[:keys.exprs.ndim - len(impl_shape)]
        specs = [jax.ShapeDtypeStruct(impl_shape, np.uint32)]
        specs += [jax.ShapeDtypeStruct((), np.dtype(o.dtype)) for o in others]
        closed = jax.make_jaxpr(fn)(*specs)
        res_dt = _dt(closed.jaxpr.outvars[0].aval)
        items = []
        for idx in np.ndindex(batch):
            args = [_Value(keys.exprs[idx], "uint32")]
            args += [_Value(np.asarray(np.broadcast_to(o.exprs, batch)[idx], dtype=object), o.dtype) for o in others]
            items.append(self.run(closed.jaxpr, closed.consts, args)[0].exprs)
        inner = closed.jaxpr.outvars[0].aval.shape
        out = np.empty(batch + tuple(inner), dtype=object)
        for k, idx in enumerate(np.ndindex(batch)):
            out[idx] = items[k]
        return _Value(out, res_dt)

    def _impl(self) -> Any:
        return self._eqn.invars[0].aval.dtype._impl

    def p_random_split(self, ins, p, avals):
        impl, shape = self._impl(), tuple(p["shape"])
        return _Value(self._per_key(lambda k: impl.split(k, shape), ins[0], self._eqn.invars[0].aval).exprs, "key")

    def p_random_fold_in(self, ins, p, avals):
        impl = self._impl()
        res = self._per_key(lambda k, m: impl.fold_in(k, m), ins[0], self._eqn.invars[0].aval, [ins[1]])
        return _Value(res.exprs, "key")

    def p_random_bits(self, ins, p, avals):
        impl, width, shape = self._impl(), int(p["bit_width"]), tuple(p["shape"])
        return self._per_key(lambda k: impl.random_bits(k, width, shape), ins[0], self._eqn.invars[0].aval)

    def p_optimization_barrier(self, ins, p, avals):
        return list(ins)

    def p_copy(self, ins, p, avals):
        return ins[0]

    p_copy_p = p_copy

    def p_stop_gradient(self, ins, p, avals):
        return ins[0]

    # -- layout rules (no code) ----------------------------------------------------------------------------
    def p_reshape(self, ins, p, avals):
        return _Value(np.reshape(ins[0].exprs, _shape(avals[0])), ins[0].dtype)

    def p_squeeze(self, ins, p, avals):
        return _Value(np.reshape(ins[0].exprs, _shape(avals[0])), ins[0].dtype)

    def p_expand_dims(self, ins, p, avals):
        return _Value(np.reshape(ins[0].exprs, _shape(avals[0])), ins[0].dtype)

    def p_broadcast_in_dim(self, ins, p, avals):
        shape, dims = tuple(p["shape"]), tuple(p["broadcast_dimensions"])
        extra = _key_shape(avals[0])
        shape, dims = shape + extra, dims + tuple(range(len(shape), len(shape) + len(extra)))
        x = ins[0].exprs
        expanded = [1] * len(shape)
        for i, d in enumerate(dims):
            expanded[d] = x.shape[i]
        return _Value(np.broadcast_to(x.reshape(expanded), shape).copy(), ins[0].dtype)

    def p_slice(self, ins, p, avals):
        strides = p.get("strides") or (1,) * len(p["start_indices"])
        idx = tuple(slice(s, e, st) for s, e, st in zip(p["start_indices"], p["limit_indices"], strides))
        return _Value(ins[0].exprs[idx], ins[0].dtype)

    def p_concatenate(self, ins, p, avals):
        return _Value(np.concatenate([i.exprs for i in ins], axis=int(p["dimension"])), _dt(avals[0]))

    def p_split(self, ins, p, avals):
        cuts = np.cumsum([int(n) for n in p["sizes"]])[:-1]
        return [_Value(part, ins[0].dtype) for part in np.split(ins[0].exprs, cuts, axis=int(p["axis"]))]

    def p_stack(self, ins, p, avals):
        return _Value(np.stack([i.exprs for i in ins], axis=int(p["axis"])), _dt(avals[0]))

    def p_transpose(self, ins, p, avals):
        perm = tuple(p["permutation"])
        perm += tuple(range(len(perm), ins[0].exprs.ndim))  # a key's data dims stay last
        return _Value(np.transpose(ins[0].exprs, perm), ins[0].dtype)

    def p_rev(self, ins, p, avals):
        return _Value(np.flip(ins[0].exprs, axis=tuple(p["dimensions"])), ins[0].dtype)

    def p_tile(self, ins, p, avals):
        return _Value(np.tile(ins[0].exprs, tuple(p["reps"])), ins[0].dtype)

    def p_iota(self, ins, p, avals):
        dt = _dt(avals[0])
        shape, dim = tuple(p["shape"]), int(p["dimension"])
        out = np.empty(shape, dtype=object)
        for idx in np.ndindex(shape):
            out[idx] = _literal(idx[dim], dt)
        return _Value(out, dt)

    def p_pad(self, ins, p, avals):
        x, fill = ins
        out = np.empty(avals[0].shape, dtype=object)
        out[...] = fill.exprs[()]
        config = p["padding_config"]
        if any(lo < 0 or hi < 0 for lo, hi, _ in config):
            raise UnsupportedPrimitive("pad with negative padding")
        idx = tuple(slice(lo, lo + (n - 1) * (interior + 1) + 1, interior + 1)
                    for (lo, hi, interior), n in zip(config, x.exprs.shape))
        out[idx] = x.exprs
        return _Value(out, x.dtype)

    # -- reductions and contractions -----------------------------------------------------------------------
    def _reduce(self, ins, p, avals, combine: Callable[[str, str], str]):
        dt = _dt(avals[0])
        x = ins[0].exprs
        axes = tuple(p["axes"])
        keep = [d for d in range(x.ndim) if d not in axes]
        moved = np.transpose(x, keep + list(axes)).reshape([x.shape[d] for d in keep] + [-1])
        out = np.empty(moved.shape[:-1], dtype=object)
        for idx in np.ndindex(out.shape):
            items = list(moved[idx])
            acc = items[0]
            for it in items[1:]:
                acc = self.scalar(dt, combine(acc, it))
            out[idx] = acc
        return _Value(out, dt)

    def p_reduce_sum(self, ins, p, avals):
        return self._reduce(ins, p, avals, lambda a, b: f"({a} + {b})")

    def p_reduce_prod(self, ins, p, avals):
        return self._reduce(ins, p, avals, lambda a, b: f"({a} * {b})")

    def p_reduce_max(self, ins, p, avals):
        return self._reduce(ins, p, avals, _pick(_dt(avals[0]), ">"))

    def p_reduce_min(self, ins, p, avals):
        return self._reduce(ins, p, avals, _pick(_dt(avals[0]), "<"))

    def p_reduce_and(self, ins, p, avals):
        return self._reduce(ins, p, avals, lambda a, b: f"({a} & {b})")

    def p_reduce_or(self, ins, p, avals):
        return self._reduce(ins, p, avals, lambda a, b: f"({a} | {b})")

    def p_dot_general(self, ins, p, avals):
        (lc, rc), (lb, rb) = p["dimension_numbers"]
        dt = _dt(avals[0])
        lhs, rhs = ins
        a, b = lhs.exprs, rhs.exprs
        if lhs.dtype != dt:
            a = self.p_convert_element_type([lhs], {}, avals).exprs
        if rhs.dtype != dt:
            b = self.p_convert_element_type([rhs], {}, avals).exprs
        lf = [d for d in range(a.ndim) if d not in lc and d not in lb]
        rf = [d for d in range(b.ndim) if d not in rc and d not in rb]
        a2 = np.transpose(a, list(lb) + lf + list(lc))
        b2 = np.transpose(b, list(rb) + rf + list(rc))
        nb, nlf, nrf = len(lb), len(lf), len(rf)
        kshape = a2.shape[nb + nlf:]
        out = np.empty(avals[0].shape, dtype=object)
        for idx in np.ndindex(out.shape):
            bi, li, ri = idx[:nb], idx[nb:nb + nlf], idx[nb + nlf:]
            terms = [f"({a2[bi + li + k]} * {b2[bi + ri + k]})" for k in np.ndindex(kshape)]
            acc = self.scalar(dt, terms[0]) if terms else _literal(0, dt)
            for t in terms[1:]:
                acc = self.scalar(dt, f"({acc} + {t})")
            out[idx] = acc
        return _Value(out, dt)

    def p_gather(self, ins, p, avals):
        """XLA gather with runtime indices: each element is a select over the positions an index can take
        (sizes here are a few elements, e.g. the row permutation of a 6x6 solve)."""
        x, idx = ins
        dn = p["dimension_numbers"]
        sizes = [int(v) for v in p["slice_sizes"]]
        offset_dims = [int(d) for d in dn.offset_dims]
        collapsed = {int(d) for d in dn.collapsed_slice_dims}
        start_map = [int(d) for d in dn.start_index_map]
        obd = [int(d) for d in getattr(dn, "operand_batching_dims", ())]
        sibd = [int(d) for d in getattr(dn, "start_indices_batching_dims", ())]
        fill = "fill" in str(p["mode"]).lower()
        dt = x.dtype
        shape = x.exprs.shape
        out_shape = tuple(avals[0].shape)
        batch_out = [d for d in range(len(out_shape)) if d not in offset_dims]
        offset_operand = [d for d in range(len(shape)) if d not in collapsed and d not in obd]
        ibatch = [d for d in range(idx.exprs.ndim - 1)]  # index_vector_dim is the last one
        out = np.empty(out_shape, dtype=object)
        for oi in np.ndindex(out_shape):
            bidx = tuple(oi[d] for d in batch_out)
            dyn: dict[int, str] = {}
            static = [0] * len(shape)
            for k, d in enumerate(start_map):
                dyn[d] = idx.exprs[bidx + (k,)]
            for od, sd in zip(obd, sibd):
                static[od] = bidx[ibatch.index(sd)]
            for j, d in enumerate(offset_operand):
                static[d] += oi[offset_dims[j]]
            out[oi] = self._lookup(x.exprs, dt, dyn, static, sizes, fill, p.get("fill_value"))
        return _Value(out, dt)

    def _lookup(self, x, dt, dyn, static, sizes, fill, fill_value):
        """x[start + offset] with dynamic starts ``dyn`` (dim -> C int expression) clamped, or filled when
        out of bounds (mode fill)."""
        dims = sorted(dyn)

        def build(level: int, index: list[int]) -> str:
            if level == len(dims):
                return x[tuple(index)]
            d = dims[level]
            hi = x.shape[d] - sizes[d]
            s = dyn[d]
            expr = None
            for v in range(hi, -1, -1):
                index[d] = static[d] + v
                leaf = build(level + 1, index)
                if expr is None:
                    expr = leaf
                else:
                    cmp = f"({s} <= {v})" if not fill and v == 0 else f"({s} == {v})"
                    expr = self.scalar(dt, f"({cmp} ? {leaf} : {expr})")
            index[d] = static[d]
            return expr  # type: ignore[return-value]

        value = build(0, list(static))
        if fill and dims:
            oob = " || ".join(f"({dyn[d]} < 0 || {dyn[d]} > {x.shape[d] - sizes[d]})" for d in dims)
            fv = _literal(fill_value if fill_value is not None else (np.nan if _is_float(dt) else 0), dt)
            value = self.scalar(dt, f"(({oob}) ? {fv} : {value})")
        return value

    # -- linear algebra (small, static sizes; the marine reset's mass-matrix solve) -------------------------
    def p_lu(self, ins, p, avals):
        """LU with partial pivoting (largest magnitude, first on ties, as LAPACK getrf): the packed LU, the
        pivot rows and the permutation, with the row swaps done by selects on the pivot index."""
        x = ins[0]
        dt = x.dtype
        fabs = "fabsf" if dt == "float32" else "fabs"
        batch = x.exprs.shape[:-2]
        n, m = x.exprs.shape[-2:]
        lu_out = np.empty(x.exprs.shape, dtype=object)
        piv_out = np.empty(batch + (min(n, m),), dtype=object)
        perm_out = np.empty(batch + (n,), dtype=object)
        for b in np.ndindex(batch):
            a = x.exprs[b].copy()
            perm = np.array([_literal(i, "int32") for i in range(n)], dtype=object)
            for k in range(min(n, m)):
                best, idx = self.scalar(dt, f"{fabs}({a[k, k]})"), _literal(k, "int32")
                for i in range(k + 1, n):
                    mag = self.scalar(dt, f"{fabs}({a[i, k]})")
                    better = self.scalar("bool", f"({mag} > {best})")
                    best = self.scalar(dt, f"({better} ? {mag} : {best})")
                    idx = self.scalar("int32", f"({better} ? {_literal(i, 'int32')} : {idx})")
                piv_out[b + (k,)] = idx
                rows = [a[k].copy()] + [a[i].copy() for i in range(k + 1, n)]
                prow = [perm[k]] + [perm[i] for i in range(k + 1, n)]
                for j in range(m):  # row k <- row idx; row idx <- old row k
                    new_k = rows[0][j]
                    for i in range(k + 1, n):
                        new_k = self.scalar(dt, f"({idx} == {i} ? {rows[i - k][j]} : {new_k})")
                    for i in range(k + 1, n):
                        a[i, j] = self.scalar(dt, f"({idx} == {i} ? {rows[0][j]} : {rows[i - k][j]})")
                    a[k, j] = new_k
                new_pk = prow[0]
                for i in range(k + 1, n):
                    new_pk = self.scalar("int32", f"({idx} == {i} ? {prow[i - k]} : {new_pk})")
                for i in range(k + 1, n):
                    perm[i] = self.scalar("int32", f"({idx} == {i} ? {prow[0]} : {prow[i - k]})")
                perm[k] = new_pk
                for i in range(k + 1, n):
                    lik = self.scalar(dt, f"({a[i, k]} / {a[k, k]})")
                    a[i, k] = lik
                    for j in range(k + 1, m):
                        a[i, j] = self.scalar(dt, f"({a[i, j]} - ({lik} * {a[k, j]}))")
            lu_out[b] = a
            perm_out[b] = perm
        return [_Value(lu_out, dt), _Value(piv_out, "int32"), _Value(perm_out, "int32")]

    def p_triangular_solve(self, ins, p, avals):
        """op(a) x = b (left_side) or x op(a) = b, by substitution; a is (..., n, n)."""
        a, b = ins
        dt = _dt(avals[0])
        lower, unit = bool(p["lower"]), bool(p["unit_diagonal"])
        left, trans = bool(p["left_side"]), bool(p["transpose_a"])
        out = np.empty(b.exprs.shape, dtype=object)
        for bi in np.ndindex(a.exprs.shape[:-2]):
            A = a.exprs[bi]
            B = b.exprs[bi]
            if trans:
                A, lower = A.T, not lower
            if not left:  # x A = b  <=>  A^T x^T = b^T
                A, B, lower = A.T, B.T, not lower
            n = A.shape[0]
            X = np.empty(B.shape, dtype=object)
            order = range(n) if lower else range(n - 1, -1, -1)
            for c in range(B.shape[1]):
                for i in order:
                    acc = B[i, c]
                    js = range(i) if lower else range(i + 1, n)
                    for j in js:
                        acc = self.scalar(dt, f"({acc} - ({A[i, j]} * {X[j, c]}))")
                    X[i, c] = acc if unit else self.scalar(dt, f"({acc} / {A[i, i]})")
            out[bi] = X if left else X.T
            lower = bool(p["lower"])
        return _Value(out, dt)

    def p_custom_linear_solve(self, ins, p, avals):
        lengths = p["const_lengths"]
        jaxprs = p["jaxprs"]
        start = lengths.matvec + lengths.vecmat
        consts = ins[start:start + lengths.solve]
        b = ins[lengths.matvec + lengths.vecmat + lengths.solve + lengths.transpose_solve:]
        solve = jaxprs.solve
        return self.run(solve.jaxpr, solve.consts, list(consts) + list(b))

    # -- control flow --------------------------------------------------------------------------------------
    def p_scan(self, ins, p, avals):
        length, nc, ncarry = int(p["length"]), int(p["num_consts"]), int(p["num_carry"])
        closed = p["jaxpr"]
        consts, carry, xs = ins[:nc], list(ins[nc:nc + ncarry]), ins[nc + ncarry:]
        ys: list[list[_Value]] = []
        order = range(length - 1, -1, -1) if p.get("reverse") else range(length)
        for i in order:
            x_i = [_Value(x.exprs[i], x.dtype) for x in xs]
            outs = self.run(closed.jaxpr, closed.consts, list(consts) + carry + x_i)
            carry, y = list(outs[:ncarry]), outs[ncarry:]
            ys.append(y)
        if p.get("reverse"):
            ys.reverse()
        stacked = []
        for j, aval in enumerate(avals[ncarry:]):
            if length:
                stacked.append(_Value(np.stack([y[j].exprs for y in ys]), ys[0][j].dtype))
            else:
                stacked.append(_Value(np.empty(aval.shape, dtype=object), _dt(aval)))
        return carry + stacked

    def p_cond(self, ins, p, avals):
        index, ops = ins[0], ins[1:]
        branches = [self.run(b.jaxpr, b.consts, list(ops)) for b in p["branches"]]
        outs = []
        for j, aval in enumerate(avals):
            cases = [br[j] for br in branches]
            if index.dtype == "bool":
                outs.append(self.p_select_n([index, *cases], {}, [aval]))
            else:
                idx = _Value(index.exprs, "int32")
                outs.append(self.p_select_n([idx, *cases], {}, [aval]))
        return outs


_NAME = re.compile(r"^[a-z]+\d+(\[\d+\])?$")


def _is_name_or_literal(expr: str) -> bool:
    if _NAME.match(expr):
        return True
    return expr.startswith("0x") and " " not in expr or expr.startswith("((") and expr.count("(") == 2 and " " not in expr


def translate(closed_jaxpr: Any, name: str = "sixdof_step") -> tuple[str, list[tuple[tuple[int, ...], str]],
                                                                  list[tuple[tuple[int, ...], str]]]:
    """C source of ``void name(void **in, void **out)`` computing ``closed_jaxpr``; with the (shape, dtype) of
    each input and each output leaf, in the jaxpr's flattened order."""
    jaxpr = closed_jaxpr.jaxpr
    tr = _Translator()
    in_specs = [(tuple(v.aval.shape), _dt(v.aval)) for v in jaxpr.invars]
    args = []
    header = []
    for i, (shape, dt) in enumerate(in_specs):
        header.append(f"  const {C_TYPES[dt]} *in{i} = (const {C_TYPES[dt]} *)in[{i}];")
        flat = np.array([f"in{i}[{k}]" for k in range(int(np.prod(shape, dtype=np.int64)))], dtype=object)
        args.append(_Value(flat.reshape(shape), dt))
    outs = tr.run(jaxpr, closed_jaxpr.consts, args)
    out_specs = []
    tail = []
    for j, val in enumerate(outs):
        dt = val.dtype
        out_specs.append((tuple(val.exprs.shape), dt))
        tail.append(f"  {C_TYPES[dt]} *out{j} = ({C_TYPES[dt]} *)out[{j}];")
        for k, e in enumerate(val.exprs.reshape(-1)):
            tail.append(f"  out{j}[{k}] = {e};")
    body = "\n".join(header + tr.lines + tail)
    src = f"{_PRELUDE}\nvoid {name}(void **in, void **out) {{\n{body}\n}}\n"
    return src, in_specs, out_specs
