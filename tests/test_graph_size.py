"""The graph-size counter of benchmarks/graph_size.py on functions and HLO text whose counts are known by construction."""

from __future__ import annotations

import numpy as np
import pytest

jax = pytest.importorskip("jax")
import jax.numpy as jnp  # noqa: E402

from sixdof.benchmarks.graph_size import count_jaxpr_eqns, graph_size, hlo_stats  # noqa: E402

# A hand-written optimised-style module: a reducer (called by a reduce inside a fusion), a fused computation, a
# while loop (condition + body) wrapped in a call, two custom calls of which one is LAPACK.
HLO = """HloModule m, is_scheduled=true, entry_computation_layout={(f32[3]{0})->f32[]}

FileNames
1 "x.py"

%add_reducer (a: f32[], b: f32[]) -> f32[] {
  %a = f32[] parameter(0)
  %b = f32[] parameter(1)
  ROOT %s = f32[] add(%a, %b)
}

%fused_computation (p: f32[3]) -> f32[] {
  %p = f32[3]{0} parameter(0)
  %z = f32[] constant(0)
  ROOT %r = f32[] reduce(%p, %z), dimensions={0}, to_apply=%add_reducer
}

%body (t: (s32[], f32[3])) -> (s32[], f32[3]) {
  %t = (s32[], f32[3]{0}) parameter(0)
  %i = s32[] get-tuple-element(%t), index=0
  %x = f32[3]{0} get-tuple-element(%t), index=1
  %one = s32[] constant(1)
  %i2 = s32[] add(%i, %one)
  %x2 = f32[3]{0} sine(%x)
  ROOT %out = (s32[], f32[3]{0}) tuple(%i2, %x2)
}

%cond (t: (s32[], f32[3])) -> pred[] {
  %t = (s32[], f32[3]{0}) parameter(0)
  %i = s32[] get-tuple-element(%t), index=0
  %n = s32[] constant(4)
  ROOT %lt = pred[] compare(%i, %n), direction=LT
}

%loop (t: (s32[], f32[3])) -> (s32[], f32[3]) {
  %t = (s32[], f32[3]{0}) parameter(0)
  ROOT %w = (s32[], f32[3]{0}) while(%t), condition=%cond, body=%body
}

ENTRY %main (x: f32[3]) -> f32[] {
  %x = f32[3]{0} parameter(0)
  %zero = s32[] constant(0)
  %init = (s32[], f32[3]{0}) tuple(%zero, %x)
  %c = (s32[], f32[3]{0}) call(%init), to_apply=%loop
  %y = f32[3]{0} get-tuple-element(%c), index=1
  %lu = (f32[3,3]{0,1}, s32[3]{0}, s32[]) custom-call(%y), custom_call_target="lapack_sgetrf_ffi"
  %other = f32[3]{0} custom-call(%lu), custom_call_target="my_kernel"
  ROOT %f = f32[] fusion(%other), kind=kInput, calls=%fused_computation
}
"""


def test_hlo_stats_on_known_module():
    s = hlo_stats(HLO)
    assert s["hlo_instructions"] == 3 + 3 + 7 + 4 + 2 + 8  # every instruction line of the six computations
    assert s["fusions"] == 1
    assert s["while_loops"] == 1
    assert s["conditionals"] == 0
    assert s["custom_calls"] == 2
    assert s["lapack_calls"] == 1
    # kernels: entry (2 custom calls + 1 fusion), loop condition (compare), loop body (add, sine); the reducer
    # and the fused body run inside the fusion, parameters/constants/tuples/calls/whiles are free
    assert s["kernels"] == 3 + 1 + 2


def test_hlo_stats_unoptimised_text_format():
    """``lower().as_text(dialect="hlo")`` names computations without '%' and without a signature."""
    text = jax.jit(lambda x: jnp.sin(x) * 2.0).lower(jnp.ones(3)).as_text(dialect="hlo")
    s = hlo_stats(text)
    assert s["hlo_instructions"] == sum(1 for ln in text.splitlines() if ln.startswith("  ") and " = " in ln)
    assert s["hlo_instructions"] >= 3  # parameter, sine, multiply (+ constant/broadcast)


def test_one_more_op_is_one_more_equation():
    x = jnp.ones(8)
    a = graph_size(lambda v: jnp.sin(v) * 2.0, x)
    b = graph_size(lambda v: jnp.cos(jnp.sin(v) * 2.0), x)
    assert b["jaxpr_eqns"] == a["jaxpr_eqns"] + 1
    assert b["jaxpr_top"] == a["jaxpr_top"] + 1
    assert a["jaxpr_eqns"] == a["jaxpr_top"] == 2  # sin, mul
    # pure elementwise work fuses into one kernel, no loops or calls
    assert (a["fusions"], a["kernels"], a["while_loops"], a["custom_calls"]) == (1, 1, 0, 0)


def test_while_loop_counts_and_recursion():
    def f(x, n):
        return jax.lax.while_loop(lambda c: c[0] < n, lambda c: (c[0] + 1, c[1] * 2.0 + 1.0), (0, x))[1]

    g = graph_size(f, jnp.ones(3), 5)  # trip count is an argument: XLA cannot unroll the loop
    assert g["while_loops"] == 1
    assert g["conditionals"] == 0
    assert g["lapack_calls"] == g["custom_calls"] == 0
    assert g["jaxpr_top"] == 1  # the while equation
    assert g["jaxpr_eqns"] == 1 + 1 + 3  # + cond (lt) + body (add, mul, add)

    def two(x, n):
        return f(f(x, n) + 1.0, n)

    g2 = graph_size(two, jnp.ones(3), 5)
    assert g2["while_loops"] == 2
    assert g2["jaxpr_eqns"] == 2 * g["jaxpr_eqns"] + 1


def test_cond_is_a_conditional_and_both_branches_count():
    def f(p, x):
        return jax.lax.cond(p > 0, lambda y: jnp.sin(y), lambda y: jnp.cos(y) * 2.0, x)

    g = graph_size(f, 1.0, jnp.ones(64))
    assert g["conditionals"] == 1
    assert g["while_loops"] == 0
    # top: gt, convert (bool -> index), cond; branches: sin | cos, mul
    assert g["jaxpr_eqns"] == g["jaxpr_top"] + 1 + 2


def test_linalg_solve_is_lapack_on_cpu():
    if jax.default_backend() != "cpu":
        pytest.skip("LAPACK custom calls are the CPU lowering of jnp.linalg")
    A = jnp.asarray(np.eye(3) + 0.1)
    b = jnp.ones(3)
    with_solve = graph_size(lambda A, b: jnp.linalg.solve(A, b), A, b)
    closed_form = graph_size(lambda A, b: A @ b, A, b)
    assert with_solve["lapack_calls"] >= 1  # getrf (+ the triangular solves)
    assert with_solve["custom_calls"] >= with_solve["lapack_calls"]
    assert closed_form["lapack_calls"] == closed_form["custom_calls"] == 0


def test_jit_wrapper_is_looked_through():
    def f(x):
        return jnp.tanh(x) + x

    x = jnp.ones(4)
    a, b = graph_size(f, x), graph_size(jax.jit(f), x)
    assert a["jaxpr_eqns"] == b["jaxpr_eqns"] == a["jaxpr_top"] == b["jaxpr_top"] == 2
    assert a["hlo_instructions"] == b["hlo_instructions"]
    # a nested jit is one equation at the top, its body counts in the recursive total
    c = graph_size(lambda v: jax.jit(f)(v) * 3.0, x)
    assert c["jaxpr_top"] == 2 and c["jaxpr_eqns"] == 2 + 2
    assert count_jaxpr_eqns(jax.make_jaxpr(f)(x)) == 2


def test_env_steps_are_measurable():
    """The benchmark's hook on the shells' jitted steps works (single env and vector env)."""
    import sixdof  # noqa: F401
    from sixdof.benchmarks.envs import graph_rows

    rows = graph_rows("QuadHover-v0", [2])
    assert [r[1] for r in rows] == ["single", "vec N=2"]
    for r in rows:
        eqns, top = (int(v.strip("()").replace(",", "")) for v in r[2].split())
        assert eqns > top > 0
        assert int(r[4].replace(",", "")) > int(r[5].replace(",", "")) > 0  # instructions > fusions > 0
