"""Property tests of artsplat_jax.geometry (quaternions, Rodrigues, lines, articulation, cameras)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from artsplat_jax import geometry as g

jax.config.update("jax_enable_x64", False)

finite = st.floats(-10, 10, allow_nan=False, width=32)
vec3 = hnp.arrays(np.float32, 3, elements=finite)
angle = st.floats(-6.28, 6.28, allow_nan=False)


def unit(v):
  n = np.linalg.norm(v)
  return v / n if n > 1e-3 else None


def unit_vec():
  return vec3.map(unit).filter(lambda v: v is not None)


def rand_quat(rng, n=()):
  q = rng.normal(size=n + (4,)).astype(np.float32)
  return q / np.linalg.norm(q, axis=-1, keepdims=True)


# ---------------------------------------------------------------- rotations and quaternions


@given(unit_vec(), angle)
def test_rodrigues_is_rotation_fixing_axis(a, th):
  R = np.asarray(g.rodrigues(jnp.asarray(a), th))
  np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-5)
  assert abs(np.linalg.det(R) - 1.0) < 1e-5
  np.testing.assert_allclose(R @ a, a, atol=1e-5)


@given(unit_vec(), angle)
def test_quat_to_rotmat_matches_rodrigues(a, th):
  q = g.quat_from_axis_angle(jnp.asarray(a), th)
  np.testing.assert_allclose(g.quat_to_rotmat(q), g.rodrigues(jnp.asarray(a), th), atol=1e-5)
  np.testing.assert_allclose(jnp.linalg.norm(q), 1.0, atol=1e-6)


def test_rodrigues_right_handed():
  R = g.rodrigues(jnp.array([0.0, 0.0, 1.0]), jnp.pi / 2)
  np.testing.assert_allclose(R @ jnp.array([1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], atol=1e-6)


@given(unit_vec(), st.floats(0.0, np.pi, allow_nan=False), unit_vec(), angle)
def test_rotation_angle_is_the_relative_rotation_angle(a, th, b, phi):
  # R_a = rod(a, th) R_b: the relative rotation R_a R_b^T is rod(a, th), whose angle is th
  Rb = g.rodrigues(jnp.asarray(b), phi)
  Ra = g.rodrigues(jnp.asarray(a), th) @ Rb
  np.testing.assert_allclose(g.rotation_angle(Ra, Rb), th, atol=2e-3)
  np.testing.assert_allclose(g.rotation_angle(Rb, Ra), th, atol=2e-3)  # symmetric


def test_rotation_angle_batched_vmapped_and_finite_at_identity():
  R = g.rodrigues(jnp.array([[0.0, 0, 1], [1.0, 0, 0]]), jnp.array([0.3, np.pi]))
  np.testing.assert_allclose(g.rotation_angle(R, jnp.eye(3)), [0.3, np.pi], atol=1e-5)
  np.testing.assert_allclose(jax.vmap(g.rotation_angle)(R, R), [0.0, 0.0], atol=1e-6)
  grad = jax.grad(lambda A: g.rotation_angle(A, jnp.eye(3)))(jnp.eye(3))
  assert _all_finite(grad)


@given(st.integers(0, 2**31 - 1))
def test_quat_product_matches_matrix_product(seed):
  rng = np.random.default_rng(seed)
  q1, q2 = rand_quat(rng), rand_quat(rng)
  lhs = g.quat_to_rotmat(g.quat_multiply(q1, q2))
  rhs = g.quat_to_rotmat(q1) @ g.quat_to_rotmat(q2)
  np.testing.assert_allclose(lhs, rhs, atol=1e-5)
  # conjugate is the inverse
  np.testing.assert_allclose(g.quat_multiply(q1, g.quat_conjugate(q1)), [1, 0, 0, 0], atol=1e-6)


@given(st.integers(0, 2**31 - 1))
def test_rotmat_to_quat_round_trip(seed):
  rng = np.random.default_rng(seed)
  q = rand_quat(rng)
  q = np.where(q[:1] < 0, -q, q)
  q2 = np.asarray(g.rotmat_to_quat(g.quat_to_rotmat(q)))
  assert q2[0] >= 0
  np.testing.assert_allclose(q2, q, atol=2e-5)


@given(unit_vec(), st.floats(-1e-3, 1e-3))
def test_rotmat_to_quat_near_180(a, eps):
  R = g.rodrigues(jnp.asarray(a), np.pi + eps)
  q = g.rotmat_to_quat(R)
  assert q[0] >= 0
  np.testing.assert_allclose(g.quat_to_rotmat(q), R, atol=1e-5)
  np.testing.assert_allclose(jnp.linalg.norm(q), 1.0, atol=1e-6)


def test_layout_conversions():
  q = jnp.array([1.0, 2.0, 3.0, 4.0])
  np.testing.assert_array_equal(g.xyzw_to_wxyz(q), [4, 1, 2, 3])
  np.testing.assert_array_equal(g.wxyz_to_xyzw(g.xyzw_to_wxyz(q)), q)


def test_quat_normalize_safe_at_zero():
  np.testing.assert_array_equal(g.quat_normalize(jnp.zeros(4)), [1, 0, 0, 0])
  grad = jax.grad(lambda q: g.quat_normalize(q).sum())(jnp.zeros(4))
  assert np.all(np.isfinite(grad))
  np.testing.assert_allclose(g.quat_normalize(jnp.array([0.0, 0.0, 3.0, 4.0])), [0, 0, 0.6, 0.8])


# ---------------------------------------------------------------- articulation


def _random_gaussians(rng, n=64):
  means = rng.normal(size=(n, 3)).astype(np.float32)
  quats = rand_quat(rng, (n,))
  return jnp.asarray(means), jnp.asarray(quats)


@given(st.integers(0, 2**31 - 1), st.sampled_from([0, 1, 2]))
def test_articulate_inverse_is_identity(seed, jt):
  rng = np.random.default_rng(seed)
  m, q = _random_gaussians(rng)
  axis = jnp.asarray(rng.normal(size=3).astype(np.float32))
  pivot = jnp.asarray(rng.normal(size=3).astype(np.float32))
  delta = float(rng.uniform(-3, 3))
  m1, q1 = g.articulate(m, q, jt, axis, pivot, delta)
  m2, q2 = g.articulate(m1, q1, jt, axis, pivot, -delta)
  np.testing.assert_allclose(m2, m, atol=1e-4)
  np.testing.assert_allclose(q2, q, atol=1e-5)


@given(st.integers(0, 2**31 - 1))
def test_articulate_prismatic_and_static(seed):
  rng = np.random.default_rng(seed)
  m, q = _random_gaussians(rng)
  axis = rng.normal(size=3).astype(np.float32)
  delta = float(rng.uniform(-2, 2))
  m1, q1 = g.articulate(m, q, 2, axis, jnp.zeros(3), delta)
  np.testing.assert_allclose(
    m1 - m, np.broadcast_to(delta * axis / np.linalg.norm(axis), m.shape), atol=1e-5
  )
  np.testing.assert_array_equal(q1, q)
  m0, q0 = g.articulate(m, q, 0, axis, jnp.zeros(3), delta)
  np.testing.assert_array_equal(m0, m)
  np.testing.assert_array_equal(q0, q)


@given(st.integers(0, 2**31 - 1))
def test_articulate_revolute_rotates_covariance_like_mean(seed):
  rng = np.random.default_rng(seed)
  m, q = _random_gaussians(rng, 8)
  axis = rng.normal(size=3).astype(np.float32)
  pivot = rng.normal(size=3).astype(np.float32)
  delta = float(rng.uniform(-3, 3))
  scales = rng.uniform(0.1, 1.0, size=(8, 3)).astype(np.float32)
  m1, q1 = g.articulate(m, q, 1, axis, pivot, delta)
  R = np.asarray(g.rodrigues(axis, delta))
  np.testing.assert_allclose(m1, (np.asarray(m) - pivot) @ R.T + pivot, atol=1e-4)
  Rq, Rq1 = np.asarray(g.quat_to_rotmat(q)), np.asarray(g.quat_to_rotmat(q1))
  S = np.einsum("nij,nj,nkj->nik", Rq, scales**2, Rq)
  S1 = np.einsum("nij,nj,nkj->nik", Rq1, scales**2, Rq1)
  np.testing.assert_allclose(S1, R @ S @ R.T, atol=1e-5)
  # distances to the pivot's axis line are preserved
  d0 = g.perpendicular_distance(m, pivot, axis)
  d1 = g.perpendicular_distance(m1, pivot, axis)
  np.testing.assert_allclose(d0, d1, atol=1e-4)


def test_articulate_per_gaussian_broadcast():
  rng = np.random.default_rng(0)
  m, q = _random_gaussians(rng, 6)
  jt = jnp.array([0, 1, 2, 0, 1, 2])
  axis = jnp.tile(jnp.array([0.0, 0.0, 1.0]), (6, 1))
  delta = jnp.full((6,), 0.5)
  m1, _ = g.articulate(m, q, jt, axis, jnp.zeros((6, 3)), delta)
  for i in range(6):
    mi, _ = g.articulate(m[i], q[i], int(jt[i]), axis[i], jnp.zeros(3), 0.5)
    np.testing.assert_allclose(m1[i], mi, atol=1e-6)


# ---------------------------------------------------------------- lines


@given(vec3, unit_vec(), vec3, st.floats(-5, 5))
def test_perpendicular_distance_slides_along_axis(p, a, ps, t):
  d0 = g.perpendicular_distance(p, ps, a)
  d1 = g.perpendicular_distance(p, ps + t * a, a)
  d2 = g.perpendicular_distance(p + t * a, ps, a)
  np.testing.assert_allclose(d0, d1, atol=1e-3, rtol=1e-4)
  np.testing.assert_allclose(d0, d2, atol=1e-3, rtol=1e-4)


@given(unit_vec(), unit_vec())
def test_axis_angle_error_sign_invariant(a, b):
  e = float(g.axis_angle_error_deg(a, b))
  assert 0.0 <= e <= 90.0 + 1e-4
  np.testing.assert_allclose(g.axis_angle_error_deg(-a, b), e, atol=1e-3)
  np.testing.assert_allclose(g.axis_angle_error_deg(a, -b), e, atol=1e-3)
  ref = np.degrees(np.arccos(np.clip(abs(a @ b), 0, 1)))
  np.testing.assert_allclose(e, ref, atol=0.05)


@given(vec3, unit_vec(), vec3, unit_vec())
def test_line_distance_symmetric(o1, a1, o2, a2):
  d12 = g.line_distance(o1, a1, o2, a2)
  d21 = g.line_distance(o2, a2, o1, a1)
  np.testing.assert_allclose(d12, d21, atol=1e-3, rtol=1e-4)
  assert d12 >= 0


@given(vec3, unit_vec(), unit_vec(), st.floats(-3, 3), st.floats(-3, 3))
def test_line_distance_zero_when_intersecting(x, a1, a2, s, t):
  # Both lines pass through x (origins slid along each line).
  d = g.line_distance(x + s * a1, a1, x + t * a2, a2)
  assert float(d) < 1e-3


def test_line_distance_parallel_and_skew_values():
  d = g.line_distance(
    jnp.zeros(3), jnp.array([0.0, 0, 1]), jnp.array([2.0, 0, 5]), jnp.array([0.0, 0, -1])
  )
  np.testing.assert_allclose(d, 2.0, atol=1e-6)
  d = g.line_distance(
    jnp.zeros(3), jnp.array([1.0, 0, 0]), jnp.array([0.0, 0, 3]), jnp.array([0.0, 1, 0])
  )
  np.testing.assert_allclose(d, 3.0, atol=1e-6)


def test_plucker_invariant_to_pivot_slide():
  a, p = jnp.array([1.0, 2.0, 2.0]), jnp.array([0.3, -1.0, 2.0])
  np.testing.assert_allclose(g.plucker(a, p), g.plucker(a, p + 1.7 * a / 3.0), atol=1e-5)
  np.testing.assert_allclose(g.plucker(a, p)[:3], a / 3.0, atol=1e-6)


# ---------------------------------------------------------------- gradients at degenerate inputs


def _all_finite(tree):
  return all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree.leaves(tree))


def test_finite_gradients_at_degenerate_inputs():
  z3 = jnp.zeros(3)
  m, q = jnp.ones((4, 3)), jnp.tile(jnp.array([1.0, 0, 0, 0]), (4, 1))
  # theta = 0 and zero-length axes, revolute and prismatic
  for jt in (1, 2):
    for axis in (z3, jnp.array([0.0, 0.0, 1.0])):
      f = lambda m, q, ax, pv, d: sum(jnp.sum(x) for x in g.articulate(m, q, jt, ax, pv, d))
      grads = jax.grad(f, argnums=(0, 1, 2, 3, 4))(m, q, axis, z3, 0.0)
      assert _all_finite(grads), (jt, axis)
  assert _all_finite(jax.grad(lambda a, t: g.rodrigues(a, t).sum(), (0, 1))(z3, 0.0))
  assert _all_finite(jax.grad(lambda a, t: g.quat_from_axis_angle(a, t).sum(), (0, 1))(z3, 0.0))
  # p = p_star
  assert _all_finite(jax.grad(g.perpendicular_distance, (0, 1, 2))(z3, z3, jnp.array([0.0, 0, 1])))
  assert _all_finite(jax.grad(g.perpendicular_distance, (0, 1, 2))(z3, z3, z3))
  # parallel and identical lines
  a = jnp.array([0.0, 0.0, 1.0])
  assert _all_finite(jax.grad(g.line_distance, (0, 1, 2, 3))(z3, a, jnp.array([1.0, 0, 0]), a))
  assert _all_finite(jax.grad(g.line_distance, (0, 1, 2, 3))(z3, a, z3, a))
  assert _all_finite(jax.grad(g.axis_angle_error_deg, (0, 1))(a, a))
  assert _all_finite(jax.grad(g.axis_angle_error_deg, (0, 1))(z3, z3))
  assert _all_finite(jax.grad(lambda r: g.rotmat_to_quat(r).sum())(jnp.eye(3)))
  assert _all_finite(
    jax.grad(lambda r: g.rotmat_to_quat(r).sum())(jnp.diag(jnp.array([1.0, -1, -1])))
  )
  assert _all_finite(jax.grad(lambda a, p: g.plucker(a, p).sum(), (0, 1))(z3, z3))


# ---------------------------------------------------------------- cameras


def _random_camera(rng, H=28, W=42):
  R = np.asarray(g.quat_to_rotmat(rand_quat(rng)))
  t = rng.normal(size=3).astype(np.float32)
  extri = np.concatenate([R, t[:, None]], axis=1).astype(np.float32)
  f = rng.uniform(0.7, 1.5) * W
  K = np.array([[f * rng.uniform(0.9, 1.1), 0, W / 2], [0, f, H / 2], [0, 0, 1]], np.float32)
  return extri, K


@given(st.integers(0, 2**31 - 1))
def test_pose_encoding_round_trip(seed):
  rng = np.random.default_rng(seed)
  H, W = 28, 42
  extri, K = _random_camera(rng, H, W)
  enc = g.extri_intri_to_pose_encoding(extri, K, H, W)
  assert enc.shape == (9,) and enc[6] >= 0
  e2, K2 = g.pose_encoding_to_extri_intri(enc, H, W)
  np.testing.assert_allclose(e2, extri, atol=1e-5)
  np.testing.assert_allclose(K2, K, rtol=1e-5, atol=1e-3)
  enc2 = g.extri_intri_to_pose_encoding(e2, K2, H, W)
  np.testing.assert_allclose(enc2, enc, atol=1e-5)


@given(st.integers(0, 2**31 - 1))
def test_unproject_then_project_gives_pixel_grid(seed):
  rng = np.random.default_rng(seed)
  H, W = 28, 42
  extri, K = _random_camera(rng, H, W)
  depth = jnp.asarray(rng.uniform(0.5, 4.0, size=(H, W)).astype(np.float32))
  pts = g.unproject_depth(depth, extri, K)
  uv, z = g.project_points(pts, extri, K)
  u, v = g.pixel_grid(H, W)
  np.testing.assert_allclose(uv[..., 0], u, atol=2e-3)
  np.testing.assert_allclose(uv[..., 1], v, atol=2e-3)
  np.testing.assert_allclose(z, depth, rtol=1e-4)
  uvc, _ = g.project_points(pts, extri, K, pixel_centers=True)
  np.testing.assert_allclose(uvc[..., 0], u + 0.5, atol=2e-3)


def test_normalize_to_first_camera():
  rng = np.random.default_rng(3)
  H, W, N = 14, 14, 3
  cams = [_random_camera(rng, H, W) for _ in range(N)]
  extr = jnp.asarray(np.stack([c[0] for c in cams]))
  K = jnp.asarray(np.stack([c[1] for c in cams]))
  depth = jnp.asarray(rng.uniform(1, 3, size=(N, H, W)).astype(np.float32))
  pts = g.unproject_depth(depth, extr, K)
  valid = jnp.asarray(rng.uniform(size=(N, H, W)) > 0.3)
  e2, p2, rbar = g.normalize_to_first_camera(extr, pts, valid)
  np.testing.assert_allclose(e2[0], np.eye(3, 4), atol=1e-5)
  d = np.linalg.norm(np.asarray(p2), axis=-1)[np.asarray(valid)]
  np.testing.assert_allclose(d.mean(), 1.0, rtol=1e-3)
  # The normalized scene is self-consistent: unprojecting normalized depth gives the points.
  depth_n = depth / rbar
  np.testing.assert_allclose(g.unproject_depth(depth_n, e2, K) * valid[..., None], p2, atol=1e-4)
  # Empty mask stays finite.
  e3, p3, r3 = g.normalize_to_first_camera(extr, pts, jnp.zeros_like(valid))
  assert _all_finite((e3, p3, r3))


def test_fov_zero_is_finite():
  enc = jnp.zeros(9).at[6].set(1.0)
  assert _all_finite(jax.jacobian(lambda e: g.pose_encoding_to_extri_intri(e, 14, 14))(enc))


# ---------------------------------------------------------------- jit / vmap equal eager


@pytest.mark.parametrize(
  "fn,args",
  [
    (g.rodrigues, lambda r: (r.normal(size=(5, 3)), r.normal(size=5))),
    (g.quat_multiply, lambda r: (rand_quat(r, (5,)), rand_quat(r, (5,)))),
    (g.rotmat_to_quat, lambda r: (np.asarray(g.quat_to_rotmat(rand_quat(r, (5,)))),)),
    (g.line_distance, lambda r: tuple(r.normal(size=(5, 3)) for _ in range(4))),
    (g.axis_angle_error_deg, lambda r: (r.normal(size=(5, 3)), r.normal(size=(5, 3)))),
    (g.perpendicular_distance, lambda r: tuple(r.normal(size=(5, 3)) for _ in range(3))),
    (
      lambda m, q, a, p, d: g.articulate(m, q, 1, a, p, d),
      lambda r: (
        r.normal(size=(5, 3)),
        rand_quat(r, (5,)),
        r.normal(size=(5, 3)),
        r.normal(size=(5, 3)),
        r.normal(size=5),
      ),
    ),
    (
      lambda e: g.pose_encoding_to_extri_intri(e, 28, 42),
      lambda r: (np.concatenate([r.normal(size=(5, 7)), r.uniform(0.5, 1.5, (5, 2))], -1),),
    ),
  ],
)
def test_jit_and_vmap_match_eager(fn, args):
  rng = np.random.default_rng(0)
  xs = tuple(jnp.asarray(np.asarray(a, np.float32)) for a in args(rng))
  eager = fn(*xs)
  jitted = jax.jit(fn)(*xs)
  vmapped = jax.vmap(fn)(*xs)
  for e, j, v in zip(jax.tree.leaves(eager), jax.tree.leaves(jitted), jax.tree.leaves(vmapped)):
    np.testing.assert_allclose(j, e, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(v, e, rtol=1e-5, atol=1e-5)
