"""The ArtSplat network and its functional API: `init`, `apply`, `Predictions`, `param_groups`.

images [S, V, H, W, 3] in [0, 1] -> aggregator (state tokens) -> camera / depth / (point) /
Gaussian heads -> CSA -> joint head (FiLM, point-map injection) -> `Predictions`.
Frames are flattened state-major (n = s·V + v); frame 0 (state 0, view 0) is the reference
camera, so the predicted world is camera 0's frame in VGGT's normalized scale.
"""

from __future__ import annotations

import functools
import re
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx, struct

# The model's per-pixel Gaussians are the shared container (leading [S, V, H, W]; quats wxyz,
# scales std devs in normalized world units, sh [.., K, 3] with K = (deg+1)^2, AnySplat's
# sh_mask applied; `part` unset). `artsplat_jax.model.Gaussians` is this class.
from artsplat_jax.geometry import (
  Gaussians,
  depth_to_camera_points,
  joint_map_to_world,
  pose_encoding_relative_to_first,
  pose_encoding_to_extri_intri,
  rotmat_to_quat,
  unproject_depth,
  wxyz_to_xyzw,
)
from artsplat_jax.geometry.view_bins import bins_to_rotation, combine_relative_bins
from artsplat_jax.model.aggregator import Aggregator
from artsplat_jax.model.config import ModelConfig
from artsplat_jax.model.csa import CrossStateAttention
from artsplat_jax.model.heads.camera import CameraHead
from artsplat_jax.model.heads.dpt import activate_depth, activate_points, dpt_head_from_cfg
from artsplat_jax.model.heads.gaussian import GaussianHead
from artsplat_jax.model.heads.joint import JointHead
from artsplat_jax.model.heads.view_bins import ViewBinsTokenHead, ViewPairBinsHead
from artsplat_jax.model.layers import AbstractRngs, Linear, NumpyRngs


@struct.dataclass
class Predictions:
  """Outputs of `apply`, leading [S, V] (see docs/INTERFACES.md).

  pose_enc [S,V,9] VGGT layout (t, quat xyzw, fov_h, fov_w); pose_enc_list [T,S,V,9];
  extrinsics [S,V,3,4] w2c (canonical = camera 0); intrinsics [S,V,3,3] pixels;
  depth, depth_conf [S,V,H,W]; points [S,V,H,W,3] = unproject(depth, predicted cameras);
  gaussians_raw [S,V,H,W,83]; merge_conf [S,V,H,W] (raw logit); gaussians (activated);
  joint_map [S,V,H,W,11]. Optional (None unless enabled): world_points / world_points_conf
  from VGGT's point head; pose_enc_object_list [T,S,V,9], the head's cameras in its shared
  object-centred frame (`camera_object_frame`; pose_enc_list is then composed from it);
  view_logits_az [S,V,A] / view_logits_el [S,V,E], the viewpoint-bin logits of
  `camera_view_bins` (the last object-frame rotation is theirs); view_logits_rel [S,V,A], the
  azimuth relative to frame 0 of `camera_view_bins_relative` (the bins are then read with it,
  unless `camera_view_bins_relative_read` is False);
  aggregator layer outputs `tokens` [L,S,V,P,2C] with `return_tokens=True`.
  """

  pose_enc: jnp.ndarray
  pose_enc_list: jnp.ndarray
  extrinsics: jnp.ndarray
  intrinsics: jnp.ndarray
  depth: jnp.ndarray
  depth_conf: jnp.ndarray
  points: jnp.ndarray
  gaussians_raw: Optional[jnp.ndarray]
  merge_conf: Optional[jnp.ndarray]
  gaussians: Optional[Gaussians]
  joint_map: Optional[jnp.ndarray]
  world_points: Optional[jnp.ndarray] = None
  world_points_conf: Optional[jnp.ndarray] = None
  pose_enc_object_list: Optional[jnp.ndarray] = None
  view_logits_az: Optional[jnp.ndarray] = None
  view_logits_el: Optional[jnp.ndarray] = None
  view_logits_rel: Optional[jnp.ndarray] = None
  tokens: Optional[jnp.ndarray] = None


def _largest_divisor_at_most(n: int, k: int) -> int:
  return max(d for d in range(1, min(n, k) + 1) if n % d == 0)


def map_frames(module: nnx.Module, chunk: int, remat: bool, fn, *xs):
  """fn(module, *xs) over the leading frame axis of every array in xs (pytrees), `chunk` frames
  at a time (lax.map), each chunk under jax.checkpoint when `remat`. chunk <= 0: one call.

  The dense heads are per-frame maps, so chunking changes memory, not results.
  """
  if chunk <= 0:
    return fn(module, *xs)
  N = jax.tree.leaves(xs)[0].shape[0]
  c = _largest_divisor_at_most(N, chunk)
  graphdef, state = nnx.split(module)

  def one(state, xs):
    return fn(nnx.merge(graphdef, state), *xs)

  body = jax.checkpoint(one) if remat else one
  split = jax.tree.map(lambda a: a.reshape((N // c, c) + a.shape[1:]), xs)
  out = jax.lax.map(lambda x: body(state, x), split)
  return jax.tree.map(lambda a: a.reshape((N,) + a.shape[2:]), out)


class ArtSplat(nnx.Module):
  """All parameters of the model; sub-module names = checkpoint prefixes (aggregator,
  camera_head, depth_head, point_head, gaussian_param_head) plus ArtSplat's csa, joint_head."""

  def __init__(self, cfg: ModelConfig, *, rngs: nnx.Rngs):
    self.cfg = cfg
    self.aggregator = Aggregator(cfg, rngs=rngs)
    self.camera_head = CameraHead(
      dim_in=cfg.token_dim,
      trunk_depth=cfg.camera_trunk_depth,
      num_heads=cfg.camera_num_heads,
      mlp_ratio=cfg.mlp_ratio,
      init_values=cfg.init_values,
      rngs=rngs,
      dtype=cfg.head_dtype,
      param_dtype=cfg.param_dtype,
      remat=cfg.remat,
    )
    view_bins_head = view_rel_head = None
    if cfg.camera_view_bins:
      kw = dict(rngs=rngs, dtype=cfg.head_dtype, param_dtype=cfg.param_dtype)
      nb = sum(cfg.camera_view_bins)
      grid = (cfg.img_size // cfg.patch_size) ** 2  # patch tokens per frame, for the token reads
      if cfg.camera_view_bins_readout == "tokens":
        view_bins_head = ViewBinsTokenHead(cfg.token_dim, grid, nb, **kw)
      else:
        view_bins_head = Linear(cfg.token_dim, nb, **kw)
      if cfg.camera_view_bins_relative:
        view_rel_head = ViewPairBinsHead(cfg.token_dim, grid, cfg.camera_view_bins[0], **kw)
    self.view_bins_head = view_bins_head
    self.view_rel_head = view_rel_head
    self.depth_head = dpt_head_from_cfg(cfg, 2, cfg.depth_head_features_2, rngs)
    self.point_head = (
      dpt_head_from_cfg(cfg, 4, cfg.depth_head_features_2, rngs) if cfg.use_point_head else None
    )
    self.gaussian_param_head = GaussianHead(cfg, rngs=rngs) if cfg.use_gaussian_head else None
    self.csa = (
      CrossStateAttention(
        cfg.token_dim,
        cfg.csa_num_heads,
        mlp_ratio=cfg.csa_mlp_ratio,
        rngs=rngs,
        dtype=cfg.head_dtype,
        param_dtype=cfg.param_dtype,
      )
      if cfg.use_csa
      else None
    )
    self.joint_head = JointHead(cfg, rngs=rngs) if cfg.use_joint_head else None

  def __call__(self, images, return_tokens: bool = False) -> Predictions:
    cfg = self.cfg
    S, V, H, W, _ = images.shape
    N = S * V
    flat = images.reshape(N, H, W, 3).astype(jnp.float32)
    tokens = self.aggregator(flat, num_states=S)  # L × [N, P, 2C]
    ps = cfg.num_special_tokens

    # [T, N, 9] and the last trunk features [N, 2C] (unused, so dropped by XLA, without bins)
    enc_list, feats = self.camera_head(
      tokens[-1][:, 0], cfg.camera_iterations, return_features=True
    )
    view_az = view_el = view_rel = None
    if cfg.camera_view_bins:
      na = cfg.camera_view_bins[0]
      if cfg.camera_view_bins_readout == "tokens":
        logits = self.view_bins_head(tokens[-1][:, ps:], feats)  # [N, A + E], fp32
      else:
        logits = self.view_bins_head(feats).astype(jnp.float32)  # [N, A + E]
      view_az, view_el = logits[:, :na], logits[:, na:]
      read_az = view_az
      if self.view_rel_head is not None:
        view_rel = self.view_rel_head(tokens[-1][:, ps:], feats)  # [N, A], fp32
        if cfg.camera_view_bins_relative_read:
          read_az = combine_relative_bins(view_az, view_rel)
      # The last iteration's object-frame rotation is the predicted viewpoint's (no gradient:
      # the bins learn from their cross-entropy, `losses.pose_bins_loss`); its translation
      # stays the head's (a camera looking at the origin has t = (0, 0, distance) whatever
      # its rotation).
      q = wxyz_to_xyzw(rotmat_to_quat(bins_to_rotation(read_az, view_el)))
      enc_list = enc_list.at[-1, :, 3:7].set(q)
    enc_object = None
    if cfg.camera_object_frame:
      enc_object = enc_list
      enc_list = pose_encoding_relative_to_first(enc_list)
    extri, intri = pose_encoding_to_extri_intri(enc_list[-1], H, W)
    # Heads see only the layers they read ({index: [N, P, 2C]}), mapped over frame chunks.
    tok = {i: tokens[i] for i in cfg.intermediate_layer_idx}
    chunk, remat = cfg.head_frames_chunk, cfg.remat

    def dense(head, fn, *xs):
      return map_frames(head, chunk, remat, fn, *xs)

    depth_raw = dense(self.depth_head, lambda m, t: m(t, ps, H, W), tok)
    depth, depth_conf = activate_depth(depth_raw)
    points = unproject_depth(depth, extri, intri)  # [N, H, W, 3]

    def sv(x):
      return None if x is None else x.reshape((S, V) + x.shape[1:])

    wp = wpc = None
    if self.point_head is not None:
      wp, wpc = activate_points(dense(self.point_head, lambda m, t: m(t, ps, H, W), tok))

    g_raw = merge = gauss = None
    if self.gaussian_param_head is not None:
      raw = dense(self.gaussian_param_head, lambda m, t, im: m(t, im, ps), tok, flat)
      g_raw, merge, act = self.gaussian_param_head.outputs(raw)
      gauss = Gaussians(
        means=sv(points),
        quats=sv(act["quats"]),
        scales=sv(act["scales"]),
        opacities=sv(act["opacities"]),
        sh=sv(act["sh"]),
      )

    joint = None
    if self.joint_head is not None:
      c_inv = c_var = None
      if cfg.use_state_tokens and cfg.joint_head_mode == "dual":
        last = tokens[-1].reshape(S, V, -1, tokens[-1].shape[-1])
        z = jnp.mean(last[:, :, 1], axis=1)  # [S, 2C] state-token outputs
        if self.csa is not None:
          z = self.csa(z, last[:, :, ps:].reshape(S, -1, last.shape[-1]))
        c_inv = jnp.broadcast_to(jnp.mean(z, axis=0), (N, z.shape[-1]))
        c_var = jnp.repeat(z, V, axis=0)  # frame n -> state n // V
      view = cfg.joint_map_frame == "view"
      jp = depth_to_camera_points(depth, intri) if view else points
      jp = jax.lax.stop_gradient(jp) if cfg.joint_points_stop_grad else jp
      if c_inv is None:
        joint = dense(self.joint_head, lambda m, t, p: m(t, p, ps), tok, jp)
      else:
        joint = dense(
          self.joint_head, lambda m, t, p, ci, cv: m(t, p, ps, ci, cv), tok, jp, c_inv, c_var
        )
      if view:  # each frame's camera frame -> camera 0's, with the predicted camera
        joint = joint_map_to_world(joint, jax.lax.stop_gradient(extri)[:, None, None])
      joint = sv(joint)

    return Predictions(
      pose_enc=sv(enc_list[-1]),
      pose_enc_list=enc_list.reshape((enc_list.shape[0], S, V, 9)),
      extrinsics=sv(extri),
      intrinsics=sv(intri),
      depth=sv(depth),
      depth_conf=sv(depth_conf),
      points=sv(points),
      gaussians_raw=sv(g_raw),
      merge_conf=sv(merge),
      gaussians=gauss,
      joint_map=joint,
      world_points=sv(wp),
      world_points_conf=sv(wpc),
      pose_enc_object_list=(
        None if enc_object is None else enc_object.reshape((enc_object.shape[0], S, V, 9))
      ),
      view_logits_az=None if view_az is None else sv(view_az),
      view_logits_el=None if view_el is None else sv(view_el),
      view_logits_rel=None if view_rel is None else sv(view_rel),
      tokens=(
        jnp.stack(tokens).reshape((len(tokens), S, V) + tokens[0].shape[1:])
        if return_tokens
        else None
      ),
    )


# ------------------------------------------------------------------ functional API
@functools.lru_cache(maxsize=8)
def _abstract(cfg: ModelConfig):
  holder = {}

  def build():
    model = ArtSplat(cfg, rngs=AbstractRngs())
    kinds = {}
    for path, mod in nnx.iter_graph(model):
      kind = getattr(type(mod), "torch_layout", None)
      if kind:
        kinds["/".join(str(p) for p in path) + "/weight"] = kind
    holder["kinds"] = tuple(sorted(kinds.items()))
    holder["graphdef"], state = nnx.split(model)
    return state

  shapes = jax.eval_shape(build)
  return holder["graphdef"], shapes, holder["kinds"]


def abstract_init(cfg: ModelConfig):
  """(graphdef, params as jax.ShapeDtypeStruct) without allocating: for full-size shape checks.

  Cached per config (the config is hashable); treat the result as read-only.
  """
  graphdef, shapes, _ = _abstract(cfg)
  return graphdef, shapes


def weight_layouts(cfg: ModelConfig) -> dict:
  """{param path of a weight: 'linear' | 'conv' | 'convT'} (modules' `torch_layout`), i.e. every
  weight whose layout differs from PyTorch's; used by the weight converter."""
  return dict(_abstract(cfg)[2])


def init(cfg: ModelConfig, seed: int = 0):
  """Build the model with PRNG seed `seed` -> (graphdef, params) as `nnx.split` (an nnx.State
  pytree, leaves in cfg.param_dtype). Initial values are drawn with numpy (see NumpyRngs)."""
  return nnx.split(ArtSplat(cfg, rngs=NumpyRngs(seed)))


def validate_images(images, cfg: Optional[ModelConfig] = None, *, check_values: bool = True):
  """Check an image batch; raise ValueError saying what is wrong. Returns a [S,V,H,W,3] array.

  Accepts an array [S, V, H, W, 3] or a sequence of per-state arrays [V, H, W, 3] (which must
  all have the same V). Checks: 5 dims, 3 channels, H and W multiples of 14 (cfg.patch_size),
  S >= 2, S <= cfg.max_states with state tokens, and (for concrete arrays) finite pixels.
  """
  patch = cfg.patch_size if cfg is not None else 14
  if isinstance(images, (list, tuple)):
    views = [np.shape(x)[0] if np.ndim(x) >= 1 else None for x in images]
    if len(set(views)) > 1:
      raise ValueError(f"images: unequal views per state {views}; every state needs the same V")
    images = jnp.stack([jnp.asarray(x) for x in images])
  shape = tuple(np.shape(images))
  if len(shape) != 5:
    raise ValueError(f"images: expected [S, V, H, W, 3], got shape {shape}")
  S, V, H, W, C = shape
  if C != 3:
    raise ValueError(f"images: expected 3 (RGB) channels in the last axis, got {C} (shape {shape})")
  if H % patch or W % patch:
    raise ValueError(f"images: H={H} and W={W} must be multiples of {patch}")
  if S < 2:
    raise ValueError(f"images: need S >= 2 articulation states, got S={S}")
  if V < 1:
    raise ValueError("images: need at least one view per state")
  if cfg is not None and cfg.use_state_tokens and S > cfg.max_states:
    raise ValueError(f"images: S={S} states exceed cfg.max_states={cfg.max_states}")
  if check_values and not isinstance(images, jax.core.Tracer):
    if not bool(np.all(np.isfinite(np.asarray(images)))):
      raise ValueError("images: non-finite pixel values (NaN or inf)")
  return images


def apply(graphdef, params, images, *, return_tokens: bool = False) -> Predictions:
  """Pure forward: images [S, V, H, W, 3] float in [0, 1] -> `Predictions` (jit/vmap-able).

  Shape checks raise ValueError at trace time; the finiteness check runs only on concrete
  (non-traced) inputs — call `validate_images` before jit to check values.
  """
  model = nnx.merge(graphdef, params)
  images = validate_images(images, model.cfg)
  return model(images, return_tokens=return_tokens)


# ------------------------------------------------------------------ parameter groups
def param_path(path) -> str:
  """A jax key path of a params leaf -> 'aggregator/frame_blocks/0/attn/qkv/weight'."""
  parts = []
  for k in path:
    for attr in ("key", "idx", "name"):
      if hasattr(k, attr):
        v = getattr(k, attr)
        break
    if v == "value":
      continue
    parts.append(str(v))
  return "/".join(parts)


def group_of(path: str, cfg: ModelConfig) -> str:
  """The one group whose rule matches `path`; ValueError if none or several match."""
  hits = [g for g, rx in cfg.group_rules if re.search(rx, path)]
  if len(hits) != 1:
    raise ValueError(f"param_groups: parameter {path!r} matches groups {hits} (need exactly 1)")
  return hits[0]


def param_groups(params, cfg: ModelConfig):
  """Pytree like `params` whose leaves are group names (cfg.group_rules, one group per leaf)."""
  return jax.tree_util.tree_map_with_path(lambda p, _: group_of(param_path(p), cfg), params)


def trainable_mask(params, cfg: ModelConfig):
  """Pytree of bools: True where the leaf's group is in cfg.trainable_groups."""
  groups = set(cfg.trainable_groups)
  return jax.tree.map(lambda g: g in groups, param_groups(params, cfg))


def count_by_group(params, cfg: ModelConfig) -> dict:
  """{group: number of scalars} over params (arrays or ShapeDtypeStructs)."""
  out = {}
  for path, leaf in jax.tree_util.tree_flatten_with_path(params)[0]:
    g = group_of(param_path(path), cfg)
    out[g] = out.get(g, 0) + int(np.prod(leaf.shape))
  return out


def flat_params(params) -> dict:
  """{'/'-joined path: leaf} of a params pytree."""
  return {param_path(p): v for p, v in jax.tree_util.tree_flatten_with_path(params)[0]}
