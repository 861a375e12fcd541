"""VGGT's alternating-attention aggregator, with ArtSplat's state tokens (DESIGN decision 1).

Per frame the token sequence is [camera (1), state (1, if enabled), registers (R), patches (h·w)].
Camera/register tokens: index 0 for frame 0 only, index 1 for every other frame (VGGT's only
reference-frame signal). The state token of state s (a learned C-wide vector, one per state index)
sits right after the camera token in every frame of state s. With state tokens off the aggregator
is exactly VGGT's.
"""

from __future__ import annotations

from typing import List

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

from artsplat_jax.model.config import ModelConfig
from artsplat_jax.model.layers import Block, as_dtype, rope_positions, trunc_normal
from artsplat_jax.model.patch_embed import ConvStem, DinoV2, PatchEmbed

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class Aggregator(nnx.Module):
  """images [N, H, W, 3] in [0, 1] (N = S·V frames, state-major) -> L layer outputs.

  Returns a list of `cfg.depth` arrays [N, P, 2C] (fp32): entry i = frame-block-i output ‖
  global-block-i output. P = num_special_tokens + h·w; patch tokens start at
  `cfg.num_special_tokens` (5 as VGGT, 6 with state tokens).
  """

  def __init__(self, cfg: ModelConfig, *, rngs: nnx.Rngs):
    C = cfg.embed_dim
    pdt = as_dtype(cfg.param_dtype)
    self.cfg = cfg
    if cfg.patch_embed == "conv":
      self.patch_embed = PatchEmbed(
        cfg.patch_size, 3, C, rngs=rngs, dtype=cfg.dtype, param_dtype=cfg.param_dtype
      )
    elif cfg.patch_embed == "conv_stem":
      self.patch_embed = ConvStem(
        cfg.patch_size,
        3,
        C,
        rngs=rngs,
        base=cfg.conv_stem_base,
        dtype=cfg.dtype,
        param_dtype=cfg.param_dtype,
      )
    else:
      self.patch_embed = DinoV2(
        patch=cfg.patch_size,
        dim=C,
        depth=cfg.dino_depth,
        num_heads=cfg.dino_num_heads,
        mlp_ratio=cfg.dino_mlp_ratio,
        num_register_tokens=cfg.dino_num_register_tokens,
        pos_grid=cfg.dino_pos_grid,
        rngs=rngs,
        lora_rank=cfg.lora_rank if cfg.lora_dino else 0,
        lora_alpha=cfg.lora_alpha,
        dtype=cfg.dtype,
        param_dtype=cfg.param_dtype,
        remat=cfg.remat,
        q_chunk=cfg.attn_q_chunk,
      )
    # VGGT initialises both special-token tables N(0, 1e-6²).
    self.camera_token = nnx.Param(trunc_normal(rngs.params(), (1, 2, 1, C), 1e-6, pdt))
    self.register_token = nnx.Param(
      trunc_normal(rngs.params(), (1, 2, cfg.num_register_tokens, C), 1e-6, pdt)
    )
    if cfg.use_state_tokens:
      self.state_token = nnx.Param(
        trunc_normal(rngs.params(), (cfg.max_states, C), cfg.state_token_init_std, pdt)
      )
    else:
      self.state_token = None
    blk = dict(
      rngs=rngs,
      mlp_ratio=cfg.mlp_ratio,
      norm_eps=1e-5,
      init_values=cfg.init_values,
      qk_norm=cfg.qk_norm,
      rope_freq=cfg.rope_freq,
      lora_rank=cfg.lora_rank,
      lora_alpha=cfg.lora_alpha,
      dtype=cfg.dtype,
      param_dtype=cfg.param_dtype,
      q_chunk=cfg.attn_q_chunk,
    )
    self.frame_blocks = nnx.List([Block(C, cfg.num_heads, **blk) for _ in range(cfg.depth)])
    self.global_blocks = nnx.List([Block(C, cfg.num_heads, **blk) for _ in range(cfg.depth)])

  def __call__(self, images, num_states: int) -> List[jnp.ndarray]:
    cfg = self.cfg
    N, H, W, _ = images.shape
    if N % num_states:
      raise ValueError(f"Aggregator: {N} frames not divisible into {num_states} states")
    V = N // num_states
    mean = jnp.asarray(IMAGENET_MEAN, jnp.float32)
    std = jnp.asarray(IMAGENET_STD, jnp.float32)
    x = (images.astype(jnp.float32) - mean) / std
    patches = self.patch_embed(x).astype(jnp.float32)  # [N, h·w, C]
    C = patches.shape[-1]
    h, w = H // cfg.patch_size, W // cfg.patch_size

    # Frame 0 takes table index 0, all others index 1.
    first = np.arange(N) == 0
    cam = self.camera_token[...].astype(jnp.float32)[0]  # [2, 1, C]
    reg = self.register_token[...].astype(jnp.float32)[0]  # [2, R, C]
    sel = jnp.asarray(np.where(first, 0, 1))
    parts = [cam[sel]]
    if self.state_token is not None:
      state_idx = jnp.asarray(np.arange(N) // V)
      parts.append(self.state_token[...].astype(jnp.float32)[state_idx][:, None, :])
    parts += [reg[sel], patches]
    tokens = jnp.concatenate(parts, axis=1)  # [N, P, C]
    P = tokens.shape[1]
    pos = rope_positions(h, w, cfg.num_special_tokens)  # [P, 2]
    pos_global = np.tile(pos, (N, 1))  # [N·P, 2]

    if cfg.remat:
      return self._scan_layers(tokens, pos, pos_global)
    outputs = []
    for fb, gb in zip(self.frame_blocks, self.global_blocks):
      tokens = fb(tokens, pos=pos)
      frame_out = tokens
      tokens = gb(tokens.reshape(1, N * P, C), pos=pos_global).reshape(N, P, C)
      outputs.append(jnp.concatenate([frame_out, tokens], axis=-1))
    return outputs

  def _scan_layers(self, tokens, pos, pos_global):
    """The same L layers as a lax.scan over stacked per-layer params with a checkpointed body.

    Why a scan: per-block jax.checkpoint in an unrolled loop did not lower memory on XLA's CPU
    backend (its schedule keeps every block's activations; measured in benchmarks/RESULTS.md),
    while a checkpointed scan body can only be recomputed inside the backward loop, so the step
    keeps just one [N, P, C] carry per layer. Numerically identical to the loop.
    """
    N, P, C = tokens.shape
    f_def, f_states = _stack_states(self.frame_blocks)
    g_def, g_states = _stack_states(self.global_blocks)

    @jax.checkpoint
    def body(x, st):
      fs, gs = st
      x = nnx.merge(f_def, fs)(x, pos=pos)
      frame_out = x
      x = nnx.merge(g_def, gs)(x.reshape(1, N * P, C), pos=pos_global).reshape(N, P, C)
      return x, jnp.concatenate([frame_out, x], axis=-1)

    _, outs = jax.lax.scan(body, tokens, (f_states, g_states))
    return [outs[i] for i in range(outs.shape[0])]


def _stack_states(blocks):
  """Identical-structure modules -> (graphdef, state with a leading [L] axis on every leaf)."""
  splits = [nnx.split(b) for b in blocks]
  graphdef = splits[0][0]
  return graphdef, jax.tree.map(lambda *a: jnp.stack(a), *[s for _, s in splits])
