"""Model benchmarks: tiny forward time, the VGGT-size CPU forward and its components against
VGGT's own PyTorch figures, and compile-only memory of the full config.

  python benchmarks/model.py tiny          # jitted forward of ModelConfig.tiny() on 8 × 112²
  python benchmarks/model.py components --size 224   # per-component table (min of --repeats)
  python benchmarks/model.py forward --size 224      # full VGGT-size forward, fp32, 8 frames
  python benchmarks/model.py attention --tokens 8232 --rows 0,2058,1372,686 [--grad]
  python benchmarks/model.py full-infer    # full config, 8 × 448², bf16 compute + bf16 weights
  python benchmarks/model.py full-train    # full config LoRA train step (AdamW), bf16, remat
  python benchmarks/model.py all           # tiny, full-infer, full-train

`components` and `forward` time the model issue 16 compared with VGGT's PyTorch code: VGGT-1B
dimensions with ArtSplat's extras off (no state tokens, CSA, joint or Gaussian head, no LoRA),
camera + depth + point heads, random weights, fp32, 8 frames (1,190,596,120 parameters, the
same count as VGGT-1B). TORCH_MS holds that issue's PyTorch figures (2-core box, 2026-12-16) as
the reference column. Run them under /work/logs/quiet.sh.

Memory numbers come from `jax.jit(f).lower(*ShapeDtypeStructs).compile().memory_analysis()`:
nothing is allocated, the reported peak is arguments + outputs + temporaries − aliased (donated)
buffers of the compiled program on the current backend.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# Measure the checkout this file is in (not whichever artsplat_jax is installed).

import jax
import jax.numpy as jnp
import numpy as np
import optax

from artsplat_jax.model import ModelConfig, abstract_init, apply, init, trainable_mask

GB = 1024**3

# VGGT's PyTorch code on a 2-core box (issue 16, 2026-12-16): ms, min of 5 (components, 224²)
# and min of 3 (full forwards).
TORCH_MS = {
  ("frame block", 224): 378,
  ("DINO block", 224): 355,
  ("global block", 224): 501,
  ("global attention core", 224): 133,
  ("one DPT head", 224): 3095,
  ("camera head", 224): 484,
  ("forward", 224): 36000,
  ("forward", 448): 221500,
}


def vggt_config(**overrides) -> ModelConfig:
  """VGGT-1B as ModelConfig: ArtSplat's extras off, point head on, fp32, heads on all frames at
  once (VGGT's frames_chunk_size 8 covers the 8 benchmark frames)."""
  base = dict(
    use_state_tokens=False,
    use_csa=False,
    use_joint_head=False,
    use_gaussian_head=False,
    use_point_head=True,
    lora_rank=0,
    head_frames_chunk=0,
  )
  base.update(overrides)
  return ModelConfig.full(**base)


def _min_time(f, args, repeats, warmup=True):
  """(compile seconds, min seconds over `repeats` calls, all call seconds) of jitted f.

  Compiled ahead of time, so no timed call includes compilation; `warmup` runs one untimed
  call first (skipped for the full forwards, where one call takes minutes)."""
  t0 = time.perf_counter()
  c = f.lower(*args).compile()
  compile_s = time.perf_counter() - t0
  if warmup:
    jax.block_until_ready(c(*args))
  times = []
  for _ in range(repeats):
    t0 = time.perf_counter()
    jax.block_until_ready(c(*args))
    times.append(time.perf_counter() - t0)
  return compile_s, min(times), times


def _legacy_chunked_attention(q, k, v, q_chunk=2048):
  """The attention core before issue 16 (queries padded to a multiple of a fixed 2,048-row
  chunk, checkpointed lax.map over chunks of all heads), kept for the "before" row."""
  import math

  scale = 1.0 / math.sqrt(q.shape[-1])

  def core(qc):
    s = jnp.einsum("bhqd,bhkd->bhqk", qc, k, preferred_element_type=jnp.float32) * scale
    return jnp.einsum("bhqk,bhkd->bhqd", jax.nn.softmax(s, axis=-1).astype(v.dtype), v)

  Tq = q.shape[-2]
  if Tq <= q_chunk:
    return core(q)
  n = -(-Tq // q_chunk)
  qp = jnp.pad(q, ((0, 0), (0, 0), (0, n * q_chunk - Tq), (0, 0)))
  qs = jnp.moveaxis(qp.reshape(q.shape[:2] + (n, q_chunk, q.shape[-1])), 2, 0)
  out = jax.lax.map(jax.checkpoint(core), qs)
  return jnp.moveaxis(out, 0, 2).reshape(q.shape[:2] + (n * q_chunk, v.shape[-1]))[:, :, :Tq]


def bench_components(size=224, frames=8, repeats=5, only=None) -> list:
  """Per-component min wall times (ms) of the VGGT-size model at `frames` × size²."""
  from flax import nnx

  from artsplat_jax.model.layers import dot_product_attention

  try:
    from artsplat_jax.model.attention import attention_reference
  except ImportError:  # a checkout before issue 16: the reference was the only version
    attention_reference = dot_product_attention
  from artsplat_jax.model.heads.camera import CameraHead
  from artsplat_jax.model.heads.dpt import dpt_head_from_cfg
  from artsplat_jax.model.layers import Block, NumpyRngs, rope_positions

  cfg = vggt_config()
  C, h = cfg.embed_dim, size // cfg.patch_size
  P = cfg.num_special_tokens + h * h
  rngs = NumpyRngs(0)
  rng = np.random.default_rng(0)
  pos = rope_positions(h, h, cfg.num_special_tokens)
  pos_g = np.tile(pos, (frames, 1))
  blk = dict(
    rngs=rngs,
    mlp_ratio=cfg.mlp_ratio,
    norm_eps=1e-5,
    init_values=cfg.init_values,
    qk_norm=cfg.qk_norm,
    rope_freq=cfg.rope_freq,
    q_chunk=cfg.attn_q_chunk,
  )

  def module_fn(mod, call):
    gd, st = nnx.split(mod)
    return jax.jit(lambda st, *x: call(nnx.merge(gd, st), *x)), st

  def arr(*shape):
    return jnp.asarray(rng.standard_normal(shape).astype(np.float32))

  rows = []

  def add(name, f, args, note=""):
    if only and name not in only:
      return
    compile_s, best, _ = _min_time(f, args, repeats)
    ref = TORCH_MS.get((name, size))
    rows.append(
      dict(
        component=name,
        jax_ms=round(best * 1e3, 1),
        torch_ms=ref,
        ratio=(round(best * 1e3 / ref, 2) if ref else None),
        compile_s=round(compile_s, 1),
        note=note,
      )
    )
    print(rows[-1], flush=True)

  x = arr(frames, P, C)
  f, st = module_fn(Block(C, cfg.num_heads, **blk), lambda m, x: m(x, pos=pos))
  add("frame block", f, (st, x))
  dino = Block(
    C, cfg.dino_num_heads, rngs=rngs, mlp_ratio=cfg.dino_mlp_ratio, norm_eps=1e-6, init_values=1.0
  )
  f, st = module_fn(dino, lambda m, x: m(x))
  add("DINO block", f, (st, arr(frames, 1 + cfg.dino_num_register_tokens + h * h, C)))
  f, st = module_fn(Block(C, cfg.num_heads, **blk), lambda m, x: m(x, pos=pos_g))
  add("global block", f, (st, x.reshape(1, frames * P, C)))
  hd = C // cfg.num_heads
  q, k, v = (arr(1, cfg.num_heads, frames * P, hd) for _ in range(3))
  add(
    "global attention core",
    jax.jit(lambda q, k, v: dot_product_attention(q, k, v)),
    (q, k, v),
    "as selected (attn_q_chunk as configured)",
  )
  add("global attention core, reference (unchunked)", jax.jit(attention_reference), (q, k, v))
  add(
    "global attention core, before (padded 2048 chunks)",
    jax.jit(_legacy_chunked_attention),
    (q, k, v),
  )
  tokens = {i: arr(frames, P, 2 * C) for i in cfg.intermediate_layer_idx}
  H = W = size
  ps = cfg.num_special_tokens
  f, st = module_fn(
    dpt_head_from_cfg(cfg, 2, cfg.depth_head_features_2, rngs), lambda m, t: m(t, ps, H, W)
  )
  add("one DPT head", f, (st, tokens))
  cam = CameraHead(
    dim_in=2 * C,
    trunk_depth=cfg.camera_trunk_depth,
    num_heads=cfg.camera_num_heads,
    mlp_ratio=cfg.mlp_ratio,
    init_values=cfg.init_values,
    rngs=rngs,
  )
  f, st = module_fn(cam, lambda m, t: m(t, cfg.camera_iterations))
  add("camera head", f, (st, arr(frames, 2 * C)))
  return rows


def bench_attention(tokens=2088, batch=1, rows=(), grad=False, repeats=3) -> list:
  """The attention core at VGGT-size heads (16 × 64) over `tokens`: reference, the legacy
  padded chunks, and the blockwise version with each query-row cap in `rows` (0 = the default
  budget). grad: time value + gradient w.r.t. q, k, v instead of the forward."""
  from artsplat_jax.model import attention as A

  rng = np.random.default_rng(0)
  q, k, v = (
    jnp.asarray(rng.standard_normal((batch, 16, tokens, 64)).astype(np.float32)) for _ in range(3)
  )
  variants = [("before (padded 2048 chunks)", _legacy_chunked_attention)]
  if batch * 16 * tokens * tokens * 4 <= 2**31:  # the reference's whole logits: <= 2 GB
    variants.insert(0, ("reference", A.attention_reference))
  for spec in rows:
    # "R" = row cap R (0: the default budgets); "R/G" also sets the groups budget to G MB.
    r, _, g = str(spec).partition("/")
    r = int(r)
    bb = A.DEFAULT_BLOCK_BYTES if r == 0 else 2**40
    gby = int(float(g) * 2**20) if g else A.GROUP_BLOCK_BYTES
    gb, bq = A.attention_blocks(batch * 16, tokens, tokens, bb, r, gby)
    variants.append(
      (
        f"blockwise {gb} group(s) x {bq} rows",
        lambda q, k, v, r=r, bb=bb, gby=gby: A.attention_blockwise(
          q, k, v, max_rows=r, block_bytes=bb, group_bytes=gby
        ),
      )
    )
  # Compiled first, then timed round-robin (one call of each variant per round), so a burst of
  # load on the shared box hits every variant alike; min over rounds.
  compiled = []
  for _name, f in variants:
    g = (
      jax.jit(jax.grad(lambda q, k, v, f=f: jnp.sum(f(q, k, v) ** 2), argnums=(0, 1, 2)))
      if grad
      else jax.jit(f)
    )
    c = g.lower(q, k, v).compile()
    jax.block_until_ready(c(q, k, v))
    compiled.append(c)
  times = [[] for _ in variants]
  for _ in range(repeats):
    for i, c in enumerate(compiled):
      t0 = time.perf_counter()
      jax.block_until_ready(c(q, k, v))
      times[i].append(time.perf_counter() - t0)
  out = []
  for (name, _), ts in zip(variants, times):
    out.append(
      dict(
        variant=name,
        tokens=tokens,
        batch=batch,
        grad=grad,
        min_ms=round(min(ts) * 1e3, 1),
        all_ms=[round(t * 1e3) for t in ts],
      )
    )
    print(out[-1], flush=True)
  return out


def bench_forward(size=224, frames=8, repeats=2) -> dict:
  """Full jitted forward of the VGGT-size model (vggt_config), frames × size², fp32."""
  cfg = vggt_config()
  t0 = time.perf_counter()
  graphdef, params = init(cfg, 0)
  init_s = time.perf_counter() - t0
  n = sum(int(np.prod(v.shape)) for v in jax.tree.leaves(params))
  # S=2 states × V views (the API needs S >= 2; without state tokens S only reshapes frames).
  x = jax.random.uniform(jax.random.key(0), (2, frames // 2, size, size, 3))
  # Every head's outputs are returned, so none is dead code.
  f = jax.jit(
    lambda p, im: (
      lambda o: (o.pose_enc_list, o.depth, o.depth_conf, o.world_points, o.world_points_conf)
    )(apply(graphdef, p, im))
  )
  compile_s, best, times = _min_time(f, (params, x), repeats, warmup=False)
  ref = TORCH_MS.get(("forward", size))
  return dict(
    size=size,
    frames=frames,
    params=n,
    init_s=round(init_s, 1),
    compile_s=round(compile_s, 1),
    min_s=round(best, 2),
    all_s=[round(t, 2) for t in times],
    torch_s=(ref / 1e3 if ref else None),
    ratio=(round(best * 1e3 / ref, 3) if ref else None),
  )


def _mem(compiled) -> dict:
  m = compiled.memory_analysis()
  arg, out = m.argument_size_in_bytes, m.output_size_in_bytes
  tmp, alias = m.temp_size_in_bytes, m.alias_size_in_bytes
  return dict(
    arguments_gb=arg / GB,
    outputs_gb=out / GB,
    temp_gb=tmp / GB,
    alias_gb=alias / GB,
    peak_gb=(arg + out + tmp - alias) / GB,
  )


def bench_tiny(repeats: int = 10) -> dict:
  cfg = ModelConfig.tiny()
  graphdef, params = init(cfg, 0)
  x = jax.random.uniform(jax.random.key(0), (2, 4, 112, 112, 3))
  f = jax.jit(lambda p, im: apply(graphdef, p, im))
  t0 = time.perf_counter()
  jax.block_until_ready(f(params, x))
  compile_s = time.perf_counter() - t0
  times = []
  for _ in range(repeats):
    t0 = time.perf_counter()
    jax.block_until_ready(f(params, x))
    times.append(time.perf_counter() - t0)
  n = sum(int(np.prod(v.shape)) for v in jax.tree.leaves(params))
  return dict(
    params=n,
    compile_plus_first_s=compile_s,
    median_s=float(np.median(times)),
    min_s=float(np.min(times)),
  )


def _sds(tree, dtype=None):
  return jax.tree.map(lambda s: jax.ShapeDtypeStruct(s.shape, dtype or s.dtype), tree)


def bench_full_infer(S=2, V=4, size=448) -> dict:
  """Inference: bf16 matmuls, bf16 weights (AnySplat stores its aggregator in bf16), fp32 heads."""
  cfg = ModelConfig.full(dtype="bfloat16")
  graphdef, shapes = abstract_init(cfg)
  params = _sds(shapes, jnp.bfloat16)
  x = jax.ShapeDtypeStruct((S, V, size, size, 3), jnp.float32)
  t0 = time.perf_counter()
  compiled = jax.jit(lambda p, im: apply(graphdef, p, im)).lower(params, x).compile()
  out = _mem(compiled)
  out["compile_s"] = time.perf_counter() - t0
  return out


def bench_full_train(S=2, V=4, size=448) -> dict:
  """One LoRA training step: fp32 params, bf16 compute, remat per block, AdamW on the trainable
  groups (LoRA, state tokens, CSA, joint head, Gaussian head); the frozen rest gets no grads."""
  cfg = ModelConfig.full(dtype="bfloat16", remat=True)
  graphdef, shapes = abstract_init(cfg)
  mask = trainable_mask(shapes, cfg)
  leaves, treedef = jax.tree.flatten(shapes)
  mflat = jax.tree.leaves(mask)
  train_idx = [i for i, m in enumerate(mflat) if m]
  frozen_idx = [i for i, m in enumerate(mflat) if not m]
  tx = optax.adamw(1e-4, b1=0.9, b2=0.95, weight_decay=0.05)

  def merge(train, frozen):
    full = [None] * len(leaves)
    for i, v in zip(train_idx, train):
      full[i] = v
    for i, v in zip(frozen_idx, frozen):
      full[i] = v
    return jax.tree.unflatten(treedef, full)

  def loss_fn(train, frozen, images):
    p = apply(graphdef, merge(train, frozen), images)
    # Touch every head so every trainable group receives gradient.
    return (
      jnp.mean(p.depth)
      + jnp.mean(p.pose_enc**2)
      + jnp.mean(p.joint_map**2)
      + jnp.mean(p.gaussians_raw**2)
      + jnp.mean(p.merge_conf)
    )

  def step(train, opt_state, frozen, images):
    loss, g = jax.value_and_grad(loss_fn)(train, frozen, images)
    upd, opt_state = tx.update(g, opt_state, train)
    return optax.apply_updates(train, upd), opt_state, loss

  train = [jax.ShapeDtypeStruct(leaves[i].shape, jnp.float32) for i in train_idx]
  frozen = [jax.ShapeDtypeStruct(leaves[i].shape, jnp.float32) for i in frozen_idx]
  opt_state = jax.eval_shape(tx.init, train)
  x = jax.ShapeDtypeStruct((S, V, size, size, 3), jnp.float32)
  t0 = time.perf_counter()
  compiled = jax.jit(step, donate_argnums=(0, 1)).lower(train, opt_state, frozen, x).compile()
  out = _mem(compiled)
  out["compile_s"] = time.perf_counter() - t0
  out["trainable_params"] = sum(int(np.prod(t.shape)) for t in train)
  out["frozen_params"] = sum(int(np.prod(t.shape)) for t in frozen)
  return out


def main(argv=None):
  ap = argparse.ArgumentParser()
  ap.add_argument(
    "what",
    choices=["tiny", "components", "forward", "attention", "full-infer", "full-train", "all"],
  )
  ap.add_argument("--size", type=int, default=224, help="components / forward: image side")
  ap.add_argument(
    "--repeats",
    type=int,
    default=0,
    help="components / forward: timed calls after the first (min reported); default 5 / 2",
  )
  ap.add_argument("--only", default="", help="components: comma-separated names to run")
  ap.add_argument("--tokens", type=int, default=2088, help="attention: token count")
  ap.add_argument("--batch", type=int, default=1, help="attention: batch (frames)")
  ap.add_argument(
    "--rows",
    default="0",
    help="attention: comma-separated row caps (0 = budget), each optionally /G: groups budget G MB",
  )
  ap.add_argument("--grad", action="store_true", help="attention: time value and gradient")
  args = ap.parse_args(argv)
  print(
    f"backend={jax.default_backend()} devices={jax.devices()} cpus={os.cpu_count()} "
    f"python={platform.python_version()} jax={jax.__version__} "
    f"XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r}"
  )
  if args.what == "components":
    bench_components(
      args.size, repeats=args.repeats or 5, only=[o for o in args.only.split(",") if o] or None
    )
    return
  if args.what == "attention":
    bench_attention(
      args.tokens, args.batch, args.rows.split(","), args.grad, repeats=args.repeats or 3
    )
    return
  if args.what == "forward":
    print("forward", bench_forward(args.size, repeats=args.repeats or 2), flush=True)
    return
  todo = ["tiny", "full-infer", "full-train"] if args.what == "all" else [args.what]
  for w in todo:
    fn = {"tiny": bench_tiny, "full-infer": bench_full_infer, "full-train": bench_full_train}[w]
    res = fn()
    print(w, {k: (round(v, 3) if isinstance(v, float) else v) for k, v in res.items()}, flush=True)


if __name__ == "__main__":
  main()
