"""Central finite differences (float64) agree with jax.grad of the tiled rasterizer for every
differentiable input: means, quats, scales, opacities, sh and the world-to-camera matrix."""

import jax
import jax.numpy as jnp
import numpy as np

from artsplat_jax import splat
from artsplat_jax.splat.scenes import frustum_scene, orbit_viewmat

H, W = 24, 40


def test_central_differences_match_grad_for_every_input():
  with jax.enable_x64(True):
    s = frustum_scene(40, W, H, seed=3, scale_range=(0.05, 0.3), dtype=np.float64)
    args = [jnp.asarray(a, jnp.float64) for a in s.args()]
    args[5] = jnp.asarray(orbit_viewmat(0.2, 0.1), jnp.float64)
    args[3] = args[3].at[:8].set(0.995)  # some near-opaque layers (termination active)
    rng = np.random.default_rng(0)
    cot = jnp.asarray(rng.normal(size=(H, W, 5)))
    bg = jnp.array([0.9, 0.8, 1.0], jnp.float64)

    def loss(*a):
      out = splat.render(*a, H, W, bg, antialiased=True)
      return (
        jnp.sum(out.color * cot[..., :3])
        + jnp.sum(out.alpha * cot[..., 3])
        + jnp.sum(out.depth * cot[..., 4])
      )

    out = splat.render(*args, H, W, bg, antialiased=True)
    assert out.color.dtype == jnp.float64 and not bool(out.overflow)
    grads = jax.grad(loss, argnums=range(6))(*args)
    f = jax.jit(loss)
    h = 1e-6
    for i, name in enumerate(("means", "quats", "scales", "opacities", "sh", "viewmat")):
      v = rng.normal(size=args[i].shape)
      if name == "viewmat":
        v[3] = 0.0  # the bottom row is not part of the camera model
      v = jnp.asarray(v / np.linalg.norm(v))
      plus = [a + h * v if j == i else a for j, a in enumerate(args)]
      minus = [a - h * v if j == i else a for j, a in enumerate(args)]
      fd = (float(f(*plus)) - float(f(*minus))) / (2 * h)
      an = float(jnp.sum(grads[i] * v))
      assert abs(an) > 1e-3, name  # a real, non-vanishing directional derivative
      assert abs(fd - an) <= 1e-5 * max(1.0, abs(an)), (name, fd, an)
