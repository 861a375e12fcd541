"""A deterministic synthetic data source with the exact training-example layout.

For smoke runs, benchmarks and the sharding/resume tests, which need batches of the right
shapes and plausible structure but not a rendered dataset. Each example is a function of
(seed, index) only: a random base/revolute/prismatic part layout per frame, smooth random
depth and images, random rotations as cameras (camera 0 = identity). The frames go through
the store's own `data.example.assemble_example` (canonical frame, r̄ normalization, joint
tables, GT joint map, exact GT points), so the layout is the store's by construction. It is
not meant to be learnable as a 3D task (the parts do not move consistently between views).
"""

import numpy as np
from scipy.spatial.transform import Rotation

from artsplat_jax.data.example import assemble_example
from artsplat_jax.geometry.joints import JointType

# The two moving parts of every synthetic object and the upper limits of their joint values
# (lower limits 0): a revolute part (θ rad) and a prismatic part (d, world units).
_JOINT_TYPES = (JointType.REVOLUTE, JointType.PRISMATIC)
_UPPER = np.array([1.5, 0.3])


class SyntheticSource:
  """grain random-access source: `len(src)` examples, `src[i]` -> example dict (numpy) with the
  keys and shapes of docs/INTERFACES.md (height, width: multiples of 14; max_parts >= 2)."""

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
    self.max_parts = max_parts
    self.seed = seed

  def __len__(self):
    return self.n

  def __getitem__(self, i):
    rng = np.random.default_rng([self.seed, int(i)])
    S, V, H, W = self.s, self.v, self.h, self.w
    axes = Rotation.random(2, random_state=rng.integers(1 << 31)).apply([0, 0, 1])  # [J, 3]
    pivots = np.zeros((2, 3))
    pivots[0] = rng.normal(size=3) * 0.3  # revolute; the prismatic joint has no pivot
    values = rng.uniform(0, 1, (S, 2)) * _UPPER  # [S, J] from the lower limit 0
    yy, xx = np.mgrid[0:H, 0:W]
    part = np.full((S, V, H, W), -1, np.int32)
    cy, cx = rng.uniform(0.3, 0.7, (2, S, V, 1, 1))
    r = np.hypot(yy / H - cy, xx / W - cx)
    fg = r < 0.35
    part[fg] = 0
    part[fg & (xx / W > cx)] = 1
    part[fg & (yy / H > cy) & (xx / W <= cx)] = 2
    mask = part >= 0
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
    return assemble_example(
      img,
      depth,
      part,
      extr,
      np.broadcast_to(K3, (S, V, 3, 3)),
      [int(t) for t in _JOINT_TYPES],
      axes,
      pivots,
      values,
      values / _UPPER,  # normalized joint values s in [0, 1]
      max_parts=self.max_parts,
      object_index=int(i),
    )
