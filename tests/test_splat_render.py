"""Tiled rasterizer vs its dense twin, analytic cases, batching, overflow, robustness."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from artsplat_jax import splat
from artsplat_jax.splat.composite import CompositeConfig
from artsplat_jax.splat.projection import project_gaussians
from artsplat_jax.splat.scenes import frustum_scene, orbit_viewmat
from artsplat_jax.splat.tiles import bin_instances, tile_counts, tile_grid, tile_rects

H, W = 40, 56  # not multiples of 16: edge tiles are cropped
N = 300
BG = jnp.array([1.0, 1.0, 1.0])


def _scene(seed, degenerate=True):
  """Overlapping Gaussians (some pixels terminate) with degenerate ones mixed in."""
  s = frustum_scene(N, W, H, seed=seed, scale_range=(0.03, 0.3))
  means, quats, scales, opac, sh = (np.array(a) for a in s.args()[:5])
  opac[40:80] = 0.995  # opaque layers so that the 1e-4 stop is exercised
  if degenerate:
    means[0] = [0.0, 0.0, -2.0]  # behind the camera
    means[1] = [0.0, 0.0, 0.0]  # at the camera centre (zero view direction)
    means[2] = [0.1, 0.0, 0.005]  # in front of the camera but before the near plane
    means[3] = [1e4, 0.0, 3.0]  # far outside the image
    scales[4] = 0.0  # zero scale: a point splat of eps2d width
    scales[5] = 1e-9  # tiny
    scales[6] = [50.0, 50.0, 50.0]  # huge, covers every tile
    means[6] = [0.0, 0.0, 60.0]
    opac[6] = 0.5
    opac[7] = 0.0  # zero opacity
    quats[8] = 0.0  # zero quaternion
    scales[9] = [0.2, 1e-7, 0.2]  # flat disc
  return [jnp.asarray(a) for a in (means, quats, scales, opac, sh)] + [
    jnp.asarray(s.viewmat),
    jnp.asarray(s.K),
  ]


def _pad(means, quats, scales, opac, sh, viewmat, K):
  """Pad a small scene to N Gaussians with zero-opacity ones (culled, so the image is
  unchanged) and degree-4 SH, so that every test reuses the same compiled programs."""
  n = means.shape[0]
  pad = lambda x, v: jnp.concatenate([x, jnp.full((N - n,) + x.shape[1:], v, x.dtype)])
  sh = jnp.concatenate([sh, jnp.zeros((n, 25 - sh.shape[1], 3))], axis=1)
  return [
    pad(means, 1.0),
    pad(quats, 1.0),
    pad(scales, 0.1),
    pad(opac, 0.0),
    pad(sh, 0.0),
    viewmat,
    K,
  ]


_project = jax.jit(project_gaussians, static_argnums=(6, 7))


def _loss(fn, cot, **kw):
  def f(means, quats, scales, opac, sh, viewmat, K):
    out = fn(means, quats, scales, opac, sh, viewmat, K, H, W, BG, **kw)
    return (
      jnp.sum(out.color * cot[..., :3])
      + jnp.sum(out.alpha * cot[..., 3])
      + 0.1 * jnp.sum(out.depth * cot[..., 4])
      + 0.1 * jnp.sum(out.expected_depth * cot[..., 4])
    )

  return f


def _rel(a, b):
  return float(jnp.linalg.norm((a - b).ravel()) / (jnp.linalg.norm(b.ravel()) + 1e-30))


NAMES = ("means", "quats", "scales", "opacities", "sh", "viewmat")


NATIVE = splat.native_available()


@pytest.mark.parametrize("backend,seed", [("xla", 0), ("native", 0), ("native", 1)])
def test_tiled_equals_dense_values_and_gradients(backend, seed):
  if backend == "native" and not NATIVE:
    pytest.skip("native CPU compositor could not be built here")
  args = _scene(seed)
  tiled = splat.render(*args, H, W, BG, backend=backend)
  dense = splat.render_dense(*args, H, W, BG)
  assert not bool(tiled.overflow)
  for field in ("color", "alpha", "depth", "expected_depth"):
    a, b = getattr(tiled, field), getattr(dense, field)
    assert bool(jnp.all(jnp.isfinite(a)))
    # Depth maps hold camera z (up to ~60 here): fp32 agreement is relative for them.
    rtol = 0.0 if field in ("color", "alpha") else 1e-6
    np.testing.assert_allclose(a, b, atol=1e-5, rtol=rtol, err_msg=field)
  # The scene is non-trivial: near-opaque (terminated) and partly covered pixels occur.
  assert float(tiled.alpha.max()) > 0.999 and float(tiled.alpha.min()) < 0.9

  cot = jax.random.normal(jax.random.PRNGKey(seed), (H, W, 5))
  gt = jax.grad(_loss(splat.render, cot, backend=backend), argnums=range(6))(*args)
  gd = jax.grad(_loss(splat.render_dense, cot), argnums=range(6))(*args)
  for name, a, b in zip(NAMES, gt, gd):
    assert bool(jnp.all(jnp.isfinite(a))), name
    assert float(jnp.abs(b).max()) > 0, name
    assert _rel(a, b) < 1e-4, (name, _rel(a, b))


@pytest.mark.parametrize("kw", [dict(antialiased=True), dict(max_alpha=0.99)])
def test_tiled_equals_dense_other_modes(kw):
  args = _scene(2)
  tiled = splat.render(*args, H, W, BG, **kw)
  dense = splat.render_dense(*args, H, W, BG, **kw)
  base = splat.render(*args, H, W, BG)
  np.testing.assert_allclose(tiled.color, dense.color, atol=1e-5)
  np.testing.assert_allclose(tiled.depth, dense.depth, atol=1e-5)
  assert float(jnp.abs(tiled.color - base.color).max()) > 1e-3  # the option does something


@pytest.mark.slow
@pytest.mark.parametrize("kw", [dict(antialiased=True), dict(max_alpha=0.99)])
def test_tiled_equals_dense_gradients_other_modes(kw):
  args = _scene(3)
  cot = jax.random.normal(jax.random.PRNGKey(3), (H, W, 5))
  gt = jax.grad(_loss(splat.render, cot, **kw), argnums=range(6))(*args)
  gd = jax.grad(_loss(splat.render_dense, cot, **kw), argnums=range(6))(*args)
  for name, a, b in zip(NAMES, gt, gd):
    assert _rel(a, b) < 1e-4, (name, _rel(a, b))


def _single(opacity, scale, sh_dc, mean=(0.0, 0.0, 4.0), size=32, f=32.0):
  means = jnp.array([mean], jnp.float32)
  quats = jnp.array([[1.0, 0.0, 0.0, 0.0]])
  scales = jnp.full((1, 3), scale, jnp.float32)
  sh = jnp.zeros((1, 1, 3)).at[0, 0].set(jnp.asarray(sh_dc, jnp.float32))
  # Principal point on a pixel centre: the mean projects to the centre of pixel (16, 16).
  K = jnp.array([[f, 0, size / 2 + 0.5], [0, f, size / 2 + 0.5], [0, 0, 1.0]])
  return means, quats, scales, jnp.array([opacity]), sh, jnp.eye(4), K


def test_single_isotropic_gaussian_has_the_analytic_footprint():
  size, z, s, o = 32, 4.0, 0.5, 0.8
  args = _pad(*_single(o, s, [0.5, -0.2, 1.0], size=size))
  out = splat.render(*args, H, W, BG)
  var = (32.0 * s / z) ** 2 + 0.3  # EWA variance + eps2d, in px^2
  yy, xx = np.mgrid[0:H, 0:W] + 0.5
  d2 = (xx - (size / 2 + 0.5)) ** 2 + (yy - (size / 2 + 0.5)) ** 2
  alpha = o * np.exp(-0.5 * d2 / var)
  alpha = np.where(alpha >= 1 / 255, alpha, 0.0)
  assert (alpha == 0).any() and (alpha > 0.5).any()
  np.testing.assert_allclose(out.alpha, alpha, atol=2e-6)
  rgb = np.maximum(0.28209479177387814 * np.array([0.5, -0.2, 1.0]) + 0.5, 0.0)
  np.testing.assert_allclose(out.color, alpha[..., None] * rgb + (1 - alpha[..., None]), atol=2e-6)
  np.testing.assert_allclose(out.depth, alpha * z, atol=1e-5)
  # depth / alpha at alpha ~ 1/255 amplifies fp32 rounding: compare relatively.
  np.testing.assert_allclose(out.expected_depth, np.where(alpha > 0, z, 0.0), rtol=1e-5)


def test_stacked_opaque_gaussians_stop_exclusively_at_1e4():
  """Three fully opaque splats on one pixel: after the first, T = 1 - 0.999 = 1e-3; the second
  would take T to 1e-6 <= 1e-4, so the pixel stops and neither the second nor the third is
  blended (gsplat's exclusive test)."""
  means = jnp.array([[0.0, 0.0, 2.0], [0.0, 0.0, 3.0], [0.0, 0.0, 4.0]])
  quats = jnp.tile(jnp.array([[1.0, 0, 0, 0]]), (3, 1))
  scales = jnp.full((3, 3), 0.2)
  sh = jnp.zeros((3, 1, 3)).at[:, 0].set(jnp.array([[1.0, -2, -2], [-2, 1, -2], [-2, -2, 1]]))
  K = jnp.array([[32.0, 0, 16.5], [0, 32.0, 16.5], [0, 0, 1]])
  bg = jnp.array([0.2, 0.3, 0.4])
  args = _pad(means, quats, scales, jnp.ones(3), sh, jnp.eye(4), K)
  out = splat.render(*args, H, W, bg)
  assert splat.DEFAULT_MAX_ALPHA == 0.999
  c0 = np.maximum(0.28209479177387814 * np.array([1.0, -2, -2]) + 0.5, 0)
  np.testing.assert_allclose(out.color[16, 16], 0.999 * c0 + 0.001 * np.asarray(bg), atol=1e-6)
  np.testing.assert_allclose(out.depth[16, 16], 0.999 * 2.0, atol=1e-5)
  dense = splat.render_dense(*args, H, W, bg)
  np.testing.assert_allclose(out.color, dense.color, atol=1e-6)


def test_render_views_equals_a_loop_over_cameras():
  args = _scene(4, degenerate=False)
  vms = jnp.stack([jnp.asarray(orbit_viewmat(a, 0.2 * a)) for a in (0.0, 0.3, -0.5)])
  Ks = jnp.stack([args[6]] * 3).at[1, 0, 0].multiply(1.2)
  many = splat.render_views(*args[:5], vms, Ks, H, W, BG)
  assert many.color.shape == (3, H, W, 3) and many.overflow.shape == (3,)
  for c in range(3):
    one = splat.render(*args[:5], vms[c], Ks[c], H, W, BG)
    for field in ("color", "alpha", "depth"):
      np.testing.assert_allclose(getattr(many, field)[c], getattr(one, field), atol=1e-5)
    assert int(many.n_pairs[c]) == int(one.n_pairs)
    assert int(many.max_tile_count[c]) == int(one.max_tile_count)


def test_vmap_over_scenes_equals_a_loop():
  scenes = [_scene(s, degenerate=False) for s in (5, 6)]
  stacked = [jnp.stack(x) for x in zip(*[sc[:5] for sc in scenes])]
  vm, K = scenes[0][5], scenes[0][6]
  out = jax.vmap(lambda *g: splat.render(*g, vm, K, H, W, BG))(*stacked)
  for i, sc in enumerate(scenes):
    one = splat.render(*sc, H, W, BG)
    np.testing.assert_allclose(out.color[i], one.color, atol=1e-6)
    np.testing.assert_allclose(out.depth[i], one.depth, atol=1e-5)


@pytest.mark.parametrize("backend", [pytest.param("xla", marks=pytest.mark.slow), "native"])
def test_overflow_is_reported_and_retry_gives_the_exact_image(backend):
  if backend == "native" and not NATIVE:
    pytest.skip("native CPU compositor could not be built here")
  args = _scene(7)
  kw = dict(backend=backend)
  default = splat.render(*args, H, W, BG, **kw)
  cap, tcap = splat.plan_buckets(default.n_pairs, default.max_tile_count)
  assert cap >= int(default.n_pairs) and tcap >= int(default.max_tile_count)
  ref = splat.render(*args, H, W, BG, capacity=cap, tile_capacity=tcap, **kw)
  assert not bool(ref.overflow) and not bool(default.overflow)
  np.testing.assert_allclose(ref.color, default.color, atol=1e-6)
  small_cap = splat.render(*args, H, W, BG, capacity=64, tile_capacity=tcap, **kw)
  small_tile = splat.render(*args, H, W, BG, capacity=cap, tile_capacity=8, **kw)
  assert int(ref.n_pairs) > 64 and int(ref.max_tile_count) > 8
  assert bool(small_cap.overflow) and bool(small_tile.overflow)
  assert int(small_cap.n_pairs) == int(ref.n_pairs)  # counts are exact anyway
  assert int(small_tile.max_tile_count) == int(ref.max_tile_count)
  # Truncated lists give an incomplete image (flagged); both backends truncate at either
  # bound (the native CSR lists hold `capacity` entries, like the XLA pair buffer).
  for b in (small_cap, small_tile):
    assert float(jnp.abs(b.color - ref.color).max()) > 1e-2
  fixed = splat.render_retry(*args, H, W, BG, capacity=64, tile_capacity=tcap, **kw)
  assert not bool(fixed.overflow)
  np.testing.assert_allclose(fixed.color, ref.color, atol=1e-6)
  np.testing.assert_allclose(fixed.depth, ref.depth, atol=1e-5)


def test_exact_tile_counts_match_brute_force():
  args = _scene(8)
  proj = _project(*args[:4], args[5], args[6], W, H)
  grid = tile_grid(W, H)
  rects = np.asarray(tile_rects(proj.means2d, proj.radii, grid))
  brute = np.zeros((grid.grid_h, grid.grid_w), int)
  for x0, x1, y0, y1 in rects:
    brute[y0:y1, x0:x1] += 1
  counts = np.asarray(tile_counts(jnp.asarray(rects)[None], grid))[0]
  np.testing.assert_array_equal(counts, brute.ravel())
  out = splat.render(*args, H, W, BG)
  assert int(out.n_pairs) == brute.sum() and int(out.max_tile_count) == brute.max()


def test_every_contributing_pixel_lies_in_the_screen_box():
  """Opacity-aware boxes: alpha >= 1/255 never occurs outside [u +- rx] x [v +- ry]."""
  args = _scene(9)
  proj = _project(*args[:4], args[5], args[6], W, H)
  yy, xx = np.mgrid[0:H, 0:W] + 0.5
  m, con, o, r = (
    np.asarray(x, np.float64) for x in (proj.means2d, proj.conics, proj.opacities, proj.radii)
  )
  for i in np.nonzero(np.asarray(proj.valid))[0]:
    dx, dy = m[i, 0] - xx, m[i, 1] - yy
    sig = 0.5 * (con[i, 0] * dx**2 + con[i, 2] * dy**2) + con[i, 1] * dx * dy
    hit = o[i] * np.exp(-sig) >= 1 / 255
    inside = (np.abs(dx) <= r[i, 0]) & (np.abs(dy) <= r[i, 1])
    assert not (hit & ~inside).any(), i


def test_degenerate_inputs_and_empty_scene_are_finite():
  args = _scene(10)
  out = splat.render(*args, H, W, BG)
  assert all(bool(jnp.all(jnp.isfinite(x))) for x in (out.color, out.alpha, out.depth))
  empty = [
    jnp.zeros((0, 3)),
    jnp.zeros((0, 4)),
    jnp.zeros((0, 3)),
    jnp.zeros((0,)),
    jnp.zeros((0, 25, 3)),
    args[5],
    args[6],
  ]
  bg = jnp.array([0.1, 0.2, 0.3])
  e = splat.render(*empty, H, W, bg)
  np.testing.assert_allclose(e.color, jnp.broadcast_to(bg, (H, W, 3)))
  np.testing.assert_array_equal(e.alpha, 0.0)
  np.testing.assert_array_equal(e.expected_depth, 0.0)
  g = jax.grad(lambda vm: jnp.sum(splat.render(*empty[:5], vm, args[6], H, W, bg).color))(args[5])
  np.testing.assert_array_equal(g, 0.0)


def test_bad_inputs_raise_value_errors():
  args = _scene(0)
  with pytest.raises(ValueError, match="quats"):
    splat.render(args[0], args[1][:, :3], *args[2:], H, W)
  with pytest.raises(ValueError, match="sh"):
    splat.render(*args[:4], args[4][:, :7], *args[5:], H, W)
  with pytest.raises(ValueError, match="viewmat"):
    splat.render(*args[:5], args[5][:3], args[6], H, W)
  with pytest.raises(ValueError, match="max_alpha"):
    splat.render(*args, H, W, max_alpha=1.0)
  with pytest.raises(ValueError, match="background"):
    splat.render(*args, H, W, jnp.ones(4))


def test_building_blocks_take_no_backend_argument():
  """bin_instances / composite are the XLA kernels; the backend choice lives only in
  render_views (splat/backends.py). Their former `backend=` arguments, which existed only to
  raise, are gone: passing one is a TypeError."""
  grid = tile_grid(W, H)
  rects, depths = jnp.zeros((1, 2, 4), jnp.int32), jnp.ones((1, 2))
  with pytest.raises(TypeError, match="backend"):
    bin_instances(rects, depths, grid, 64, 16, backend="native")
  assert "backend" not in CompositeConfig._fields
  with pytest.raises(TypeError, match="backend"):
    CompositeConfig(max_alpha=0.999, chunk=32, tiles_per_group=64, backend="native")


# Every registered rasterizer backend must be covered by the backend-parametrized tests here
# (against the dense twin): registering one without adding it to these fails the next test.
BACKENDS_UNDER_TEST = ("xla", "native")


def test_every_registered_backend_is_under_test():
  assert set(splat.backend_names()) - {"auto"} == set(BACKENDS_UNDER_TEST)


def test_backend_registry_resolves_and_rejects():
  from artsplat_jax.splat import backends

  assert splat.get_backend("xla").name == "xla"
  assert backends.resolve_backend("auto") == ("native" if NATIVE else "xla")
  with pytest.raises(ValueError, match=r"backend='cuda'.*expected one of .*'xla'"):
    splat.render(*_scene(0), H, W, BG, backend="cuda")
  with pytest.raises(ValueError, match="reserved"):
    splat.register_backend(splat.Backend("auto", render=None))
  # An unavailable backend is refused with its hint, and "auto" skips it.
  fake = splat.Backend(
    "fake_unavailable",
    render=None,
    available=lambda: False,
    auto_platforms=("*",),
    priority=100,
    unavailable_hint="build it first",
  )
  splat.register_backend(fake)
  try:
    with pytest.raises(ValueError, match="not available here; build it first"):
      splat.get_backend("fake_unavailable")
    assert backends.resolve_backend("auto") == ("native" if NATIVE else "xla")
  finally:
    del backends._REGISTRY["fake_unavailable"]


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["xla", "native"])
def test_render_views_gradients_equal_a_loop(backend):
  if backend == "native" and not NATIVE:
    pytest.skip("native CPU compositor could not be built here")
  args = _scene(11)
  vms = jnp.stack([jnp.asarray(orbit_viewmat(a, 0.1)) for a in (0.0, 0.4)])
  Ks = jnp.stack([args[6]] * 2)
  cot = jax.random.normal(jax.random.PRNGKey(11), (2, H, W, 3))

  def many(means, opac, vms):
    out = splat.render_views(
      means, args[1], args[2], opac, args[4], vms, Ks, H, W, BG, backend=backend
    )
    return jnp.sum(out.color * cot)

  def loop(means, opac, vms):
    return sum(
      jnp.sum(
        splat.render(
          means, args[1], args[2], opac, args[4], vms[c], Ks[c], H, W, BG, backend=backend
        ).color
        * cot[c]
      )
      for c in range(2)
    )

  ga = jax.grad(many, argnums=(0, 1, 2))(args[0], args[3], vms)
  gb = jax.grad(loop, argnums=(0, 1, 2))(args[0], args[3], vms)
  for a, b in zip(ga, gb):
    assert _rel(a, b) < 1e-5
