"""Dense reference twin of the rasterizer: every Gaussian x every pixel, depth-sorted.

O(N * H * W) and differentiated by plain autodiff (no tiles, no custom VJP, no buffers), so it
is an independent check of the tiled path. Same projection, SH and per-pair semantics; same
arguments and `RenderResult` (overflow is always False, n_pairs / max_tile_count are 0).
For tests and small benchmarks only.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from artsplat_jax.splat.api import (
  DEFAULT_MAX_ALPHA,
  RenderResult,
  _check_inputs,
  _finish,
  _project_all,
)
from artsplat_jax.splat.composite import TRANSMITTANCE_THRESHOLD
from artsplat_jax.splat.projection import ALPHA_THRESHOLD, EPS2D

_BLOCK = 64  # Gaussians per rematerialised block of the scan (bounds autodiff memory)


def _composite_dense(means2d, conics, opac, feats, height, width, max_alpha):
  """Front-to-back compositing of depth-sorted Gaussians over all pixels.

  means2d [N, 2], conics [N, 3], opac [N], feats [N, F] -> acc [F, H*W], trans [H*W].
  """
  dtype = means2d.dtype
  ys, xs = jnp.meshgrid(
    jnp.arange(height, dtype=dtype) + 0.5, jnp.arange(width, dtype=dtype) + 0.5, indexing="ij"
  )
  px, py = xs.reshape(-1), ys.reshape(-1)
  nf = feats.shape[1]

  def step(carry, g):
    trans, acc, done = carry
    m, con, o, f = g
    dx, dy = m[0] - px, m[1] - py
    sigma = 0.5 * (con[0] * dx * dx + con[2] * dy * dy) + con[1] * dx * dy
    alpha = jnp.minimum(max_alpha, o * jnp.exp(-jnp.maximum(sigma, 0.0)))
    ok = (sigma >= 0.0) & (alpha >= ALPHA_THRESHOLD) & ~done
    t_next = trans * (1.0 - alpha)
    stop = ok & (t_next <= TRANSMITTANCE_THRESHOLD)
    blend = ok & ~stop
    w = jnp.where(blend, alpha * trans, 0.0)
    return (jnp.where(blend, t_next, trans), acc + w[None] * f[:, None], done | stop), None

  n = means2d.shape[0]
  nb = -(-n // _BLOCK)
  pad = nb * _BLOCK - n

  def blocks(x):
    x = jnp.pad(x, [(0, pad)] + [(0, 0)] * (x.ndim - 1))  # padding has opacity 0
    return x.reshape((nb, _BLOCK) + x.shape[1:])

  @jax.checkpoint
  def block(carry, g):
    return jax.lax.scan(step, carry, g)[0], None

  init = (jnp.ones_like(px), jnp.zeros((nf, px.shape[0]), dtype), jnp.zeros(px.shape, bool))
  (trans, acc, _), _ = jax.lax.scan(block, init, tuple(map(blocks, (means2d, conics, opac, feats))))
  return acc, trans


@functools.partial(
  jax.jit,
  static_argnames=(
    "height",
    "width",
    "max_alpha",
    "antialiased",
    "near",
    "far",
    "eps2d",
    "sh_degree",
  ),
)
def render_dense(
  means,
  quats,
  scales,
  opacities,
  sh,
  viewmat,
  K,
  height: int,
  width: int,
  background=None,
  *,
  max_alpha: float = DEFAULT_MAX_ALPHA,
  antialiased: bool = False,
  near: float = 0.01,
  far: float = 1e10,
  eps2d: float = EPS2D,
  sh_degree: int | None = None,
  **unused,
) -> RenderResult:
  """Dense twin of `render` for one camera (viewmat [4, 4], K [3, 3]); same outputs.

  Buffer arguments of `render` (capacity, tile_capacity, chunk, ...) are accepted and ignored.
  """
  viewmat, K = jnp.asarray(viewmat), jnp.asarray(K)
  if viewmat.shape != (4, 4) or K.shape != (3, 3):
    raise ValueError(
      f"splat.render_dense: viewmat {viewmat.shape} / K {K.shape}; expected [4, 4] / [3, 3]"
    )
  _check_inputs(
    "render_dense",
    means,
    quats,
    scales,
    opacities,
    sh,
    viewmat[None],
    K[None],
    height,
    width,
    background,
    max_alpha,
  )
  dtype = jnp.result_type(means.dtype, jnp.float32)
  means, quats, scales, opacities, sh, viewmat, K = (
    jnp.asarray(x, dtype) for x in (means, quats, scales, opacities, sh, viewmat, K)
  )
  proj, colors = _project_all(
    means,
    quats,
    scales,
    opacities,
    sh,
    viewmat[None],
    K[None],
    height,
    width,
    near=near,
    far=far,
    eps2d=eps2d,
    antialiased=antialiased,
    sh_degree=sh_degree,
  )
  proj = jax.tree_util.tree_map(lambda x: x[0], proj)
  colors = colors[0]
  # Stable depth sort; culled Gaussians go last (and have opacity 0 anyway).
  key = jnp.where(proj.valid, jax.lax.stop_gradient(proj.depths), jnp.inf)
  order = jnp.argsort(key, stable=True)
  feats = jnp.concatenate([colors, proj.depths[:, None]], axis=1)
  acc, trans = _composite_dense(
    proj.means2d[order],
    proj.conics[order],
    proj.opacities[order],
    feats[order],
    height,
    width,
    float(max_alpha),
  )
  acc_img = acc.reshape(acc.shape[0], height, width)
  trans_img = trans.reshape(height, width)
  color, alpha, depth, exp_depth = _finish(
    jnp.moveaxis(acc_img, 0, -1), trans_img, background, dtype
  )
  zero = jnp.zeros((), jnp.int32)
  return RenderResult(
    color=color,
    alpha=alpha,
    depth=depth,
    expected_depth=exp_depth,
    overflow=jnp.zeros((), bool),
    n_pairs=zero,
    max_tile_count=zero,
  )
