"""The 3D perceptual model (the paper's Appendix B): a frame -> a 512-dim feature, and the
cosine-similarity likelihood of a frame's feature against the memory images' features.

Architecture: conv 32 8x8 stride 4, ReLU, conv 64 4x4 stride 2, ReLU, fully connected 512
(no activation: the feature is compared by cosine, so its sign carries information), on
(N, 60, 108, 3) uint8 RGB frames, normalised inside to [-1, 1]. The frames arrive
channels-last, and the convolutions run channels-last (no layout copy).

Likelihood map: `similarity_likelihood` turns a cosine c in [-1, 1] into exp(k (c - 1)),
in (0, 1] with 1 for identical features; k > 0 is the sharpness (learned here as
log k, clamped to k <= 40, so it stays positive and the floor exp(-2k) never underflows:
a likelihood is never 0 at a free state that reads a memory point). A larger k trusts the best matches more.
"""
import math

import torch
from torch import nn

FRAME_HEIGHT, FRAME_WIDTH, CHANNELS = 60, 108, 3
FEATURE_SIZE = 512
CONV1_CHANNELS, CONV1_KERNEL, CONV1_STRIDE = 32, 8, 4
CONV2_CHANNELS, CONV2_KERNEL, CONV2_STRIDE = 64, 4, 2
PIXEL_HALF_RANGE = 127.5  # uint8 -> [-1, 1]
INITIAL_SHARPNESS = 10.0
# exp(-2k), the likelihood floor, stays a normal float32 (> 1.2e-38 = exp(-87.3)) up to k = 40.
MAX_LOG_SHARPNESS = math.log(40.0)


def conv_output_size(size: int, kernel: int, stride: int) -> int:
    return (size - kernel) // stride + 1


def similarity_likelihood(cosine: torch.Tensor, sharpness: torch.Tensor | float) -> torch.Tensor:
    """exp(k (cos - 1)): non-negative, 1 at a perfect match, monotone in the cosine."""
    return torch.exp(sharpness * (cosine - 1.0))


class PerceptionCNN(nn.Module):
    """frames (N, 60, 108, 3) uint8 -> features (N, 512) float32; `sharpness` is the learned k."""

    def __init__(self, bf16: bool = False):
        super().__init__()
        self.conv1 = nn.Conv2d(CHANNELS, CONV1_CHANNELS, CONV1_KERNEL, stride=CONV1_STRIDE)
        self.conv2 = nn.Conv2d(CONV1_CHANNELS, CONV2_CHANNELS, CONV2_KERNEL, stride=CONV2_STRIDE)
        rows = conv_output_size(conv_output_size(FRAME_HEIGHT, CONV1_KERNEL, CONV1_STRIDE), CONV2_KERNEL, CONV2_STRIDE)
        cols = conv_output_size(conv_output_size(FRAME_WIDTH, CONV1_KERNEL, CONV1_STRIDE), CONV2_KERNEL, CONV2_STRIDE)
        self.fc = nn.Linear(CONV2_CHANNELS * rows * cols, FEATURE_SIZE)
        self.log_sharpness = nn.Parameter(torch.tensor(math.log(INITIAL_SHARPNESS)))
        self.bf16 = bf16
        self.to(memory_format=torch.channels_last)

    @property
    def sharpness(self) -> torch.Tensor:
        return self.log_sharpness.clamp(max=MAX_LOG_SHARPNESS).exp()

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        # (N, H, W, 3) contiguous, permuted to (N, 3, H, W): already channels-last strides.
        x = frames.permute(0, 3, 1, 2).float().mul_(1.0 / PIXEL_HALF_RANGE).sub_(1.0)
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=self.bf16):
            x = torch.relu(self.conv1(x))
            x = torch.relu(self.conv2(x))
            # Flatten in (C, H, W) order whatever the memory layout, so weights load across layouts.
            features = self.fc(x.contiguous().flatten(1))
        return features.float()  # (N, 512)
