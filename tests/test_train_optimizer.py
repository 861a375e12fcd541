"""Optimizer: frozen groups get exactly zero updates and no state, LoRA trains at 0.1× lr, the
clip ignores frozen gradients, the schedule follows warm-up + cosine; FSDP sharding rule."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from artsplat_jax.train import sharding as sh
from artsplat_jax.train.optimizer import FROZEN, lr_schedule, make_optimizer, optimizer_labels
from configs.common import base_config

GROUPS = dict(
  backbone=dict(w="aggregator", b="aggregator"), lora=dict(a="lora", b="lora"), head=dict(w="joint")
)
KNOWN = ("aggregator", "lora", "joint", "camera")


def params():
  k = jax.random.split(jax.random.PRNGKey(0), 5)
  return dict(
    backbone=dict(w=jax.random.normal(k[0], (8, 8)), b=jax.random.normal(k[1], (8,))),
    lora=dict(a=jax.random.normal(k[2], (8, 2)), b=jax.random.normal(k[3], (2, 8))),
    head=dict(w=jax.random.normal(k[4], (8, 3))),
  )


def optim_cfg(**kw):
  c = base_config().optim
  c.total_steps = 100
  c.warmup_steps = 10
  for k, v in kw.items():
    c[k] = v
  return c


def test_labels_and_unknown_group():
  lbl = optimizer_labels(GROUPS, ("lora", "joint"), {"lora": 0.1}, KNOWN)
  assert lbl["backbone"]["w"] == FROZEN and lbl["lora"]["a"] == "lr_x0.1"
  assert lbl["head"]["w"] == "lr_x1.0"
  with pytest.raises(ValueError, match="lroa"):
    optimizer_labels(GROUPS, ("lora",), {"lroa": 0.1}, KNOWN)


def run_steps(p, tx, grads_fn, n=5):
  st = tx.init(p)
  for i in range(n):
    upd, st = tx.update(grads_fn(i), st, p)
    p = optax.apply_updates(p, upd)
  return p, st


def test_frozen_bit_identical_and_no_state():
  p0 = params()
  lbl = optimizer_labels(GROUPS, ("lora", "joint"), {"lora": 0.1}, KNOWN)
  tx = make_optimizer(optim_cfg(), lbl)
  grads = lambda i: jax.tree.map(lambda x: jnp.ones_like(x) * (i + 1), p0)
  p, st = run_steps(p0, tx, grads)
  for path in (("backbone", "w"), ("backbone", "b")):
    a, b = p0[path[0]][path[1]], p[path[0]][path[1]]
    assert np.array_equal(np.asarray(a).view(np.uint32), np.asarray(b).view(np.uint32))
  for path in (("lora", "a"), ("head", "w")):
    assert not np.allclose(p0[path[0]][path[1]], p[path[0]][path[1]])
  # No Adam moments are kept for frozen leaves: every optimizer-state array has the shape of a
  # trainable leaf (or is a scalar count).
  shapes = {x.shape for x in jax.tree.leaves(st) if hasattr(x, "shape") and x.ndim}
  assert (8, 8) not in shapes and (8,) not in shapes
  assert {(8, 2), (2, 8), (8, 3)} <= shapes


def test_masked_would_not_freeze():
  """The trap this design avoids: optax.masked passes raw gradients through for unmasked leaves."""
  p0 = params()
  mask = jax.tree.map(lambda g: g != "aggregator", GROUPS)
  tx = optax.masked(optax.adamw(1e-3), mask)
  upd, _ = tx.update(jax.tree.map(jnp.ones_like, p0), tx.init(p0), p0)
  assert np.all(np.asarray(upd["backbone"]["w"]) == 1.0)


def test_lora_lr_multiplier_and_clip_ignores_frozen():
  p0 = params()
  lbl = optimizer_labels(GROUPS, ("lora", "joint"), {"lora": 0.1}, KNOWN)
  tx = make_optimizer(optim_cfg(weight_decay=0.0, clip_norm=1e9), lbl)
  g = jax.tree.map(lambda x: jnp.full_like(x, 0.01), p0)
  _, st = tx.update(g, tx.init(p0), p0)  # step 0 of the warm-up has lr 0
  upd, _ = tx.update(g, st, p0)
  # With constant gradients Adam's step is lr per element: the ratio of the two groups is the lr multiplier.
  ratio = np.asarray(upd["lora"]["a"]) / np.asarray(upd["head"]["w"]).mean()
  np.testing.assert_allclose(ratio, 0.1, rtol=1e-4)
  # A huge frozen gradient must not shrink the trainable updates through the global-norm clip.
  tx = make_optimizer(optim_cfg(weight_decay=0.0, clip_norm=0.5), lbl)
  st = tx.init(p0)
  small = jax.tree.map(lambda x: jnp.full_like(x, 1e-3), p0)
  big = dict(small, backbone=jax.tree.map(lambda x: jnp.full_like(x, 1e6), p0["backbone"]))
  u1, _ = tx.update(small, st, p0)
  u2, _ = tx.update(big, st, p0)
  np.testing.assert_array_equal(u1["head"]["w"], u2["head"]["w"])
  assert np.all(np.asarray(u2["backbone"]["w"]) == 0)


def test_schedule():
  s = lr_schedule(optim_cfg(lr=1e-4, end_lr=1e-5))
  np.testing.assert_allclose(s(0), 0.0)
  np.testing.assert_allclose(s(5), 0.5e-4, rtol=1e-5)
  np.testing.assert_allclose(s(10), 1e-4, rtol=1e-5)
  np.testing.assert_allclose(s(100), 1e-5, rtol=1e-5)
  np.testing.assert_allclose(s(55), 1e-5 + 0.5 * (1e-4 - 1e-5), rtol=1e-4)
  with pytest.raises(ValueError, match="total_steps"):
    lr_schedule(optim_cfg(total_steps=5))


class FakeMesh:
  def __init__(self, data, fsdp):
    self.shape = {sh.DATA: data, sh.FSDP: fsdp}


def test_fsdp_spec_rule():
  m = FakeMesh(2, 4)
  P = jax.sharding.PartitionSpec
  assert sh.fsdp_spec((1024, 4096), m, min_size=16) == P(None, "fsdp")
  assert sh.fsdp_spec((4096, 1023), m, min_size=16) == P("fsdp", None)
  assert sh.fsdp_spec((1023, 1021), m, min_size=16) == P()  # nothing divisible
  assert sh.fsdp_spec((64,), m, min_size=1000) == P()  # too small
  assert sh.fsdp_spec((), m) == P()
  assert sh.fsdp_spec((4096, 4096), FakeMesh(8, 1)) == P()  # no fsdp axis
  with pytest.raises(ValueError, match="fsdp"):
    sh.make_mesh(data=-1, fsdp=3, devices=jax.devices()[:1] * 1)
