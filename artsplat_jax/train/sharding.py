"""Device mesh and shardings: a `data` axis and an FSDP `fsdp` axis.

Axis types are `Auto` on purpose: the model is written without per-einsum `out_sharding`
annotations, so we let GSPMD propagate shardings from the inputs (parameters sharded over
`fsdp`, the batch over both axes). `jax.make_mesh` defaults to Explicit axes, under which the
same code raises ShardingTypeError at contractions over sharded dimensions.

FSDP rule (`fsdp_spec`): an array with at least `min_size` elements is split along its largest
dimension that the fsdp axis size divides; smaller or indivisible arrays are replicated. The
rule depends only on the shape, so optimizer moments get the sharding of their parameter.
The batch's leading (object) dimension is split over data × fsdp.
"""

import jax
import numpy as np
from jax.sharding import AxisType, NamedSharding
from jax.sharding import PartitionSpec as P

DATA, FSDP = "data", "fsdp"


def make_mesh(data: int = -1, fsdp: int = 1, devices=None):
  """Mesh of shape (data, fsdp) over `devices` (default all); data=-1 takes what is left."""
  devices = jax.devices() if devices is None else list(devices)
  n = len(devices)
  if fsdp < 1 or n % fsdp:
    raise ValueError(f"mesh: fsdp={fsdp} must divide the device count {n}")
  if data == -1:
    data = n // fsdp
  if data * fsdp != n:
    raise ValueError(f"mesh: data={data} × fsdp={fsdp} != {n} devices")
  return jax.make_mesh(
    (data, fsdp), (DATA, FSDP), axis_types=(AxisType.Auto, AxisType.Auto), devices=devices
  )


def fsdp_spec(shape, mesh, min_size: int = 2**14) -> P:
  """PartitionSpec of an array of `shape` under the FSDP rule (see module docstring)."""
  n = mesh.shape[FSDP]
  if n == 1 or int(np.prod(shape, dtype=np.int64)) < min_size:
    return P()
  order = sorted(range(len(shape)), key=lambda i: -shape[i])
  for i in order:
    if shape[i] % n == 0:
      spec = [None] * len(shape)
      spec[i] = FSDP
      return P(*spec)
  return P()


def tree_shardings(tree, mesh, min_size: int = 2**14):
  """NamedShardings for every array leaf of `tree` (arrays or ShapeDtypeStructs)."""
  return jax.tree.map(lambda x: NamedSharding(mesh, fsdp_spec(x.shape, mesh, min_size)), tree)


def batch_sharding(mesh):
  """Leading (object) dimension split over data × fsdp; everything else replicated."""
  return NamedSharding(mesh, P((DATA, FSDP)))


def replicated(mesh):
  return NamedSharding(mesh, P())


def global_batch_size_ok(batch_size: int, mesh) -> None:
  n = mesh.shape[DATA] * mesh.shape[FSDP]
  if batch_size % n:
    raise ValueError(f"data.batch_size {batch_size} must be a multiple of data×fsdp = {n}")


def to_global(local_batch, mesh):
  """Per-process numpy batch (leading dim = this process's objects) -> global jax.Arrays."""
  sh = batch_sharding(mesh)
  return jax.tree.map(
    lambda x: jax.make_array_from_process_local_data(sh, np.asarray(x)), local_batch
  )
