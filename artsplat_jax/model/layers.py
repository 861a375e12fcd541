"""Transformer building blocks shared by the DINOv2 encoder, the aggregator, the camera head and CSA.

Parameters mirror PyTorch state-dict names (`weight`, `bias`, `gamma`) so the weight converter
maps names one to one; layouts are JAX's: a Linear `weight` is [in, out] (PyTorch stores
[out, in]). All modules are Flax NNX, used functionally (split once, merged inside `apply`).

Numerics follow PyTorch/VGGT: exact-erf GELU, LayerNorm computed in fp32 with an explicit eps,
softmax attention with scale 1/sqrt(head_dim). Mixed precision mimics CUDA autocast: matmuls run in
the layer's compute `dtype` (e.g. bf16) while LayerNorm outputs and the residual stream stay fp32.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

# The attention implementations (XLA reference twin, blockwise CPU version, cuDNN / splash) and
# the one place that chooses between them live in model/attention.py; re-exported for callers.
from artsplat_jax.model.attention import attention_reference, dot_product_attention  # noqa: F401


def as_dtype(name) -> jnp.dtype:
  """'float32' / 'bfloat16' / a dtype -> jnp dtype."""
  return jnp.dtype(name)


def gelu(x):
  """Exact (erf) GELU, as torch.nn.GELU() (Flax's default is the tanh approximation)."""
  return jax.nn.gelu(x, approximate=False)


class NumpyRngs:
  """Stands in for nnx.Rngs during `init`: initial values drawn with numpy on the host.

  Eager jax.random init compiles one kernel per distinct shape (tens of seconds on a loaded
  2-core CPU); numpy draws cost milliseconds. Under `jax.eval_shape` (abstract init) a real
  nnx.Rngs is used, so no values are computed.
  """

  def __init__(self, seed: int):
    self.gen = np.random.default_rng(seed)

  def params(self):
    return self


class AbstractRngs(NumpyRngs):
  """For building a model under `jax.eval_shape` only: random initialisers return traced zeros
  of the right shape (tracing ~1500 threefry samplers at full size costs tens of seconds)."""

  def __init__(self):
    pass


def trunc_normal(key, shape, std=0.02, dtype=jnp.float32):
  """Truncated normal N(0, std²) cut at ±2σ (timm's trunc_normal_, used by VGGT/DINOv2)."""
  if isinstance(key, AbstractRngs):
    return jnp.zeros(shape, dtype)
  if isinstance(key, NumpyRngs):
    x = key.gen.standard_normal(shape)
    bad = np.abs(x) > 2.0
    while bad.any():
      x[bad] = key.gen.standard_normal(int(bad.sum()))
      bad = np.abs(x) > 2.0
    return jnp.asarray((std * x).astype(np.dtype(dtype)))
  return (std * jax.random.truncated_normal(key, -2.0, 2.0, shape)).astype(dtype)


def uniform(key, shape, bound, dtype=jnp.float32):
  """U(−bound, bound)."""
  if isinstance(key, AbstractRngs):
    return jnp.zeros(shape, dtype)
  if isinstance(key, NumpyRngs):
    return jnp.asarray(key.gen.uniform(-bound, bound, shape).astype(np.dtype(dtype)))
  return jax.random.uniform(key, shape, dtype, -bound, bound)


def const(shape, value, dtype=jnp.float32):
  """A constant array, built on the host (no per-shape compile)."""
  return jnp.asarray(np.full(shape, value, np.dtype(dtype)))


class Identity(nnx.Module):
  """Parameter-free placeholder so list indices match PyTorch nn.Sequential indices."""

  def __call__(self, x):
    return x


class ReLU(Identity):
  def __call__(self, x):
    return jax.nn.relu(x)


class SiLU(Identity):
  def __call__(self, x):
    return jax.nn.silu(x)


class Linear(nnx.Module):
  """y = x W + b, W [in, out]; optional LoRA y += (α/r)·(x A) B with A [in, r], B [r, out].

  LoRA B starts at zero, so a fresh adapter leaves the base output unchanged. LoRA params are
  `nnx.LoRAParam` leaves named `lora_a` / `lora_b` (the path-based groups select them).
  x: [..., in] -> [..., out] in `dtype`.
  """

  torch_layout = "linear"  # PyTorch stores weight [out, in]

  def __init__(
    self,
    in_features: int,
    out_features: int,
    *,
    rngs: nnx.Rngs,
    bias: bool = True,
    lora_rank: int = 0,
    lora_alpha: float = 16.0,
    dtype="float32",
    param_dtype="float32",
    init_std: float = 0.02,
    zero_init: bool = False,
  ):
    pdt = as_dtype(param_dtype)
    self.in_features, self.out_features = in_features, out_features
    self.dtype = as_dtype(dtype)
    if zero_init:
      w = const((in_features, out_features), 0.0, pdt)
    else:
      w = trunc_normal(rngs.params(), (in_features, out_features), init_std, pdt)
    self.weight = nnx.Param(w)
    self.bias = nnx.Param(const((out_features,), 0.0, pdt)) if bias else None
    self.lora_rank = lora_rank
    if lora_rank > 0:
      # PEFT-style init: A ~ U(±1/sqrt(in)) (kaiming-uniform with a = sqrt(5)), B = 0.
      bound = 1.0 / math.sqrt(in_features)
      self.lora_a = nnx.LoRAParam(uniform(rngs.params(), (in_features, lora_rank), bound, pdt))
      self.lora_b = nnx.LoRAParam(const((lora_rank, out_features), 0.0, pdt))
      self.lora_scale = float(lora_alpha) / float(lora_rank)

  def __call__(self, x):
    dt = self.dtype
    x = x.astype(dt)
    y = jnp.matmul(x, self.weight[...].astype(dt))
    if self.lora_rank > 0:
      low = jnp.matmul(x, self.lora_a[...].astype(dt))
      y = y + (self.lora_scale * jnp.matmul(low, self.lora_b[...].astype(dt))).astype(dt)
    if self.bias is not None:
      y = y + self.bias[...].astype(dt)
    return y


class LayerNorm(nnx.Module):
  """LayerNorm over the last axis, computed in fp32 (autocast keeps LN fp32). Returns fp32."""

  def __init__(self, dim: int, eps: float, *, affine: bool = True, param_dtype="float32"):
    self.eps = float(eps)
    pdt = as_dtype(param_dtype)
    self.weight = nnx.Param(const((dim,), 1.0, pdt)) if affine else None
    self.bias = nnx.Param(const((dim,), 0.0, pdt)) if affine else None

  def __call__(self, x):
    x = x.astype(jnp.float32)
    mu = jnp.mean(x, axis=-1, keepdims=True)
    var = jnp.mean(jnp.square(x - mu), axis=-1, keepdims=True)
    y = (x - mu) * jax.lax.rsqrt(var + self.eps)
    if self.weight is not None:
      y = y * self.weight[...].astype(jnp.float32) + self.bias[...].astype(jnp.float32)
    return y


class LayerScale(nnx.Module):
  """x * γ, γ [dim] initialised to `init_values` (0.01 in VGGT blocks, 1.0 in DINOv2)."""

  def __init__(self, dim: int, init_values: float, param_dtype="float32"):
    self.gamma = nnx.Param(const((dim,), init_values, as_dtype(param_dtype)))

  def __call__(self, x):
    # fp32 like autocast's promotion of (bf16 activation) * (fp32 gamma).
    return x.astype(jnp.float32) * self.gamma[...].astype(jnp.float32)


class Mlp(nnx.Module):
  """fc1 -> exact GELU -> fc2. [..., in] -> [..., out]."""

  def __init__(
    self,
    in_features: int,
    hidden: int,
    out_features: int,
    *,
    rngs: nnx.Rngs,
    dtype="float32",
    param_dtype="float32",
  ):
    self.fc1 = Linear(in_features, hidden, rngs=rngs, dtype=dtype, param_dtype=param_dtype)
    self.fc2 = Linear(hidden, out_features, rngs=rngs, dtype=dtype, param_dtype=param_dtype)

  def __call__(self, x):
    return self.fc2(gelu(self.fc1(x)))


# ----------------------------------------------------------------------------------- RoPE
def rope_positions(h: int, w: int, num_special: int) -> np.ndarray:
  """VGGT's 2D RoPE positions for one frame: [num_special + h·w, 2] int32 (y, x).

  Patch tokens (row-major) get (row + 1, col + 1); special tokens (camera, state, registers)
  get (0, 0). The same per-frame positions are reused in global attention.
  """
  yy, xx = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
  patches = np.stack([yy.reshape(-1), xx.reshape(-1)], -1) + 1
  special = np.zeros((num_special, 2), np.int64)
  return np.concatenate([special, patches], 0).astype(np.int32)


def apply_rope_2d(x, pos, base: float):
  """2D rotary embedding (VGGT's RoPE2D): x [..., T, D] (per head), pos [T, 2] (y, x).

  The first D/2 channels rotate with y, the last D/2 with x. In each half of size d: frequencies
  f_i = base^(−2i/d), i < d/2, tables duplicated as [a_0..a_{d/2−1}, a_0..], rotate-half style:
  out = x cos + rot(x) sin with rot(x) = concat(−x[d/2:], x[:d/2]). Computed in x's dtype.
  """
  D = x.shape[-1]
  d = D // 2
  inv_freq = 1.0 / (base ** (np.arange(0, d, 2, dtype=np.float64) / d))  # [d/2]

  def rot1d(t, p):
    ang = p.astype(np.float64)[:, None] * inv_freq[None, :]  # [T, d/2]
    ang = np.concatenate([ang, ang], -1)  # [T, d]
    cos = jnp.asarray(np.cos(ang), x.dtype)
    sin = jnp.asarray(np.sin(ang), x.dtype)
    t1, t2 = t[..., : d // 2], t[..., d // 2 :]
    rot = jnp.concatenate([-t2, t1], -1)
    return t * cos + rot * sin

  return jnp.concatenate([rot1d(x[..., :d], pos[:, 0]), rot1d(x[..., d:], pos[:, 1])], -1)


class Attention(nnx.Module):
  """Multi-head self-attention as VGGT/DINOv2: fused qkv [q | k | v] (head-major), optional
  per-head q/k LayerNorm (shared across heads, before RoPE), optional 2D RoPE, proj.

  x [B, T, C] -> [B, T, C]. LoRA (rank > 0) on qkv and proj.
  """

  def __init__(
    self,
    dim: int,
    num_heads: int,
    *,
    rngs: nnx.Rngs,
    qk_norm: bool = False,
    norm_eps: float = 1e-5,
    rope_freq: float = 0.0,
    lora_rank: int = 0,
    lora_alpha: float = 16.0,
    dtype="float32",
    param_dtype="float32",
    q_chunk: int = 0,
  ):
    self.num_heads = num_heads
    self.head_dim = dim // num_heads
    self.rope_freq = float(rope_freq)
    self.q_chunk = q_chunk
    self.dtype = as_dtype(dtype)
    lin = dict(
      rngs=rngs, lora_rank=lora_rank, lora_alpha=lora_alpha, dtype=dtype, param_dtype=param_dtype
    )
    self.qkv = Linear(dim, 3 * dim, **lin)
    if qk_norm:
      self.q_norm = LayerNorm(self.head_dim, norm_eps, param_dtype=param_dtype)
      self.k_norm = LayerNorm(self.head_dim, norm_eps, param_dtype=param_dtype)
    else:
      self.q_norm = self.k_norm = None
    self.proj = Linear(dim, dim, **lin)

  def __call__(self, x, pos=None):
    B, T, C = x.shape
    qkv = self.qkv(x).reshape(B, T, 3, self.num_heads, self.head_dim)
    q, k, v = (jnp.moveaxis(qkv[:, :, i], 2, 1) for i in range(3))  # [B, h, T, d]
    if self.q_norm is not None:
      q, k = self.q_norm(q), self.k_norm(k)  # fp32 out, as under autocast
    if self.rope_freq > 0 and pos is not None:
      q = apply_rope_2d(q, pos, self.rope_freq)
      k = apply_rope_2d(k, pos, self.rope_freq)
    dt = self.dtype
    o = dot_product_attention(q.astype(dt), k.astype(dt), v.astype(dt), q_chunk=self.q_chunk)
    o = jnp.moveaxis(o, 1, 2).reshape(B, T, C)
    return self.proj(o)


class Block(nnx.Module):
  """Pre-norm transformer block: x += ls1(attn(norm1(x))); x += ls2(mlp(norm2(x))).

  x [B, T, C] (fp32 residual stream) -> [B, T, C] fp32.
  """

  def __init__(
    self,
    dim: int,
    num_heads: int,
    *,
    rngs: nnx.Rngs,
    mlp_ratio: float = 4.0,
    norm_eps: float = 1e-5,
    init_values: float = 0.01,
    qk_norm: bool = False,
    rope_freq: float = 0.0,
    lora_rank: int = 0,
    lora_alpha: float = 16.0,
    dtype="float32",
    param_dtype="float32",
    q_chunk: int = 0,
  ):
    self.norm1 = LayerNorm(dim, norm_eps, param_dtype=param_dtype)
    self.attn = Attention(
      dim,
      num_heads,
      rngs=rngs,
      qk_norm=qk_norm,
      norm_eps=norm_eps,
      rope_freq=rope_freq,
      lora_rank=lora_rank,
      lora_alpha=lora_alpha,
      dtype=dtype,
      param_dtype=param_dtype,
      q_chunk=q_chunk,
    )
    self.ls1 = LayerScale(dim, init_values, param_dtype)
    self.norm2 = LayerNorm(dim, norm_eps, param_dtype=param_dtype)
    self.mlp = Mlp(dim, int(dim * mlp_ratio), dim, rngs=rngs, dtype=dtype, param_dtype=param_dtype)
    self.ls2 = LayerScale(dim, init_values, param_dtype)

  def __call__(self, x, pos=None):
    x = x.astype(jnp.float32)
    x = x + self.ls1(self.attn(self.norm1(x), pos)).astype(jnp.float32)
    x = x + self.ls2(self.mlp(self.norm2(x))).astype(jnp.float32)
    return x


def call_block(block: nnx.Module, remat: bool, x, **static):
  """block(x, **static), optionally under jax.checkpoint (activations recomputed in backward).

  `static` (e.g. numpy RoPE positions) is closed over, not traced. The module is split/merged
  around the checkpointed pure function so nnx state stays functional.
  """
  if not remat:
    return block(x, **static)
  graphdef, state = nnx.split(block)

  @jax.checkpoint
  def f(state, x):
    return nnx.merge(graphdef, state)(x, **static)

  return f(state, x)
