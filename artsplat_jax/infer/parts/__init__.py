"""Part discovery: HDBSCAN per joint type on the merged Gaussians' joint-map predictions.

Host-side post-processing (numpy + scikit-learn). Following the paper (Sec. 3.3), revolute
Gaussians are clustered on Plücker line coordinates (a, a x p) and prismatic Gaussians on the axis
direction a alone; HDBSCAN infers the number of parts. To scale to millions of Gaussians we cluster
a fixed-size random subsample and assign every Gaussian to the nearest cluster centroid in the
same feature space (HDBSCAN's cost grows super-linearly; the centroid assignment is O(N K)).

Modules (each step its own): `datatypes` (PartConfig, Part, PartSegmentation, thresholds),
`clustering` (features, HDBSCAN, assignment), `fitting` (a part's joint: `JointFit`),
`splitting` (parts sharing one joint line), `confidence` (a Part's confidence, warning and
diagnostics), `coincident` (final merge of coincident parts), `fragments` (optional: joining
the one-state fragments a noisy joint map cuts parts into), `discover` (`discover_parts`, the
pipeline). This package re-exports the public names.

Joint-map channel layout (`geometry.joints`, docs/INTERFACES.md): 0-2 type logits, 3-5 unit axis, 6-8 pivot,
9 theta (rad), 10 d (normalized units); theta/d are absolute from the closed configuration.
Axis signs are used as predicted (the training target fixes a sign per joint, and theta's sign is
tied to it), so a and -a are different features here.
"""

from artsplat_jax.infer.parts.clustering import joint_features
from artsplat_jax.infer.parts.coincident import merge_coincident_parts
from artsplat_jax.infer.parts.datatypes import (
  COINCIDENT_AXIS_DEG,
  COINCIDENT_PIVOT,
  COINCIDENT_VALUE,
  COINCIDENT_VALUE_RAD,
  Part,
  PartConfig,
  PartSegmentation,
)
from artsplat_jax.infer.parts.discover import discover_parts

__all__ = [
  "PartConfig",
  "Part",
  "PartSegmentation",
  "discover_parts",
  "joint_features",
  "merge_coincident_parts",
  "COINCIDENT_AXIS_DEG",
  "COINCIDENT_PIVOT",
  "COINCIDENT_VALUE_RAD",
  "COINCIDENT_VALUE",
]
