"""Fixed-budget learning probes of the tiny model (issue 13): what makes it learn cross-view
geometry on 2 CPU cores. The argument is a '+'-joined list of modifications of tiny stage 1:

  python train.py --config=configs/tiny_probe.py:points+pose_first+curriculum \
      --workdir=runs/probe_ppc --config.data.root=/work/data_cache/proc112
  python benchmarks/probes.py runs/probe_*          # the table of validation curves

No argument (or "baseline") is tiny stage 1 itself with the probe's logging. Modifications:
  points      VGGT's point head + point-map loss (weight 3, as depth): dense supervision of
              where every pixel lies in camera 0's frame
  pose_first  pose, depth (and points) only: the joint, consistency and smoothness weights 0,
              single-joint objects (a first stage before the joint terms)
  pose_only   pose_first without the depth and point terms: only the camera losses train (the
              dense heads are then dead code in the step), the cheapest test of the camera path
  curriculum  views within 30° of the first view at step 0, widening linearly to the whole
              hemisphere at step 1800 (60% of the default 3000 steps)
  batch2      2 objects per step
  lr1e3       peak learning rate 1e-3 (tiny stage 1: 3e-4)
  ema         validate (and export) an exponential moving average of the parameters, decay
              0.999 (`optim.ema_decay`, train/optimizer.py); training itself is unchanged
  wide        width 192, 6 heads (camera/CSA heads follow)
  deep        8 alternating-attention layers (DPT reads layers 1, 3, 5, 7)
  dino        a 2-layer DINO-style patch embed (ViT blocks with registers) instead of one conv
  patch8      8-pixel patches: 14 × 14 tokens per 112² frame instead of 8 × 8
  half        56² frames (the 112² store downsampled by 2, `data.downsample`): ~4× cheaper
  patch7      7-pixel patches (with `half`: 8 × 8 tokens per 56² frame, as 112² with 14)
  objframe    the camera head predicts every frame's camera in the object's frame, the relative
              cameras are composed from them (`model.camera_object_frame`), and those per-frame
              cameras get the camera loss against the GT object-frame cameras (weight 3, as
              pose): each frame's pose becomes recognition of its own image
  stem        a conv stem instead of the linear patch projection: three 3×3 stride-2 convs with
              ReLU and a 1×1 conv (`model.patch_embed="conv_stem"`, patch 8; with `half`: 7 × 7
              tokens per 56² frame)
  bins        (with objframe) each frame's viewpoint as azimuth × elevation classes (36 × 10°,
              9 × 10°; `model.camera_view_bins`) with their cross-entropy (`pose_bins`,
              weight 1); the object-frame rotation is the predicted bins' (one mode of a
              multimodal answer, where the quaternion regression averages the modes)
  widestem    (with stem) conv stem channels 32, 64, 128 (`model.conv_stem_base=32`; default
              16, 32, 64 at width 128)
  tokbins     (with bins) the bins read from a spatial flatten of each frame's last-layer patch
              tokens as well as the camera features (`model.camera_view_bins_readout="tokens"`,
              heads/view_bins.py): where things sit in the frame is kept as position
  viewjoints  the joint head predicts axis and pivot in each frame's own camera frame, fed that
              frame's camera-frame points, and the map is composed to camera 0's with the
              predicted camera (`model.joint_map_frame="view"`, geometry.joint_map_to_world)
  relbins     (with bins, tokbins) a second head classifies each frame's azimuth relative to
              frame 0's and the bins are read jointly with it
              (`model.camera_view_bins_relative`, `losses.pose_bins_rel_loss`, weight 1); the
              head may be missing from `train.init_from` (`train.init_fresh`)
  relaux      (after relbins) the relative head trains but the cameras are read from the
              absolute bins alone (`model.camera_view_bins_relative_read=False`), so a young
              head cannot spoil them; its reading is judged offline (view_flips.py bins)
  camhead     train only the camera group (camera head, viewpoint and relative bins): a new
              camera head learns on a trained model's tokens, every other output unchanged
  jointhead   train only the joint head and the CSA (their losses alone: joint, consistency,
              smoothness; rgb if the stage has it), on a trained model's tokens and cameras
  heldout     (render stage) the rendering loss also renders 2 held-out GT views per state at
              their GT cameras (`data.num_target_views=2`, `loss.rgb.target_weight=1`;
              losses/render.py): input views alone can be reproduced by each view's own
              splats, held-out ones need the views' splats to agree
  mixed4      objects whose joints mix types (doors and drawers: 93 of the 740 proc112 training
              objects) are drawn 4 times as often (`data.mixed_type_repeat=4`; training stream
              only): the type head makes one choice per object on them
  objpoints   the point-map loss in the object frame (`loss.points.frame="object"`, NOCS-style
              canonical coordinates per pixel; with `points`): dense per-pixel supervision of
              the object's orientation in each image
  l1values    the joint values' terms as smooth L1 (`loss.joint.theta_beta=0.05` rad,
              `d_beta=0.01` normalized units, losses/joint.py) instead of the paper's Huber with
              δ = 1, whose gradient on d is ≈ 20× under the axis term's (RESULTS session 20:
              better single-joint Ang_m / Pos_m and θ, d itself still unlearned)
Every probe validates every 100 steps on the same 10 validation examples (camera rotation
error next to the identity guess, axis error, type accuracy, depth AbsRel). The paper-scale
configs are untouched by all of this.
"""

from configs import tiny_stage1


def _points(c):
  c.model.overrides["use_point_head"] = True
  c.loss.weights.points = 3.0


def _pose_first(c):
  c.loss.weights.joint = c.loss.weights.consist = c.loss.weights.smooth = 0.0
  c.data.max_joints = 1


def _pose_only(c):
  _pose_first(c)
  c.loss.weights.depth = c.loss.weights.points = 0.0


def _curriculum(c):
  c.data.view_curriculum = (30.0, 1800)


def _batch2(c):
  c.data.batch_size = 2
  c.train.eval_batches = 5  # the same 10 validation examples as every other probe


def _lr1e3(c):
  c.optim.lr, c.optim.end_lr = 1e-3, 1e-4


def _ema(c):
  c.optim.ema_decay = 0.999


def _wide(c):
  c.model.overrides.update(embed_dim=192, num_heads=6, camera_num_heads=6, csa_num_heads=6)


def _deep(c):
  c.model.overrides.update(depth=8, intermediate_layer_idx=(1, 3, 5, 7))


def _dino(c):
  w = c.model.overrides.get("embed_dim", 128)
  c.model.overrides.update(
    patch_embed="dino", dino_depth=2, dino_num_heads=w // 32, dino_pos_grid=8
  )


def _objframe(c):
  c.model.overrides["camera_object_frame"] = True
  c.loss.weights.pose_object = 3.0


def _bins(c):
  c.model.overrides["camera_view_bins"] = (36, 9)
  c.loss.weights.pose_bins = 1.0


def _widestem(c):
  c.model.overrides["conv_stem_base"] = 32


def _tokbins(c):
  c.model.overrides["camera_view_bins_readout"] = "tokens"


def _viewjoints(c):
  c.model.overrides["joint_map_frame"] = "view"


def _camhead(c):
  c.model.overrides["trainable_groups"] = ("camera",)


def _jointhead(c):
  c.model.overrides["trainable_groups"] = ("joint", "csa")
  for k in ("pose", "pose_object", "pose_bins", "pose_bins_rel", "depth", "points"):
    c.loss.weights[k] = 0.0


def _relbins(c):
  c.model.overrides["camera_view_bins_relative"] = True
  c.loss.weights.pose_bins_rel = 1.0
  c.train.init_fresh = ("view_rel_head",)


def _relaux(c):
  if not c.model.overrides.get("camera_view_bins_relative"):
    raise ValueError("tiny_probe: relaux needs relbins")
  c.model.overrides["camera_view_bins_relative_read"] = False


def _heldout(c):
  c.data.num_target_views = 2
  c.loss.rgb.target_weight = 1.0


def _mixed4(c):
  c.data.mixed_type_repeat = 4


def _objpoints(c):
  c.loss.points.frame = "object"


def _l1values(c):
  c.loss.joint.theta_beta = 0.05
  c.loss.joint.d_beta = 0.01


def _half(c):
  c.data.downsample = 2
  c.data.height = c.data.width = 56
  c.model.overrides["img_size"] = 56


def _stem(c):
  c.model.overrides.update(patch_embed="conv_stem", patch_size=8)


def _patch7(c):
  c.model.overrides.update(patch_size=7)


def _patch8(c):
  c.model.overrides.update(patch_size=8)
  if c.model.overrides.get("patch_embed") == "dino":
    c.model.overrides["dino_pos_grid"] = 14


MODIFICATIONS = dict(
  points=_points,
  pose_first=_pose_first,
  pose_only=_pose_only,
  curriculum=_curriculum,
  batch2=_batch2,
  lr1e3=_lr1e3,
  ema=_ema,
  wide=_wide,
  deep=_deep,
  dino=_dino,
  patch8=_patch8,
  objframe=_objframe,
  objpoints=_objpoints,
  heldout=_heldout,
  mixed4=_mixed4,
  l1values=_l1values,
  half=_half,
  patch7=_patch7,
  stem=_stem,
  bins=_bins,
  tokbins=_tokbins,
  widestem=_widestem,
  viewjoints=_viewjoints,
  relbins=_relbins,
  relaux=_relaux,
  camhead=_camhead,
  jointhead=_jointhead,
)
# order of application: dims before the modules that read them
_ORDER = (
  "half",
  "wide",
  "deep",
  "dino",
  "patch8",
  "patch7",
  "stem",
  "widestem",
  "points",
  "objframe",
  "bins",
  "tokbins",
  "viewjoints",
  "relbins",
  "relaux",
  "camhead",
  "jointhead",
  "objpoints",
  "heldout",
  "mixed4",
  "l1values",
  "pose_first",
  "pose_only",
  "batch2",
  "lr1e3",
  "ema",
  "curriculum",
)


def get_config(arg=None):
  c = tiny_stage1.get_config()
  c.total_steps = 3000
  c.model.overrides = {}
  c.train.eval_every = 100
  c.train.eval_batches = 10
  c.train.save_every = 100
  c.train.keep = 2
  names = [] if arg in (None, "", "baseline") else arg.split("+")
  unknown = sorted(set(names) - set(MODIFICATIONS))
  if unknown:
    raise ValueError(f"tiny_probe: unknown modifications {unknown}; known {sorted(MODIFICATIONS)}")
  for n in _ORDER:
    if n in names:
      MODIFICATIONS[n](c)
  return c
