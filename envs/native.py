"""The ``backend="native"`` single-env step: the env's jitted JAX step compiled to one C function.

A single env steps a few 3-vectors and quaternions; XLA runs that as ~170 tiny kernels whose launch overhead is
most of the step. Here the same step is traced once (:func:`jax.make_jaxpr`, so it is the same model as the JAX
backend by construction), translated to straight-line C on scalars (:mod:`sixdof.envs.jaxpr_c`), compiled with
the system C compiler (``$CC``, else ``cc``/``gcc``; ``-O1 -ffp-contract=off``, no fast-math) and loaded with
:mod:`ctypes`. The shared library is cached on disk by the hash of its source and flags, next to JAX's cache
(``compile_cache_dir()/native``; a temporary directory when that cache is off), so the compile is paid once per
machine. Reset still runs the jitted JAX reset (it is rare); only the step is native.

Numbers: the C library's sin/exp/... differ from XLA's by a few ulps, so trajectories match the JAX backend to
float rounding, not bit for bit (``tests/test_native.py``); the uint32 noise hash is exact.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from typing import Any

import numpy as np

from sixdof.envs.jaxpr_c import C_TYPES, translate

__all__ = ["NativeFunction", "NativeBuildError", "c_compiler", "CFLAGS"]

CFLAGS = ("-O1", "-ffp-contract=off", "-fno-fast-math", "-fPIC", "-shared", "-fno-math-errno")
_NP_TYPES = {k: np.dtype("bool" if k == "bool" else k) for k in C_TYPES}
_LOADED: dict[str, Any] = {}  # library path -> ctypes function (a library loads once per process)


class NativeBuildError(RuntimeError):
    """No C compiler, or the compiler failed on the translated step."""


def c_compiler() -> str | None:
    """The C compiler ``backend="native"`` uses: ``$CC``, else ``cc`` or ``gcc`` on PATH (None: none found)."""
    return _find_compiler("CC", ("cc", "gcc"))


def cxx_compiler() -> str | None:
    """The C++ compiler of the native vector env's lane code: ``$CXX``, else ``c++`` or ``g++`` (None: none)."""
    return _find_compiler("CXX", ("c++", "g++"))


def _find_compiler(variable: str, names: tuple[str, ...]) -> str | None:
    chosen = os.environ.get(variable)
    if chosen:
        return shutil.which(chosen) or (chosen if os.path.exists(chosen) else None)
    for name in names:
        found = shutil.which(name)
        if found:
            return found
    return None


def _cpu_signature() -> str:
    """The CPU's model and feature flags (Linux ``/proc/cpuinfo``), for libraries built with -march=native."""
    try:
        with open("/proc/cpuinfo") as f:
            lines = [ln for ln in f if ln.startswith(("model name", "flags"))][:2]
        return "".join(lines)
    except OSError:
        import platform

        return platform.machine() + platform.processor()


def _cache_dir() -> str:
    """``compile_cache_dir()/native``; a per-user temporary directory when that cache is off or not writable."""
    from sixdof.envs.shell import compile_cache_dir

    base = compile_cache_dir()
    fallback = os.path.join(tempfile.gettempdir(), f"sixdof-native-{os.getuid()}")
    for path in ([os.path.join(base, "native")] if base else []) + [fallback]:
        try:
            os.makedirs(path, exist_ok=True)
            if os.access(path, os.W_OK):
                return path
        except OSError:
            continue
    raise NativeBuildError(f"backend='native': no writable directory for the compiled step (tried {fallback})")


def _build(source: str, extra_flags: tuple[str, ...] = (), cxx: bool = False, libs: tuple[str, ...] = ()) -> str:
    """The cached shared library of ``source`` compiled with :data:`CFLAGS` + ``extra_flags`` (its path); C++
    (``-x c++``, :func:`cxx_compiler`) with ``cxx``; ``libs`` are linked after the source (``-lm`` always)."""
    flags = CFLAGS + tuple(extra_flags) + (("-x", "c++", "-std=gnu++17") if cxx else ())
    cc = cxx_compiler() if cxx else c_compiler()
    if cc is None:
        raise NativeBuildError("backend='native' needs a C compiler: none of $CC, cc, gcc found on PATH "
                               "(install gcc, set $CC, or use backend='jax')" if not cxx else
                               "no C++ compiler for lane code: none of $CXX, c++, g++ found on PATH")
    key = source + "\0" + " ".join(flags + libs) + "\0" + os.path.basename(cc)
    if "-march=native" in flags:
        key += "\0" + _cpu_signature()
    digest = hashlib.sha256(key.encode()).hexdigest()[:24]
    directory = _cache_dir()
    lib = os.path.join(directory, f"step_{digest}.so")
    if os.path.exists(lib):
        return lib
    fd, c_path = tempfile.mkstemp(suffix=".c", dir=directory)
    with os.fdopen(fd, "w") as f:
        f.write(source)
    tmp_lib = c_path[:-2] + ".so"
    try:
        proc = subprocess.run([cc, *flags, "-o", tmp_lib, c_path, *libs, "-lm"], capture_output=True, text=True)
        if proc.returncode != 0:
            raise NativeBuildError(f"{cc} failed on the translated step ({c_path}):\n{proc.stderr[-2000:]}")
        os.replace(tmp_lib, lib)  # atomic: concurrent builders of the same step agree
    finally:
        if os.path.exists(tmp_lib):
            os.remove(tmp_lib)
    os.remove(c_path)
    return lib


class NativeFunction:
    """A jittable function of fixed-shape array arguments, run as compiled C on numpy arrays.

    ``NativeFunction(fn, *example_args)`` traces ``fn`` at the examples' shapes and dtypes; calling it with
    arguments of the same structure returns the same pytree of outputs as ``fn`` would (as fresh numpy arrays).
    :meth:`spawn` gives another caller of the same compiled library (own input buffers, no re-translation).
    """

    def __init__(self, fn: Any, *example_args: Any):
        import jax

        closed = self._closed = jax.make_jaxpr(fn)(*example_args)
        self._out_tree = jax.tree_util.tree_structure(jax.eval_shape(fn, *example_args))
        source, in_specs, out_specs = translate(closed)
        self.source = source
        lib = _build(source)
        func = _LOADED.get(lib)
        if func is None:
            func = ctypes.CDLL(lib).sixdof_step
            func.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
            func.restype = None
            _LOADED[lib] = func
        self._func = func
        self.address = int(ctypes.cast(func, ctypes.c_void_p).value or 0)  # for batch loops in C
        self._in_specs = [(shape, _NP_TYPES[dt]) for shape, dt in in_specs]
        self._out_specs = [(shape, _NP_TYPES[dt]) for shape, dt in out_specs]
        self._buffers()

    def _buffers(self) -> None:
        self._in_bufs = [np.zeros(s, d) for s, d in self._in_specs]
        self._out_bufs = [np.zeros(s, d) for s, d in self._out_specs]
        self._in_ptrs = (ctypes.c_void_p * len(self._in_bufs))(*[b.ctypes.data for b in self._in_bufs])
        self._out_ptrs = (ctypes.c_void_p * len(self._out_bufs))(*[b.ctypes.data for b in self._out_bufs])

    def spawn(self) -> "NativeFunction":
        """A new caller of the same compiled function, with its own buffers."""
        other = object.__new__(NativeFunction)
        other.__dict__.update(self.__dict__)
        other._buffers()
        return other

    def __call__(self, *args: Any) -> Any:
        import jax

        leaves = jax.tree_util.tree_leaves(args)
        if len(leaves) != len(self._in_bufs):
            raise ValueError(f"expected {len(self._in_bufs)} array leaves, got {len(leaves)}")
        for buf, leaf in zip(self._in_bufs, leaves):
            if np.shape(leaf) != buf.shape:
                raise ValueError(f"argument leaf of shape {np.shape(leaf)}, the compiled function takes {buf.shape}")
            buf[...] = leaf
        self._func(self._in_ptrs, self._out_ptrs)
        return jax.tree_util.tree_unflatten(self._out_tree, [b.copy() for b in self._out_bufs])
