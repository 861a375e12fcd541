"""Heads consuming the aggregator's frame‖global tokens: camera, DPT (depth/point), Gaussian,
joint."""
