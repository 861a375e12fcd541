"""Viewpoint-bin classifier read from a frame's own patch tokens (issue 13, tiny configs only).

`model.camera_view_bins_readout="tokens"`: the logits of `camera_view_bins` come from a spatial
read of the last aggregator layer's patch tokens of each frame instead of the camera head's
trunk features alone. Where something sits in the frame is most of what says where the camera
is (a handle on the left, a lid at the top), and attention pooling into one camera token keeps
that only through RoPE's relative phases; a flatten keeps it as position. Per frame:

  patch tokens [h·w, 2C] -> LayerNorm -> Linear 2C->k per token -> flatten [h·w·k]
  -> Linear -> + Linear(camera features [2C]) -> ReLU -> Linear -> logits [A + E]

The flatten ties the head to one token grid (h, w) = img_size / patch_size; other sizes are a
clear error. Params `norm`, `token_proj`, `spatial`, `camera`, `out` (group "camera").

`ViewPairBinsHead` (`model.camera_view_bins_relative`) classifies each frame's azimuth relative
to frame 0's (bins of geometry/view_bins.py `relative_bin_targets`) from the same per-frame
read, paired siamese-style with frame 0's:

  h_n = ReLU(Linear(flatten(Linear(LayerNorm(patches_n)))) + Linear(feats_n))   [hidden]
  logits_n = Linear(ReLU(Linear([h_n, h_0, h_n · h_0])))                          [A]

The product term lets one layer compare the two frames feature by feature. Params `norm`,
`token_proj`, `spatial`, `camera`, `pair`, `out` (group "camera").
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import nnx

from artsplat_jax.model.layers import LayerNorm, Linear


class ViewBinsTokenHead(nnx.Module):
  """Shapes: patches [N, h·w, 2C], feats [N, 2C] -> logits [N, num_bins] (fp32)."""

  def __init__(
    self,
    dim_in: int,
    num_patches: int,
    num_bins: int,
    *,
    rngs: nnx.Rngs,
    token_channels: int = 16,
    hidden: int = 256,
    dtype="float32",
    param_dtype="float32",
  ):
    kw = dict(rngs=rngs, dtype=dtype, param_dtype=param_dtype)
    self.num_patches = num_patches
    self.norm = LayerNorm(dim_in, 1e-5, param_dtype=param_dtype)
    self.token_proj = Linear(dim_in, token_channels, **kw)
    self.spatial = Linear(num_patches * token_channels, hidden, **kw)
    self.camera = Linear(dim_in, hidden, bias=False, **kw)
    self.out = Linear(hidden, num_bins, **kw)

  def read(self, patches, feats):
    """The per-frame read before the output layer (no ReLU): [N, hidden]."""
    N, P, _ = patches.shape
    if P != self.num_patches:
      raise ValueError(
        f"{type(self).__name__}: {P} patch tokens per frame, built for {self.num_patches} "
        "(the token readout fixes the token grid: frames must be img_size × img_size)"
      )
    t = self.token_proj(self.norm(patches))  # [N, P, k]
    return self.spatial(t.reshape(N, -1)) + self.camera(feats)

  def __call__(self, patches, feats):
    return self.out(jax.nn.relu(self.read(patches, feats))).astype(jnp.float32)


class ViewPairBinsHead(ViewBinsTokenHead):
  """Shapes: patches [N, h·w, 2C], feats [N, 2C] -> relative-azimuth logits [N, num_az] (fp32)
  of frame n to frame 0 (row 0 compares frame 0 with itself; the loss leaves it out). The
  per-frame read is `ViewBinsTokenHead`'s; `pair` compares it with frame 0's."""

  def __init__(
    self,
    dim_in: int,
    num_patches: int,
    num_az: int,
    *,
    rngs: nnx.Rngs,
    token_channels: int = 16,
    hidden: int = 256,
    dtype="float32",
    param_dtype="float32",
  ):
    super().__init__(
      dim_in,
      num_patches,
      num_az,
      rngs=rngs,
      token_channels=token_channels,
      hidden=hidden,
      dtype=dtype,
      param_dtype=param_dtype,
    )
    self.pair = Linear(3 * hidden, hidden, rngs=rngs, dtype=dtype, param_dtype=param_dtype)

  def __call__(self, patches, feats):
    h = jax.nn.relu(self.read(patches, feats))  # [N, hidden]
    h0 = jnp.broadcast_to(h[:1], h.shape)
    z = jax.nn.relu(self.pair(jnp.concatenate([h, h0, h * h0], -1)))
    return self.out(z).astype(jnp.float32)
