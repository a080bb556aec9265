"""Pack a pytree of arrays into one array per dtype, and back (for fast jit dispatch).

A jitted call pays about 3-4 us per array argument on the CPU (measured: 219 arguments cost 0.7 ms per call
whatever the work), so the native vector env carries its ~200-leaf shell state and its parameters as a few
packed arrays between steps and unpacks them inside the jitted step, where the slices are free. Unlike
``jax.flatten_util.ravel_pytree``, every dtype keeps its own array, so integers (the episode step counter)
and booleans pass through exactly.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from sixdof.dynamics.backend import DeferredModule

if TYPE_CHECKING:
    import jax
    import jax.numpy as jnp
else:
    jax, jnp = DeferredModule("jax", __name__, "jax"), DeferredModule("jax.numpy", __name__, "jnp")

__all__ = ["TreePacker"]


class _LeafSpec(NamedTuple):
    group: int  # index of the packed array holding this leaf
    start: int  # first column in that array
    size: int  # number of columns (product of the per-item shape)
    shape: tuple[int, ...]  # per-item shape (without the batch axes)
    dtype: str


class TreePacker:
    """Packs pytrees shaped like ``example`` into a tuple of arrays ``(*batch, K_g)``, one per leaf dtype.

    ``batch_ndim``: the leading axes every leaf shares (1 for a vector env's state, 0 for unbatched
    parameters). :meth:`pack` / :meth:`unpack` are pure JAX functions (they trace under ``jit``); the
    packer is hashable, so jitted functions built from it can be cached per tree structure.
    ``enabled=False`` makes both the identity (the tree is passed as it is).
    """

    def __init__(self, example: Any, batch_ndim: int, enabled: bool = True):
        leaves, self.treedef = jax.tree_util.tree_flatten(example)
        self.batch_ndim = int(batch_ndim)
        self.enabled = bool(enabled)
        dtypes: list[str] = []
        widths: list[int] = []
        specs = []
        for leaf in leaves:
            shape = tuple(int(d) for d in np.shape(leaf))
            if len(shape) < self.batch_ndim:
                raise ValueError(f"a leaf of shape {shape} lacks the {self.batch_ndim} batch axes")
            item = shape[self.batch_ndim :]
            # canonical: a numpy float64 leaf inside a float32 trace is packed (and comes out) as float32
            dtype = str(jax.dtypes.canonicalize_dtype(np.dtype(leaf.dtype) if hasattr(leaf, "dtype") else jnp.asarray(leaf).dtype))
            if dtype not in dtypes:
                dtypes.append(dtype)
                widths.append(0)
            g = dtypes.index(dtype)
            size = int(np.prod(item, dtype=np.int64))
            specs.append(_LeafSpec(g, widths[g], size, item, dtype))
            widths[g] += size
        self.dtypes = tuple(dtypes)
        self.specs = tuple(specs)

    def _signature(self) -> tuple:
        return (self.treedef, self.batch_ndim, self.specs, self.enabled)

    def __hash__(self) -> int:
        return hash(self._signature())

    def __eq__(self, other: object) -> bool:
        return isinstance(other, TreePacker) and self._signature() == other._signature()

    def pack(self, tree: Any) -> Any:
        """The leaves of ``tree`` (same structure as the example) concatenated along a last axis, per dtype."""
        if not self.enabled:
            return tree
        leaves = self.treedef.flatten_up_to(tree)  # type: ignore[attr-defined]  # PyTreeDef method (jaxlib, untyped here)
        batch = tuple(jnp.shape(leaves[0])[: self.batch_ndim]) if leaves else ()
        parts: list[list[Any]] = [[] for _ in self.dtypes]
        for leaf, spec in zip(leaves, self.specs):
            parts[spec.group].append(jnp.reshape(jnp.asarray(leaf, dtype=spec.dtype), batch + (spec.size,)))
        return tuple(p[0] if len(p) == 1 else jnp.concatenate(p, axis=-1) for p in parts)

    def unpack(self, packed: Any) -> Any:
        """The pytree :meth:`pack` was given (same structure, shapes and dtypes)."""
        if not self.enabled:
            return packed
        if len(packed) != len(self.dtypes):
            raise ValueError(f"expected {len(self.dtypes)} packed arrays ({self.dtypes}), got {len(packed)}")
        batch = tuple(jnp.shape(packed[0])[:-1]) if packed else ()
        leaves = [jnp.reshape(packed[s.group][..., s.start : s.start + s.size], batch + s.shape) for s in self.specs]
        return jax.tree_util.tree_unflatten(self.treedef, leaves)
