"""Size of a jitted function's graph: jaxpr equations and the optimised XLA module's instructions and kernels.

``graph_size(fn, *args)`` traces ``fn`` (``jax.make_jaxpr``) and compiles it (``jax.jit(fn).lower(*args).compile()``;
a function that is already jitted is lowered as it is, so its compile is shared with its calls and the persistent
cache) and returns a dict:

- ``jaxpr_eqns``: equations of the jaxpr counted recursively into every sub-jaxpr held in an equation's params
  (while/scan/cond bodies and branches, pjit, custom_jvp/vjp, custom_linear_solve), each occurrence counted
  once per place it appears; ``jaxpr_top``: equations of the outermost jaxpr. A jitted ``fn`` traces to one
  ``jit`` equation wrapping the whole body: that wrapper is looked through (neither count includes it).
- ``hlo_instructions``: instruction lines of the optimised HLO module (all computations, fused bodies included);
  ``hlo_lowered``: instruction lines of the module before XLA's optimisation (``lower(*args).as_text("hlo")``);
- ``fusions``: ``fusion`` instructions (each one kernel of fused elementwise/reduction work);
- ``kernels``: static count of the instructions that run as their own kernel/thunk: those of the entry
  computation and of the computations it runs by control flow (while condition/body, call, conditional
  branches), less the free ones (parameter, constant, tuple, get-tuple-element, bitcast, call, while,
  conditional). A loop body counts once, however often it runs;
- ``while_loops``, ``conditionals``: ``while`` and ``conditional`` instructions of the module;
- ``custom_calls`` and ``lapack_calls``: ``custom-call`` instructions, and those whose target is a LAPACK
  kernel (``lapack_*``, the CPU path of ``jnp.linalg``).

Used by ``python -m sixdof.benchmarks.envs --graph``.
"""

from __future__ import annotations

import re
from typing import Any, Callable, Iterator

import jax

__all__ = ["graph_size", "count_jaxpr_eqns", "iter_jaxpr_eqns", "hlo_stats"]

# ``%name = TYPE opcode(...)``: the opcode is the first `` word(`` after the `` = ``
_OPCODE = re.compile(r" ([a-z][a-z0-9_\-]*)\(")
_HEADER = re.compile(r"^(ENTRY\s+)?%?([^\s({]+)")
_REF = {
    "condition": re.compile(r"condition=%?([^\s,}]+)"),
    "body": re.compile(r"body=%?([^\s,}]+)"),
    "to_apply": re.compile(r"to_apply=%?([^\s,}]+)"),
    "true_computation": re.compile(r"true_computation=%?([^\s,}]+)"),
    "false_computation": re.compile(r"false_computation=%?([^\s,}]+)"),
}
_BRANCHES = re.compile(r"branch_computations=\{([^}]*)\}")
_LAPACK = re.compile(r'custom_call_target="lapack_')
_FREE = {"parameter", "constant", "tuple", "get-tuple-element", "bitcast", "call", "while", "conditional",
         "after-all", "add-dependency", "opt-barrier"}


def _subjaxprs(value: Any):
    """The jaxprs (open or closed) inside one equation parameter (which may be a tuple/list/namedtuple of them)."""
    if hasattr(value, "eqns"):
        yield value
    elif hasattr(getattr(value, "jaxpr", None), "eqns"):
        yield value.jaxpr
    elif isinstance(value, (tuple, list)):
        for v in value:
            yield from _subjaxprs(v)


def _unwrap(jaxpr: Any) -> Any:
    """The body of a jaxpr that is a single jit (pjit) equation (what tracing a jitted function gives)."""
    jaxpr = getattr(jaxpr, "jaxpr", jaxpr)
    while len(jaxpr.eqns) == 1 and jaxpr.eqns[0].primitive.name in ("pjit", "jit"):
        jaxpr = getattr(jaxpr.eqns[0].params["jaxpr"], "jaxpr", jaxpr.eqns[0].params["jaxpr"])
    return jaxpr


def iter_jaxpr_eqns(jaxpr: Any) -> Iterator[Any]:
    """Every equation of a (closed) jaxpr and, recursively, of every sub-jaxpr in its equations' params."""
    jaxpr = getattr(jaxpr, "jaxpr", jaxpr)
    for eqn in jaxpr.eqns:
        yield eqn
        for p in eqn.params.values():
            for sub in _subjaxprs(p):
                yield from iter_jaxpr_eqns(sub)


def count_jaxpr_eqns(jaxpr: Any) -> int:
    """Equations of a (closed) jaxpr including, recursively, those of every sub-jaxpr in its equations' params."""
    return sum(1 for _ in iter_jaxpr_eqns(jaxpr))


def hlo_stats(text: str) -> dict[str, int]:
    """Instruction, fusion, kernel, while, conditional and custom-call counts of an HLO module's text
    (``compiled.as_text()``; see the module docstring for what each counts)."""
    comps: dict[str, list[tuple[str, str]]] = {}  # computation -> [(opcode, line)]
    entry = None
    current: list[tuple[str, str]] | None = None
    for line in text.splitlines():
        if not line.strip():
            continue
        if not line[0].isspace():
            if line.rstrip().endswith("{") and not line.startswith("HloModule"):
                m = _HEADER.match(line)
                if m:
                    current = comps.setdefault(m.group(2), [])
                    if m.group(1):
                        entry = m.group(2)
                    continue
            current = None  # "}", the module header, metadata tables
            continue
        if current is None or " = " not in line:
            continue
        rhs = line.split(" = ", 1)[1]
        m = _OPCODE.search(" " + rhs)
        if m:
            current.append((m.group(1), line))
    # computations run by control flow from the entry (the rest are fused bodies, reducers, comparators)
    control: set[str] = set()
    todo = [entry] if entry is not None else []
    while todo:
        name = todo.pop()
        if name in control or name not in comps:
            continue
        control.add(name)
        for op, line in comps[name]:
            keys = {"while": ("condition", "body"), "call": ("to_apply",),
                    "conditional": ("true_computation", "false_computation")}.get(op, ())
            for key in keys:
                m = _REF[key].search(line)
                if m is not None:
                    todo.append(m.group(1))
            if op == "conditional":
                b = _BRANCHES.search(line)
                if b is not None:
                    todo += [s.strip().lstrip("%") for s in b.group(1).split(",") if s.strip()]
    ops = [(op, line) for body in comps.values() for op, line in body]
    return {
        "hlo_instructions": len(ops),
        "fusions": sum(op == "fusion" for op, _ in ops),
        "kernels": sum(op not in _FREE for name in control for op, _ in comps[name]),
        "while_loops": sum(op == "while" for op, _ in ops),
        "conditionals": sum(op == "conditional" for op, _ in ops),
        "custom_calls": sum(op == "custom-call" for op, _ in ops),
        "lapack_calls": sum(op == "custom-call" and bool(_LAPACK.search(line)) for op, line in ops),
    }


def graph_size(fn: Callable, *args: Any) -> dict[str, int]:
    """Graph size of ``fn(*args)``: jaxpr equation counts and optimised-HLO statistics (see the module docstring).

    ``fn`` is a JAX-traceable function or an already jitted one (``jax.jit`` result); ``args`` are its
    arguments (arrays or pytrees; shapes and dtypes matter, values do not). Compiles for the default backend.
    """
    # a jitted function with compiler options (the vector env's step) cannot be traced inside another trace:
    # its jaxpr comes from the Python function it wraps (the same equations, without the outer jit)
    closed = jax.make_jaxpr(getattr(fn, "__wrapped__", fn))(*args)
    body = _unwrap(closed)
    jitted = fn if hasattr(fn, "lower") else jax.jit(fn)
    lowered = jitted.lower(*args)
    before = hlo_stats(lowered.as_text(dialect="hlo"))["hlo_instructions"]
    text = lowered.compile().as_text()
    return {"jaxpr_eqns": count_jaxpr_eqns(body), "jaxpr_top": len(body.eqns), "hlo_lowered": before,
            **hlo_stats(text)}
