"""`python -m artsplat_jax.train.export`: the command keeps its name; the code (export a
training run's parameters as an inference checkpoint) is `train.export_checkpoint`."""

from artsplat_jax.train.export_checkpoint import export, main

__all__ = ["export", "main"]

if __name__ == "__main__":
  main()
