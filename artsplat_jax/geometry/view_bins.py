"""Viewpoint bins: a camera that looks at the origin with no roll, as (azimuth, elevation) classes.

The training and evaluation cameras of App. A/C sit on a hemisphere around the object, look at
its centre and have a horizontal x axis (data/cameras.py `look_at`). Such a world-to-camera
rotation is fixed by the direction d from the target to the camera: azimuth a = atan2(d_y, d_x)
∈ [−π, π), elevation e = asin(d_z) ∈ [−π/2, π/2]. Classifying (a, e) into bins is a per-frame
recognition task with a multimodal answer (a near-symmetric object seen from the front or the
back), which a softmax can hold and an L1 quaternion regression cannot (it averages the modes).
These functions are the pure geometry of that option (`model.camera_view_bins`, a tiny-config
option of issue 13): angles of a rotation, soft bin targets and the rotation of predicted bins.

Bins: `num_az` equal azimuth bins over [−π, π) (bin i centred at −π + (i + ½)·2π/num_az, the
first and last are neighbours) and `num_el` equal elevation bins over [0, π/2] (a camera below
the horizon falls in bin 0). Radians throughout.
"""

import jax
import jax.numpy as jnp

from artsplat_jax.geometry._safe import safe_normalize

EL_MAX = jnp.pi / 2


def view_angles(R):
  """(azimuth [...], elevation [...]) of the target -> camera direction of w2c rotations
  R [..., 3, 3] (OpenCV axes: the camera looks along +z, so d = −R[2, :] in world)."""
  d = -R[..., 2, :]
  az = jnp.arctan2(d[..., 1], d[..., 0])
  el = jnp.arcsin(jnp.clip(d[..., 2], -1.0, 1.0))
  return az, el


def look_at_rotation(az, el):
  """w2c rotation [..., 3, 3] of a camera at (az, el) looking at the origin, x axis horizontal
  (-sin a, cos a, 0), y down: the rotation of data/cameras.py `look_at`. Rows: camera axes."""
  ca, sa, ce, se = jnp.cos(az), jnp.sin(az), jnp.cos(el), jnp.sin(el)
  d = jnp.stack([ce * ca, ce * sa, se], -1)
  fwd = -d
  right = jnp.stack([-sa, ca, jnp.zeros_like(az)], -1)
  down = jnp.cross(fwd, right)
  return jnp.stack([right, down, fwd], -2)


def bin_centres(num_az: int, num_el: int):
  """(azimuth centres [num_az], elevation centres [num_el]), radians."""
  a = -jnp.pi + (jnp.arange(num_az) + 0.5) * (2 * jnp.pi / num_az)
  e = (jnp.arange(num_el) + 0.5) * (EL_MAX / num_el)
  return a, e


def bin_targets(az, el, num_az: int, num_el: int, sigma: float = 1.0):
  """Soft class targets of angles az, el [...]: Gaussians of `sigma` bins around the true
  angle (circular in azimuth), normalized -> ([..., num_az], [..., num_el]). sigma → 0 gives
  the one-hot bin."""
  ca, ce = bin_centres(num_az, num_el)
  wa, we = 2 * jnp.pi / num_az, EL_MAX / num_el
  da = jnp.angle(jnp.exp(1j * (az[..., None] - ca)))  # wrapped to (−π, π]
  de = jnp.clip(el, 0.0, EL_MAX)[..., None] - ce
  s = max(float(sigma), 1e-3)
  ta = jax.nn.softmax(-0.5 * (da / (s * wa)) ** 2, axis=-1)
  te = jax.nn.softmax(-0.5 * (de / (s * we)) ** 2, axis=-1)
  return ta, te


def bins_to_angles(logits_az, logits_el):
  """Angles of predicted bins: the most probable bin refined by the probability-weighted mean of
  it and its two neighbours (circular for azimuth), so one mode is read, not the mean of two.
  logits_az [..., num_az], logits_el [..., num_el] -> (az [...], el [...]). No gradient (the
  bins are trained by their cross-entropy)."""
  logits_az, logits_el = jax.lax.stop_gradient((logits_az, logits_el))
  na, ne = logits_az.shape[-1], logits_el.shape[-1]
  ca, ce = bin_centres(na, ne)
  pa, pe = jax.nn.softmax(logits_az, -1), jax.nn.softmax(logits_el, -1)
  ia, ie = jnp.argmax(pa, -1), jnp.argmax(pe, -1)
  off = jnp.array([-1, 0, 1])
  ja = (ia[..., None] + off) % na  # circular neighbours
  wa = jnp.take_along_axis(pa, ja, -1)
  va = safe_normalize(
    jnp.stack(
      [jnp.sum(wa * jnp.cos(ca[ja]), -1), jnp.sum(wa * jnp.sin(ca[ja]), -1)],
      -1,
    )
  )
  az = jnp.arctan2(va[..., 1], va[..., 0])
  je = jnp.clip(ie[..., None] + off, 0, ne - 1)
  we = jnp.take_along_axis(pe, je, -1) * (jnp.abs(je - ie[..., None]) == jnp.abs(off))
  el = jnp.sum(we * ce[je], -1) / jnp.maximum(jnp.sum(we, -1), 1e-12)
  return az, el


def bins_to_rotation(logits_az, logits_el):
  """w2c rotation [..., 3, 3] of the predicted bins (`bins_to_angles`, `look_at_rotation`)."""
  return look_at_rotation(*bins_to_angles(logits_az, logits_el))


# --- relative azimuth (`model.camera_view_bins_relative`)
# Bin k of the relative azimuth of frame n to frame 0 (az_n − az_0, wrapped) is centred at
# k·2π/num_az, so that a frame-0 bin b0 and relative bin k give exactly the absolute bin
# (b0 + k) mod num_az.


def relative_bin_targets(rel, num_az: int, sigma: float = 1.0):
  """Soft class targets [..., num_az] of relative azimuths rel [...] (radians): Gaussians of
  `sigma` bins around rel on the circular grid k·2π/num_az, normalized."""
  w = 2 * jnp.pi / num_az
  c = jnp.arange(num_az) * w
  d = jnp.angle(jnp.exp(1j * (rel[..., None] - c)))
  s = max(float(sigma), 1e-3)
  return jax.nn.softmax(-0.5 * (d / (s * w)) ** 2, axis=-1)


def combine_relative_bins(logits_az, logits_rel):
  """Azimuth logits [N, A] of N frames read jointly with their relative-azimuth logits
  logits_rel [N, A] (frame n's azimuth minus frame 0's; row 0 unused).

  Frame 0's bin b0 is scored by the joint log-likelihood
    L(b0) = log p_0(b0) + Σ_{n≥1} log Σ_b p_n(b) r_n((b − b0) mod A),
  the most likely b0* = argmax L is taken (no gradient), and frame n ≥ 1's azimuth logits become
  log p_n(b) + log r_n((b − b0*) mod A): a frame whose own bins hold two modes (a near-symmetric
  object seen from the front or the back) takes the one its relation to frame 0 agrees with.
  Row 0 of the result is L itself, so `bins_to_angles` reads b0* with its neighbours. Finite
  for any finite logits (log-softmax throughout). -> [N, A]."""
  logits_az, logits_rel = jax.lax.stop_gradient((logits_az, logits_rel))
  la = jax.nn.log_softmax(logits_az, -1)  # [N, A]
  lr = jax.nn.log_softmax(logits_rel, -1)
  A = la.shape[-1]
  idx = (jnp.arange(A)[None, :] - jnp.arange(A)[:, None]) % A  # [b0, b] -> (b − b0) mod A
  # pair[n, b0, b] = log p_n(b) + log r_n((b − b0) mod A)
  pair = la[1:, None, :] + lr[1:][:, idx]
  score = la[0] + jnp.sum(jax.scipy.special.logsumexp(pair, -1), 0)  # [A]
  b0 = jnp.argmax(score)
  rest = pair[:, b0, :]  # [N − 1, A]
  return jnp.concatenate([score[None], rest], 0)
