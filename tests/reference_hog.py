"""A plain-torch HOG descriptor: the reference the Taichi cell histograms are tested against."""
import math

import torch

from anl_ti.perception.hog import BLOCK_CELLS, CELL_PIXELS, EPSILON, HYS_CLIP, ORIENTATION_BINS
from kernels.hog import GREY_WEIGHTS


def _l2(x: torch.Tensor) -> torch.Tensor:
    return x / (x.norm(dim=-1, keepdim=True) + EPSILON)


def reference_hog(frames: torch.Tensor) -> torch.Tensor:
    """(N, H, W, 3) uint8 -> (N, D) float32 HOG descriptors, in plain torch operations."""
    grey = frames.float() @ torch.tensor(GREY_WEIGHTS)  # (N, H, W)
    grad_row = torch.zeros_like(grey)
    grad_col = torch.zeros_like(grey)
    grad_row[:, 1:-1] = grey[:, 2:] - grey[:, :-2]
    grad_col[:, :, 1:-1] = grey[:, :, 2:] - grey[:, :, :-2]
    magnitude = torch.hypot(grad_row, grad_col)
    angle = torch.atan2(grad_row, grad_col) % math.pi  # unsigned, [0, pi)
    position = angle * (ORIENTATION_BINS / math.pi) - 0.5  # bin centres at (k + 0.5) pi / bins
    lower = torch.floor(position)
    upper_share = position - lower
    lower_bin = lower.long() % ORIENTATION_BINS
    upper_bin = (lower_bin + 1) % ORIENTATION_BINS
    count, height, width = grey.shape
    votes = torch.zeros(count, height, width, ORIENTATION_BINS)
    votes.scatter_add_(3, lower_bin[..., None], (magnitude * (1 - upper_share))[..., None])
    votes.scatter_add_(3, upper_bin[..., None], (magnitude * upper_share)[..., None])
    rows, cols = height // CELL_PIXELS, width // CELL_PIXELS
    cells = votes[:, : rows * CELL_PIXELS, : cols * CELL_PIXELS].reshape(
        count, rows, CELL_PIXELS, cols, CELL_PIXELS, ORIENTATION_BINS
    ).sum(dim=(2, 4))  # (N, rows, cols, bins)
    blocks = cells.unfold(1, BLOCK_CELLS, 1).unfold(2, BLOCK_CELLS, 1)  # (N, rows-1, cols-1, bins, 2, 2)
    blocks = blocks.reshape(count, rows - BLOCK_CELLS + 1, cols - BLOCK_CELLS + 1, -1)
    blocks = _l2(_l2(blocks).clamp(max=HYS_CLIP))
    return blocks.flatten(1)
