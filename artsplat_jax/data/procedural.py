"""Procedural articulated objects modelled on PartNet-Mobility categories.

`generate_object(category, seed, out_dir)` writes a PartNet-Mobility-format folder (URDF +
OBJ/MTL + textures) that `assets.load_object` reads like a real object. Everything comes from
the seed: proportions, layout, hinge sides, joint ranges, handles, colours and textures.

Object frame while building: z up, the object's front faces -y, x to the right; sizes in
arbitrary units of order 1 (the renderer normalizes to a fixed extent). Joints are closed at
their lower limit: drawers and doors are shut at q = lower = 0 (faucets are centred instead).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from artsplat_jax.data import procedural_parts as pp
from artsplat_jax.data.procedural_parts import PartSpec, box, cylinder

CATEGORIES = (
  "cabinet",
  "chest_of_drawers",
  "laptop",
  "box_with_lid",
  "microwave",
  "oven",
  "refrigerator",
  "dishwasher",
  "table",
  "sliding_window",
  "faucet",
)
MAX_JOINTS = 6


class _Ctx:
  """Materials registry + rng for one object."""

  def __init__(self, rng):
    self.rng = rng
    self.materials = {}

  def material(self, palette=None, kind=None):
    name = f"mat{len(self.materials)}"
    self.materials[name] = pp.make_texture(self.rng, pp.random_color(self.rng, palette), kind)
    return name


def _carcass(ctx, w, d, h, t, mat, z0=0.0, open_front=True):
  """Hollow box [-w/2, w/2] x [-d/2, d/2] x [z0, z0 + h] open at the front (-y)."""
  x0, x1, y0, y1, z1 = -w / 2, w / 2, -d / 2, d / 2, z0 + h
  pieces = [
    box([x0, y0, z0], [x1, y1, z0 + t], mat),
    box([x0, y0, z1 - t], [x1, y1, z1], mat),
    box([x0, y0, z0], [x0 + t, y1, z1], mat),
    box([x1 - t, y0, z0], [x1, y1, z1], mat),
    box([x0, y1 - t, z0], [x1, y1, z1], mat),
  ]
  if not open_front:
    pieces.append(box([x0, y0, z0], [x1, y0 + t, z1], mat))
  return pieces


def _handle(ctx, center, kind, length, mat, vertical):
  """A bar, knob or flat plate handle sticking out toward -y at center [3]."""
  c = np.asarray(center, float)
  r = ctx.rng
  if kind == "knob":
    rad = r.uniform(0.015, 0.03)
    return [cylinder(c, c + [0, -rad * 1.5, 0], rad, mat, n=10)]
  off = r.uniform(0.025, 0.045)
  th = r.uniform(0.01, 0.018)
  half = np.array([0, 0, length / 2]) if vertical else np.array([length / 2, 0, 0])
  if kind == "bar":
    bar = box(
      np.minimum(c - half, c + half) - [th, off + th, th],
      np.maximum(c - half, c + half) + [th, -off + th, th],
      mat,
    )
    legs = [
      box(c + s * half * 0.8 - [th, off, th], c + s * half * 0.8 + [th, 0, th], mat)
      for s in (-1, 1)
    ]
    return [bar] + legs
  # flat plate
  return [
    box(
      np.minimum(c - half, c + half) - [th * 2, th, th * 2],
      np.maximum(c - half, c + half) + [th * 2, 0, th * 2],
      mat,
    )
  ]


def _drawer(ctx, x0, x1, z0, z1, y_front, depth, t, mat, hmat, handle):
  """Drawer closed flush with y_front, sliding out along -y. Returns PartSpec pieces + joint."""
  r = ctx.rng
  g = 0.004  # gap so closed parts do not coincide with the carcass
  xa, xb, za, zb = x0 + g, x1 - g, z0 + g, z1 - g
  pieces = [
    box([xa, y_front, za], [xb, y_front + t, zb], mat),  # front
    box([xa + t, y_front + t, za], [xb - t, y_front + depth, za + t], mat),  # bottom
    box([xa + t, y_front + t, za], [xa + 2 * t, y_front + depth, zb - t], mat),
    box([xb - 2 * t, y_front + t, za], [xb - t, y_front + depth, zb - t], mat),
    box([xa + t, y_front + depth - t, za], [xb - t, y_front + depth, zb - t], mat),
  ]
  hl = min(0.5 * (xb - xa), r.uniform(0.12, 0.3))
  pieces += _handle(
    ctx,
    [(xa + xb) / 2, y_front, (za + zb) / 2 + r.uniform(0, 0.25) * (zb - za)],
    handle,
    hl,
    hmat,
    vertical=False,
  )
  joint = dict(
    type="prismatic",
    axis=np.array([0.0, -1.0, 0.0]),
    origin=np.array([(xa + xb) / 2, y_front, (za + zb) / 2]),
    lower=0.0,
    upper=float(depth * r.uniform(0.55, 0.85)),
  )
  return pieces, joint


def _door(ctx, x0, x1, z0, z1, y_front, t, mat, hmat, handle, side, max_angle=None):
  """Door panel closed in the plane y in [y_front - t, y_front], hinged on `side`
  (left/right/top/bottom), opening outward (-y)."""
  r = ctx.rng
  g = 0.004
  xa, xb, za, zb = x0 + g, x1 - g, z0 + g, z1 - g
  pieces = [box([xa, y_front - t, za], [xb, y_front, zb], mat)]
  # handle at the edge opposite the hinge
  m = 0.12
  if side == "left":
    hc, vert, line, hp = (
      [xb - m * (xb - xa), y_front - t, (za + zb) / 2],
      True,
      [0, 0, 1],
      [xa, y_front, za],
    )
  elif side == "right":
    hc, vert, line, hp = (
      [xa + m * (xb - xa), y_front - t, (za + zb) / 2],
      True,
      [0, 0, 1],
      [xb, y_front, za],
    )
  elif side == "bottom":
    hc, vert, line, hp = (
      [(xa + xb) / 2, y_front - t, zb - m * (zb - za)],
      False,
      [1, 0, 0],
      [xa, y_front, za],
    )
  else:
    hc, vert, line, hp = (
      [(xa + xb) / 2, y_front - t, za + m * (zb - za)],
      False,
      [1, 0, 0],
      [xa, y_front, zb],
    )
  hl = r.uniform(0.25, 0.6) * ((zb - za) if vert else (xb - xa))
  pieces += _handle(ctx, hc, handle, hl, hmat, vertical=vert)
  center = [(xa + xb) / 2, y_front, (za + zb) / 2]
  axis = pp.hinge_axis(line, hp, center, [0, -1, 0])
  hi = max_angle if max_angle is not None else r.uniform(0.45, 0.7) * np.pi
  joint = dict(type="revolute", axis=axis, origin=np.asarray(hp, float), lower=0.0, upper=float(hi))
  return pieces, joint


def _pick_handle(r):
  return ("bar", "knob", "plate")[r.integers(3)]


# ---------------------------------------------------------------------------------------------
# Categories. Each returns a list of PartSpec, part 0 the static body.


def _cabinet(ctx):
  r = ctx.rng
  w, d, h = r.uniform(0.6, 1.4), r.uniform(0.4, 0.7), r.uniform(0.5, 1.3)
  t = r.uniform(0.015, 0.03)
  body, front, hmat = ctx.material("wood"), ctx.material(), ctx.material("metal")
  parts = [PartSpec("cabinet_body", _carcass(ctx, w, d, h, t, body))]
  cols, rows = int(r.integers(1, 4)), int(r.integers(1, 4))
  while cols * rows > MAX_JOINTS:
    rows -= 1
  xs = np.linspace(-w / 2 + t, w / 2 - t, cols + 1)
  zs = np.linspace(t, h - t, rows + 1)
  handle = _pick_handle(r)
  for i in range(cols):
    for j in range(rows):
      if r.random() < 0.5:
        pieces, joint = _drawer(
          ctx, xs[i], xs[i + 1], zs[j], zs[j + 1], -d / 2, d - 2 * t, t, front, hmat, handle
        )
        parts.append(PartSpec("drawer", pieces, joint))
      else:
        side = (
          ("left", "right")[r.integers(2)] if r.random() < 0.8 else ("top", "bottom")[r.integers(2)]
        )
        pieces, joint = _door(
          ctx, xs[i], xs[i + 1], zs[j], zs[j + 1], -d / 2, t, front, hmat, handle, side
        )
        parts.append(PartSpec("door", pieces, joint))
  return parts


def _chest(ctx):
  r = ctx.rng
  w, d, h = r.uniform(0.5, 1.2), r.uniform(0.35, 0.6), r.uniform(0.5, 1.4)
  t = r.uniform(0.015, 0.03)
  body, front, hmat = (
    ctx.material("wood"),
    ctx.material(),
    ctx.material(("metal", "dark")[r.integers(2)]),
  )
  parts = [PartSpec("chest_body", _carcass(ctx, w, d, h, t, body))]
  # a plinth under the carcass
  parts[0].pieces.append(box([-w / 2, -d / 2 + 0.02, -0.06], [w / 2, d / 2 - 0.02, 0.0], body))
  cols = int(r.integers(1, 3))
  rows = int(r.integers(2, MAX_JOINTS // cols + 1))
  xs = np.linspace(-w / 2 + t, w / 2 - t, cols + 1)
  zs = np.linspace(t, h - t, rows + 1)
  handle = _pick_handle(r)
  for i in range(cols):
    for j in range(rows):
      pieces, joint = _drawer(
        ctx, xs[i], xs[i + 1], zs[j], zs[j + 1], -d / 2, d - 2 * t, t, front, hmat, handle
      )
      parts.append(PartSpec("drawer", pieces, joint))
  return parts


def _laptop(ctx):
  r = ctx.rng
  w, d = r.uniform(0.3, 0.45), r.uniform(0.2, 0.32)
  tb, ts = r.uniform(0.012, 0.025), r.uniform(0.006, 0.012)
  shell, keys, screen = (
    ctx.material(("metal", "dark", "bright")[r.integers(3)]),
    ctx.material("dark", "checker"),
    ctx.material("bright", "noise"),
  )
  base = [
    box([-w / 2, -d / 2, 0], [w / 2, d / 2, tb], shell),
    box([-w / 2 + 0.02, -d / 2 + 0.08 * d, tb], [w / 2 - 0.02, d / 2 - 0.05 * d, tb + 0.002], keys),
  ]
  g = 0.003
  lid = [
    box([-w / 2, -d / 2, tb + g], [w / 2, d / 2, tb + g + ts], shell),
    box(
      [-w / 2 + 0.015, -d / 2 + 0.015, tb + g - 0.001],
      [w / 2 - 0.015, d / 2 - 0.015, tb + g],
      screen,
    ),
  ]
  hp = np.array([0.0, d / 2, tb + g])
  axis = pp.hinge_axis([1, 0, 0], hp, [0, 0, tb + g], [0, 0, 1])
  joint = dict(
    type="revolute", axis=axis, origin=hp, lower=0.0, upper=float(r.uniform(0.55, 0.72) * np.pi)
  )
  return [PartSpec("laptop_base", base), PartSpec("screen", lid, joint)]


def _box_with_lid(ctx):
  r = ctx.rng
  w, d, h = r.uniform(0.3, 0.9), r.uniform(0.3, 0.7), r.uniform(0.2, 0.6)
  t = r.uniform(0.01, 0.03)
  mat, lmat, hmat = ctx.material(), ctx.material(), ctx.material("metal")
  x0, x1, y0, y1 = -w / 2, w / 2, -d / 2, d / 2
  body = [
    box([x0, y0, 0], [x1, y1, t], mat),
    box([x0, y0, 0], [x0 + t, y1, h], mat),
    box([x1 - t, y0, 0], [x1, y1, h], mat),
    box([x0, y0, 0], [x1, y0 + t, h], mat),
    box([x0, y1 - t, 0], [x1, y1, h], mat),
  ]
  g = 0.003
  lt = r.uniform(0.015, 0.04)
  lid = [box([x0, y0, h + g], [x1, y1, h + g + lt], lmat)]
  side = ("back", "front", "left", "right")[r.integers(4)]
  hp, line, far = {
    "back": ([0, y1, h + g], [1, 0, 0], [0, y0 + 0.1 * d, h + g + lt]),
    "front": ([0, y0, h + g], [1, 0, 0], [0, y1 - 0.1 * d, h + g + lt]),
    "left": ([x0, 0, h + g], [0, 1, 0], [x1 - 0.1 * w, 0, h + g + lt]),
    "right": ([x1, 0, h + g], [0, 1, 0], [x0 + 0.1 * w, 0, h + g + lt]),
  }[side]
  lid.append(box(np.array(far) - [0.03, 0.03, 0], np.array(far) + [0.03, 0.03, 0.02], hmat))
  axis = pp.hinge_axis(line, hp, [0, 0, h + g], [0, 0, 1])
  joint = dict(
    type="revolute",
    axis=axis,
    origin=np.array(hp, float),
    lower=0.0,
    upper=float(r.uniform(0.4, 0.7) * np.pi),
  )
  parts = [PartSpec("box_body", body), PartSpec("lid", lid, joint)]
  return parts


def _appliance(ctx, w, d, h, door_side, extra_drawers=0, panel=False):
  r = ctx.rng
  t = r.uniform(0.015, 0.03)
  body = ctx.material(("white", "metal", "dark")[r.integers(3)])
  door, hmat = (
    ctx.material(("white", "metal", "dark", "bright")[r.integers(4)]),
    ctx.material("metal"),
  )
  parts = [PartSpec("appliance_body", _carcass(ctx, w, d, h, t, body))]
  x0, x1 = -w / 2 + t, w / 2 - t
  if panel:  # control panel on the right (static)
    pw = 0.22 * w
    parts[0].pieces.append(
      box([x1 - pw, -d / 2 - 0.005, t], [x1, -d / 2 + t, h - t], ctx.material("dark", "speckle"))
    )
    x1 = x1 - pw
  zlo = t
  zs = np.linspace(t, h * 0.25, extra_drawers + 1) if extra_drawers else None
  handle = ("bar", "plate")[r.integers(2)]
  if extra_drawers:
    for j in range(extra_drawers):
      pieces, joint = _drawer(
        ctx, x0, x1, zs[j], zs[j + 1], -d / 2, d - 2 * t, t, door, hmat, handle
      )
      parts.append(PartSpec("drawer", pieces, joint))
    zlo = zs[-1]
  pieces, joint = _door(
    ctx,
    x0,
    x1,
    zlo,
    h - t,
    -d / 2,
    t,
    door,
    hmat,
    handle,
    door_side,
    max_angle=(r.uniform(0.42, 0.5) * np.pi if door_side in ("bottom", "top") else None),
  )
  parts.append(PartSpec("door", pieces, joint))
  return parts


def _microwave(ctx):
  r = ctx.rng
  return _appliance(
    ctx,
    r.uniform(0.45, 0.65),
    r.uniform(0.3, 0.45),
    r.uniform(0.25, 0.38),
    ("left", "right")[r.integers(2)] if r.random() < 0.85 else "bottom",
    panel=True,
  )


def _oven(ctx):
  r = ctx.rng
  return _appliance(
    ctx,
    r.uniform(0.5, 0.8),
    r.uniform(0.5, 0.7),
    r.uniform(0.5, 0.9),
    "bottom",
    extra_drawers=int(r.integers(0, 2)),
    panel=r.random() < 0.3,
  )


def _dishwasher(ctx):
  r = ctx.rng
  parts = _appliance(ctx, r.uniform(0.5, 0.65), r.uniform(0.5, 0.65), r.uniform(0.7, 0.9), "bottom")
  return parts


def _refrigerator(ctx):
  r = ctx.rng
  w, d, h = r.uniform(0.55, 0.95), r.uniform(0.55, 0.75), r.uniform(1.3, 1.9)
  t = r.uniform(0.02, 0.035)
  body, door, hmat = (
    ctx.material(("white", "metal")[r.integers(2)]),
    ctx.material(("white", "metal", "bright")[r.integers(3)]),
    ctx.material("metal"),
  )
  parts = [PartSpec("fridge_body", _carcass(ctx, w, d, h, t, body))]
  x0, x1, z0, z1 = -w / 2 + t, w / 2 - t, t, h - t
  layout = ("single", "side_by_side", "stacked", "stacked_drawer")[r.integers(4)]
  handle = ("bar", "plate")[r.integers(2)]
  if layout == "single":
    cells = [(x0, x1, z0, z1, ("left", "right")[r.integers(2)])]
  elif layout == "side_by_side":
    xm = (x0 + x1) / 2
    cells = [(x0, xm, z0, z1, "left"), (xm, x1, z0, z1, "right")]
  else:
    zm = z0 + r.uniform(0.55, 0.7) * (z1 - z0)
    sd = ("left", "right")[r.integers(2)]
    cells = [(x0, x1, zm, z1, sd)] + ([(x0, x1, z0, zm, sd)] if layout == "stacked" else [])
  for c in cells:
    pieces, joint = _door(ctx, *c[:4], -d / 2, t, door, hmat, handle, c[4])
    parts.append(PartSpec("door", pieces, joint))
  if layout == "stacked_drawer":
    pieces, joint = _drawer(ctx, x0, x1, z0, zm, -d / 2, d - 2 * t, t, door, hmat, handle)
    parts.append(PartSpec("drawer", pieces, joint))
  return parts


def _table(ctx):
  r = ctx.rng
  w, d, h = r.uniform(0.8, 1.6), r.uniform(0.5, 0.9), r.uniform(0.55, 0.8)
  tt = r.uniform(0.025, 0.05)
  top, leg, front, hmat = (
    ctx.material("wood"),
    ctx.material(),
    ctx.material(),
    ctx.material("metal"),
  )
  ls = r.uniform(0.03, 0.06)
  x0, x1, y0, y1 = -w / 2, w / 2, -d / 2, d / 2
  body = [box([x0, y0, h - tt], [x1, y1, h], top)]
  for sx in (x0 + 0.03, x1 - 0.03 - ls):
    for sy in (y0 + 0.03, y1 - 0.03 - ls):
      body.append(box([sx, sy, 0], [sx + ls, sy + ls, h - tt], leg))
  ah = r.uniform(0.1, 0.16)  # apron height holding the drawers
  t = 0.015
  yf = y0 + 0.05
  body += [
    box([x0 + 0.05, y1 - 0.06, h - tt - ah], [x1 - 0.05, y1 - 0.05, h - tt], leg),
    box([x0 + 0.05, yf, h - tt - ah - t], [x1 - 0.05, y1 - 0.05, h - tt - ah], leg),
  ]
  n = int(r.integers(1, 5))
  xs = np.linspace(x0 + 0.05, x1 - 0.05, n + 1)
  handle = _pick_handle(r)
  parts = [PartSpec("table_body", body)]
  for i in range(n):
    pieces, joint = _drawer(
      ctx, xs[i], xs[i + 1], h - tt - ah, h - tt, yf, d - 0.12, t, front, hmat, handle
    )
    parts.append(PartSpec("drawer", pieces, joint))
  return parts


def _sliding_window(ctx):
  r = ctx.rng
  w, h = r.uniform(0.6, 1.4), r.uniform(0.6, 1.4)
  f = r.uniform(0.04, 0.07)
  dep = r.uniform(0.06, 0.12)
  frame, pane = (
    ctx.material(("white", "wood", "metal")[r.integers(3)]),
    ctx.material("bright", ("noise", "stripes", "marble")[r.integers(3)]),
  )
  body = [
    box([-w / 2, -dep / 2, 0], [w / 2, dep / 2, f], frame),
    box([-w / 2, -dep / 2, h - f], [w / 2, dep / 2, h], frame),
    box([-w / 2, -dep / 2, 0], [-w / 2 + f, dep / 2, h], frame),
    box([w / 2 - f, -dep / 2, 0], [w / 2, dep / 2, h], frame),
  ]
  vertical = r.random() < 0.35
  n = int(r.integers(1, 3))
  parts = [PartSpec("window_frame", body)]
  iw, ih = w - 2 * f, h - 2 * f
  pt = 0.012
  for k in range(n):
    yc = -dep / 4 if k == 0 else dep / 4
    if vertical:  # sash window: pane k covers the lower (k=0) or upper half, slides up/down
      z0 = f + (0 if k == 0 else ih / 2)
      lo, hi = [-w / 2 + f, yc - pt, z0], [w / 2 - f, yc + pt, z0 + ih / 2]
      axis = np.array([0.0, 0.0, 1.0 if k == 0 else -1.0])
    else:
      x0 = -w / 2 + f + (0 if k == 0 else iw / 2)
      lo, hi = [x0, yc - pt, f], [x0 + iw / 2, yc + pt, h - f]
      axis = np.array([1.0 if k == 0 else -1.0, 0.0, 0.0])
    lo, hi = np.array(lo), np.array(hi)
    # a grip bar on the pane's face near its trailing edge (makes the motion visible)
    gc = (lo + hi) / 2 - np.abs(axis) * (hi - lo) * 0.4 * np.sign(axis.sum())
    gl = np.where(np.abs(axis) > 0, 0.02, (hi - lo) * 0.3)
    gl[1] = 0.0
    sash = [box(lo, hi, pane), box(gc - gl - [0, pt + 0.02, 0], gc + gl + [0, -pt, 0], frame)]
    joint = dict(
      type="prismatic",
      axis=axis,
      origin=(lo + hi) / 2,
      lower=0.0,
      upper=float(r.uniform(0.5, 0.95) * (ih / 2 if vertical else iw / 2)),
    )
    parts.append(PartSpec("sash", sash, joint))
  return parts


def _faucet(ctx):
  r = ctx.rng
  metal, base_m = (
    ctx.material("metal", ("noise", "speckle")[r.integers(2)]),
    ctx.material(("white", "dark")[r.integers(2)]),
  )
  bw = r.uniform(0.25, 0.45)
  body = [
    box([-bw / 2, -0.12, 0], [bw / 2, 0.12, 0.03], base_m),
    cylinder([0, 0, 0.03], [0, 0, r.uniform(0.12, 0.2)], r.uniform(0.025, 0.04), metal),
  ]
  ht = body[1].vertices[:, 2].max()
  sh = r.uniform(0.12, 0.25)
  sl = r.uniform(0.15, 0.3)
  rad = r.uniform(0.012, 0.02)
  spout = [
    cylinder([0, 0, ht], [0, 0, ht + sh], rad, metal),
    cylinder([0, 0, ht + sh], [0, -sl, ht + sh], rad, metal),
    cylinder([0, -sl, ht + sh], [0, -sl, ht + sh - 0.05], rad * 1.1, metal),
  ]
  a = r.uniform(0.25, 0.5) * np.pi
  parts = [
    PartSpec("faucet_base", body),
    PartSpec(
      "spout",
      spout,
      dict(
        type="revolute",
        axis=np.array([0.0, 0.0, 1.0]),
        origin=np.array([0.0, 0.0, ht]),
        lower=float(-a),
        upper=float(a),
      ),
    ),
  ]
  nl = int(r.integers(1, 3))
  for k in range(nl):
    sx = 0.0 if nl == 1 else (-1 if k == 0 else 1) * bw * 0.35
    if nl == 1:  # single lever on top of the column, behind the spout
      piv = np.array([0.0, 0.04, ht])
      lever = [
        cylinder(piv, piv + [0, 0.03, 0.04], 0.012, metal),
        cylinder(piv + [0, 0.03, 0.04], piv + [0, 0.13, 0.06], 0.01, metal),
      ]
      axis = np.array([1.0, 0.0, 0.0])
    else:  # two side knobs with handles, turning about z
      piv = np.array([sx, 0.0, 0.03])
      lever = [
        cylinder(piv, piv + [0, 0, 0.05], 0.018, metal),
        box(piv + [-0.05, -0.008, 0.05], piv + [0.05, 0.008, 0.065], metal),
      ]
      axis = np.array([0.0, 0.0, 1.0])
    parts.append(
      PartSpec(
        "lever",
        lever,
        dict(
          type="revolute",
          axis=axis,
          origin=piv,
          lower=0.0,
          upper=float(r.uniform(0.25, 0.5) * np.pi),
        ),
      )
    )
  return parts


_BUILDERS = {
  "cabinet": _cabinet,
  "chest_of_drawers": _chest,
  "laptop": _laptop,
  "box_with_lid": _box_with_lid,
  "microwave": _microwave,
  "oven": _oven,
  "refrigerator": _refrigerator,
  "dishwasher": _dishwasher,
  "table": _table,
  "sliding_window": _sliding_window,
  "faucet": _faucet,
}


def generate_object(category: str, seed: int, out_dir) -> Path:
  """Write a random object of `category` (one of CATEGORIES) to out_dir; returns the folder.

  Deterministic in (category, seed). The folder holds mobility.urdf, textured_objs/*.obj/.mtl,
  images/*.png, mobility_v2.json, semantics.txt, meta.json, bounding_box.json.
  """
  if category not in _BUILDERS:
    raise ValueError(f"generate_object: unknown category {category!r}; choose from {CATEGORIES}")
  seed = int(seed)
  if seed < 0:
    raise ValueError(f"generate_object: seed must be >= 0, got {seed}")
  rng = np.random.default_rng([seed, CATEGORIES.index(category)])
  ctx = _Ctx(rng)
  parts = _BUILDERS[category](ctx)
  if not 2 <= len(parts) <= MAX_JOINTS + 1:
    raise AssertionError(f"{category} seed {seed}: {len(parts) - 1} joints")
  return pp.write_object(out_dir, parts, ctx.materials, category=category, seed=seed)
