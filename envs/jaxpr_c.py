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

import re
from typing import Any, Callable, Sequence

import numpy as np

from sixdof.envs.jaxpr_c_base import (_ARITH, _BITS, _COMPARE, _INLINE, _LIBM, _PRELUDE, C_TYPES, UnsupportedPrimitive,
                                      _dt, _is_float, _key_shape, _literal, _pick, _shape, _Uint32Aval, _Value)
from sixdof.envs.jaxpr_c_rules import StructuredRules

__all__ = ["translate", "UnsupportedPrimitive", "C_TYPES"]


class _Translator(StructuredRules):
    """A jaxpr evaluated on C scalar expressions (see the module docstring)."""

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
        return self.elementwise(dt, lambda a, b: f"({b} != 0 ? {a} / {self._nonzero(b, dt)} : ({C_TYPES[dt]})-1)", *ins)

    def _nonzero(self, b: str, dt: str) -> str:
        """The divisor ``b`` of an integer division; in lane mode 1 in the lanes where it is 0 (the lanes compute
        every case before selecting, and a lane dividing by zero would trap)."""
        return f"({b} != 0 ? {b} : {_literal(1, dt)})" if self.lanes else b

    def p_rem(self, ins, p, avals):
        dt = _dt(avals[0])
        if _is_float(dt):
            return self._libm2("fmod", ins, avals)
        return self.elementwise(dt, lambda a, b: f"({b} != 0 ? {a} % {self._nonzero(b, dt)} : {a})", *ins)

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
        if self.lanes:  # exponent bits not all ones (float32)
            return self.elementwise("bool", lambda a: f"(((vu)sd_vf({a}) & 0x7f800000u) != 0x7f800000u)", *ins)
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
        return self.elementwise(dt, (lambda a: f"(!{a})") if dt == "bool" else (lambda a: self.cast(dt, f"~{a}")), *ins)

    def _bitwise(self, op: str, ins, avals):
        dt = _dt(avals[0])
        return self.elementwise(dt, lambda a, b: self.cast(dt, f"({a} {op} {b})"), *ins)

    def p_and(self, ins, p, avals):
        return self._bitwise("&", ins, avals)

    def p_or(self, ins, p, avals):
        return self._bitwise("|", ins, avals)

    def p_xor(self, ins, p, avals):
        return self._bitwise("^", ins, avals)

    def p_shift_left(self, ins, p, avals):
        dt = _dt(avals[0])
        u, zero, bits = self._shift_types(dt)
        return self.elementwise(dt, lambda a, b: f"({self.cast(u, b)} < {bits}u ? "
                                                 f"{self.cast(dt, f'({self.cast(u, a)} << {b})')} : {zero})", *ins)

    def _shift_types(self, dt: str) -> tuple[str, str, int]:
        """(the unsigned dtype of ``dt``, a literal 0, bits) of a shift's operands."""
        return dt if dt.startswith("u") else "u" + dt, f"({C_TYPES[dt]})0", _BITS[dt]

    def cast(self, dt: str, expr: str) -> str:
        """``expr`` as dtype ``dt``: a C cast; in lane mode ``sd_<type>()``, which also broadcasts a scalar and
        reinterprets between the 32-bit integer lanes."""
        return f"sd_{self.ctype(dt)}({expr})" if self.lanes else f"(({C_TYPES[dt]}){expr})"

    def p_shift_right_logical(self, ins, p, avals):
        dt = _dt(avals[0])
        u, zero, bits = self._shift_types(dt)
        return self.elementwise(dt, lambda a, b: f"({self.cast(u, b)} < {bits}u ? "
                                                 f"{self.cast(dt, f'({self.cast(u, a)} >> {b})')} : {zero})", *ins)

    def p_shift_right_arithmetic(self, ins, p, avals):
        dt = _dt(avals[0])
        bits = _BITS[dt]
        return self.elementwise(dt, lambda a, b: f"({a} >> ({self.cast('uint32', b)} < {bits}u ? {b} : {bits - 1}))", *ins)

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
            if pred.dtype == "bool":
                return f"({c} ? {xs[1]} : {xs[0]})"
            expr = xs[-1]
            for i in range(len(xs) - 2, -1, -1):
                expr = f"({c} == {i} ? {xs[i]} : {expr})"
            return expr

        return self.elementwise(dt, pick, pred, *cases)

    def p_convert_element_type(self, ins, p, avals):
        src, dst = ins[0].dtype, _dt(avals[0])
        t = C_TYPES[dst]
        if src == dst:
            return _Value(ins[0].exprs, dst)
        if dst == "bool":
            return self.elementwise(dst, lambda a: f"({a} != 0)", *ins)
        if self.lanes:  # a value conversion of vectors (a cast would reinterpret the bits)
            sv, dv = self.ctype(src), self.ctype(dst)
            convert = lambda a: f"__builtin_convertvector(sd_{sv}({a}), {dv})"  # noqa: E731
        else:
            convert = lambda a: f"(({t}){a})"  # noqa: E731
        if _is_float(src) and not _is_float(dst):
            bits = _BITS[dst]
            lo = 0 if dst.startswith("u") else -(2 ** (bits - 1))
            hi = 2 ** bits - 1 if dst.startswith("u") else 2 ** (bits - 1) - 1
            # lanes (float32 only): the bounds as float32; no float32 lies strictly between hi and its rounding
            flo, fhi = (_literal(lo, src), _literal(hi, src)) if self.lanes else (repr(float(lo)), repr(float(hi)))
            return self.elementwise(dst, lambda a: (f"({a} != {a} ? ({t})0 : ({a} <= {flo} ? {_literal(lo, dst)} : "
                                                    f"({a} >= {fhi} ? {_literal(hi, dst)} : {convert(a)})))"), *ins)
        return self.elementwise(dst, convert, *ins)

    def p_bitcast_convert_type(self, ins, p, avals):
        src, dst = ins[0].dtype, _dt(avals[0])
        fns = {("uint32", "float32"): "sd_u2f", ("float32", "uint32"): "sd_f2u", ("uint64", "float64"): "sd_u2d",
               ("float64", "uint64"): "sd_d2u", ("uint32", "int32"): "sd_i2f32",
               ("int32", "uint32"): "sd_i2u" if self.lanes else "(uint32_t)"}
        if (src, dst) not in fns:
            raise UnsupportedPrimitive(f"bitcast_convert_type {src} -> {dst}")
        fn = fns[(src, dst)]
        return self.elementwise(dst, lambda a: f"{fn}({a})", *ins)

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


_INPUT_REF = re.compile(r"\bin\d+\[")  # an output expression that reads an input element


def translate(closed_jaxpr: Any, name: str = "sixdof_step") -> tuple[str, list[tuple[tuple[int, ...], str]],
                                                                  list[tuple[tuple[int, ...], str]]]:
    """C source of ``void name(void **in, void **out)`` computing ``closed_jaxpr``; with the (shape, dtype) of
    each input and each output leaf, in the jaxpr's flattened order.

    ``out[j]`` may be ``in[j]`` itself (same shape and dtype: the state updated in place, as the native vector
    env runs it): every output is computed before the first one is written, and an element passed through
    unchanged (``out[j][k] = in[j][k]``) is then not written at all."""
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
    pointers, copies, writes = [], [], []
    for j, val in enumerate(outs):
        dt = val.dtype
        out_specs.append((tuple(val.exprs.shape), dt))
        pointers.append(f"  {C_TYPES[dt]} *out{j} = ({C_TYPES[dt]} *)out[{j}];")
        same = j < len(in_specs) and in_specs[j] == out_specs[j]
        group = []
        for k, e in enumerate(val.exprs.reshape(-1)):
            if same and e == f"in{j}[{k}]":
                group.append(f"    out{j}[{k}] = {e};")  # unchanged element: nothing to write in place
            elif _INPUT_REF.search(e):
                tr.lines.append(f"  const {C_TYPES[dt]} t{j}_{k} = {e};")  # read before any output is written
                writes.append(f"  out{j}[{k}] = t{j}_{k};")
            else:
                writes.append(f"  out{j}[{k}] = {e};")
        if group:
            copies += [f"  if ((const void *)out{j} != (const void *)in{j}) {{"] + group + ["  }"]
    body = "\n".join(header + tr.lines + pointers + copies + writes)
    src = f"{_PRELUDE}\nvoid {name}(void **in, void **out) {{\n{body}\n}}\n"
    return src, in_specs, out_specs
