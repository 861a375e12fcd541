"""The trainer: `run(config, workdir)`; `build(config, mesh)` for tests and benchmarks.

Phases of `run`:
  1. refuse early: LPIPS weights missing while used, bad mesh/batch sizes;
  2. mesh + model + optimizer: parameters are initialised under jit directly into their FSDP
     shardings (the full model is never materialised on one device);
  3. resume: the newest checkpoint of `workdir` that restores (state + data iterator; damaged
     newer ones are reported and moved aside; metrics.jsonl records of the steps about to be
     replayed are dropped), or for a fresh stage-2 run the parameters of `train.init_from` (a
     stage-1 work directory, or an exported model folder); a run already at total_steps says
     so and returns;
  4. compile the step once, print its per-device memory and FLOPs;
  5. loop: step, log (tqdm, JSONL, TensorBoard), stop after `max_bad_steps` non-finite updates in
     a row (the last checkpoint stays the last good one), checkpoint, validate.
"""

import dataclasses
import json
from pathlib import Path
from typing import Any

import jax
from tqdm import tqdm

from artsplat_jax import model as model_lib
from artsplat_jax.losses import lpips as lpips_lib
from artsplat_jax.train import data as data_lib
from artsplat_jax.train import sharding as sh
from artsplat_jax.train import state as state_lib
from artsplat_jax.train.checkpoint import Checkpointer
from artsplat_jax.train.evaluate import make_eval_step, mean_metrics
from artsplat_jax.train.logging import MetricWriter, last_logged, to_floats
from artsplat_jax.train.optimizer import lr_schedule, make_optimizer, optimizer_labels
from artsplat_jax.train.step import make_train_step


def model_config(config) -> model_lib.ModelConfig:
  """ModelConfig from `config.model.preset` ("tiny" | "full") and `config.model.overrides`."""
  presets = dict(tiny=model_lib.ModelConfig.tiny, full=model_lib.ModelConfig.full)
  if config.model.preset not in presets:
    raise ValueError(f"model.preset must be one of {sorted(presets)}, got {config.model.preset!r}")
  overrides = (
    config.model.overrides.to_dict()
    if hasattr(config.model.overrides, "to_dict")
    else dict(config.model.overrides)
  )
  try:
    return presets[config.model.preset](**overrides)
  except TypeError as e:
    raise ValueError(f"model.overrides: {e}") from None


def uses_lpips(config) -> bool:
  return config.loss.weights.rgb > 0 and config.loss.rgb.lpips_weight > 0


def load_lpips(config):
  """LPIPS weights if the config uses them (FileNotFoundError with instructions if missing)."""
  return lpips_lib.load_params(config.loss.rgb.lpips_path) if uses_lpips(config) else None


@dataclasses.dataclass
class Setup:
  model_cfg: Any
  graphdef: Any
  labels: Any
  tx: Any
  schedule: Any
  mesh: Any
  state: Any
  state_shardings: Any
  batch_sharding: Any
  step_fn: Any
  eval_fn: Any
  lpips_params: Any


def build(config, mesh, *, lpips_params=None, abstract_only: bool = False) -> Setup:
  """Model, optimizer, sharded state and the jitted step for `config` on `mesh`.

  With abstract_only the state is a tree of ShapeDtypeStructs with shardings (nothing is
  allocated): enough to lower/compile the step and read its memory use.
  """
  sh.global_batch_size_ok(config.data.batch_size, mesh)
  mcfg = model_config(config)
  graphdef, abstract_params = model_lib.abstract_init(mcfg)
  groups = model_lib.param_groups(abstract_params, mcfg)
  labels = optimizer_labels(
    groups, mcfg.trainable_groups, dict(config.optim.lr_mult), [g for g, _ in mcfg.group_rules]
  )
  tx = make_optimizer(config.optim, labels)
  schedule = lr_schedule(config.optim)
  min_size = config.mesh.min_shard_size
  param_sh = sh.tree_shardings(abstract_params, mesh, min_size)

  def init_state():
    params = model_lib.init(mcfg, config.seed)[1]
    return state_lib.create(params, tx, config.seed)

  abstract_state = jax.eval_shape(init_state)
  rep = sh.replicated(mesh)
  # Same FSDP rule for every array: optimizer moments land with their parameter's sharding.
  state_sh = sh.tree_shardings(abstract_state, mesh, min_size)
  state_sh = state_sh.replace(params=param_sh, step=rep, rng=rep, bad_streak=rep, skipped=rep)
  if abstract_only:
    state = jax.tree.map(
      lambda a, s: jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=s), abstract_state, state_sh
    )
  else:
    with jax.set_mesh(mesh):
      state = jax.jit(init_state, out_shardings=state_sh)()
  bsh = sh.batch_sharding(mesh)
  const_sh = None if lpips_params is None else jax.tree.map(lambda _: rep, lpips_params)
  step_fn = make_train_step(
    graphdef, config.loss, tx, labels, schedule, state_sh, bsh, const_sh, rep
  )
  eval_fn = make_eval_step(graphdef, config.loss, bsh, const_sh, rep, params_sharding=param_sh)
  return Setup(
    mcfg, graphdef, labels, tx, schedule, mesh, state, state_sh, bsh, step_fn, eval_fn, lpips_params
  )


def compile_step(setup: Setup, batch):
  """Lower + compile the train step for `batch`'s shapes; returns (compiled, info dict)."""
  lowered = setup.step_fn.lower(setup.state, batch, setup.lpips_params)
  compiled = lowered.compile()
  info = {}
  mem = compiled.memory_analysis()
  if mem is not None:
    for k in (
      "argument_size_in_bytes",
      "output_size_in_bytes",
      "temp_size_in_bytes",
      "alias_size_in_bytes",
      "peak_memory_in_bytes",
    ):
      if hasattr(mem, k):
        info[k] = int(getattr(mem, k))
  cost = compiled.cost_analysis()
  if isinstance(cost, (list, tuple)):
    cost = cost[0] if cost else {}
  if cost and "flops" in cost:
    info["flops"] = float(cost["flops"])
  return compiled, info


def _abstract_batch(config, mesh, local_batch):
  """Global ShapeDtypeStructs of a batch from one per-process batch."""
  pc = jax.process_count()
  bsh = sh.batch_sharding(mesh)
  return jax.tree.map(
    lambda x: jax.ShapeDtypeStruct((x.shape[0] * pc,) + x.shape[1:], x.dtype, sharding=bsh),
    local_batch,
  )


def _meta(config, step):
  return dict(step=int(step), config=json.loads(config.to_json_best_effort()))


def evaluate(setup: Setup, config, state):
  """Mean validation metrics over `train.eval_batches` batches of the val split."""
  it = data_lib.make_iterator(config.data, "val")
  results = []
  for _ in range(config.train.eval_batches):
    batch = sh.to_global(next(it), setup.mesh)
    results.append(
      jax.device_get(setup.eval_fn(state_lib.eval_params(state), batch, setup.lpips_params))
    )
  return mean_metrics(results)


def warm_start_params(init_from, state, model_cfg, fresh=()):
  """The parameters a fresh run starts from (`train.init_from`) -> (params, description).

  init_from: a work directory (its newest checkpoint's parameters: their EMA when it kept one),
  or an exported model folder (config.json + params.npz from `python -m
  artsplat_jax.train.export`, e.g. the bundled one; or model_config.json + params/ from
  convert-weights), so that a later stage or a continued run can start from a shipped model
  when the work directory is gone. Either must hold every parameter of `model_cfg` with its
  shape (a clear error otherwise), except, for an exported folder, parameters under the
  path prefixes `fresh` (`train.init_fresh`), which keep their initialization. The optimizer
  state starts fresh. params come back with `state.params`' dtypes and shardings.
  """
  from artsplat_jax.model import checkpoint_formats

  path = Path(init_from)
  orbax = checkpoint_formats.is_orbax_format(path)
  if not (path / "checkpoints").is_dir() and (orbax or (path / "params.npz").is_file()):
    if orbax:
      if fresh:
        raise ValueError(f"train.init_fresh needs a params.npz export, {path} is orbax-format")
      _, loaded = checkpoint_formats.load_params(path, model_cfg)
    else:
      _, loaded = checkpoint_formats.load_npz(path, model_cfg, fresh)
    params = jax.tree.map(
      lambda new, old: jax.device_put(new.astype(old.dtype), old.sharding), loaded, state.params
    )
    return params, f"exported model {path}"
  if fresh:
    raise ValueError(
      f"train.init_fresh={tuple(fresh)} needs train.init_from to be an exported model folder "
      f"(python -m artsplat_jax.train.export), got the work directory {init_from}"
    )
  src = Checkpointer(path / "checkpoints", async_save=False)
  src_step = src.latest_step()
  if src_step is None:
    raise FileNotFoundError(
      f"train.init_from={init_from}: no checkpoint there (expected a work directory with "
      "checkpoints/, or an exported model folder with config.json + params.npz)"
    )
  try:
    prev = src.restore_state_only(src_step, state_lib.abstract(state))
  except Exception as e:  # orbax raises assorted errors on a structure mismatch
    raise ValueError(
      f"train.init_from: checkpoint at {src.directory} step {src_step} does not "
      f"match this config's state (same model, trainable groups and optim.ema_decay "
      f"on or off?): {e}"
    ) from None
  src.close()
  return state_lib.eval_params(prev), f"{src.directory} step {src_step}"


def run(config, workdir):
  """Train according to `config`, writing checkpoints/metrics under `workdir`. Returns the last
  logged train metrics (dict of floats)."""
  workdir = Path(workdir)
  is_main = jax.process_index() == 0
  lpips_params = load_lpips(config)  # fail before any heavy work
  if config.data.kind == "store" and not Path(config.data.root).exists():
    raise FileNotFoundError(
      f"data.root {config.data.root} does not exist; build the dataset "
      "first (see artsplat_jax.data) or fix the path"
    )
  mesh = sh.make_mesh(config.mesh.data, config.mesh.fsdp)
  setup = build(config, mesh, lpips_params=lpips_params)
  train_it = data_lib.make_iterator(config.data, "train")
  ckpt = Checkpointer(
    workdir / "checkpoints", max_to_keep=config.train.keep, async_save=config.train.async_checkpoint
  )
  state = setup.state
  # The newest checkpoint that restores (a damaged newer one is reported and moved aside).
  resumed = ckpt.restore_newest(state_lib.abstract(state), train_it)
  writer = MetricWriter(workdir, tensorboard=config.log.tensorboard, enabled=is_main)
  if resumed is not None:
    latest, state, _ = resumed
    # Steps after the checkpoint were logged by the interrupted run and are replayed now.
    dropped = writer.drop_after(latest)
    print(
      f"[train] resumed from {ckpt.directory} step {latest}"
      + (f" (dropped {dropped} metrics.jsonl records of the replayed steps)" if dropped else ""),
      flush=True,
    )
    if latest >= config.total_steps:
      ckpt.close()
      writer.close()
      last = last_logged(workdir, "train", latest)
      print(
        f"[train] already finished: step {latest} of total_steps {config.total_steps}; "
        "nothing to do (raise --config.total_steps to train further)",
        flush=True,
      )
      print(
        f"[train] done: process {jax.process_index()} step {latest}"
        + (f" total {last['total']!r}" if "total" in last else ""),
        flush=True,
      )
      return last
  elif config.train.init_from:
    params, source = warm_start_params(
      config.train.init_from, state, setup.model_cfg, tuple(config.train.get("init_fresh", ()))
    )
    state = state.replace(params=params)
    print(f"[train] initialised parameters from {source}", flush=True)

  first = next(train_it)
  compiled, info = compile_step(setup, _abstract_batch(config, mesh, first))
  counts = model_lib.count_by_group(state.params, setup.model_cfg)
  trainable = sum(v for g, v in counts.items() if g in setup.model_cfg.trainable_groups)
  if is_main:
    print(
      f"[train] mesh {dict(mesh.shape)}; params {sum(counts.values()):,} "
      f"(trainable {trainable:,}); compiled step per device: "
      + ", ".join(f"{k}={v:,.0f}" for k, v in info.items()),
      flush=True,
    )
    writer.text(int(state.step), "compile", info)

  total = config.total_steps
  step = int(state.step)
  last = {}
  pbar = tqdm(total=total, initial=step, disable=not is_main, desc="train", dynamic_ncols=True)
  local = first
  try:
    while step < total:
      batch = sh.to_global(local, mesh)
      state, metrics = compiled(state, batch, lpips_params)
      step += 1
      pbar.update(1)
      bad = int(metrics["bad_streak"])
      if bad >= config.train.max_bad_steps:
        ckpt.wait()
        raise RuntimeError(
          f"[train] {bad} non-finite updates in a row at step {step}; stopping. The last "
          f"checkpoint ({ckpt.latest_step()}) holds the last good state; lower the lr or "
          "inspect the data."
        )
      if step % config.train.log_every == 0 or step == total:
        last = to_floats(metrics)
        writer.write(step, last)
        pbar.set_postfix(loss=f"{last['total']:.4f}", skipped=int(last["skipped"]))
      if step % config.train.save_every == 0 or step == total:
        ckpt.save(step, state, train_it, _meta(config, step))
      if config.train.eval_every and (step % config.train.eval_every == 0 or step == total):
        ev = evaluate(setup, config, state)
        writer.write(step, ev, prefix="val")
        if is_main:
          tqdm.write(f"[val] step {step}: " + ", ".join(f"{k}={v:.4g}" for k, v in ev.items()))
      if step < total:
        local = next(train_it)
  finally:
    pbar.close()
    ckpt.close()
    writer.close()
  # Every process prints this (tests compare processes): metrics are replicated arrays.
  print(
    f"[train] done: process {jax.process_index()} step {step} "
    f"total {last.get('total', float('nan'))!r}",
    flush=True,
  )
  return last
