"""`ModelConfig`: every dimension of the ArtSplat network (VGGT backbone + heads + ArtSplat parts).

One frozen dataclass builds both the paper-scale model (`ModelConfig.full()`, VGGT-1B / AnySplat
dimensions) and CPU-sized ones (`ModelConfig.tiny()`), from the same code. Any VGGT dimensions
can be expressed (width, depth, heads, patch embed, camera trunk depth, DPT features,
out_channels, layer indices), so a tiny VGGT checkpoint converts and runs.
"""

from __future__ import annotations

import dataclasses
from typing import Tuple

# Parameter groups, by path. Each rule is (group, regex matched with re.search against the
# '/'-joined parameter path). Rules must be mutually exclusive: `param_groups` raises if a
# parameter matches zero or several rules (coverage: test_every_param_in_exactly_one_group in
# tests/test_model_params.py).
# LoRA adapters live inside aggregator / DINO Linear layers, so the LoRA rule is the only one
# that matches a 'lora_' leaf and the others exclude it.
DEFAULT_GROUP_RULES: Tuple[Tuple[str, str], ...] = (
  ("lora", r"/lora_[ab]$"),
  ("dino", r"^aggregator/patch_embed/(?!.*/lora_[ab]$)"),
  ("state_tokens", r"^aggregator/state_token$"),
  ("aggregator", r"^aggregator/(?!patch_embed/)(?!state_token$)(?!.*/lora_[ab]$)"),
  ("camera", r"^(camera_head|view_bins_head|view_rel_head)/"),
  ("depth", r"^depth_head/"),
  ("point", r"^point_head/"),
  ("gaussian", r"^gaussian_param_head/"),
  ("csa", r"^csa/"),
  ("joint", r"^joint_head/"),
)

ALL_GROUPS = tuple(g for g, _ in DEFAULT_GROUP_RULES)


@dataclasses.dataclass(frozen=True)
class ModelConfig:
  """Dimensions and switches of the ArtSplat model. All fields hashable (usable as jit static).

  Backbone (VGGT aggregator, reference §2): `embed_dim` C, `depth` L alternating frame/global
  block pairs, `num_heads`, `mlp_ratio`, `num_register_tokens`, `patch_embed` in {"conv", "dino", "conv_stem"}
  (DINOv2 with registers; `dino_*` give its dims), `rope_freq` (0 disables RoPE), `qk_norm`.
  Heads consume 2C-wide frame‖global tokens of layers `intermediate_layer_idx`.
  """

  # --- images
  img_size: int = 518  # the resolution the DINO pos-embed table is stored for
  patch_size: int = 14
  # --- aggregator
  embed_dim: int = 1024
  depth: int = 24
  num_heads: int = 16
  mlp_ratio: float = 4.0
  num_register_tokens: int = 4
  qk_norm: bool = True
  rope_freq: float = 100.0
  init_values: float = 0.01
  # "dino" (DINOv2 ViT with registers), "conv" (one linear patch projection) or "conv_stem"
  # (3×3 stride-2 convs, patch a power of two: a from-scratch option of the tiny configs)
  patch_embed: str = "dino"
  # conv_stem's first-layer channels, doubling per layer (0: embed_dim / 2^k toward embed_dim/2)
  conv_stem_base: int = 0
  dino_depth: int = 24
  dino_num_heads: int = 16
  dino_mlp_ratio: float = 4.0
  dino_num_register_tokens: int = 4
  dino_pos_grid: int = 37  # pos_embed is stored for a dino_pos_grid² grid (518/14)
  # --- camera head
  camera_trunk_depth: int = 4
  camera_num_heads: int = 16
  camera_iterations: int = 4
  # False (VGGT, the paper): the head predicts each camera relative to frame 0 directly.
  # True (an option of the from-scratch tiny configs, issue 13): it predicts every frame's camera
  # in one shared object-centred frame and the relative cameras are composed from those
  # (`geometry.pose_encoding_relative_to_first`), so a frame's pose is a per-image recognition
  # task and frame 0 is exactly the identity. Same parameters either way.
  camera_object_frame: bool = False
  # () (VGGT, the paper) or (num_azimuth, num_elevation): with camera_object_frame, a linear
  # layer on the camera head's last trunk features classifies each frame's viewpoint (azimuth,
  # elevation of a no-roll camera looking at the object, geometry/view_bins.py) and the
  # object-frame rotation of the last iteration is the predicted bins' (a multimodal answer a
  # quaternion regression averages away). A from-scratch tiny-config option (issue 13).
  camera_view_bins: Tuple[int, ...] = ()
  # What the bins are read from: "camera" (a linear layer on the camera head's features) or
  # "tokens" (also a spatial read of the frame's last-layer patch tokens, heads/view_bins.py;
  # fixes the token grid to img_size / patch_size).
  camera_view_bins_readout: str = "camera"
  # With camera_view_bins: a second head (heads/view_bins.py `ViewPairBinsHead`) classifies each
  # frame's azimuth relative to frame 0's, and the frames' azimuths are read jointly with it
  # (geometry/view_bins.py `combine_relative_bins`): a frame whose own bins cannot tell the
  # front of a near-symmetric object from its back takes the mode its relation to frame 0
  # agrees with. Reads the token grid (img_size / patch_size). Tiny-config option (issue 13).
  camera_view_bins_relative: bool = False
  # With camera_view_bins_relative: read the cameras jointly with the relative head (True) or from
  # the absolute bins alone (False: the head still trains on its loss, and its reading is judged
  # offline, benchmarks/diagnostics/view_flips.py bins, before it is trusted with the cameras).
  camera_view_bins_relative_read: bool = True
  # --- DPT heads (depth, point, Gaussian, joint share the layout)
  dpt_features: int = 256
  dpt_out_channels: Tuple[int, int, int, int] = (256, 512, 1024, 1024)
  intermediate_layer_idx: Tuple[int, int, int, int] = (4, 11, 17, 23)
  depth_head_features_2: int = 32  # VGGT's head_features_2 for output_dim <= 50
  use_point_head: bool = False  # VGGT's point head (AnySplat drops it; needed for VGGT parity)
  # --- Gaussian head (AnySplat)
  use_gaussian_head: bool = True
  sh_degree: int = 4
  gs_head_features_2: int = 128
  # --- ArtSplat parts
  use_state_tokens: bool = True
  max_states: int = 8  # state-token table size: S must be <= max_states
  state_token_init_std: float = 0.02
  use_csa: bool = True
  csa_num_heads: int = 16
  csa_mlp_ratio: float = 4.0
  use_joint_head: bool = True
  joint_head_mode: str = "dual"  # "dual" (invariant 9 + variant 2, FiLM) or "single" (11)
  joint_head_features_2: int = 32
  joint_points_stop_grad: bool = True  # point map fed to the joint head carries no gradient
  # "first" (the paper): the joint head predicts axis and pivot in camera 0's frame (the
  # canonical frame) and is fed the point map in it. "view" (an option of the from-scratch tiny
  # configs, issue 13): each frame's head is fed its own camera-frame points and predicts in
  # its own camera frame, as the depth head does, and the map is composed to camera 0 with the
  # predicted camera (`geometry.joint_map_to_world`, no gradient into the camera): the axis
  # becomes per-image recognition and the camera head supplies the cross-view relation. Same
  # parameters either way; the output joint_map is in camera 0's frame in both.
  joint_map_frame: str = "first"
  # --- LoRA (on aggregator attention qkv/proj; DINO blocks behind a switch)
  lora_rank: int = 16
  lora_alpha: float = 16.0
  lora_dino: bool = False
  # --- numerics
  dtype: str = "float32"  # compute dtype of the backbone matmuls ("bfloat16" for mixed)
  head_dtype: str = "float32"  # compute dtype of the heads (VGGT runs heads in fp32)
  param_dtype: str = "float32"
  remat: bool = False  # jax.checkpoint each transformer block (and each head chunk)
  # Dense heads run over frames in chunks of this many (0 = all frames at once). With remat,
  # each chunk is checkpointed, so a training step holds one chunk's full-resolution head
  # activations instead of all N frames' (VGGT's frames_chunk_size, 8).
  head_frames_chunk: int = 0
  # Cap on the query rows per block of the CPU blockwise attention (model/attention.py); 0 =
  # blocks chosen from its logits memory budget alone (never padded either way).
  attn_q_chunk: int = 0
  # --- parameter groups
  group_rules: Tuple[Tuple[str, str], ...] = DEFAULT_GROUP_RULES
  trainable_groups: Tuple[str, ...] = ("lora", "state_tokens", "csa", "joint", "gaussian")

  def __post_init__(self):
    # ModelConfig(**dict) from a config file may carry lists; the dataclass must stay hashable.
    for f in dataclasses.fields(self):
      v = getattr(self, f.name)
      if isinstance(v, list):
        v = tuple(tuple(x) if isinstance(x, list) else x for x in v)
        object.__setattr__(self, f.name, v)

    def bad(msg):
      raise ValueError(f"ModelConfig: {msg}")

    if self.embed_dim % self.num_heads:
      bad(f"embed_dim {self.embed_dim} not divisible by num_heads {self.num_heads}")
    hd = self.embed_dim // self.num_heads
    if self.rope_freq > 0 and hd % 4:
      bad(f"head_dim {hd} must be divisible by 4 for 2D RoPE")
    if (2 * self.embed_dim) % self.camera_num_heads:
      bad(f"camera_num_heads {self.camera_num_heads} must divide 2*embed_dim")
    if (2 * self.embed_dim) % self.csa_num_heads:
      bad(f"csa_num_heads {self.csa_num_heads} must divide 2*embed_dim")
    if len(self.dpt_out_channels) != 4 or len(self.intermediate_layer_idx) != 4:
      bad("dpt_out_channels and intermediate_layer_idx need exactly 4 entries")
    if any(not 0 <= i < self.depth for i in self.intermediate_layer_idx):
      bad(f"intermediate_layer_idx {self.intermediate_layer_idx} outside [0, {self.depth})")
    if self.camera_view_bins and (
      len(self.camera_view_bins) != 2
      or min(self.camera_view_bins) < 2
      or not self.camera_object_frame
    ):
      bad(
        "camera_view_bins needs (num_azimuth >= 2, num_elevation >= 2) and camera_object_frame,"
        f" got {self.camera_view_bins!r}"
      )
    if self.camera_view_bins_readout not in ("camera", "tokens"):
      bad(
        "camera_view_bins_readout must be 'camera' or 'tokens', got "
        f"{self.camera_view_bins_readout!r}"
      )
    # the heads that read the frame's token grid
    for option, on in (
      ("camera_view_bins_readout 'tokens'", self.camera_view_bins_readout == "tokens"),
      ("camera_view_bins_relative", self.camera_view_bins_relative),
    ):
      if on and (not self.camera_view_bins or self.img_size % self.patch_size):
        bad(
          f"{option} needs camera_view_bins and img_size divisible by patch_size, got bins "
          f"{self.camera_view_bins!r}, {self.img_size} / {self.patch_size}"
        )
    if self.patch_embed not in ("conv", "dino", "conv_stem"):
      bad(f"patch_embed must be 'conv', 'dino' or 'conv_stem', got {self.patch_embed!r}")
    if self.patch_embed == "conv_stem" and (
      self.patch_size < 2 or self.patch_size & (self.patch_size - 1)
    ):
      bad(f"patch_embed 'conv_stem' needs a power-of-two patch_size, got {self.patch_size}")
    if self.joint_head_mode not in ("dual", "single"):
      bad(f"joint_head_mode must be 'dual' or 'single', got {self.joint_head_mode!r}")
    if self.joint_map_frame not in ("first", "view"):
      bad(f"joint_map_frame must be 'first' or 'view', got {self.joint_map_frame!r}")
    if self.use_csa and not self.use_state_tokens:
      bad("use_csa needs use_state_tokens (CSA queries are the state tokens)")
    if self.dpt_features % 2:
      bad("dpt_features must be even")
    if self.use_state_tokens and self.max_states < 2:
      bad("max_states must be >= 2")
    known = {g for g, _ in self.group_rules}
    if not set(self.trainable_groups) <= known:
      bad(f"trainable_groups {self.trainable_groups} not all in group_rules {sorted(known)}")

  # ------------------------------------------------------------------ derived
  @property
  def head_dim(self) -> int:
    return self.embed_dim // self.num_heads

  @property
  def token_dim(self) -> int:
    """Width of the tokens the heads consume: frame ‖ global = 2C."""
    return 2 * self.embed_dim

  @property
  def num_special_tokens(self) -> int:
    """camera (+ state) + registers: index of the first patch token in each frame."""
    return 1 + int(self.use_state_tokens) + self.num_register_tokens

  @property
  def raw_gs_dim(self) -> int:
    """AnySplat raw Gaussian channels: opacity 1 + scale 3 + rot 4 + 3·(deg+1)² SH."""
    return 1 + 3 + 4 + 3 * (self.sh_degree + 1) ** 2

  # ------------------------------------------------------------------ presets
  @classmethod
  def full(cls, **overrides) -> "ModelConfig":
    """Paper scale: VGGT-1B / AnySplat dims, DINOv2 ViT-L/14 reg4, LoRA r16 α16, 448² inputs."""
    base = dict(head_frames_chunk=1)
    base.update(overrides)
    return cls(**base)

  @classmethod
  def tiny(cls, **overrides) -> "ModelConfig":
    """CPU-trainable: width 128, 4 AA layers, 4 heads, conv patch embed, DPT 32 features.

    Trained from scratch (no pretrained weights at this size), so every group is trainable and
    LoRA is off by default.
    """
    base = dict(
      img_size=112,
      embed_dim=128,
      depth=4,
      num_heads=4,
      patch_embed="conv",
      camera_trunk_depth=1,
      camera_num_heads=4,
      dpt_features=32,
      dpt_out_channels=(16, 32, 64, 64),
      intermediate_layer_idx=(0, 1, 2, 3),
      gs_head_features_2=32,
      csa_num_heads=4,
      lora_rank=0,
      max_states=4,
      head_frames_chunk=0,
      trainable_groups=ALL_GROUPS,
    )
    base.update(overrides)
    return cls(**base)

  @classmethod
  def vggt_tiny_fixture(cls, patch_embed: str = "conv", **overrides) -> "ModelConfig":
    """The exact dims of the golden VGGT fixtures (tests/fixtures/vggt_tiny), state tokens off.

    Aggregator 64 wide, 4 layers, 4 heads; camera trunk 1; DPT 32 features, out (16,32,64,64);
    point head on. With patch_embed="dino": a DINOv2 of width 64, depth 2, 4 heads, pos-embed
    for a 4×4 grid (img_size 56).
    """
    base = dict(
      img_size=56,
      embed_dim=64,
      depth=4,
      num_heads=4,
      patch_embed=patch_embed,
      dino_depth=2,
      dino_num_heads=4,
      dino_pos_grid=4,
      camera_trunk_depth=1,
      camera_num_heads=4,
      dpt_features=32,
      dpt_out_channels=(16, 32, 64, 64),
      intermediate_layer_idx=(0, 1, 2, 3),
      use_point_head=True,
      use_state_tokens=False,
      use_gaussian_head=False,
      use_csa=False,
      gs_head_features_2=32,
      csa_num_heads=4,
      lora_rank=0,
      trainable_groups=ALL_GROUPS,
    )
    base.update(overrides)
    return cls(**base)

  @classmethod
  def anysplat_tiny_fixture(cls, **overrides) -> "ModelConfig":
    """The dims of the golden AnySplat Gaussian-head fixture (tests/fixtures/anysplat_tiny):
    tokens 128 wide (aggregator width 64, 4 layers, all read), DPT 32 features, out
    (16, 32, 64, 64), Gaussian-head hidden width 16 (= features // 2, see its SOURCE.md), SH
    degree 4, state tokens off (patch tokens start at 5). Only the Gaussian head is pinned."""
    base = dict(
      img_size=56,
      embed_dim=64,
      depth=4,
      num_heads=4,
      patch_embed="conv",
      camera_trunk_depth=1,
      camera_num_heads=4,
      dpt_features=32,
      dpt_out_channels=(16, 32, 64, 64),
      intermediate_layer_idx=(0, 1, 2, 3),
      gs_head_features_2=16,
      sh_degree=4,
      use_state_tokens=False,
      use_csa=False,
      use_joint_head=False,
      csa_num_heads=4,
      lora_rank=0,
      trainable_groups=ALL_GROUPS,
    )
    base.update(overrides)
    return cls(**base)
