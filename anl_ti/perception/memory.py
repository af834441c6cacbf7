"""The memory-image path shared by the feature-based models: features of the memory images on the
stride-s memory grid, cosine similarity with a frame's feature, interpolation to every state.

Memory image m (from `PaperMap.memory_images()`) of environment b at cell (i s, j s) and
orientation o sits in slot o * Hm * Wm + i * Wm + j of b's memory grid (B, 4, Hm * Wm);
missing points (walls) keep likelihood 0. Features are stored padded per environment,
(B, P, F) with P the largest count of memory images in one environment, so that one
batched matrix product gives every cosine; padding rows go to a spare slot that is dropped.
"""
from dataclasses import dataclass, replace

import torch

from anl_ti.conventions import NUM_ORIENTATIONS
from anl_ti.models.perception3d import similarity_likelihood
from anl_ti.perception.base import env_occupancy, unique_worlds
from anl_ti.perception.interpolation import (InterpolationWeights, build_interpolation, interpolate_memory,
                                            interpolate_memory_at)
from anl_ti.perception.known_map import PaperMap


@dataclass(frozen=True)
class MemoryLayout:
    """Where each environment's memory images go: padded rows and their memory-grid slots."""

    image_index: torch.Tensor  # (B, P) int64 row of memory_images() (0 on padding)
    slot: torch.Tensor  # (B, P) int64 slot in the (4 * Hm * Wm) grid; `slots` (the spare) on padding
    valid: torch.Tensor  # (B, P) bool
    slots: int  # 4 * Hm * Wm


def memory_layout(memory, batch_size: int, memory_shape: tuple[int, int]) -> MemoryLayout:
    rows, cols = memory_shape
    slots = NUM_ORIENTATIONS * rows * cols
    stride = memory.stride
    counts = torch.bincount(memory.env, minlength=batch_size)  # (B,)
    width = int(counts.max()) if len(memory.env) else 0
    order = torch.argsort(memory.env, stable=True)  # images grouped by environment
    starts = torch.cumsum(counts, 0) - counts  # (B,)
    position = torch.arange(len(order)) - starts[memory.env[order]]  # rank within its environment
    image_index = torch.zeros(batch_size, width, dtype=torch.int64)
    slot = torch.full((batch_size, width), slots, dtype=torch.int64)
    valid = torch.zeros(batch_size, width, dtype=torch.bool)
    env = memory.env[order]
    cells = memory.cells[order]  # (M, 3) row, col, orientation
    image_index[env, position] = order
    slot[env, position] = cells[:, 2] * rows * cols + (cells[:, 0] // stride) * cols + cells[:, 1] // stride
    valid[env, position] = True
    return MemoryLayout(image_index, slot, valid, slots)


def unit(features: torch.Tensor) -> torch.Tensor:
    """Rows scaled to unit length (a zero row stays zero), so that dot products are cosines."""
    return torch.nn.functional.normalize(features, dim=-1)


def padded(features: torch.Tensor, layout: MemoryLayout) -> torch.Tensor:
    """(M, F) features of the memory images -> (B, P, F), zeros on padding."""
    return features[layout.image_index] * layout.valid[..., None]


def memory_cosine_likelihood(
    frame_features: torch.Tensor, memory_features: torch.Tensor, layout: MemoryLayout, world: torch.Tensor, sharpness
) -> torch.Tensor:
    """frame (B, F) and padded memory (U, P, F) unit features, `world` (B,) the memory world of each
    frame -> (B, 4, Hm * Wm) likelihood, 0 at missing points."""
    batch = frame_features.shape[0]
    cosine = torch.empty(batch, memory_features.shape[1], dtype=frame_features.dtype)  # (B, P)
    for index in range(memory_features.shape[0]):  # one product per world, not a (B, P, F) copy
        rows = (world == index).nonzero().squeeze(1)
        cosine[rows] = frame_features[rows] @ memory_features[index].T
    values = similarity_likelihood(cosine, sharpness) * layout.valid[world]
    grid = torch.zeros(batch, layout.slots + 1, dtype=values.dtype).scatter_add(1, layout.slot[world], values)
    return grid[:, : layout.slots].view(batch, NUM_ORIENTATIONS, -1)


class MemoryGrid:
    """Per-world state of a feature-based model: layout, unit memory features, interpolation weights,
    computed once for each distinct world of the batch (`unique_worlds`)."""

    def __init__(self, known: PaperMap, memory_features_of):
        """`memory_features_of(images (M, H, W, 3) uint8) -> (M, F)`; called once on all memory images."""
        representatives, self.world = unique_worlds(known)  # U environments, (B,) world of each
        occupancy = env_occupancy(known)[representatives]  # (U, H, W)
        memory = known.memory_images(envs=representatives)
        memory = replace(memory, env=self.world[memory.env])  # rows by world, not by environment
        self.interpolation: InterpolationWeights = build_interpolation(occupancy, memory.stride)
        self.layout = memory_layout(memory, len(representatives), self.interpolation.memory_shape)
        self.features = padded(unit(memory_features_of(memory.images)), self.layout)  # (U, P, F)

    def likelihood(self, frame_features: torch.Tensor, sharpness) -> torch.Tensor:
        """(B, F) frame features -> (B, 4, H, W) likelihood at every state, each against its own world."""
        at_memory = memory_cosine_likelihood(unit(frame_features), self.features, self.layout, self.world, sharpness)
        return interpolate_memory(at_memory, self.interpolation.index, self.interpolation.weight, self.world)

    def likelihood_at(self, frame_features: torch.Tensor, sharpness, env: torch.Tensor,
                      state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, F) frame features, (env, flat state) pairs (N,) each -> the likelihood there (N,) and each
        environment's peak over every state (B,), without the rest of the grid. The interpolation's
        weights are convex and a memory point's own cell reads it alone, so the peak over the states is
        the peak over the memory points."""
        at_memory = memory_cosine_likelihood(unit(frame_features), self.features, self.layout, self.world, sharpness)
        values = interpolate_memory_at(at_memory, self.interpolation.index, self.interpolation.weight, self.world,
                                       env, state)
        return values, at_memory.flatten(1).amax(dim=1)
