"""Softmax attention: the XLA reference, a blockwise fused version for CPU, and the platforms'
fused kernels, chosen in one place (`dot_product_attention`).

All take q [B, h, Tq, d], k/v [B, h, Tk, d] and an optional boolean mask broadcastable to
[B, h, Tq, Tk] (True = attend), compute logits and softmax in fp32 with scale 1/sqrt(d), and
return [B, h, Tq, d] in v's dtype. A fully masked row attends uniformly to every key (the
reference's finfo.min fill), in every implementation.

- `attention_reference`: einsum -> softmax -> einsum (the obviously-correct twin). Writes the
  whole [B, h, Tq, Tk] logits tensor; its autodiff keeps the softmax for the backward.
- `attention_blockwise`: the same function computed over blocks of (batch·head) groups and
  query rows, each block's logits at most `block_bytes`, with a custom VJP that saves only the
  per-row max and sum and recomputes each block's probabilities in the backward (flash-style).
  Blocks divide the token counts (never padded; a remainder block where no divisor fits), and
  with everything inside the budget it is a single block (no loop at all). It also folds the
  1/sqrt(d) scale into the exponent and normalises after the PV product (one pass less over the
  logits). Measured speed-ups on the project's 2-core CPU box: benchmarks/RESULTS.md,
  "VGGT-size CPU forward".
- `attention_native` (CPU, fp32, no mask): the blockwise function with a native forward
  (model/native/attention_cpu.cc: register-blocked AVX2 products and a fused max/exp/sum pass
  per row) and the blockwise XLA backward from the same saved row statistics. The default on
  CPU wherever the native library builds.
- `attention_cudnn` (GPU, bf16/fp16: jax.nn.dot_product_attention's cuDNN flash attention) and
  `attention_splash` (TPU: Pallas splash attention).

Why no online softmax over key blocks: with whole key rows per block the largest key count the
model meets (8 × 448² = 8,232 tokens, or 32 × 518² = 44,000) still gives blocks of ≥ 400 query
rows inside the budget, and in a scratch comparison on the shared 2-core box (sequential
timings, not kept in benchmarks/) a flash-style loop over key blocks with carry rescaling was
1.4–2.4× slower than whole rows on XLA:CPU.
"""

from __future__ import annotations

import functools
import math
import os
import warnings
from typing import Optional, Tuple

import jax
import jax.numpy as jnp
import numpy as np

from artsplat_jax.model import native

IMPLEMENTATIONS = ("reference", "blockwise", "native", "cudnn", "splash")
# Budgets of the blockwise attention's fp32 logits blocks, bytes, measured on the 2-core box
# (benchmarks/RESULTS.md, "VGGT-size CPU forward", round-robin timings). Rows of one (batch,
# head) group: 2,088 tokens: all 2,088 rows 121 ms, 1,044 rows 127 ms, 348 rows 153 ms;
# 8,232 tokens: 686-2,058 rows all 2.18-2.35 s. So cache-sized blocks are not what XLA:CPU
# wants (its per-op cost dominates small blocks), and 72 MB keeps whole rows at 2,088 tokens
# and 2,058-row blocks at 8,232. Several groups per block only for short sequences: 2 groups x
# 2,088 rows took 213 ms against 121 ms for one, while frame attention (128 groups x 261 rows)
# took 32 ms with 8 groups per block (2 MB), 43 ms with 1 and 64 ms with all 128.
DEFAULT_BLOCK_BYTES = 72 * 2**20
GROUP_BLOCK_BYTES = 4 * 2**20
# The backward holds ~4 block-sized fp32 arrays (p, dP, dS and a cast) where the forward holds
# 2: its budgets are the forward's divided by this, for memory (speed measured alike: 2,088
# tokens, value + grad, 463 ms by default = forward 2,088 rows, backward 1,044; 460 ms with
# 1,044 rows both ways; 477 ms with 348).
BWD_BUDGET_DIVISOR = 8
_ENV = "ARTSPLAT_ATTENTION"


# ------------------------------------------------------------------------- reference twin
def attention_reference(q, k, v, *, mask=None):
  """einsum -> softmax -> einsum over the whole [B, h, Tq, Tk] logits (see module docstring)."""
  scale = 1.0 / math.sqrt(q.shape[-1])
  s = jnp.einsum("bhqd,bhkd->bhqk", q, k, preferred_element_type=jnp.float32) * scale
  if mask is not None:
    s = jnp.where(mask, s, jnp.finfo(jnp.float32).min)
  p = jax.nn.softmax(s, axis=-1)
  return jnp.einsum("bhqk,bhkd->bhqd", p.astype(v.dtype), v)


# ------------------------------------------------------------------------- block choice
def _largest_divisor_at_most(n: int, cap: int) -> int:
  cap = max(1, min(n, cap))
  for c in range(cap, 0, -1):
    if n % c == 0:
      return c
  return 1


def attention_blocks(
  groups: int,
  tq: int,
  tk: int,
  block_bytes: int = DEFAULT_BLOCK_BYTES,
  max_rows: int = 0,
  group_bytes: int = GROUP_BLOCK_BYTES,
) -> Tuple[int, int]:
  """(groups per block, query rows per block) for the blockwise attention.

  The fp32 logits of one group's block, bq·tk·4 bytes, stay within `block_bytes` (one row is the
  floor): bq is the largest divisor of tq within that and `max_rows` (if > 0); where that
  divisor is under half the allowed rows (tq prime or nearly), bq = the allowed rows and the
  last block is a shorter remainder. With whole rows (bq = tq) a block takes as many groups as
  divide `groups` and keep gb·tq·tk·4 within min(`group_bytes`, `block_bytes`). Nothing is
  ever padded; everything within budget is one block (no loop).
  """
  for name, val in (
    ("groups", groups),
    ("tq", tq),
    ("tk", tk),
    ("block_bytes", block_bytes),
    ("group_bytes", group_bytes),
  ):
    if int(val) < 1:
      raise ValueError(f"attention_blocks: {name} must be >= 1, got {val}")
  row_bytes = 4 * tk
  cap = max(1, min(tq, block_bytes // row_bytes))
  if max_rows > 0:
    cap = min(cap, max_rows)
  bq = _largest_divisor_at_most(tq, cap)
  if 2 * bq < cap:
    bq = cap
  gb = 1
  if bq == tq:
    gb = _largest_divisor_at_most(groups, max(1, min(group_bytes, block_bytes) // (row_bytes * tq)))
  return gb, bq


def _backward_blocks(groups, tq, tk, block_bytes, max_rows, group_bytes):
  """The backward's (groups per block, rows per block): both budgets / BWD_BUDGET_DIVISOR."""
  return attention_blocks(
    groups,
    tq,
    tk,
    max(1, block_bytes // BWD_BUDGET_DIVISOR),
    max_rows,
    max(1, group_bytes // BWD_BUDGET_DIVISOR),
  )


# ------------------------------------------------------------------------- blockwise
def _row_segments(tq: int, bq: int):
  """[(start, rows per block, number of blocks)]: full blocks, then the remainder (if any)."""
  n, r = divmod(tq, bq)
  segs = [(0, bq, n)] if n else []
  if r:
    segs.append((n * bq, r, 1))
  return segs


def _logits(qb, kb, mb):
  s = jnp.einsum("gqd,gkd->gqk", qb, kb, preferred_element_type=jnp.float32)
  if mb is not None:
    s = jnp.where(mb, s, jnp.finfo(jnp.float32).min)
  return s


def _fwd_block(qb, kb, vb, mb, scale):
  """One block: qb [g, r, d], kb/vb [g, Tk, d], mb [g, r|1, Tk] or None ->
  (out [g, r, d] in v's dtype, scaled row max [g, r], row sum [g, r]) (fp32 statistics)."""
  s = _logits(qb, kb, mb)
  m = jnp.max(s, axis=-1, keepdims=True)
  e = jnp.exp((s - m) * scale)
  l = jnp.sum(e, axis=-1, keepdims=True)
  o = jnp.einsum("gqk,gkd->gqd", e.astype(vb.dtype), vb, preferred_element_type=jnp.float32)
  return (o / l).astype(vb.dtype), (m * scale)[..., 0], l[..., 0]


def _bwd_block(qb, kb, vb, mb, dob, msb, lb, deltab, scale):
  """Gradients of one block from the saved row statistics: (dq [g, r, d], dk, dv [g, Tk, d]),
  fp32. p = exp(s·scale − m)/l; dS = scale·p·(dP − δ) with δ = rowsum(dO·O)."""
  dt = qb.dtype
  s = _logits(qb, kb, mb)
  p = jnp.exp(s * scale - msb[..., None]) / lb[..., None]
  dv = jnp.einsum("gqk,gqd->gkd", p.astype(dt), dob, preferred_element_type=jnp.float32)
  dp = jnp.einsum("gqd,gkd->gqk", dob, vb, preferred_element_type=jnp.float32)
  ds = p * (dp - deltab[..., None]) * scale
  if mb is not None:
    ds = jnp.where(mb, ds, 0.0)  # the reference's where() passes no gradient to masked logits
  ds = ds.astype(dt)
  dq = jnp.einsum("gqk,gkd->gqd", ds, kb, preferred_element_type=jnp.float32)
  dk = jnp.einsum("gqk,gqd->gkd", ds, qb, preferred_element_type=jnp.float32)
  return dq, dk, dv


def _split_groups(x, gb):
  """[G, ...] -> [G/gb, gb, ...]."""
  return x.reshape((x.shape[0] // gb, gb) + x.shape[1:])


def _rows(x, start, rows, n):
  """Rows [start, start + rows·n) of axis 1 of x [g, T, ...] -> [n, g, rows, ...]."""
  x = jax.lax.slice_in_dim(x, start, start + rows * n, axis=1)
  x = x.reshape((x.shape[0], n, rows) + x.shape[2:])
  return jnp.moveaxis(x, 1, 0)


def _unrows(x):
  """[n, g, rows, ...] -> [g, n·rows, ...]."""
  x = jnp.moveaxis(x, 0, 1)
  return x.reshape((x.shape[0], x.shape[1] * x.shape[2]) + x.shape[3:])


def _mask_rows(mg, start, rows, n):
  """The mask of a row segment: [n, g, rows|1, Tk] (a row-broadcast mask is shared)."""
  if mg.shape[1] == 1:
    return jnp.broadcast_to(mg[None], (n,) + mg.shape)
  return _rows(mg, start, rows, n)


def _maybe_map(f, xs, n):
  """lax.map over the leading axis, or a direct call when there is one element (no loop)."""
  if n == 1:
    return jax.tree.map(lambda a: a[None], f(jax.tree.map(lambda a: a[0], xs)))
  return jax.lax.map(f, xs)


def _blockwise_fwd_impl(qg, kg, vg, mg, gb, bq):
  """qg [G, Tq, d], kg/vg [G, Tk, d], mg [G, Tq|1, Tk] or None -> (o, m, l) ([G, Tq, ...])."""
  scale = 1.0 / math.sqrt(qg.shape[-1])
  G, Tq = qg.shape[:2]
  outs = []
  for start, rows, n in _row_segments(Tq, bq):

    def group_block(a, start=start, rows=rows, n=n):
      qb, kb, vb, mb = a
      xs = (_rows(qb, start, rows, n), None if mb is None else _mask_rows(mb, start, rows, n))
      res = _maybe_map(lambda x: _fwd_block(x[0], kb, vb, x[1], scale), xs, n)
      return tuple(_unrows(r) for r in res)

    xs = tuple(None if x is None else _split_groups(x, gb) for x in (qg, kg, vg, mg))
    res = _maybe_map(group_block, xs, G // gb)
    outs.append(tuple(r.reshape((G,) + r.shape[2:]) for r in res))
  return tuple(
    jnp.concatenate(parts, axis=1) if len(parts) > 1 else parts[0] for parts in zip(*outs)
  )


def _blockwise_bwd_impl(qg, kg, vg, mg, og, msg, lg, dog, gb, bq):
  scale = 1.0 / math.sqrt(qg.shape[-1])
  G, Tq = qg.shape[:2]
  delta = jnp.sum(dog.astype(jnp.float32) * og.astype(jnp.float32), axis=-1)  # [G, Tq]
  dqs, dk, dv = [], 0.0, 0.0
  for start, rows, n in _row_segments(Tq, bq):

    def group_block(a, start=start, rows=rows, n=n):
      qb, kb, vb, mb, dob, msb, lb, deltab = a
      xs = tuple(_rows(x, start, rows, n) for x in (qb, dob, msb, lb, deltab))
      xs = xs + ((None if mb is None else _mask_rows(mb, start, rows, n)),)

      def step(carry, x):
        qr, dor, msr, lr, dr, mr = x
        dq, dkb, dvb = _bwd_block(qr, kb, vb, mr, dor, msr, lr, dr, scale)
        return (carry[0] + dkb, carry[1] + dvb), dq

      # dk and dv have their own widths (d and dv differ in cross-attention-like uses).
      zeros = (jnp.zeros(kb.shape, jnp.float32), jnp.zeros(vb.shape, jnp.float32))
      if n == 1:
        (dkb, dvb), dq = step(zeros, jax.tree.map(lambda a: a[0], xs))
        dq = dq[None]
      else:
        (dkb, dvb), dq = jax.lax.scan(step, zeros, xs)
      return _unrows(dq), dkb, dvb

    xs = tuple(
      None if x is None else _split_groups(x, gb) for x in (qg, kg, vg, mg, dog, msg, lg, delta)
    )
    dq, dkp, dvp = _maybe_map(group_block, xs, G // gb)
    dqs.append(dq.reshape((G,) + dq.shape[2:]))
    dk = dk + dkp.reshape(kg.shape)
    dv = dv + dvp.reshape(vg.shape)
  dq = jnp.concatenate(dqs, axis=1) if len(dqs) > 1 else dqs[0]
  return dq.astype(qg.dtype), dk.astype(kg.dtype), dv.astype(vg.dtype)


# blocks = ((gb, bq) of the forward, (gb, bq) of the backward): the saved row statistics make
# the two independent.
@functools.partial(jax.custom_vjp, nondiff_argnums=(4,))
def _blockwise(qg, kg, vg, mg, blocks):
  return _blockwise_fwd_impl(qg, kg, vg, mg, *blocks[0])[0]


def _blockwise_fwd(qg, kg, vg, mg, blocks):
  o, ms, l = _blockwise_fwd_impl(qg, kg, vg, mg, *blocks[0])
  return o, (qg, kg, vg, mg, o, ms, l)


def _blockwise_bwd(blocks, res, do):
  qg, kg, vg, mg, o, ms, l = res
  dq, dk, dv = _blockwise_bwd_impl(qg, kg, vg, mg, o, ms, l, do, *blocks[1])
  return dq, dk, dv, None


_blockwise.defvjp(_blockwise_fwd, _blockwise_bwd)


# The native forward returns the same (o, scaled row max, row sum) as _blockwise_fwd_impl, so
# the backward is the XLA blockwise one. bwd_blocks = (gb, bq) of that backward.
@functools.partial(jax.custom_vjp, nondiff_argnums=(3,))
def _native(qg, kg, vg, bwd_blocks):
  return native.attention_fwd(qg, kg, vg)[0]


def _native_fwd(qg, kg, vg, bwd_blocks):
  o, ms, l = native.attention_fwd(qg, kg, vg)
  return o, (qg, kg, vg, o, ms, l)


def _native_bwd(bwd_blocks, res, do):
  qg, kg, vg, o, ms, l = res
  return _blockwise_bwd_impl(qg, kg, vg, None, o, ms, l, do, *bwd_blocks)


_native.defvjp(_native_fwd, _native_bwd)


def attention_native(q, k, v, *, max_rows: int = 0):
  """`attention_blockwise` with the native CPU forward (fp32, no mask; needs
  `native.available()`). Values match `attention_reference` to fp32 rounding (the native exp
  is a ~1-ulp polynomial); the gradients are the blockwise backward's (`max_rows` caps its
  query rows per block; the forward's blocks are sized for the cache in the kernel)."""
  _check_qkv(q, k, v, None, "attention_native")
  if q.dtype != jnp.float32 or k.dtype != jnp.float32 or v.dtype != jnp.float32:
    raise ValueError(f"attention_native: float32 only, got {q.dtype}, {k.dtype}, {v.dtype}")
  B, h, Tq, d = q.shape
  Tk = k.shape[2]
  G = B * h
  bwd_blocks = _backward_blocks(G, Tq, Tk, DEFAULT_BLOCK_BYTES, max_rows, GROUP_BLOCK_BYTES)
  o = _native(q.reshape(G, Tq, d), k.reshape(G, Tk, d), v.reshape(G, Tk, v.shape[-1]), bwd_blocks)
  return o.reshape(B, h, Tq, v.shape[-1])


def attention_blockwise(
  q,
  k,
  v,
  *,
  mask=None,
  block_bytes: int = DEFAULT_BLOCK_BYTES,
  max_rows: int = 0,
  group_bytes: int = GROUP_BLOCK_BYTES,
):
  """The reference's function over logits blocks chosen by `attention_blocks(block_bytes,
  max_rows, group_bytes)` (module docstring); the backward's blocks use both budgets divided by
  BWD_BUDGET_DIVISOR. Values and gradients (q, k, v) match `attention_reference` to fp32
  rounding."""
  _check_qkv(q, k, v, mask, "attention_blockwise")
  B, h, Tq, d = q.shape
  Tk = k.shape[2]
  G = B * h
  blocks = (
    attention_blocks(G, Tq, Tk, block_bytes, max_rows, group_bytes),
    _backward_blocks(G, Tq, Tk, block_bytes, max_rows, group_bytes),
  )
  mg = None
  if mask is not None:
    m = jnp.asarray(mask)
    m = m.reshape((1,) * (4 - m.ndim) + m.shape)
    m = jnp.broadcast_to(m, (B, h, m.shape[2], Tk))  # rows stay 1 when broadcast over queries
    mg = m.reshape(G, m.shape[2], Tk)
  o = _blockwise(
    q.reshape(G, Tq, d), k.reshape(G, Tk, d), v.reshape(G, Tk, v.shape[-1]), mg, blocks
  )
  return o.reshape(B, h, Tq, v.shape[-1])


# ------------------------------------------------------------------------- platform kernels
def attention_cudnn(q, k, v, *, mask=None):
  """cuDNN flash attention via jax.nn.dot_product_attention (GPU; bf16/fp16; layout BTNH)."""
  sw = lambda x: jnp.swapaxes(x, 1, 2)  # noqa: E731  [B, h, T, d] <-> [B, T, h, d]
  m = (
    None
    if mask is None
    else jnp.asarray(mask).reshape((1,) * (4 - jnp.ndim(mask)) + jnp.shape(mask))
  )
  return sw(jax.nn.dot_product_attention(sw(q), sw(k), sw(v), mask=m, implementation="cudnn"))


def attention_splash(q, k, v, *, mask=None, interpret: bool = False):
  """TPU Pallas splash attention (no mask; Tq, Tk multiples of 128). `interpret` runs the
  kernel in Pallas' interpreter (any backend; for tests)."""
  if mask is not None:
    raise ValueError("attention_splash: dynamic masks are not supported (use blockwise)")
  from jax.experimental.pallas.ops.tpu import splash_attention as sa

  B, h, Tq, d = q.shape
  Tk = k.shape[2]
  heads = sa.MultiHeadMask([sa.FullMask((Tq, Tk)) for _ in range(h)])
  bs = sa.BlockSizes(
    block_q=min(512, Tq),
    block_kv=min(512, Tk),
    block_kv_compute=min(512, Tk),
    block_q_dkv=min(512, Tq),
    block_kv_dkv=min(512, Tk),
    block_kv_dkv_compute=min(512, Tk),
    block_q_dq=min(512, Tq),
    block_kv_dq=min(512, Tk),
  )
  kernel = sa.make_splash_mha(
    heads, head_shards=1, q_seq_shards=1, block_sizes=bs, interpret=interpret
  )
  scale = 1.0 / math.sqrt(d)  # splash does not scale the logits
  return jax.vmap(kernel)((q.astype(jnp.float32) * scale).astype(q.dtype), k, v).astype(v.dtype)


# ------------------------------------------------------------------------- selection
def select_attention(
  platform: str,
  dtype,
  head_dim: int,
  tq: int,
  tk: int,
  has_mask: bool,
  override: Optional[str] = None,
  native_available: bool = False,
) -> str:
  """The implementation for a call: the one place the choice is made.

  `override` (else $ARTSPLAT_ATTENTION) forces one of IMPLEMENTATIONS; a platform kernel forced
  where its conditions fail falls back like the automatic choice. Automatic: GPU -> "cudnn" for
  bf16/fp16 with head_dim ≤ 128 and a multiple of 8; TPU -> "splash" without a mask and with
  Tq, Tk multiples of 128; CPU -> "native" for fp32 without a mask when `native_available`
  (the caller's check that the native library loaded); everything else (bf16 or masked CPU,
  fp32 GPU, masked TPU, ...) -> "blockwise" (XLA).
  """
  override = override if override is not None else os.environ.get(_ENV, "") or None
  if override is not None and override not in IMPLEMENTATIONS:
    raise ValueError(
      f"attention implementation {override!r} (from {'$' + _ENV}) not in {IMPLEMENTATIONS}"
    )
  dt = jnp.dtype(dtype)
  cudnn_ok = (
    platform in ("gpu", "cuda", "rocm")
    and dt in (jnp.bfloat16, jnp.float16)
    and head_dim <= 128
    and head_dim % 8 == 0
    and platform != "rocm"
  )
  splash_ok = platform == "tpu" and not has_mask and tq % 128 == 0 and tk % 128 == 0
  native_ok = platform == "cpu" and dt == jnp.float32 and not has_mask and native_available
  if override in ("reference", "blockwise"):
    return override
  if override == "native":
    return "native" if native_ok else "blockwise"
  if override == "cudnn":
    return "cudnn" if cudnn_ok else "blockwise"
  if override == "splash":
    return "splash" if splash_ok else "blockwise"
  if cudnn_ok:
    return "cudnn"
  if splash_ok:
    return "splash"
  if native_ok:
    return "native"
  return "blockwise"


def _check_qkv(q, k, v, mask, where):
  if q.ndim != 4 or k.ndim != 4 or v.ndim != 4:
    raise ValueError(f"{where}: q, k, v must be [B, h, T, d], got {q.shape}, {k.shape}, {v.shape}")
  if (
    k.shape != v.shape[:3] + (k.shape[3],)
    or q.shape[:2] != k.shape[:2]
    or (q.shape[3] != k.shape[3])
  ):
    raise ValueError(f"{where}: incompatible q {q.shape}, k {k.shape}, v {v.shape}")
  if mask is not None:
    try:
      np.broadcast_shapes(jnp.shape(mask), q.shape[:3] + (k.shape[2],))
    except ValueError:
      raise ValueError(
        f"{where}: mask {jnp.shape(mask)} does not broadcast to {q.shape[:3] + (k.shape[2],)}"
      ) from None


def _platform() -> str:
  return jax.default_backend()


def dot_product_attention(
  q, k, v, *, mask=None, q_chunk: int = 0, implementation: Optional[str] = None
):
  """Softmax attention (module docstring), implementation from `select_attention` for the
  default backend. `q_chunk` > 0 caps the query rows per block of the blockwise version (the
  logits block is otherwise bounded by DEFAULT_BLOCK_BYTES); other implementations ignore it.
  q [B, h, Tq, d], k/v [B, h, Tk, d] -> [B, h, Tq, d] in v's dtype.
  """
  _check_qkv(q, k, v, mask, "dot_product_attention")
  platform = _platform()
  fp32 = all(x.dtype == jnp.float32 for x in (q, k, v))
  # Only look for (and build) the native library where it could be chosen.
  native_ok = platform == "cpu" and fp32 and mask is None and native.available()
  impl = select_attention(
    platform,
    q.dtype,
    q.shape[-1],
    q.shape[2],
    k.shape[2],
    mask is not None,
    implementation,
    native_available=native_ok,
  )
  if impl == "reference":
    return attention_reference(q, k, v, mask=mask)
  if impl == "native":
    return attention_native(q, k, v, max_rows=q_chunk)
  if impl == "cudnn":
    try:
      return attention_cudnn(q, k, v, mask=mask)
    except (ValueError, NotImplementedError, RuntimeError) as e:  # raised while tracing
      warnings.warn(
        f"cuDNN attention unavailable ({e}); using the blockwise XLA version", stacklevel=2
      )
  elif impl == "splash":
    try:
      return attention_splash(q, k, v, mask=mask)
    except (ValueError, NotImplementedError, RuntimeError, ImportError) as e:
      warnings.warn(
        f"splash attention unavailable ({e}); using the blockwise XLA version", stacklevel=2
      )
  return attention_blockwise(q, k, v, mask=mask, max_rows=q_chunk)
