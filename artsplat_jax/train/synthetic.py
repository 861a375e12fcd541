"""A deterministic synthetic data source with the exact training-example layout.

For smoke runs, benchmarks and the sharding/resume tests, which need batches of the right
shapes and plausible structure but not a rendered dataset. Each example is a function of
(seed, index) only: a random base/revolute/prismatic part layout per frame, a consistent GT
joint map, random rotations as cameras (camera 0 = identity, as in the canonical frame),
smooth random images. It is not meant to be learnable as a 3D task.
"""

import numpy as np
from scipy.spatial.transform import Rotation


class SyntheticSource:
  """grain random-access source: `len(src)` examples, `src[i]` -> example dict (numpy)."""

  def __init__(
    self,
    num_examples: int,
    states: int,
    views: int,
    height: int,
    width: int,
    max_parts: int = 7,
    seed: int = 0,
  ):
    self.n, self.s, self.v, self.h, self.w = num_examples, states, views, height, width
    self.k = max_parts + 1
    self.seed = seed

  def __len__(self):
    return self.n

  def __getitem__(self, i):
    rng = np.random.default_rng([self.seed, int(i)])
    S, V, H, W, K = self.s, self.v, self.h, self.w, self.k
    jt = np.zeros(K, np.int32)
    jt[1], jt[2] = 1, 2
    pv = np.zeros(K, bool)
    pv[:3] = True
    axis = np.zeros((K, 3), np.float32)
    axis[1:3] = Rotation.random(2, random_state=rng.integers(1 << 31)).apply([0, 0, 1])
    pivot = np.zeros((K, 3), np.float32)
    pivot[1] = rng.normal(size=3) * 0.3
    pivot[1] -= np.dot(pivot[1], axis[1]) * axis[1]  # closest point to the origin
    value = np.zeros((S, K), np.float32)
    value[:, 1] = rng.uniform(0, 1.5, S)
    value[:, 2] = rng.uniform(0, 0.3, S)
    yy, xx = np.mgrid[0:H, 0:W]
    part = np.full((S, V, H, W), -1, np.int32)
    cy, cx = rng.uniform(0.3, 0.7, (2, S, V, 1, 1))
    r = np.hypot(yy / H - cy, xx / W - cx)
    fg = r < 0.35
    part[fg] = 0
    part[fg & (xx / W > cx)] = 1
    part[fg & (yy / H > cy) & (xx / W <= cx)] = 2
    mask = part >= 0
    lbl = np.clip(part, 0, None)
    sv = np.arange(S)[:, None, None, None]
    jmap = np.zeros((S, V, H, W, 11), np.float32)
    jmap[..., 0:3] = np.eye(3, dtype=np.float32)[jt[lbl]]
    jmap[..., 3:6] = axis[lbl]
    jmap[..., 6:9] = pivot[lbl]
    jmap[..., 9] = np.where(jt[lbl] == 1, value[sv, lbl], 0)
    jmap[..., 10] = np.where(jt[lbl] == 2, value[sv, lbl], 0)
    jmap[~mask] = 0
    depth = np.where(mask, 1.0 + 0.3 * r + 0.05 * part, 0).astype(np.float32)
    R = Rotation.random(S * V, random_state=rng.integers(1 << 31)).as_matrix()
    R[0] = np.eye(3)
    t = rng.normal(size=(S * V, 3)) * 0.3
    t[0] = 0
    extr = np.concatenate([R, t[:, :, None]], -1).reshape(S, V, 3, 4).astype(np.float32)
    f = 0.9 * W
    K3 = np.array([[f, 0, W / 2], [0, f, H / 2], [0, 0, 1]], np.float32)
    low = rng.random((S, V, 4, 4, 3)).astype(np.float32)
    img = np.repeat(np.repeat(low, -(-H // 4), 2), -(-W // 4), 3)[:, :, :H, :W]
    img = np.where(mask[..., None], img, 1.0).astype(np.float32)
    points = np.where(mask[..., None], rng.normal(size=(S, V, H, W, 3)) * 0.1, 0)
    return dict(
      images=img,
      depth=depth,
      mask=mask,
      part=part,
      points=points.astype(np.float32),
      extrinsics=extr,
      intrinsics=np.broadcast_to(K3, (S, V, 3, 3)).copy(),
      joint_map=jmap,
      joint_type=jt,
      joint_axis=axis,
      joint_pivot=pivot,
      joint_value=value,
      part_valid=pv,
      rbar=np.float32(1.0),
      state_s=np.zeros((S, 4), np.float32),
      object_index=np.int32(i),
    )
