"""`Gaussians`: the one container of a set of 3D Gaussians, used by every layer.

Fields (any leading dims `[...]`, the same for every field; numpy or jax arrays):
  means [..., 3]      centres (the frame of whoever holds them; canonical normalized units in
                      the model's outputs and a Reconstruction)
  quats [..., 4]      rotations, (w, x, y, z)
  scales [..., 3]     std devs along the rotated axes (not logs)
  opacities [...]     in [0, 1]
  sh [..., K, 3]      SH coefficients per colour channel, K = (degree + 1)^2 (colour = SH sum +
                      0.5)
  part [...] | None   optional int part label (0 = static base, k = part k)

It is a `flax.struct` dataclass, so it is a pytree: it passes through jit / vmap / grad and
`jax.tree.map` (a `part` of None has no leaves). The helpers below keep the field's array type
(numpy stays numpy, jax stays jax).
"""

from __future__ import annotations

from typing import Any, Mapping, Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

__all__ = ["GAUSSIAN_FIELDS", "Gaussians", "as_gaussians"]

# The required fields, in the rasterizer's positional order (`splat.render_views`).
GAUSSIAN_FIELDS = ("means", "quats", "scales", "opacities", "sh")
# Trailing (per-Gaussian) dims of each field; the rest are the leading dims.
_TRAILING = dict(means=1, quats=1, scales=1, opacities=0, sh=2, part=0)


@struct.dataclass
class Gaussians:
  """A set of 3D Gaussians, leading dims `[...]` (see the module docstring for the fields)."""

  means: Any
  quats: Any
  scales: Any
  opacities: Any
  sh: Any
  part: Optional[Any] = None

  @classmethod
  def from_dict(cls, d: Mapping) -> "Gaussians":
    """From a mapping with the keys means, quats, scales, opacities, sh (and optionally part).

    Raises KeyError naming the first missing field; other keys are ignored."""
    missing = [k for k in GAUSSIAN_FIELDS if d.get(k) is None]
    if missing:
      raise KeyError(
        f"Gaussians.from_dict: missing field {missing[0]!r} (has {sorted(d)}; needs "
        f"{list(GAUSSIAN_FIELDS)} and optionally 'part')"
      )
    return cls(**{k: d[k] for k in GAUSSIAN_FIELDS}, part=d.get("part"))

  def to_dict(self) -> dict:
    """dict of the fields (`part` only when set)."""
    out = {k: getattr(self, k) for k in GAUSSIAN_FIELDS}
    if self.part is not None:
      out["part"] = self.part
    return out

  def _fields(self):
    return [(k, getattr(self, k)) for k in GAUSSIAN_FIELDS + ("part",)]

  @property
  def shape(self) -> tuple:
    """The leading dims (means.shape without its trailing 3)."""
    return tuple(self.means.shape[:-1])

  @property
  def count(self) -> int:
    """Number of Gaussians (product of the leading dims)."""
    return int(np.prod(self.shape, dtype=np.int64))

  def reshape(self, *shape) -> "Gaussians":
    """The same Gaussians with leading dims `shape` (-1 allowed); trailing dims kept."""
    shape = tuple(shape[0]) if len(shape) == 1 and isinstance(shape[0], (tuple, list)) else shape
    out = {}
    for k, v in self._fields():
      if v is not None:
        t = _TRAILING[k]
        out[k] = v.reshape(shape + (tuple(v.shape[v.ndim - t :]) if t else ()))
    return self.replace(**out)

  def flatten(self) -> "Gaussians":
    """Leading dims flattened to one: [N] with N = `count`."""
    return self.reshape(-1)

  def take(self, index) -> "Gaussians":
    """Index the leading dims of every field: a bool mask over them, integer indices or a
    slice (`g.take(mask)` = `g[mask]` of each field)."""
    return self.replace(**{k: v[index] for k, v in self._fields() if v is not None})

  @staticmethod
  def concatenate(items: Sequence["Gaussians"], axis: int = 0) -> "Gaussians":
    """Gaussians of `items` joined along leading axis `axis` (>= 0). `part` must be set on all
    or on none. The result is a jax array where any input field is one, else numpy."""
    items = list(items)
    if not items:
      raise ValueError("Gaussians.concatenate: no items")
    if axis < 0:
      raise ValueError("Gaussians.concatenate: axis counts leading dims and must be >= 0")
    has_part = [g.part is not None for g in items]
    if any(has_part) and not all(has_part):
      raise ValueError("Gaussians.concatenate: `part` is set on some items and not on others")
    out = {}
    for k in GAUSSIAN_FIELDS + (("part",) if all(has_part) else ()):
      vals = [getattr(g, k) for g in items]
      xp = jnp if any(isinstance(v, jax.Array) for v in vals) else np
      out[k] = xp.concatenate(vals, axis=axis)
    return Gaussians(**out)

  def astype(self, dtype) -> "Gaussians":
    """Float fields cast to `dtype` (`part` keeps its integer type)."""
    return self.replace(**{k: getattr(self, k).astype(dtype) for k in GAUSSIAN_FIELDS})


def as_gaussians(obj) -> Gaussians:
  """A `Gaussians` from a `Gaussians` (returned as is) or a mapping (`Gaussians.from_dict`):
  the one place where a user's dict becomes the container."""
  if isinstance(obj, Gaussians):
    return obj
  if isinstance(obj, Mapping):
    return Gaussians.from_dict(obj)
  raise TypeError(f"expected Gaussians or a dict of its fields, got {type(obj).__name__}")
