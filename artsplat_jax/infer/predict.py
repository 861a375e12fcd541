"""The model path: load a checkpoint, run the jitted forward, post-process into a Reconstruction.

Checkpoint formats read by `load_model`, a folder with either
  * model_config.json + params/  the orbax checkpoint of `model.weights.save_params` (what
    `artsplat convert-weights` writes), or
  * config.json + params.npz     the ModelConfig fields (JSON) and one array per parameter keyed
    by its '/'-joined path (`model.flat_params`), written by `save_model` (no orbax needed).
The bundled tiny checkpoint lives in `artsplat_jax/assets/tiny/` (`DEFAULT_CHECKPOINT`).
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import jax
import numpy as np

from artsplat_jax.infer.reconstruction import PostConfig, Reconstruction, postprocess

__all__ = ["DEFAULT_CHECKPOINT", "LoadedModel", "MissingCheckpointError", "load_model",
           "save_model", "predict", "reconstruct", "reconstruct_images"]

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent.parent / "assets" / "tiny"


class MissingCheckpointError(FileNotFoundError):
    """The checkpoint folder (or one of its files) does not exist."""


@dataclasses.dataclass
class LoadedModel:
    """cfg: model.ModelConfig; graphdef/params: nnx.split of the model; path: where from."""

    cfg: object
    graphdef: object
    params: object
    path: Path

    def __call__(self, images):
        return _jitted_apply()(self.graphdef, self.params, images)


_APPLY = None


def _jitted_apply():
    """One jitted `model.apply` for the process (graphdef static), so models loaded again with
    the same architecture reuse the compiled forward."""
    global _APPLY
    if _APPLY is None:
        from artsplat_jax import model as model_lib

        _APPLY = jax.jit(model_lib.apply, static_argnums=0)
    return _APPLY


def _tuplify(x):
    if isinstance(x, list):
        return tuple(_tuplify(v) for v in x)
    return x


def save_model(path, cfg, params) -> Path:
    """Write a checkpoint folder readable by `load_model` (config.json + params.npz)."""
    from artsplat_jax import model as model_lib

    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    fields = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)}
    (path / "config.json").write_text(json.dumps(fields, indent=1, default=list))
    flat = {k: np.asarray(v) for k, v in model_lib.flat_params(params).items()}
    np.savez(path / "params.npz", **flat)
    return path


def load_model(path=None) -> LoadedModel:
    """Load a checkpoint folder (default: the bundled tiny checkpoint).

    Raises MissingCheckpointError (with what to do) if it does not exist, ValueError if its
    parameters do not match its config.
    """
    from artsplat_jax import model as model_lib

    path = DEFAULT_CHECKPOINT if path is None else Path(path)
    if (path / "model_config.json").is_file() and (path / "params").is_dir():
        from artsplat_jax.model import weights

        cfg = weights.load_config(path)
        graphdef, params = weights.load_params(path, cfg)
        return LoadedModel(cfg=cfg, graphdef=graphdef, params=params, path=path)
    missing = [n for n in ("config.json", "params.npz") if not (path / n).is_file()]
    if missing:
        hint = (" The bundled tiny checkpoint has not been trained and shipped yet; pass a "
                "checkpoint with --checkpoint, or run with --oracle."
                if path == DEFAULT_CHECKPOINT else "")
        raise MissingCheckpointError(f"checkpoint {path}: missing {', '.join(missing)} (a "
                                     "checkpoint is a folder with config.json + params.npz, or "
                                     "model_config.json + params/ from convert-weights)."
                                     f"{hint}")
    fields = {k: _tuplify(v) for k, v in json.loads((path / "config.json").read_text()).items()}
    known = {f.name for f in dataclasses.fields(model_lib.ModelConfig)}
    cfg = model_lib.ModelConfig(**{k: v for k, v in fields.items() if k in known})
    graphdef, params = model_lib.init(cfg, 0)
    stored = np.load(path / "params.npz")
    flat = model_lib.flat_params(params)
    absent = sorted(set(flat) - set(stored.files))
    extra = sorted(set(stored.files) - set(flat))
    if absent or extra:
        raise ValueError(f"checkpoint {path}: parameters do not match the config (missing "
                         f"{absent[:5]}{'...' if len(absent) > 5 else ''}, unexpected "
                         f"{extra[:5]}{'...' if len(extra) > 5 else ''})")

    def take(p, leaf):
        arr = stored[model_lib.param_path(p)]
        if arr.shape != leaf.shape:
            raise ValueError(f"checkpoint {path}: {model_lib.param_path(p)} has shape "
                             f"{arr.shape}, the config needs {leaf.shape}")
        return jax.numpy.asarray(arr, leaf.dtype)

    params = jax.tree_util.tree_map_with_path(take, params)
    return LoadedModel(cfg=cfg, graphdef=graphdef, params=params, path=path)


def predict(model: LoadedModel, images) -> object:
    """Jitted forward on images [S, V, H, W, 3] in [0, 1] -> model.Predictions (device arrays).

    Checks the images first (model.validate_images: S >= 2, H, W multiples of 14, finite)."""
    from artsplat_jax import model as model_lib

    images = model_lib.validate_images(np.asarray(images, np.float32), model.cfg)
    return model(images)


_ACTIVATE = None


def raw_activation(sh_degree: int):
    """merged raw [M, 83] -> dict of numpy activated parameters, with AnySplat's activation
    (`model.heads.gaussian.activate_gaussians`) jitted once per process: M is padded to a power
    of two so successive reconstructions reuse the compile."""
    global _ACTIVATE
    if _ACTIVATE is None:
        from artsplat_jax.model.heads.gaussian import activate_gaussians

        _ACTIVATE = jax.jit(activate_gaussians, static_argnums=1)

    def act(raw):
        raw = np.asarray(raw, np.float32)
        m = raw.shape[0]
        padded = np.zeros((max(1024, 1 << max(m - 1, 0).bit_length()), raw.shape[1]), np.float32)
        padded[:m] = raw
        out = _ACTIVATE(padded, sh_degree)
        return {k: np.asarray(v)[:m] for k, v in out.items()}

    return act


def reconstruct(preds, sh_degree: int, config: PostConfig = PostConfig(),
                valid=None) -> Reconstruction:
    """Post-process model Predictions (AnySplat raw-channel voxel merge, then activation).

    valid: optional [S, V, H, W] bool, the pixels that may make Gaussians (the object's; see
    `infer.background`); None keeps every pixel.

    The predicted intrinsics follow VGGT's integer-pixel convention (`unproject_depth`); the
    Reconstruction stores them in the rasterizer's pixel-centre convention
    (`geometry.vggt_to_pixel_center_K`), so renders at the input cameras line up with the inputs.
    """
    from artsplat_jax import geometry

    act = raw_activation(sh_degree)
    g = preds.gaussians
    fields = dict(
        gaussians=dict(means=np.asarray(g.means), quats=np.asarray(g.quats),
                       scales=np.asarray(g.scales), opacities=np.asarray(g.opacities),
                       sh=np.asarray(g.sh)),
        gaussians_raw=np.asarray(preds.gaussians_raw), merge_conf=np.asarray(preds.merge_conf),
        joint_map=np.asarray(preds.joint_map), depth_conf=np.asarray(preds.depth_conf),
        extrinsics=np.asarray(preds.extrinsics),
        intrinsics=np.asarray(geometry.vggt_to_pixel_center_K(preds.intrinsics)))
    if valid is not None:
        fields["valid"] = np.asarray(valid, bool)
    return postprocess(fields, config, raw_to_gaussians=act)


def reconstruct_images(model: LoadedModel, images, config: PostConfig = PostConfig(),
                       masks=None, remove_background: bool = True):
    """images [S, V, H, W, 3] -> (Reconstruction, Predictions); timings in recon.timings
    (forward includes compilation on the first call).

    Only object pixels make Gaussians: `masks` [S, V, H, W] bool if given, else (with
    remove_background) `background.foreground_masks(images)` (the plain backdrop connected to
    the image border is dropped); remove_background=False keeps every pixel.
    """
    from artsplat_jax.infer.background import foreground_masks

    t0 = time.perf_counter()
    preds = predict(model, images)
    jax.block_until_ready(preds.joint_map)
    t1 = time.perf_counter()
    imgs = np.asarray(images, np.float32)
    if masks is not None:
        masks = np.asarray(masks, bool)
        if masks.shape != imgs.shape[:-1]:
            raise ValueError(f"reconstruct_images: masks must be {imgs.shape[:-1]} (one per "
                             f"image pixel), got {masks.shape}")
    elif remove_background:
        masks = foreground_masks(imgs)
    recon = reconstruct(preds, model.cfg.sh_degree, config, valid=masks)
    recon.timings["forward"] = t1 - t0
    return recon, preds
