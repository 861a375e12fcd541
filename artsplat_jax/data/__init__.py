"""Articulated-object data: PartNet-Mobility loader, procedural objects, GT renderer, joint maps,
on-disk store and the grain pipeline (see docs/INTERFACES.md, `artsplat_jax.data`)."""

from artsplat_jax.data.assets import ArticulatedObject, AssetError, Joint, load_object
from artsplat_jax.data.procedural import CATEGORIES, generate_object
from artsplat_jax.data.render import render_frame

__all__ = [
  "AssetError",
  "ArticulatedObject",
  "Joint",
  "load_object",
  "CATEGORIES",
  "generate_object",
  "render_frame",
]
