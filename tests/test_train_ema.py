"""The parameters' EMA (`optim.ema_decay`, train/optimizer.py): it is the warm-up-decay average of
the parameter trajectory, training is bit-identical with it on, and validation, checkpoints and
export read it."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from helpers.train import smoke_config

from artsplat_jax.train.optimizer import (
  EmaState,
  ema_params,
  eval_params,
  find_ema,
  make_optimizer,
  optimizer_labels,
)
from configs.common import base_config

GROUPS = dict(backbone=dict(w="aggregator"), head=dict(w="joint", b="joint"))
KNOWN = ("aggregator", "joint")


def _params():
  k = jax.random.split(jax.random.PRNGKey(0), 3)
  return dict(
    backbone=dict(w=jax.random.normal(k[0], (4, 4))),
    head=dict(w=jax.random.normal(k[1], (4, 3)), b=jax.random.normal(k[2], (3,))),
  )


def _cfg(ema):
  c = base_config().optim
  c.total_steps, c.warmup_steps = 50, 5
  c.ema_decay = ema
  return c


def test_ema_is_the_trajectory_average_and_training_is_unchanged():
  p0 = _params()
  labels = optimizer_labels(GROUPS, ("joint",), {}, KNOWN)  # the backbone is frozen
  runs = {}
  for ema in (0.0, 0.9):
    tx = make_optimizer(_cfg(ema), labels)
    p, st, traj = p0, tx.init(p0), []
    for i in range(8):
      g = jax.tree.map(lambda x: jnp.sin(x * (i + 1)), p)
      upd, st = tx.update(g, st, p)
      p = optax.apply_updates(p, upd)
      traj.append(p)
    runs[ema] = (p, st, traj)
  p_off, st_off, _ = runs[0.0]
  p_on, st_on, traj = runs[0.9]
  # training is bit-identical: the EMA only watches
  for a, b in zip(jax.tree.leaves(p_off), jax.tree.leaves(p_on)):
    assert np.array_equal(np.asarray(a), np.asarray(b))
  assert find_ema(st_off) is None and eval_params(p_off, st_off) is p_off
  s = find_ema(st_on)
  assert isinstance(s, EmaState) and int(s.count) == 8
  # the recurrence by hand, with the warm-up decay min(0.9, (1 + n) / (10 + n))
  ref = jax.tree.map(np.asarray, p0)
  for n, pt in enumerate(traj):
    d = min(0.9, (1 + n) / (10 + n))
    ref = jax.tree.map(lambda e, x: d * e + (1 - d) * np.asarray(x), ref, pt)
  got = eval_params(p_on, st_on)
  for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(ref)):
    np.testing.assert_allclose(np.asarray(a), b, rtol=1e-6, atol=1e-6)
  # frozen leaves never move, so their average is themselves (to the average's rounding)
  np.testing.assert_allclose(np.asarray(got["backbone"]["w"]), p0["backbone"]["w"], rtol=1e-6)
  assert not np.allclose(np.asarray(got["head"]["w"]), np.asarray(p_on["head"]["w"]))


def test_ema_needs_params_and_a_decay_in_range():
  with pytest.raises(ValueError, match="ema_decay"):
    ema_params(1.0)
  tx = ema_params(0.5)
  with pytest.raises(ValueError, match="needs params"):
    tx.update({"a": jnp.ones(2)}, tx.init({"a": jnp.ones(2)}))


def test_ema_survives_a_checkpoint_and_is_what_evaluation_and_export_read(tmp_path):
  from artsplat_jax.model import checkpoint_formats
  from artsplat_jax.train import loop, sharding
  from artsplat_jax.train import state as state_lib
  from artsplat_jax.train.checkpoint import Checkpointer
  from artsplat_jax.train.export_checkpoint import export

  c = smoke_config(**{"optim.ema_decay": 0.5})
  setup = loop.build(c, sharding.make_mesh(1, 1))
  st = setup.state
  # a state whose average differs from its parameters, as after training
  s = find_ema(st.opt_state)
  assert s is not None
  shifted = jax.tree.map(lambda x: x + 1.0, s.ema)
  st = st.replace(
    opt_state=jax.tree.map(
      lambda x: EmaState(x.count, shifted) if isinstance(x, EmaState) else x,
      st.opt_state,
      is_leaf=lambda x: isinstance(x, EmaState),
    )
  )
  ck = Checkpointer(tmp_path / "w" / "checkpoints", async_save=False)
  ck.save(1, st.replace(step=jnp.asarray(1, st.step.dtype)))
  ck.close()
  ck = Checkpointer(tmp_path / "w" / "checkpoints", async_save=False)
  _, back, _ = ck.restore_newest(state_lib.abstract(setup.state))
  ck.close()
  ev = state_lib.eval_params(back)
  for a, b in zip(jax.tree.leaves(ev), jax.tree.leaves(shifted)):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
  out = export(c, tmp_path / "w", tmp_path / "ckpt")
  _, _, params = checkpoint_formats.load_checkpoint(out)
  for a, b in zip(jax.tree.leaves(params), jax.tree.leaves(shifted)):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
