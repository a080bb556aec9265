"""Lane code: a traced JAX function translated to C++ on W-lane GCC vectors, W sub-envs per call.

The same translator as :mod:`sixdof.envs.jaxpr_c` (the same rules, the same jaxpr of the env's own step) run in
lane mode: every value is a vector of one element per sub-env (``vf``/``vu``/``vi``/``vb``, GCC's vector
extensions), so the straight-line step becomes SIMD code over W sub-envs. Arithmetic is the same IEEE
operations in the same order (``-ffp-contract=off``), selects are vector selects (C++'s ``?:`` on vectors),
and the C library's functions run lane by lane, so each lane equals the scalar function bit for bit; with
``vector_libm`` glibc's vector math (libmvec) replaces them, and the lanes equal it to float rounding.

Entry point: :func:`translate_lanes` gives the source of ::

    extern "C" void NAME(int nvalid, const uint8_t *skip, void *const *in, const int64_t *in_stride,
                         void *const *out, const int64_t *out_stride)

Lane ``l`` reads input leaf ``i`` at ``in[i] + l * in_stride[i]`` bytes (a row of a row-major batch; stride 0:
shared) and writes output leaf ``j`` at ``out[j] + l * out_stride[j]``. Lanes ``l >= nvalid`` (a partial last
block) and lanes with ``skip[l]`` compute on a valid row and write nowhere. Every output is computed before the
first store, so an output may be its own input (the state updated in place); an element passed through unchanged
is then not stored. Only 32-bit dtypes have lanes: anything else raises :class:`UnsupportedPrimitive`, and the
caller keeps the scalar function.
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np

from sixdof.envs.jaxpr_c_base import _LIBM, _PRELUDE, C_TYPES, UnsupportedPrimitive, _dt, _Value
from sixdof.envs.jaxpr_c import _Translator

__all__ = ["translate_lanes", "lane_prelude", "UnsupportedPrimitive"]

_ONE_ARG = sorted({f + "f" for f in _LIBM.values()} | {"rintf", "roundf"})
_TWO_ARG = ("powf", "atan2f", "fmodf")


#: glibc's libmvec AVX2 variants (``_ZGVdN8v_<f>``; 8 lanes), used by lane code built with ``vector_libm``
_MVEC_ONE = ("acosf", "acoshf", "asinf", "asinhf", "atanf", "atanhf", "cbrtf", "cosf", "coshf", "erfcf", "erff", "exp2f",
             "expf", "expm1f", "log1pf", "logf", "sinf", "sinhf", "tanf", "tanhf")
_MVEC_TWO = ("atan2f", "powf")
#: 8 lanes: 8 consecutive 4-byte elements of 8 rows moved as one 8 x 8 transpose (AVX shuffles; plain loops
#: without AVX) instead of one gather or 8 scalar stores per element
_GROUPS = """#if defined(__AVX__)
static inline void sd_tr8(__m256 *r) {
  __m256 t[8], s[8];
  for (int k = 0; k < 8; k += 2) { t[k] = _mm256_unpacklo_ps(r[k], r[k + 1]); t[k + 1] = _mm256_unpackhi_ps(r[k], r[k + 1]); }
  for (int k = 0; k < 8; k += 4) {
    s[k] = _mm256_shuffle_ps(t[k], t[k + 2], 0x44); s[k + 1] = _mm256_shuffle_ps(t[k], t[k + 2], 0xEE);
    s[k + 2] = _mm256_shuffle_ps(t[k + 1], t[k + 3], 0x44); s[k + 3] = _mm256_shuffle_ps(t[k + 1], t[k + 3], 0xEE);
  }
  for (int k = 0; k < 4; k++) { r[k] = _mm256_permute2f128_ps(s[k], s[k + 4], 0x20); r[k + 4] = _mm256_permute2f128_ps(s[k], s[k + 4], 0x31); }
}
static inline void sd_load8(const char *const *p, int64_t off, vf *out) {
  __m256 r[8];
  for (int l = 0; l < 8; l++) r[l] = _mm256_loadu_ps((const float *)(p[l] + off));
  sd_tr8(r);
  for (int k = 0; k < 8; k++) out[k] = (vf)r[k];
}
static inline void sd_store8(char *const *p, int64_t off, const vf *in) {
  __m256 r[8];
  for (int k = 0; k < 8; k++) r[k] = (__m256)in[k];
  sd_tr8(r);
  for (int l = 0; l < 8; l++) _mm256_storeu_ps((float *)(p[l] + off), r[l]);
}
#else
static inline void sd_load8(const char *const *p, int64_t off, vf *out) {
  for (int k = 0; k < 8; k++) for (int l = 0; l < 8; l++) { float v; memcpy(&v, p[l] + off + 4 * k, 4); out[k][l] = v; }
}
static inline void sd_store8(char *const *p, int64_t off, const vf *in) {
  for (int k = 0; k < 8; k++) for (int l = 0; l < 8; l++) { float v = in[k][l]; memcpy(p[l] + off + 4 * k, &v, 4); }
}
#endif"""
#: 8 lanes: the correctly rounded functions as AVX instructions where the target has AVX, else lane by lane
_EXACT_AVX = """#if defined(__AVX__)
static inline vf sqrtf(vf x) { return (vf)_mm256_sqrt_ps((__m256)x); }
static inline vf floorf(vf x) { return (vf)_mm256_round_ps((__m256)x, _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC); }
static inline vf ceilf(vf x) { return (vf)_mm256_round_ps((__m256)x, _MM_FROUND_TO_POS_INF | _MM_FROUND_NO_EXC); }
static inline vf rintf(vf x) { return (vf)_mm256_round_ps((__m256)x, _MM_FROUND_CUR_DIRECTION); }
#else
SD_LANE1(sqrtf)
SD_LANE1(floorf)
SD_LANE1(ceilf)
SD_LANE1(rintf)
#endif"""


def lane_prelude(width: int, vector_libm: bool = False) -> str:
    """The C++ helpers lane code includes: the scalar prelude, the lane types and their overloads. With
    ``vector_libm`` (8 lanes, AVX2) the functions glibc's libmvec has run as one vector call (its accuracy,
    a few ulp, not the scalar functions' last bits); the others lane by lane."""
    if vector_libm and width != 8:
        raise ValueError(f"vector_libm: libmvec's AVX2 functions take 8 lanes, got width={width}")
    mvec1 = _MVEC_ONE if vector_libm else ()
    mvec2 = _MVEC_TWO if vector_libm else ()
    exact = ("sqrtf", "floorf", "ceilf", "rintf") if width == 8 else ()  # correctly rounded: AVX instructions
    one = "\n".join(f"SD_MVEC1({f})" if f in mvec1 else f"SD_LANE1({f})" for f in _ONE_ARG if f not in exact)
    two = "\n".join(f"SD_MVEC2({f})" if f in mvec2 else f"SD_LANE2({f})" for f in _TWO_ARG)
    return f"""{_PRELUDE}
#if defined(__AVX__)
#include <immintrin.h>
#endif
#define SD_W {int(width)}
typedef float vf __attribute__((vector_size(4 * SD_W)));
typedef uint32_t vu __attribute__((vector_size(4 * SD_W)));
typedef int32_t vi __attribute__((vector_size(4 * SD_W)));
typedef vi vb; /* bool: 0 or 1 in a 32-bit lane */
/* sd_<type>(x): a vector passes through, a scalar is broadcast (x - 0 keeps -0.0) */
static inline vf sd_vf(vf x) {{ return x; }}
static inline vf sd_vf(float x) {{ return x - (vf){{}}; }}
static inline vu sd_vu(vu x) {{ return x; }}
static inline vu sd_vu(uint32_t x) {{ return x + (vu){{}}; }}
static inline vi sd_vi(vi x) {{ return x; }}
static inline vi sd_vi(int32_t x) {{ return x + (vi){{}}; }}
static inline vu sd_vu(vi x) {{ return (vu)x; }} /* the same bits, as in C's int <-> unsigned casts */
static inline vi sd_vi(vu x) {{ return (vi)x; }}
static inline vb sd_vb(vi x) {{ return (x != 0) & 1; }} /* a comparison's -1 mask -> 1 */
static inline vb sd_vb(int32_t x) {{ return sd_vb(x + (vi){{}}); }}
/* the C library lane by lane (each lane bit-equal to the scalar call) */
#define SD_CONST __attribute__((const)) /* a function of its arguments only: calls with equal ones are merged */
#define SD_LANE1(F) static inline SD_CONST vf F(vf x) {{ vf r; for (int l = 0; l < SD_W; l++) r[l] = F(x[l]); return r; }}
#define SD_LANE2(F) static inline SD_CONST vf F(vf x, vf y) {{ vf r; for (int l = 0; l < SD_W; l++) r[l] = F(x[l], y[l]); return r; }} \\
  static inline vf F(vf x, float y) {{ return F(x, sd_vf(y)); }} static inline vf F(float x, vf y) {{ return F(sd_vf(x), y); }}
#define SD_MVEC1(F) extern "C" SD_CONST vf _ZGVdN8v_##F(vf); static inline vf F(vf x) {{ return _ZGVdN8v_##F(x); }}
#define SD_MVEC2(F) extern "C" SD_CONST vf _ZGVdN8vv_##F(vf, vf); static inline vf F(vf x, vf y) {{ return _ZGVdN8vv_##F(x, y); }} \\
  static inline vf F(vf x, float y) {{ return F(x, sd_vf(y)); }} static inline vf F(float x, vf y) {{ return F(sd_vf(x), y); }}
{"#if !defined(__AVX2__)" + chr(10) + '#error "vector_libm: libmvec lane code needs AVX2"' + chr(10) + "#endif" if vector_libm else ""}
{one}
{two}
{_EXACT_AVX if exact else ""}
static inline vf fabsf(vf x) {{ return (vf)((vu)x & 0x7fffffffu); }}
static inline SD_CONST vf sd_erfinvf(vf x) {{ vf r; for (int l = 0; l < SD_W; l++) r[l] = sd_erfinvf(x[l]); return r; }}
static inline vf sd_u2f(vu x) {{ return (vf)x; }}
static inline vu sd_f2u(vf x) {{ return (vu)x; }}
static inline vi sd_i2f32(vu x) {{ return (vi)x; }}
static inline uint32_t sd_i2u(int32_t x) {{ return (uint32_t)x; }}
static inline vu sd_i2u(vi x) {{ return (vu)x; }}
static inline void sd_threefry2x32(vu k1, vu k2, vu x1, vu x2, vu *out) {{
  static const int rot[2][4] = {{{{13, 15, 26, 6}}, {{17, 29, 16, 24}}}};
  vu ks[3] = {{k1, k2, k1 ^ k2 ^ 0x1BD11BDAu}};
  vu a = x1 + ks[0], b = x2 + ks[1];
  for (int i = 0; i < 5; i++) {{
    for (int j = 0; j < 4; j++) {{ a += b; b = (b << rot[i % 2][j]) | (b >> (32 - rot[i % 2][j])); b ^= a; }}
    a += ks[(i + 1) % 3];
    b += ks[(i + 2) % 3] + (uint32_t)(i + 1);
  }}
  out[0] = a; out[1] = b;
}}
{_GROUPS if width == 8 else ""}
#define SD_LOAD(VT, T, NAME, P, K) VT NAME; for (int l = 0; l < SD_W; l++) NAME[l] = ((const T *)P[l])[K];
#define SD_STORE(VT, T, P, K, E) {{ const VT s_ = sd_##VT(E); for (int l = 0; l < SD_W; l++) ((T *)P[l])[K] = (T)s_[l]; }}
"""


_LOADED_REF = re.compile(r"\bld(\d+)_(\d+)\b")


def translate_lanes(closed_jaxpr: Any, width: int, name: str = "sixdof_lanes", vector_libm: bool = False) -> str:
    """C++ source of the lane function (see the module docstring) computing ``closed_jaxpr`` for ``width`` rows
    per call. Raises :class:`UnsupportedPrimitive` for a dtype or primitive lane code lacks."""
    jaxpr = closed_jaxpr.jaxpr
    tr = _Translator(lanes=width)
    in_specs = [(tuple(v.aval.shape), _dt(v.aval)) for v in jaxpr.invars]
    args = []
    for i, (shape, dt) in enumerate(in_specs):
        tr.ctype(dt)  # raises for a dtype without lanes
        names = np.array([f"ld{i}_{k}" for k in range(int(np.prod(shape, dtype=np.int64)))], dtype=object)
        args.append(_Value(names.reshape(shape), dt))
    outs = tr.run(jaxpr, closed_jaxpr.consts, args)
    copies: list[str] = []
    stores: list[str] = []
    junk = 64
    for j, val in enumerate(outs):
        dt = val.dtype
        vt, t = tr.ctype(dt), C_TYPES[dt]
        spec = (tuple(val.exprs.shape), dt)
        same = j < len(in_specs) and in_specs[j] == spec
        junk = max(junk, int(val.exprs.size) * np.dtype(dt).itemsize)
        group: list[str] = []
        flat = list(val.exprs.reshape(-1))
        kept = [same and e == f"ld{j}_{k}" for k, e in enumerate(flat)]  # passed through
        grouped: set[int] = set()
        if width == 8 and dt != "bool":  # whole groups of 8 written: one transpose
            for g in range(len(flat) // 8):
                if not any(kept[8 * g:8 * g + 8]):
                    items = ", ".join(f"(vf)sd_{vt}({e})" for e in flat[8 * g:8 * g + 8])
                    stores.append(f"  {{ const vf s8_[8] = {{{items}}}; sd_store8(op{j}, {32 * g}, s8_); }}")
                    grouped.update(range(8 * g, 8 * g + 8))
        for k, e in enumerate(flat):
            if k not in grouped:
                (group if kept[k] else stores).append(f"  SD_STORE({vt}, {t}, op{j}, {k}, {e})")
        if group:  # passed through: stored only when the output is not the input itself
            copies += [f"  if (out[{j}] != in[{j}] || out_stride[{j}] != in_stride[{j}]) {{"] + group + ["  }"]
    body = tr.lines + copies + stores
    used = sorted({(int(a), int(b)) for line in body for a, b in _LOADED_REF.findall(line)})
    pointers = []
    for i, (shape, dt) in enumerate(in_specs):
        pointers.append(f"  const char *ip{i}[SD_W]; for (int l = 0; l < SD_W; l++) "
                        f"ip{i}[l] = (const char *)in[{i}] + (l < nvalid ? l : 0) * in_stride[{i}];")
    for j in range(len(outs)):
        pointers.append(f"  char *op{j}[SD_W]; for (int l = 0; l < SD_W; l++) op{j}[l] = "
                        f"(l < nvalid && !(skip && skip[l])) ? (char *)out[{j}] + l * out_stride[{j}] : sd_junk;")
    loads = []
    groups = {(i, k // 8) for i, k in used if width == 8 and in_specs[i][1] != "bool"
              and 8 * (k // 8 + 1) <= int(np.prod(in_specs[i][0], dtype=np.int64))}
    for i, g in sorted(groups):
        loads.append(f"  vf g{i}_{g}[8]; sd_load8(ip{i}, {32 * g}, g{i}_{g});")
    for i, k in used:
        vt, t = tr.ctype(in_specs[i][1]), C_TYPES[in_specs[i][1]]
        if (i, k // 8) in groups:
            loads.append(f"  const {vt} ld{i}_{k} = ({vt})g{i}_{k // 8}[{k % 8}];")
        else:
            loads.append(f"  SD_LOAD({vt}, {t}, ld{i}_{k}, ip{i}, {k})")
    head = (f'extern "C" void {name}(int nvalid, const uint8_t *skip, void *const *in, const int64_t *in_stride, '
            f"void *const *out, const int64_t *out_stride) {{\n"
            f"  static thread_local char sd_junk[{junk}] __attribute__((aligned(64))); /* skipped lanes' stores */")
    # GCC inserts vzeroupper only from -O2 on; without it the scalar SSE code run after the lanes (the resets)
    # ran 2x slower (AVX-SSE transitions)
    tail = ["#if defined(__AVX__)", "  _mm256_zeroupper();", "#endif", "}"]
    return "\n".join([lane_prelude(width, vector_libm), head] + pointers + loads + body + tail) + "\n"
