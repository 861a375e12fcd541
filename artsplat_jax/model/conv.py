"""Convolutions and resizes for the DPT heads and patch embeds, channels-last (NHWC).

Layouts: Conv2d `weight` [kh, kw, in, out] (HWIO; PyTorch stores [out, in, kh, kw]);
ConvTranspose2d (kernel = stride, no padding, the only kind VGGT uses) `weight` [in, kh, kw, out]
(PyTorch [in, out, kh, kw]). The weight converter does the transposes.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

from artsplat_jax.model.layers import as_dtype, const, uniform


def _torch_uniform(key, shape, fan_in, dtype):
  # PyTorch's default Conv init (kaiming-uniform, a = sqrt(5)) reduces to U(±1/sqrt(fan_in)).
  return uniform(key, shape, 1.0 / math.sqrt(fan_in), dtype)


class Conv2d(nnx.Module):
  """2D convolution, symmetric zero padding as PyTorch. x [N, H, W, in] -> [N, H', W', out]."""

  torch_layout = "conv"  # PyTorch stores weight [out, in, kh, kw]

  def __init__(
    self,
    in_ch: int,
    out_ch: int,
    kernel: int,
    *,
    rngs: nnx.Rngs,
    stride: int = 1,
    padding: int = 0,
    bias: bool = True,
    dtype="float32",
    param_dtype="float32",
    zero_init: bool = False,
  ):
    pdt = as_dtype(param_dtype)
    fan_in = in_ch * kernel * kernel
    shape = (kernel, kernel, in_ch, out_ch)
    self.weight = nnx.Param(
      const(shape, 0.0, pdt) if zero_init else _torch_uniform(rngs.params(), shape, fan_in, pdt)
    )
    self.bias = (
      nnx.Param(
        const((out_ch,), 0.0, pdt)
        if zero_init
        else _torch_uniform(rngs.params(), (out_ch,), fan_in, pdt)
      )
      if bias
      else None
    )
    self.kernel, self.stride, self.padding = kernel, stride, padding
    self.dtype = as_dtype(dtype)

  def __call__(self, x):
    dt = self.dtype
    w = self.weight[...].astype(dt)
    x = x.astype(dt)
    if self.kernel == self.stride and self.padding == 0:
      # Non-overlapping patches (patch embed): an exact reshape + matmul, cheaper than conv.
      N, H, W, C = x.shape
      k = self.kernel
      h, ww = H // k, W // k
      x = x[:, : h * k, : ww * k].reshape(N, h, k, ww, k, C)
      y = jnp.einsum("nhiwjc,ijco->nhwo", x, w)
    elif self.kernel == 1 and self.stride == 1:
      y = jnp.einsum("nhwc,co->nhwo", x, w[0, 0])
    else:
      p = self.padding
      y = jax.lax.conv_general_dilated(
        x,
        w,
        window_strides=(self.stride, self.stride),
        padding=((p, p), (p, p)),
        dimension_numbers=("NHWC", "HWIO", "NHWC"),
      )
    if self.bias is not None:
      y = y + self.bias[...].astype(dt)
    return y


class ConvTranspose2d(nnx.Module):
  """Transposed conv with kernel = stride, no padding: per-pixel linear map + depth-to-space.

  Output pixel (k·y + i, k·x + j, o) = Σ_c x[y, x, c] W[c, i, j, o] + b[o] (no kernel flip to get
  wrong). x [N, h, w, in] -> [N, k·h, k·w, out].
  """

  torch_layout = "convT"  # PyTorch stores weight [in, out, kh, kw]

  def __init__(
    self,
    in_ch: int,
    out_ch: int,
    kernel: int,
    *,
    rngs: nnx.Rngs,
    dtype="float32",
    param_dtype="float32",
  ):
    pdt = as_dtype(param_dtype)
    # PyTorch computes ConvTranspose fan_in from weight.size(1) * k * k = out * k * k.
    fan_in = out_ch * kernel * kernel
    self.weight = nnx.Param(
      _torch_uniform(rngs.params(), (in_ch, kernel, kernel, out_ch), fan_in, pdt)
    )
    self.bias = nnx.Param(_torch_uniform(rngs.params(), (out_ch,), fan_in, pdt))
    self.kernel = kernel
    self.dtype = as_dtype(dtype)

  def __call__(self, x):
    dt = self.dtype
    N, h, w, _ = x.shape
    k = self.kernel
    y = jnp.einsum("nyxc,cijo->nyixjo", x.astype(dt), self.weight[...].astype(dt))
    y = y.reshape(N, h * k, w * k, -1)
    return y + self.bias[...].astype(dt)


def _align_corners_matrix(n_in: int, n_out: int) -> np.ndarray:
  """[n_out, n_in] linear-interpolation weights with align_corners=True (PyTorch semantics)."""
  m = np.zeros((n_out, n_in), np.float64)
  scale = (n_in - 1) / (n_out - 1) if n_out > 1 else 0.0
  for i in range(n_out):
    src = scale * i
    i0 = min(int(math.floor(src)), n_in - 1)
    i1 = min(i0 + 1, n_in - 1)
    lam = src - i0
    m[i, i0] += 1.0 - lam
    m[i, i1] += lam
  return m


def _align_corners_taps(n_in: int, n_out: int):
  """The two taps of each output row of `_align_corners_matrix`: (i0, i1, weight of i1), numpy."""
  scale = (n_in - 1) / (n_out - 1) if n_out > 1 else 0.0
  src = scale * np.arange(n_out, dtype=np.float64)
  i0 = np.minimum(np.floor(src).astype(np.int64), n_in - 1)
  i1 = np.minimum(i0 + 1, n_in - 1)
  return i0, i1, src - i0


def resize_bilinear_align_corners_reference(x, size):
  """The dense-matrix twin of `resize_bilinear_align_corners`: two einsums with the
  [out, in] interpolation matrices (obviously the PyTorch formula; O(in) work per output)."""
  H, W = x.shape[1], x.shape[2]
  oh, ow = int(size[0]), int(size[1])
  if (oh, ow) == (H, W):
    return x
  dt = x.dtype
  mh = jnp.asarray(_align_corners_matrix(H, oh), jnp.float32).astype(dt)
  mw = jnp.asarray(_align_corners_matrix(W, ow), jnp.float32).astype(dt)
  y = jnp.einsum("oh,nhwc->nowc", mh, x)
  return jnp.einsum("pw,nowc->nopc", mw, y)


def _lerp_axis(x, axis: int, n_out: int):
  """align_corners=True linear interpolation of x along `axis` to n_out: two gathers, a lerp."""
  i0, i1, lam = _align_corners_taps(x.shape[axis], n_out)
  shape = [1] * x.ndim
  shape[axis] = n_out
  lam = jnp.asarray(lam.reshape(shape), jnp.float32).astype(x.dtype)
  return jnp.take(x, i0, axis=axis) * (1 - lam) + jnp.take(x, i1, axis=axis) * lam


@functools.partial(jax.custom_vjp, nondiff_argnums=(1,))
def _resize_taps(x, size):
  return _lerp_axis(_lerp_axis(x, 1, size[0]), 2, size[1])


def _resize_taps_fwd(x, size):
  return _resize_taps(x, size), x.shape


def _resize_taps_bwd(size, shape, g):
  # The adjoint with the dense matrices' transposes (what autodiff of the reference does):
  # the gathers' own transpose is a scatter-add, which XLA:CPU runs far slower.
  dt = g.dtype
  mh = jnp.asarray(_align_corners_matrix(shape[1], size[0]), jnp.float32).astype(dt)
  mw = jnp.asarray(_align_corners_matrix(shape[2], size[1]), jnp.float32).astype(dt)
  y = jnp.einsum("pw,nopc->nowc", mw, g)
  return (jnp.einsum("oh,nowc->nhwc", mh, y),)


_resize_taps.defvjp(_resize_taps_fwd, _resize_taps_bwd)


def resize_bilinear_align_corners(x, size):
  """Bilinear resize with align_corners=True (jax.image.resize uses half-pixel centres instead).

  x [N, H, W, C] -> [N, size[0], size[1], C]. Separable, two taps per output along each axis
  (gathers with numpy indices + a lerp; the backward uses the dense matrices' transposes), so
  it is jit/grad/vmap-safe and exact for identity sizes. Equals
  `resize_bilinear_align_corners_reference` to rounding; measured 224²-DPT speed-up in
  benchmarks/RESULTS.md.
  """
  H, W = x.shape[1], x.shape[2]
  oh, ow = int(size[0]), int(size[1])
  if (oh, ow) == (H, W):
    return x
  return _resize_taps(x, (oh, ow))
