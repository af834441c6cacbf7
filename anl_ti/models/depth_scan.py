"""The depth-scan network: a first-person frame -> a horizontal depth scan with its uncertainty.

In the ray-cast worlds a wall's extent on screen is a function of its depth alone (it spans
focal * height / depth rows about the horizon), so each frame column says how far the first
wall is, whatever the textures and the light. The network reads that column by column:
three strided convolutions shrink the frame (60 x 108 -> 4 x 31), the rows left are folded into
the channels (every column sees the whole height), a 1-D convolution along the columns mixes
neighbours, and the columns are pooled to `rays` strips, one per ray of the scan
(kernels/scan.py `scan_planes`: strip k's centre is ray k). Out come, per ray, the log of the
depth in cells and the log of its standard deviation (trained by the Gaussian negative log
likelihood, so the network says where it cannot tell: a dark frame, a far wall).

Input (N, 60, 108, 3) uint8 RGB, channels-last, normalised inside to [-1, 1].
"""
import math

import torch
from torch import nn

from anl_ti.models.perception3d import CHANNELS, FRAME_HEIGHT, FRAME_WIDTH, PIXEL_HALF_RANGE

SCAN_RAYS = 16
CONV_CHANNELS = (16, 32, 32)
CONV_KERNELS = ((6, 6), (3, 3), (3, 3))
CONV_STRIDES = ((3, 3), (2, 1), (2, 1))  # after the first, the columns are kept
COLUMN_CHANNELS = 64
COLUMN_KERNEL = 3
OUTPUTS_PER_RAY = 2  # log depth, log standard deviation
# The standard deviation of log depth is kept in [MIN_LOG_STD, MAX_LOG_STD]: never a zero
# variance (an infinitely sharp likelihood), never a ray that says nothing at all.
MIN_LOG_STD, MAX_LOG_STD = math.log(0.02), math.log(2.0)
# The output starts at the depth of a typical corridor wall, about 4 cells.
INITIAL_LOG_DEPTH = math.log(4.0)


def _conv_size(size: int, kernel: int, stride: int) -> int:
    return (size - kernel) // stride + 1


class DepthScanCNN(nn.Module):
    """frames (N, 60, 108, 3) uint8 -> (log depth (N, K), log std (N, K)), K = rays."""

    def __init__(self, rays: int = SCAN_RAYS):
        super().__init__()
        self.rays = rays
        layers, channels, rows, cols = [], CHANNELS, FRAME_HEIGHT, FRAME_WIDTH
        for out_channels, kernel, stride in zip(CONV_CHANNELS, CONV_KERNELS, CONV_STRIDES):
            layers += [nn.Conv2d(channels, out_channels, kernel, stride=stride), nn.ReLU()]
            channels = out_channels
            rows, cols = _conv_size(rows, kernel[0], stride[0]), _conv_size(cols, kernel[1], stride[1])
        self.convs = nn.Sequential(*layers)
        self.column = nn.Conv1d(channels * rows, COLUMN_CHANNELS, COLUMN_KERNEL, padding=COLUMN_KERNEL // 2)
        self.head = nn.Conv1d(COLUMN_CHANNELS, OUTPUTS_PER_RAY, 1)
        with torch.no_grad():
            self.head.bias.copy_(torch.tensor([INITIAL_LOG_DEPTH, 0.5 * (MIN_LOG_STD + MAX_LOG_STD)]))
        self.to(memory_format=torch.channels_last)

    def forward(self, frames: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = frames.permute(0, 3, 1, 2).float().mul_(1.0 / PIXEL_HALF_RANGE).sub_(1.0)  # (N, 3, H, W)
        x = self.convs(x).contiguous()  # (N, C, h, w)
        x = x.flatten(1, 2)  # (N, C * h, w): every column sees its whole height
        x = torch.relu(self.column(x))  # (N, COLUMN_CHANNELS, w)
        x = nn.functional.adaptive_avg_pool1d(x, self.rays)  # (N, COLUMN_CHANNELS, K)
        out = self.head(x)  # (N, 2, K)
        log_depth = out[:, 0]
        log_std = out[:, 1].clamp(MIN_LOG_STD, MAX_LOG_STD)
        return log_depth, log_std


def scan_nll(log_depth: torch.Tensor, log_std: torch.Tensor, target_log_depth: torch.Tensor) -> torch.Tensor:
    """Mean Gaussian negative log likelihood of the true log depths (N, K), constant dropped."""
    z = (target_log_depth - log_depth) * torch.exp(-log_std)
    return (0.5 * z * z + log_std).mean()
