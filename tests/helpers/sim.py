"""Step an exported URDF in MuJoCo at rest and report what the simulation did."""

import numpy as np


def simulate_at_rest(urdf_path, seconds=1.0, q0=None):
  """Load the URDF in MuJoCo (gravity (0, 0, -9.81) of the URDF frame), start at rest at q0
  (default: every joint at 0, the closed configuration) and step `seconds`.

  Returns dict(contacts_at_rest: contacts between different links before stepping,
  penetration: their deepest penetration, max_limit_violation (joint units, over the whole
  run), max_body_travel (URDF units, over the run, of the bodies' centres of mass), finite, model, data,
  q_final [njnt]).
  """
  import mujoco

  model = mujoco.MjModel.from_xml_path(str(urdf_path))
  data = mujoco.MjData(model)
  if q0 is not None:
    data.qpos[:] = q0
  mujoco.mj_forward(model, data)
  cross = [
    c for c in data.contact[: data.ncon] if model.geom_bodyid[c.geom1] != model.geom_bodyid[c.geom2]
  ]
  pen = max([-c.dist for c in cross], default=0.0)
  start = data.xipos.copy()
  lo, hi = model.jnt_range[:, 0], model.jnt_range[:, 1]
  adr = model.jnt_qposadr
  viol, travel = 0.0, 0.0
  for _ in range(int(round(seconds / model.opt.timestep))):
    mujoco.mj_step(model, data)
    q = data.qpos[adr]
    if model.njnt:
      viol = max(viol, float(np.max(np.maximum(lo - q, 0) + np.maximum(q - hi, 0))))
    travel = max(travel, float(np.linalg.norm(data.xipos - start, axis=1).max()))
  return dict(
    contacts_at_rest=len(cross),
    penetration=float(pen),
    max_limit_violation=viol,
    max_body_travel=travel,
    finite=bool(np.isfinite(data.qpos).all()),
    model=model,
    data=data,
    q_final=data.qpos[adr].copy(),
  )
