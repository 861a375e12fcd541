"""ArtSplat-JAX: feed-forward articulated 3D Gaussian splatting in JAX/Flax."""

__version__ = "0.1.0"
