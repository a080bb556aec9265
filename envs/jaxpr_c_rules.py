"""The jaxpr -> C translator's structured rules: PRNG keys and Threefry, gathers with runtime indices, small
LU / triangular solves, and control flow (``scan`` unrolled, ``cond`` as selects). See :mod:`sixdof.envs.jaxpr_c`."""

from __future__ import annotations

from typing import Any, Callable, Sequence

import numpy as np

from sixdof.envs.jaxpr_c_base import Emitter, _dt, _is_float, _key_shape, _literal, _Value

__all__ = ["StructuredRules"]


class StructuredRules(Emitter):
    """Rules for primitives that are more than one C expression per element."""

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
            args = [a[idx] if not self.lanes else f"sd_vu({a[idx]})" for a in arrays]
            self.lines.append(f"  {self.ctype('uint32')} {name}[2]; sd_threefry2x32({', '.join(args)}, {name});")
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
