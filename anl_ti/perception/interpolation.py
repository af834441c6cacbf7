"""Likelihood on the memory grid -> likelihood at every state, by wall-aware bilinear weights.

`interpolation_weights` precomputes, per world, which memory points each cell reads
and with what weight (the rule is in kernels/interp3d.py: bilinear over the four
surrounding memory points, renormalised over those in sight, else the nearest
visible point, else the nearest in the cell's free region); `interpolate_memory`
applies them to (B, 4, Hm * Wm) memory values with a Taichi forward and adjoint
kernel inside a `torch.autograd.Function`, so gradients flow back to whatever
produced the memory likelihood (the perceptual model's weights).

The kernels are generic in the float type: gradcheck runs the same kernels in
float64 (tests/test_interp3d.py).
"""
from dataclasses import dataclass

import cv2
import numpy as np
import torch

from anl_ti.conventions import NUM_ORIENTATIONS, FREE
from anl_ti.errors import AnlError
from kernels import interp3d
from kernels.interp3d import CORNERS

FOUR_CONNECTED = 4


def memory_grid_shape(height: int, width: int, stride: int) -> tuple[int, int]:
    """(Hm, Wm): memory points at rows and columns 0, s, 2s, ... inside the grid."""
    return (height + stride - 1) // stride, (width + stride - 1) // stride


def free_regions(occupancy: np.ndarray) -> np.ndarray:
    """(B, H, W) int32 label of the 4-connected free region of every cell (walls get 0)."""
    labels = np.zeros(occupancy.shape, dtype=np.int32)
    for b, grid in enumerate(occupancy):
        _, labels[b] = cv2.connectedComponents((grid == FREE).astype(np.uint8), connectivity=FOUR_CONNECTED)
    return labels


@dataclass(frozen=True)
class InterpolationWeights:
    index: torch.Tensor  # (B, H, W, 4) int32 into the Hm * Wm grid
    weight: torch.Tensor  # (B, H, W, 4) float32
    memory_shape: tuple[int, int]  # (Hm, Wm)


def interpolation_weights(occupancy: np.ndarray, stride: int) -> tuple[torch.Tensor, torch.Tensor]:
    """index (B, H, W, 4) int32 into the Hm * Wm grid and weight (B, H, W, 4) float32, one launch for all B."""
    occupancy = np.ascontiguousarray(occupancy, dtype=np.uint8)
    if occupancy.ndim != 3:
        raise AnlError(f"occupancy must be (B, H, W), got shape {occupancy.shape}")
    if stride < 1:
        raise AnlError(f"memory stride must be positive, got {stride}")
    batch, height, width = occupancy.shape
    index = torch.empty(batch, height, width, CORNERS, dtype=torch.int32)
    weight = torch.empty(batch, height, width, CORNERS, dtype=torch.float32)
    interp3d.interpolation_weights(
        occupancy.reshape(-1), free_regions(occupancy).reshape(-1), index.view(-1), weight.view(-1),
        batch, height, width, stride,
    )
    return index, weight


def build_interpolation(occupancy: np.ndarray, stride: int) -> InterpolationWeights:
    """The weights together with the memory grid shape they index."""
    index, weight = interpolation_weights(occupancy, stride)
    return InterpolationWeights(index, weight, memory_grid_shape(*occupancy.shape[1:], stride))


class _InterpolateMemory(torch.autograd.Function):
    @staticmethod
    def forward(ctx, values: torch.Tensor, index: torch.Tensor, weight: torch.Tensor, world: torch.Tensor) -> torch.Tensor:
        batch = values.shape[0]
        _, height, width, _ = index.shape
        values = values.contiguous()
        weight = weight.to(values.dtype).contiguous()
        out = torch.empty(batch, NUM_ORIENTATIONS, height, width, dtype=values.dtype)
        interp3d.interpolate(
            values.view(-1), index.view(-1), weight.view(-1), world, out.view(-1), batch, height * width,
            values.shape[-1],
        )
        ctx.save_for_backward(index, weight, world)
        ctx.points = values.shape[-1]
        return out

    @staticmethod
    def backward(ctx, grad_out: torch.Tensor):
        index, weight, world = ctx.saved_tensors
        _, height, width, _ = index.shape
        batch = grad_out.shape[0]
        grad_out = grad_out.contiguous()
        grad_values = torch.zeros(batch, NUM_ORIENTATIONS, ctx.points, dtype=grad_out.dtype)
        interp3d.interpolate_adjoint(
            grad_out.view(-1), index.view(-1), weight.to(grad_out.dtype).contiguous().view(-1), world,
            grad_values.view(-1), batch, height * width, ctx.points,
        )
        return grad_values, None, None, None


def interpolate_memory(
    values: torch.Tensor, index: torch.Tensor, weight: torch.Tensor, world: torch.Tensor | None = None,
) -> torch.Tensor:
    """(B, 4, Hm * Wm) memory values -> (B, 4, H, W) at every cell (0 on walls); differentiable in values.

    index and weight are (W, H, W, 4) for W worlds; `world` (B,) says which world's weights environment
    b reads (default: world b, so W = B), so environments that share a world share its weights."""
    batch = values.shape[0]
    if world is None:
        world = torch.arange(batch, dtype=torch.int32)
    world = world.to(torch.int32).contiguous()
    if values.ndim != 3 or values.shape[1] != NUM_ORIENTATIONS or world.shape != (batch,):
        raise AnlError(f"memory values must be (B, {NUM_ORIENTATIONS}, points) with one world per row, "
                       f"got {tuple(values.shape)} and {tuple(world.shape)} worlds")
    if index.shape != weight.shape or index.ndim != 4 or index.shape[-1] != CORNERS:
        raise AnlError(f"index and weight must both be (W, H, W, {CORNERS})")
    if batch and (int(world.min()) < 0 or int(world.max()) >= index.shape[0]):
        raise AnlError(f"world indices must be in 0..{index.shape[0] - 1}")
    if index.numel() and int(index.max()) >= values.shape[-1]:
        raise AnlError(f"the weights index {int(index.max()) + 1} memory points, the values have {values.shape[-1]}")
    return _InterpolateMemory.apply(values, index.contiguous(), weight, world)


def interpolate_memory_at(
    values: torch.Tensor, index: torch.Tensor, weight: torch.Tensor, world: torch.Tensor, env: torch.Tensor,
    state: torch.Tensor,
) -> torch.Tensor:
    """(B, 4, Hm * Wm) memory values -> (N,) `interpolate_memory`'s values at the (env, flat state) pairs
    (N,) each, bit for bit, without the rest of the grid; no gradient."""
    _, height, width, _ = index.shape
    out = torch.empty(len(env), dtype=values.dtype)
    if len(env):
        interp3d.interpolate_at(
            values.detach().contiguous().view(-1), index.contiguous().view(-1), weight.to(values.dtype).contiguous().view(-1),
            world.to(torch.int32).contiguous(), env.to(torch.int32).contiguous(), state.to(torch.int32).contiguous(),
            out, len(env), height * width, values.shape[-1],
        )
    return out
