"""Taichi kernels only: ray casting, belief transition, likelihoods, interpolation."""
import os

os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")
