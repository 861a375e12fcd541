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


def test_init_fresh_lets_named_parameters_start_from_their_initialization(trained, tmp_path):
  """`train.init_fresh`: an export that lacks a head (here: one the test drops) warm-starts a
  model with it when the head's path prefix is named, and only then; other parameters still
  come from the export, the named ones keep the initialization; a work directory is refused."""
  c, setup, workdir, exported, want = trained
  fresh = setup.state
  stored = dict(np.load(exported / "params.npz"))
  head = sorted(stored)[0].split("/")[0]
  other = tmp_path / "lacks_head"
  other.mkdir()
  (other / "config.json").write_text((exported / "config.json").read_text())
  np.savez(other / "params.npz", **{k: v for k, v in stored.items() if not k.startswith(head)})
  with pytest.raises(ValueError, match="parameters do not match"):
    loop.warm_start_params(other, fresh, setup.model_cfg)
  with pytest.raises(ValueError, match="parameters do not match"):  # a prefix, not a substring
    loop.warm_start_params(other, fresh, setup.model_cfg, (head[:-1],))
  got, _ = loop.warm_start_params(other, fresh, setup.model_cfg, (head,))
  flat_got = checkpoint_formats.flat_params(got)
  flat_want = checkpoint_formats.flat_params(want)
  flat_init = checkpoint_formats.flat_params(checkpoint_formats.init(setup.model_cfg, 0)[1])
  assert any(k.startswith(head + "/") for k in flat_got)
  for k, v in flat_got.items():
    ref = flat_init[k] if k.startswith(head + "/") else flat_want[k]
    np.testing.assert_array_equal(np.asarray(v), np.asarray(ref).astype(v.dtype))
  with pytest.raises(ValueError, match="exported model folder"):
    loop.warm_start_params(workdir, fresh, setup.model_cfg, (head,))


def test_export_records_the_runs_own_config_and_names_a_differing_one(tmp_path, capsys):
  """VERSION.json gets the config the checkpoint was saved with; a --config that differs from
  it (an override not repeated) is named in a warning, the model still exports."""
  import json

  from artsplat_jax.train.loop import _meta

  c = smoke_config(**{"total_steps": 7})
  setup = loop.build(c, sharding.make_mesh(1, 1))
  ck = Checkpointer(tmp_path / "w" / "checkpoints", async_save=False)
  ck.save(2, setup.state, meta=_meta(c, 2))
  ck.close()
  given = smoke_config()  # total_steps not overridden
  out = export(given, tmp_path / "w", tmp_path / "e")
  err = capsys.readouterr().err
  assert "total_steps (given" in err and "run 7)" in err
  version = json.loads((out / "VERSION.json").read_text())
  assert version["config"]["total_steps"] == 7 and version["step"] == 2
  # the same config as the run's: no warning
  export(c, tmp_path / "w", tmp_path / "e2")
  assert "warning" not in capsys.readouterr().err
