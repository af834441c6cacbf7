"""Taichi kernels only: ray casting, belief transition, likelihoods, interpolation, planners."""
