"""Small procedural stores for tests: `build_store` runs the dataset build quietly and checks
that every object was written."""

from artsplat_jax.data import build


def build_store(root, workers: int = 1, **options):
  """Build a store at `root` with `python -m artsplat_jax.data.build`'s options given as
  keywords (`size=56, test=1, categories="cabinet"` -> `--size 56 --test 1 --categories
  cabinet`; underscores become dashes), one worker, no progress bar. Returns root."""
  argv = ["--out", str(root), "--workers", str(workers), "--no-progress"]
  for key, value in options.items():
    argv += [f"--{key.replace('_', '-')}", str(value)]
  assert build.main(argv) == 0, f"build_store: objects failed to build ({argv})"
  return root


def one_eval_example(root, **options):
  """`build_store(root, test=1, **options)`'s one held-out object as an eval example
  (`data.pipeline.load_eval_example`)."""
  from artsplat_jax.data.pipeline import load_eval_example

  return load_eval_example(build_store(root, test=1, **options), 0)
