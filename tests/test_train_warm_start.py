"""`train.init_from` (train/loop.py `warm_start_params`): a fresh run starts from a work
directory's newest checkpoint or from an exported model folder (what survives a lost machine:
the shipped model), with the same parameters either way, and a clear error for a folder that
holds neither or parameters of another model."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers.train import smoke_config

from artsplat_jax.model import checkpoint_formats
from artsplat_jax.train import loop, sharding
from artsplat_jax.train.checkpoint import Checkpointer
from artsplat_jax.train.export_checkpoint import export


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
  """A work directory whose checkpoint's parameters differ from a fresh init, and its export."""
  tmp = tmp_path_factory.mktemp("warm")
  c = smoke_config()
  setup = loop.build(c, sharding.make_mesh(1, 1))
  st = setup.state
  st = st.replace(
    params=jax.tree.map(lambda x: x + 0.25, st.params), step=jnp.asarray(3, jnp.int32)
  )
  ck = Checkpointer(tmp / "w" / "checkpoints", async_save=False)
  ck.save(3, st)
  ck.close()
  out = export(c, tmp / "w", tmp / "exported")
  return c, setup, tmp / "w", out, jax.device_get(st.params)


def _assert_same(a, b):
  la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
  assert len(la) == len(lb)
  for x, y in zip(la, lb):
    np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_work_directory_and_exported_folder_give_the_same_parameters(trained):
  c, setup, workdir, exported, want = trained
  fresh = loop.build(c, sharding.make_mesh(1, 1)).state
  from_dir, what_dir = loop.warm_start_params(workdir, fresh, setup.model_cfg)
  from_export, what_export = loop.warm_start_params(exported, fresh, setup.model_cfg)
  _assert_same(from_dir, want)
  _assert_same(from_export, want)
  assert "step 3" in what_dir and "exported model" in what_export
  # same dtypes and shardings as the state they go into
  for new, old in zip(jax.tree.leaves(from_export), jax.tree.leaves(fresh.params)):
    assert new.dtype == old.dtype and new.sharding == old.sharding


@pytest.mark.slow  # compiles and runs the smoke step (~1.5 min on 2 cores)
def test_a_run_starts_from_an_exported_folder(trained, tmp_path, capsys):
  c, _, _, exported, _ = trained
  c = smoke_config(**{"train.init_from": str(exported), "total_steps": 3})
  loop.run(c, tmp_path / "run")
  assert f"initialised parameters from exported model {exported}" in capsys.readouterr().out


def test_bad_init_from_is_a_clear_error(trained, tmp_path):
  c, setup, _, exported, _ = trained
  fresh = setup.state
  with pytest.raises(FileNotFoundError, match="no checkpoint there"):
    loop.warm_start_params(tmp_path / "nothing", fresh, setup.model_cfg)
  # an exported folder of another model: a parameter it lacks is named
  cfg = checkpoint_formats.read_config(exported)
  other = tmp_path / "other"
  other.mkdir()
  (other / "config.json").write_text((exported / "config.json").read_text())
  stored = dict(np.load(exported / "params.npz"))
  stored.pop(sorted(stored)[0])
  np.savez(other / "params.npz", **stored)
  with pytest.raises(ValueError, match="parameters do not match"):
    loop.warm_start_params(other, fresh, cfg)
