"""ArtSplat network (VGGT aggregator with state tokens, camera/depth/Gaussian/joint heads, CSA,
LoRA) and VGGT/AnySplat weight import. Functional API: `init`, `apply`, `param_groups`."""

from artsplat_jax.model.artsplat import (
  ArtSplat,
  Gaussians,
  Predictions,
  abstract_init,
  apply,
  count_by_group,
  flat_params,
  init,
  param_groups,
  param_path,
  trainable_mask,
  validate_images,
)
from artsplat_jax.model.config import ALL_GROUPS, ModelConfig

__all__ = [
  "ALL_GROUPS",
  "ArtSplat",
  "Gaussians",
  "ModelConfig",
  "Predictions",
  "abstract_init",
  "apply",
  "count_by_group",
  "flat_params",
  "init",
  "param_groups",
  "param_path",
  "trainable_mask",
  "validate_images",
]
