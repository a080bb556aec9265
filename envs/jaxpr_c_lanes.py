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

The batch is stored as tiles of W rows, element-major inside a tile (:class:`sixdof.envs.native_vector.Tiles`):
lane ``l`` reads element ``k`` of input leaf ``i`` at ``in[i] + k * in_stride[i] + 4 l`` bytes and writes element
``k`` of output leaf ``j`` at ``out[j] + k * out_stride[j] + 4 l``, so one element of W sub-envs is one vector
load or store (bool: a 4-byte 0/1 lane in memory). All W lanes are read and computed; lanes ``l >= nvalid`` (a
partial last tile) are padding, written like the others; lanes with ``skip[l]`` keep their outputs' old values.
Every output is computed before the first store, so an output may be its own input (the state updated in place);
an element passed through unchanged is then not stored. Only 32-bit dtypes and bool have lanes: anything else
raises :class:`UnsupportedPrimitive`, and the caller keeps the scalar function.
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
/* one element of a tile's W lanes: one vector load / store (unaligned: numpy aligns buffers to 16 bytes) */
typedef float vfu __attribute__((vector_size(4 * SD_W), aligned(4)));
typedef uint32_t vuu __attribute__((vector_size(4 * SD_W), aligned(4)));
typedef int32_t viu __attribute__((vector_size(4 * SD_W), aligned(4)));
static inline vf sd_ld_vf(const char *p) {{ return *(const vfu *)p; }}
static inline vu sd_ld_vu(const char *p) {{ return *(const vuu *)p; }}
static inline vi sd_ld_vi(const char *p) {{ return *(const viu *)p; }}
static inline vb sd_ld_vb(const char *p) {{ return sd_vb(sd_ld_vi(p)); }} /* bool: a 4-byte 0/1 lane in memory */
/* skipped lanes (keep: -1) keep the old value */
static inline void sd_st_vf(char *p, vf v, int any, vi keep) {{ vfu *q = (vfu *)p; *q = any ? (keep ? *q : v) : v; }}
static inline void sd_st_vu(char *p, vu v, int any, vi keep) {{ vuu *q = (vuu *)p; *q = any ? (keep ? *q : v) : v; }}
static inline void sd_st_vi(char *p, vi v, int any, vi keep) {{ viu *q = (viu *)p; *q = any ? (keep ? *q : v) : v; }}
static inline void sd_st_vb(char *p, vb v, int any, vi keep) {{ sd_st_vi(p, sd_vb(v), any, keep); }}
"""


_LOADED_REF = re.compile(r"\bld(\d+)_(\d+)\b")


def translate_lanes(closed_jaxpr: Any, width: int, name: str = "sixdof_lanes", vector_libm: bool = False,
                    shared: tuple[bool, ...] = ()) -> str:
    """C++ source of the lane function (see the module docstring) computing ``closed_jaxpr`` for ``width`` rows
    per call. Inputs flagged in ``shared`` are one contiguous array for all lanes (element ``k`` at
    ``in[i] + k * itemsize``, broadcast to every lane; their stride is not read). Raises
    :class:`UnsupportedPrimitive` for a dtype or primitive lane code lacks."""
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
    for j, val in enumerate(outs):
        vt = tr.ctype(val.dtype)
        same = j < len(in_specs) and in_specs[j] == (tuple(val.exprs.shape), val.dtype)
        group: list[str] = []
        for k, e in enumerate(val.exprs.reshape(-1)):
            line = f"  sd_st_{vt}(op{j} + {k} * os{j}, sd_{vt}({e}), sd_any, sd_keep);"
            (group if same and e == f"ld{j}_{k}" else stores).append(line)
        if group:  # passed through: stored only when the output is not the input itself
            copies += [f"  if (out[{j}] != in[{j}] || out_stride[{j}] != in_stride[{j}]) {{"] + group + ["  }"]
    body = tr.lines + copies + stores
    used = sorted({(int(a), int(b)) for line in body for a, b in _LOADED_REF.findall(line)})
    pointers = ["  (void)nvalid; /* lanes past it: the last tile's padding rows, computed and written too */",
                "  vi sd_keep = {}; int sd_any = 0;",
                "  if (skip) for (int l = 0; l < SD_W; l++) if (skip[l]) { sd_keep[l] = -1; sd_any = 1; }"]
    for i in range(len(in_specs)):
        pointers.append(f"  const char *ip{i} = (const char *)in[{i}]; const int64_t is{i} = in_stride[{i}];")
    for j in range(len(outs)):
        pointers.append(f"  char *op{j} = (char *)out[{j}]; const int64_t os{j} = out_stride[{j}];")
    loads = []
    for i, k in used:
        vt, t = tr.ctype(in_specs[i][1]), C_TYPES[in_specs[i][1]]
        if i < len(shared) and shared[i]:  # one value for every lane
            cast = "(int32_t)" if vt == "vb" else ""
            loads.append(f"  const {vt} ld{i}_{k} = sd_{vt}({cast}((const {t} *)ip{i})[{k}]);")
        else:
            loads.append(f"  const {vt} ld{i}_{k} = sd_ld_{vt}(ip{i} + {k} * is{i});")
    head = (f'extern "C" void {name}(int nvalid, const uint8_t *skip, void *const *in, const int64_t *in_stride, '
            f"void *const *out, const int64_t *out_stride) {{")
    # GCC inserts vzeroupper only from -O2 on; without it the scalar SSE code run after the lanes (the resets)
    # ran 2x slower (AVX-SSE transitions)
    tail = ["#if defined(__AVX__)", "  _mm256_zeroupper();", "#endif", "}"]
    return "\n".join([lane_prelude(width, vector_libm), head] + pointers + loads + body + tail) + "\n"
