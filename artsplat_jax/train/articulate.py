"""Stage-2 articulation of predicted Gaussians by ground-truth part labels: the functions live
in `geometry.parts` (pure jnp, importable by losses without an upward edge); this module keeps
the old import path working."""

from artsplat_jax.geometry.parts import gaussians_to_state, part_joints, part_means

__all__ = ["gaussians_to_state", "part_joints", "part_means"]
