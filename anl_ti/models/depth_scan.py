"""The depth-scan network: a first-person frame -> a horizontal depth scan with its uncertainty.

In the ray-cast worlds a wall's extent on screen is a function of its depth alone (it spans
focal * height / depth rows about the horizon), and where a near wall fills the column, the
scale of its texture and its shade still tell the depth: each frame column says how far the
first wall is, whatever the textures and the light. The network reads the frame strip by
strip. The frame's 108 columns are cut into `rays` strips of equal width (18 of 6 columns:
strip k's centre is ray k of kernels/scan.py `scan_planes`); each strip becomes a profile
down its 60 rows of STRIP_FEATURES values (the mean R, G, B of its pixels and the mean
absolute grey differences across and down: edges and texture scale); a 1-D convolution
along the rows, shared by the strips, reads each profile, and a 1-D convolution across the
strips mixes neighbours. Out come, per ray, the log of the depth in cells and the log of its
standard deviation (trained by the Gaussian negative log likelihood, so that the network
says where it cannot tell: a dark frame, a far wall).

Input (N, 60, 108, 3) uint8 RGB.
"""
import math

import torch
from torch import nn

from anl_ti.models.perception3d import FRAME_HEIGHT, FRAME_WIDTH, PIXEL_HALF_RANGE
from anl_ti.runtime import init_taichi
from kernels.strips import PROFILE_FEATURES
from kernels.strips import strip_profiles as kernel_profiles

SCAN_RAYS = 18  # strips of 6 columns
STRIP_FEATURES = PROFILE_FEATURES  # mean R, G, B; mean |grey difference| across and down
GREY_WEIGHTS = (0.299, 0.587, 0.114)  # BT.601
ROW_CHANNELS = 16
ROW_KERNEL = 5
ROW_STRIDES = (2, 2, 1)  # 60 -> 30 -> 15 -> 15 rows
STRIP_CHANNELS = 48
STRIP_KERNEL = 3
OUTPUTS_PER_RAY = 2  # log depth, log standard deviation
# The standard deviation of log depth is kept in [MIN_LOG_STD, MAX_LOG_STD]: never a zero
# variance (an infinitely sharp likelihood), never a ray that says nothing at all.
MIN_LOG_STD, MAX_LOG_STD = math.log(0.02), math.log(2.0)
# The output starts at the depth of a typical wall, about 3.5 cells.
INITIAL_LOG_DEPTH = math.log(3.5)


def _rows_after(rows: int, strides) -> int:
    for stride in strides:
        rows = (rows - 1) // stride + 1  # 'same' padding
    return rows


def strip_profiles(frames: torch.Tensor, rays: int) -> torch.Tensor:
    """(N, H, W, 3) uint8 -> (N * rays, STRIP_FEATURES, H): each strip's mean colour and mean absolute
    grey differences (across the columns, down the rows) in every row, in one Taichi pass
    (kernels/strips.py; the frames carry no gradient)."""
    init_taichi()
    count, rows, cols, _ = frames.shape
    profiles = torch.empty(count * rays, STRIP_FEATURES, rows)
    if count:
        kernel_profiles(frames.contiguous().view(-1), profiles.view(-1), count, rows, cols, rays,
                        1.0 / PIXEL_HALF_RANGE, *GREY_WEIGHTS)
    return profiles


class DepthScanCNN(nn.Module):
    """frames (N, 60, 108, 3) uint8 -> (log depth (N, K), log std (N, K)), K = rays."""

    def __init__(self, rays: int = SCAN_RAYS):
        super().__init__()
        if FRAME_WIDTH % rays:
            raise ValueError(f"the frame's {FRAME_WIDTH} columns do not split into {rays} strips")
        self.rays = rays
        layers, channels = [], STRIP_FEATURES
        for stride in ROW_STRIDES:
            layers += [nn.Conv1d(channels, ROW_CHANNELS, ROW_KERNEL, stride=stride, padding=ROW_KERNEL // 2), nn.ReLU()]
            channels = ROW_CHANNELS
        self.rows = nn.Sequential(*layers)
        profile = ROW_CHANNELS * _rows_after(FRAME_HEIGHT, ROW_STRIDES)
        padding = STRIP_KERNEL // 2
        self.strips = nn.Sequential(
            nn.Conv1d(profile, STRIP_CHANNELS, STRIP_KERNEL, padding=padding), nn.ReLU(),
            nn.Conv1d(STRIP_CHANNELS, STRIP_CHANNELS, STRIP_KERNEL, padding=padding), nn.ReLU(),
            nn.Conv1d(STRIP_CHANNELS, OUTPUTS_PER_RAY, 1),
        )
        with torch.no_grad():
            self.strips[-1].bias.copy_(torch.tensor([INITIAL_LOG_DEPTH, 0.5 * (MIN_LOG_STD + MAX_LOG_STD)]))

    def forward(self, frames: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return read_strips(self.strips, self.strip_features(frames))

    def strip_features(self, frames: torch.Tensor) -> torch.Tensor:
        """(N, 60, 108, 3) uint8 -> (N, C h, K): each strip's profile as the row convolution reads it."""
        count = frames.shape[0]
        x = self.rows(strip_profiles(frames, self.rays))  # (N K, C, h)
        return x.view(count, self.rays, -1).transpose(1, 2)  # (N, C h, K): a strip's whole profile, strips along


def read_strips(strips: nn.Module, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(N, C h, K) strip features -> (log depth (N, K), log std (N, K)) through `strips` (a network's own,
    or a copy adapted to one world: anl_ti/perception/adaptation.py)."""
    out = strips(features)  # (N, 2, K)
    return out[:, 0], out[:, 1].clamp(MIN_LOG_STD, MAX_LOG_STD)


def scan_nll(log_depth: torch.Tensor, log_std: torch.Tensor, target_log_depth: torch.Tensor) -> torch.Tensor:
    """Mean Gaussian negative log likelihood of the true log depths (N, K), constant dropped."""
    z = (target_log_depth - log_depth) * torch.exp(-log_std)
    return (0.5 * z * z + log_std).mean()
