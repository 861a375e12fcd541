"""Cross-State Attention (DESIGN decision 2): each state's summary attends to the other states.

One pre-norm block at the heads' width D = 2C: z̃_s = z_s + proj(attn(q(LN_q(z_s)),
kv(LN_kv(F_{≠s})))), then z̃_s += MLP(LN_2(z̃_s)). Keys/values are the last-layer patch tokens of
every frame of all *other* states (for S = 2 exactly the paper's F_{1−s}).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from flax import nnx

from artsplat_jax.model.layers import LayerNorm, Linear, Mlp, dot_product_attention


class CrossStateAttention(nnx.Module):
  def __init__(
    self,
    dim: int,
    num_heads: int,
    *,
    mlp_ratio: float = 4.0,
    rngs: nnx.Rngs,
    dtype="float32",
    param_dtype="float32",
  ):
    kw = dict(rngs=rngs, dtype=dtype, param_dtype=param_dtype)
    self.num_heads = num_heads
    self.norm_q = LayerNorm(dim, 1e-5, param_dtype=param_dtype)
    self.norm_kv = LayerNorm(dim, 1e-5, param_dtype=param_dtype)
    self.q = Linear(dim, dim, **kw)
    self.kv = Linear(dim, 2 * dim, **kw)
    self.proj = Linear(dim, dim, **kw)
    self.norm2 = LayerNorm(dim, 1e-5, param_dtype=param_dtype)
    self.mlp = Mlp(dim, int(dim * mlp_ratio), dim, **kw)

  def __call__(self, z, patches):
    """z [S, D] state summaries; patches [S, T, D] (T = V·N_p patch tokens of state s).

    -> z̃ [S, D] fp32. Requires S >= 2 (every state needs another state to attend to).
    """
    S, D = z.shape
    T = patches.shape[1]
    h, d = self.num_heads, D // self.num_heads
    q = self.q(self.norm_q(z)).reshape(S, 1, h, d).transpose(0, 2, 1, 3)  # [S, h, 1, d]
    kv = self.kv(self.norm_kv(patches.reshape(S * T, D)))  # [S·T, 2D]
    k, v = (
      kv[:, i * D : (i + 1) * D].reshape(1, S * T, h, d).transpose(0, 2, 1, 3) for i in range(2)
    )  # [1, h, S·T, d]
    owner = np.repeat(np.arange(S), T)
    mask = jnp.asarray(owner[None, :] != np.arange(S)[:, None])[:, None, None, :]  # [S,1,1,S·T]
    o = dot_product_attention(
      q, jnp.broadcast_to(k, (S,) + k.shape[1:]), jnp.broadcast_to(v, (S,) + v.shape[1:]), mask=mask
    )
    o = o.transpose(0, 2, 1, 3).reshape(S, D)
    z = z.astype(jnp.float32) + self.proj(o).astype(jnp.float32)
    return z + self.mlp(self.norm2(z)).astype(jnp.float32)
