"""L_points: VGGT's point-map loss on the point head's world points (camera 0's frame).

Not one of the paper's terms (ArtSplat and AnySplat drop VGGT's point head); an optional
auxiliary for models trained from scratch (issue 13): the point map says, for every pixel of
every view, where it lies in camera 0's frame, a dense supervision of exactly the cross-view
relation (relative pose × depth) that a camera head trained on 9 numbers per view can miss.
Off unless `loss.weights.points > 0`, which needs `use_point_head=True` in the model.

`loss.points.frame = "object"` (another from-scratch option) supervises the point head with the
same points in the object's own frame instead (`object_extrinsics`; NOCS-style canonical
coordinates): where every pixel lies on the object, a dense per-image target of the object's
orientation in that image, which the object-frame camera head (`model.camera_object_frame`)
needs per frame.

Follows VGGT's released `regression_loss` with `gradient_loss_fn="normal"` (reference §5.4):
with e = ‖X̂ − X‖₂ per valid GT pixel and c the predicted confidence,
  L_conf = mean(γ e c − α log c)            quantile-filtered, as in the depth loss
  L_reg  = mean(e)                          quantile-filtered
  L_norm = mean over scales of 1 − cos(n̂, n) between surface normals of the predicted and GT
           point maps (cross products of the 4 neighbour pairs, `normal_scales` strides 2^k)
  L_points = L_conf + L_reg + L_norm.
"""

import jax.numpy as jnp

from artsplat_jax.geometry import invert_extrinsics, safe_norm, safe_normalize, transform_points
from artsplat_jax.losses._masked import confidence_regression, field, masked_mean


def point_map_normals(points, mask):
  """Per-pixel normals of a point map from its 4 neighbour pairs.

  points: [N, H, W, 3]; mask: [N, H, W] bool. For the pairs (up, left), (left, down),
  (down, right), (right, up) of vectors from a pixel to its neighbours, n = a × b normalized.
  Returns (normals [4, N, H-2, W-2, 3], valid [4, N, H-2, W-2]) for the interior pixels; a
  normal is valid where the pixel and both neighbours are valid and the cross product is not
  degenerate (zero normals have zero gradient, never NaN).
  """
  c = points[:, 1:-1, 1:-1]
  nb = dict(
    up=points[:, :-2, 1:-1],
    left=points[:, 1:-1, :-2],
    down=points[:, 2:, 1:-1],
    right=points[:, 1:-1, 2:],
  )
  mb = dict(
    up=mask[:, :-2, 1:-1], left=mask[:, 1:-1, :-2], down=mask[:, 2:, 1:-1], right=mask[:, 1:-1, 2:]
  )
  mc = mask[:, 1:-1, 1:-1]
  normals, valid = [], []
  for a, b in (("up", "left"), ("left", "down"), ("down", "right"), ("right", "up")):
    n = jnp.cross(nb[a] - c, nb[b] - c)
    normals.append(safe_normalize(n))
    valid.append(mc & mb[a] & mb[b] & (jnp.sum(n * n, -1) > 1e-20))
  return jnp.stack(normals), jnp.stack(valid)


def normal_loss(pred, gt, mask, n_scales=3):
  """Mean over scales k (stride 2^k) of 1 − cos between predicted and GT normals where the GT
  normal is valid. pred, gt: [N, H, W, 3]; mask [N, H, W] bool. -> []."""
  total = 0.0
  for k in range(n_scales):
    s = 2**k
    p, g, m = pred[:, ::s, ::s], gt[:, ::s, ::s], mask[:, ::s, ::s]
    if min(p.shape[1:3]) < 3:
      break
    n_p, _ = point_map_normals(p, m)
    n_g, v = point_map_normals(g, m)
    total = total + masked_mean(1.0 - jnp.sum(n_p * n_g, -1), v)
  return total / n_scales


def points_loss(preds, batch, cfg):
  """Point-map loss of one example.

  Args:
    preds: `world_points` [S, V, H, W, 3] (canonical camera-0 frame, normalized units) and
      `world_points_conf` [S, V, H, W] (> 0), from the point head.
    batch: `points` [S, V, H, W, 3] (GT, same frame; 0 on bg), `mask` [S, V, H, W] bool.
    cfg: `gamma`, `alpha`, `quantile`, `min_elements`, `normal_scales`, optional `frame`
      ("first", default: GT `points` as stored; "object": those points mapped into the object
      frame by `object_extrinsics[0, 0]`, camera 0 in the object frame).

  Returns:
    dict: points_conf, points_reg, points_normal, points (their sum).
  """
  pred = field(preds, "world_points")
  conf = field(preds, "world_points_conf")
  if pred is None or conf is None:
    raise ValueError(
      "points_loss: the predictions have no world_points; loss.weights.points > 0 "
      "needs the point head (model.overrides.use_point_head=True)"
    )
  pred, conf = pred.astype(jnp.float32), conf.astype(jnp.float32)
  gt, mask = batch["points"], batch["mask"]
  frame = cfg.get("frame", "first")
  if frame == "object":
    if "object_extrinsics" not in batch:
      raise ValueError("points_loss: frame='object' needs object_extrinsics in the batch")
    # camera 0 -> object: the inverse of object_extrinsics[0, 0] (lengths / r̄, as the points)
    gt = transform_points(invert_extrinsics(batch["object_extrinsics"][0, 0]), gt)
  elif frame != "first":
    raise ValueError(f"points_loss: frame must be 'first' or 'object', got {frame!r}")
  if pred.shape != gt.shape or conf.shape != mask.shape or mask.shape != gt.shape[:-1]:
    raise ValueError(
      f"points_loss: shapes pred {pred.shape} conf {conf.shape} gt {gt.shape} "
      f"mask {mask.shape} must agree ([S,V,H,W,3] / [S,V,H,W])"
    )
  h, w = mask.shape[-2:]
  pred, gt = pred.reshape(-1, h, w, 3), gt.reshape(-1, h, w, 3)
  conf, mask = conf.reshape(-1, h, w), mask.reshape(-1, h, w)
  # safe norm: the residual is exactly 0 on background pixels, where a plain sqrt has an
  # infinite derivative (they are masked out of the mean, but 0 · inf is NaN).
  c, r = confidence_regression(safe_norm(gt - pred), conf, mask, cfg)
  out = dict(
    points_conf=c,
    points_reg=r,
    points_normal=normal_loss(pred, gt, mask, n_scales=cfg.normal_scales),
  )
  out["points"] = out["points_conf"] + out["points_reg"] + out["points_normal"]
  return out
