"""Native CPU kernels (splat/cpu.py) against their XLA twins, stage by stage.

projection + SH (project_cpu.cc) vs projection.project_gaussians + sh.sh_to_color +
tiles.tile_rects; CSR binning vs tiles.bin_instances; the image-layout compositor vs
composite.composite (XLA); values within 1e-5, gradients (VJPs of random cotangents) within
1e-4 relative. Plus determinism and the graceful fallback when the build fails.
"""

import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from artsplat_jax import splat
from artsplat_jax.splat import cpu
from artsplat_jax.splat.api import _lanes_to_image, _tile_origins
from artsplat_jax.splat.composite import CompositeConfig, composite
from artsplat_jax.splat.projection import project_gaussians, view_directions
from artsplat_jax.splat.scenes import frustum_scene, orbit_viewmat
from artsplat_jax.splat.sh import sh_to_color
from artsplat_jax.splat.tiles import bin_instances, tile_grid, tile_rects

H, W = 40, 56
N = 300

pytestmark = pytest.mark.skipif(
  not splat.native_available(), reason="native CPU kernels could not be built here"
)


def _rel(a, b):
  a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
  return float(np.linalg.norm((a - b).ravel()) / (np.linalg.norm(b.ravel()) + 1e-30))


def _scene(seed, dtype=np.float32):
  """Overlapping Gaussians with the degenerate cases of test_splat_render mixed in."""
  s = frustum_scene(N, W, H, seed=seed, scale_range=(0.03, 0.3), dtype=dtype)
  means, quats, scales, opac, sh = (np.array(a) for a in s.args()[:5])
  opac[40:80] = 0.995
  means[0] = [0.0, 0.0, -2.0]  # behind the camera
  means[1] = [0.0, 0.0, 0.0]  # at the camera centre
  means[2] = [0.1, 0.0, 0.005]  # before the near plane
  means[3] = [1e4, 0.0, 3.0]  # far outside the image
  means[10] = [2.2, 0.1, 2.0]  # off-screen centre, large: the Jacobian clamp is active
  scales[10] = 0.6
  scales[4] = 0.0
  scales[5] = 1e-9
  scales[6] = [50.0, 50.0, 50.0]
  means[6] = [0.0, 0.0, 60.0]
  opac[6] = 0.5
  opac[7] = 0.0
  quats[8] = 0.0
  scales[9] = [0.2, 1e-7, 0.2]
  vms = np.stack([s.viewmat, orbit_viewmat(0.3, 0.2)]).astype(dtype)
  Ks = np.stack([s.K, s.K * np.array([[1.2], [1.1], [1.0]], dtype)]).astype(dtype)
  return [jnp.asarray(a) for a in (means, quats, scales, opac, sh, vms, Ks)]


def _xla_records(means, quats, scales, opac, sh, vms, Ks, *, antialiased, degree):
  """The XLA twin of cpu.project: records [C, N, 10] and tile rects [C, N, 4]."""
  grid = tile_grid(W, H)

  def one(vm, k):
    p = project_gaussians(means, quats, scales, opac, vm, k, W, H, antialiased=antialiased)
    col = sh_to_color(sh, view_directions(means, vm), degree)
    rec = jnp.concatenate([p.means2d, p.conics, p.opacities[:, None], col, p.depths[:, None]], -1)
    return rec, tile_rects(p.means2d, p.radii, grid)

  return jax.vmap(one)(vms, Ks)


def _native_records(means, quats, scales, opac, sh, vms, Ks, *, antialiased, degree):
  grid = tile_grid(W, H)
  cfg = cpu.ProjectConfig(W, H, grid.grid_w, grid.grid_h, degree, 0.01, 1e10, 0.3, antialiased)
  rec, rects = cpu.project(means, quats, scales, opac, sh, vms, Ks, cfg)
  return rec[..., :10], rects


@pytest.mark.parametrize("antialiased,degree", [(False, 4), (True, 4), (False, 2)])
def test_native_projection_and_sh_match_the_xla_twin(antialiased, degree):
  args = _scene(0)
  kw = dict(antialiased=antialiased, degree=degree)
  ref, ref_rects = jax.jit(lambda *a: _xla_records(*a, **kw))(*args)
  out, rects = jax.jit(lambda *a: _native_records(*a, **kw))(*args)
  np.testing.assert_array_equal(np.asarray(rects), np.asarray(ref_rects))
  np.testing.assert_allclose(out, ref, rtol=1e-5, atol=1e-5)
  assert int(jnp.sum(rects[..., 1] > rects[..., 0])) > 200  # most instances are live

  cot = jnp.asarray(np.random.default_rng(1).normal(size=ref.shape), jnp.float32)
  loss = lambda f: lambda *a: jnp.sum(f(*a, **kw)[0] * cot)
  g_ref = jax.jit(jax.grad(loss(_xla_records), argnums=range(7)))(*args)
  g_out = jax.jit(jax.grad(loss(_native_records), argnums=range(7)))(*args)
  for name, a, b in zip(
    ("means", "quats", "scales", "opacities", "sh", "viewmats", "Ks"), g_out, g_ref
  ):
    assert bool(jnp.all(jnp.isfinite(a))), name
    assert float(jnp.linalg.norm(b)) > 0, name
    assert _rel(a, b) < 1e-4, (name, _rel(a, b))


def test_native_projection_gradients_in_float64_match():
  with jax.enable_x64(True):
    args = _scene(2, np.float64)
    kw = dict(antialiased=True, degree=4)
    ref, _ = _xla_records(*args, **kw)
    out, _ = _native_records(*args, **kw)
    np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-12)
    cot = jnp.asarray(np.random.default_rng(2).normal(size=ref.shape))
    loss = lambda f: lambda *a: jnp.sum(f(*a, **kw)[0] * cot)
    g_ref = jax.grad(loss(_xla_records), argnums=range(7))(*args)
    g_out = jax.grad(loss(_native_records), argnums=range(7))(*args)
    for a, b in zip(g_out, g_ref):
      assert _rel(a, b) < 1e-10


def _pipeline_inputs(seed=3):
  """Native records, CSR lists and the equivalent XLA table of a one-camera scene."""
  args = _scene(seed)
  args[5], args[6] = args[5][:1], args[6][:1]
  grid = tile_grid(W, H)
  cfg = cpu.ProjectConfig(W, H, grid.grid_w, grid.grid_h, 4, 0.01, 1e10, 0.3, False)
  rec, rects = cpu.project(*args, cfg)
  rec, rects = rec.reshape(N, cpu.REC), rects.reshape(N, 4)
  lists, offsets, counts = cpu._bin_csr(rects, rec, N, 1, grid, 1 << 14, 512)
  return args, grid, rec, rects, lists, offsets, counts


def test_csr_binning_gives_the_xla_lists():
  args, grid, rec, rects, lists, offsets, counts = _pipeline_inputs()
  ref = bin_instances(rects[None], rec[None, :, 9], grid, 1 << 14, 512)
  np.testing.assert_array_equal(counts, ref.counts)
  lists, offsets = np.asarray(lists), np.asarray(offsets)
  table = np.asarray(ref.table)
  assert offsets[-1] == int(ref.n_pairs) > 500
  for t in range(grid.num_tiles):
    mine = lists[offsets[t] : offsets[t + 1]]
    np.testing.assert_array_equal(mine, table[: len(mine), t])
  # Truncation at capacity / tile_capacity keeps the list prefixes (same as the XLA buffer).
  small, small_off, _ = cpu._bin_csr(rects, rec, N, 1, grid, 256, 512)
  assert int(small_off[-1]) == 256
  np.testing.assert_array_equal(np.asarray(small)[:256], lists[:256])
  _, tile_off, _ = cpu._bin_csr(rects, rec, N, 1, grid, 1 << 14, 8)
  assert int(np.max(np.diff(np.asarray(tile_off)))) == 8


@pytest.mark.parametrize("max_alpha", [0.999, 0.99])
def test_native_compositor_matches_the_xla_compositor(max_alpha):
  args, grid, rec, rects, lists, offsets, counts = _pipeline_inputs()
  rcfg = cpu.RasterConfig(1, H, W, max_alpha)
  # The same lists as an XLA table [kmax, tiles] (sentinel = I) and feats [10, I + 1].
  lists_np, off_np = np.asarray(lists), np.asarray(offsets)
  kmax = int(np.max(np.diff(off_np)))
  table = np.full((kmax, grid.num_tiles), N, np.int32)
  for t in range(grid.num_tiles):
    seg = lists_np[off_np[t] : off_np[t + 1]]
    table[: len(seg), t] = seg
  ox, oy = _tile_origins(grid, 1, jnp.float32)
  ccfg = CompositeConfig(max_alpha=max_alpha, chunk=32, tiles_per_group=64)

  def xla_maps(r):
    feats = jnp.concatenate([r[:, :10], jnp.zeros((1, 10), r.dtype)], 0).T
    acc, trans = composite(feats, jnp.asarray(table), counts, ox, oy, ccfg)
    return (jnp.moveaxis(_lanes_to_image(acc, grid, 1), 0, -1), _lanes_to_image(trans, grid, 1))

  def native_maps(r):
    return cpu.raster(r, lists, offsets, rcfg)

  acc_x, tr_x = xla_maps(rec)
  acc_n, tr_n = native_maps(rec)
  assert float(jnp.min(tr_n)) < 1e-3  # some pixels terminate (the 1e-4 stop is exercised)
  np.testing.assert_allclose(acc_n, acc_x, atol=1e-5)
  np.testing.assert_allclose(tr_n, tr_x, atol=1e-6)

  rng = np.random.default_rng(4)
  ca = jnp.asarray(rng.normal(size=acc_x.shape), jnp.float32)
  ct = jnp.asarray(rng.normal(size=tr_x.shape), jnp.float32)
  loss = lambda f: lambda r: jnp.sum(f(r)[0] * ca) + jnp.sum(f(r)[1] * ct)
  g_x = jax.grad(loss(xla_maps))(rec)[:, :10]
  g_n = jax.grad(loss(native_maps))(rec)
  np.testing.assert_array_equal(g_n[:, 10:], 0.0)  # window helpers: not differentiable
  for col in range(10):
    assert _rel(g_n[:, col], g_x[:, col]) < 1e-4, (col, _rel(g_n[:, col], g_x[:, col]))


def test_native_gradients_are_deterministic():
  args = _scene(5)
  args[5], args[6] = args[5][:1], args[6][:1]
  cot = jnp.asarray(np.random.default_rng(5).normal(size=(H, W, 3)), jnp.float32)

  def loss(*a):
    out = splat.render(*a[:5], a[5][0], a[6][0], H, W, backend="native")
    return jnp.sum(out.color * cot) + jnp.sum(out.depth)

  f = jax.jit(jax.grad(loss, argnums=range(7)))
  g1, g2 = f(*args), f(*args)
  for a, b in zip(g1, g2):
    np.testing.assert_array_equal(a, b)


def test_failed_build_warns_and_falls_back_to_xla(tmp_path):
  code = textwrap.dedent("""
        import warnings, jax.numpy as jnp
        from artsplat_jax import splat
        from artsplat_jax.splat.api import resolve_backend
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always")
            ok = splat.native_available()
        assert not ok and any("unavailable" in str(x.message) for x in w), w
        assert resolve_backend("auto") == "xla"
        out = splat.render(jnp.zeros((1, 3)) + jnp.array([0, 0, 3.0]), jnp.array([[1.0, 0, 0, 0]]),
                           jnp.full((1, 3), 0.1), jnp.array([0.9]), jnp.zeros((1, 1, 3)),
                           jnp.eye(4), jnp.array([[16.0, 0, 8], [0, 16, 8], [0, 0, 1]]), 16, 16)
        assert float(out.alpha[8, 8]) > 0.5
        print("fallback ok")
    """)
  env = dict(
    os.environ,
    CXX=str(tmp_path / "no-such-compiler"),
    ARTSPLAT_CACHE_DIR=str(tmp_path / "cache"),
    JAX_PLATFORMS="cpu",
  )
  proc = subprocess.run(
    [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300
  )
  assert proc.returncode == 0 and "fallback ok" in proc.stdout, proc.stderr[-2000:]
