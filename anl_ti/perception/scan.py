"""`scan`: the paper's setting by geometry: a depth scan read from the frame, matched against the map design.

The depth-scan network (anl_ti/models/depth_scan.py) reads a horizontal scan of SCAN_RAYS
log depths, each with its standard deviation, from the frame alone. begin() ray-casts, on
each world's occupancy (the map design: nothing but walls and free cells), the scan every
state would see from a 3 x 3 grid of points in its cell (kernels/scan.py `cast_scans`); the
likelihood of a state is then the mean over its points of

    exp(-1/2 sum_k min(sharpness (mu_k - m_k)^2 / (sigma_k^2 + floor^2), cap))

(kernels/scan.py `scan_log_likelihood`): a Gaussian in log depth with the network's own
uncertainty plus a floor (the map scans are taken at points, the agent stands anywhere),
capped per ray so that one wrong ray (an occluder, a bad guess) cannot rule a state out, and
tempered by `sharpness` (neighbouring rays see the same wall, so their errors are not
independent). The result is scaled so that its peak is 1 in each environment.

Adaptation and calibration on the memory images. How far a near wall is shows mostly in the
scale of its texture, and textures differ: the network's log depths in a world are off in ways
that depend on the world's textures (unseen textures most). The memory images are frames at
known poses, and the map design gives the true scan at each pose, so they are labelled
examples of the world. begin() first fine-tunes a copy of the network's strip layers on each
world's memory images (anl_ti/perception/adaptation.py, whose docstring has the figures; the
standard deviation stays the network's own, which the adapted copy, fitted on these images, would
understate); then
it fits, per world, the least-squares line true = a + b predicted over up to CALIBRATION_IMAGES
memory images and applies it to every frame of the world (the standard deviation scaled by b;
without the adaptation, on six validation worlds of unseen textures, the mean absolute
log-depth error goes from 0.46 to 0.26). What is left of the scale is taken as unknown within
SCAN_OFFSET_STD (kernels/scan.py).

Landmarks: the scan sees geometry only, and a maze has many places of one shape. The memory
images see the landmarks' textures, so the likelihood is multiplied by that of `hog` (the
frame's histograms of oriented gradients against the memory images', interpolated to every
state: anl_ti/perception/hog.py), scaled to a peak of 1 and tempered by APPEARANCE_WEIGHT: on
100 validation episodes at K = 10 (explore) 0.44 -> 0.52, at K = 0 0.69 -> 0.70.

Planning (AML in the paper's setting): `state_features(known)` predicts each state's scan from
the map design alone (the scan from its cell's centre), and two states' scans are as likely to
be confused as the likelihood would make them (the same Gaussian in log depth and floor; no
per-ray cap, no offset), so that a planner on them knows no more than the paper's agent.

What it reads at test time: the frames, the occupancy, the memory images with their poses and
the camera: the paper's setting; no textures, no scenes, no true pose. It is a SupportLikelihood
(anl_ti/pipeline.py): after the first steps of an episode the kernel visits only the
predicted belief's support.
"""
import hashlib
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from anl_ti.conventions import NUM_ORIENTATIONS
from anl_ti.errors import AnlError
from anl_ti.world.views import render_poses
from anl_ti.models.depth_scan import DepthScanCNN, read_strips
from anl_ti.perception.adaptation import AdaptationConfig, adapt_strips
from anl_ti.perception.base import Perception, check_frames, env_occupancy, unique_worlds
from anl_ti.perception.hog import HogPerception
from anl_ti.perception.known_map import PaperMap, Setting
from anl_ti.perception.render import CELL_CENTRE, cell_grid
from anl_ti.perception.state_features import StateFeatures
from kernels.raycast import pose_views
from kernels.scan import cast_scans, scan_log_likelihood, scan_planes

# Where in its cell a state is seen from: a 3 x 3 grid of (row, col) offsets, each point the
# centre of a ninth of the cell (a planner predicts it from CELL_CENTRE).
CELL_POINTS = cell_grid(3)
# Defaults measured on validation episodes (docs/results.md): the tempering of the rays' product
# and the standard deviation of log depth added to the network's own.
SCAN_SHARPNESS = 0.5
SCAN_STD_FLOOR = 0.1
SCAN_OFFSET_STD = 0.3  # the prior on the scan's offset in log depth (kernels/scan.py)
APPEARANCE_WEIGHT = 0.3  # the power of the memory images' hog likelihood (module docstring)
# Where the appearance likelihood is 0 (no memory point reaches a state) it counts as this share of its peak.
APPEARANCE_FLOOR = 1e-12
# No free state is ruled out by one frame: its likelihood is at least this share of the peak.
LIKELIHOOD_FLOOR = 1e-30
FRAME_CHUNK = 1024  # frames per network pass
CALIBRATION_IMAGES = 128  # memory images per world that calibrate the network's depths
CALIBRATION_SLOPES = (0.5, 2.0)  # a fitted slope outside these is clamped: too few or too alike images
IDENTITY = (0.0, 1.0)  # the calibration of a world without memory images
ADAPTED_WORLDS_KEPT = 64  # adapted strip layers kept for worlds seen again


def map_log_scans(occupancy: np.ndarray, planes: np.ndarray, points=CELL_POINTS) -> np.ndarray:
    """(U, H, W) uint8 occupancy -> (U, 4 H W, P, K) float32 log depth of the scan of every state
    (flat index o H W + row W + col) from each of its P points."""
    worlds, rows, cols = occupancy.shape
    offsets = np.asarray(points, dtype=np.float64)  # (P, 2)
    orientation, row, col = np.meshgrid(np.arange(NUM_ORIENTATIONS), np.arange(rows), np.arange(cols), indexing="ij")
    cells = np.column_stack([row.ravel(), col.ravel()])  # (S, 2) in flat-state order
    positions = (cells[:, None, :] + offsets[None]).reshape(-1, 2)  # (S P, 2)
    views = pose_views(render_poses(positions, np.repeat(orientation.ravel(), len(offsets))))
    states = len(cells)
    out = np.empty((worlds, states, len(offsets), len(planes)), dtype=np.float32)
    occupancy = np.ascontiguousarray(occupancy, dtype=np.uint8)
    depth = np.empty((len(views), len(planes)), dtype=np.float32)
    for w in range(worlds):
        cast_scans(views, np.full(len(views), w, dtype=np.int32), occupancy, planes, depth)
        out[w] = np.log(depth).reshape(states, len(offsets), len(planes))
    return out


@dataclass(frozen=True)
class LabelledMemory:
    """Memory images with the scans the map design gives at their poses."""

    images: torch.Tensor  # (C, 60, 108, 3) uint8
    truth: torch.Tensor  # (C, K) float32 true log depths
    world: torch.Tensor  # (C,) int64 world of each image


def labelled_memory(memory, memory_world: torch.Tensor, occupancy: np.ndarray, planes: np.ndarray,
                    per_world: int) -> LabelledMemory:
    """Up to `per_world` memory images of each world (evenly spread over its own), labelled with the true
    scans ray-cast on its occupancy from their poses."""
    chosen = torch.cat([_spread((memory_world == w).nonzero().squeeze(1), per_world) for w in range(len(occupancy))]
                       + [torch.zeros(0, dtype=torch.int64)])
    world = memory_world[chosen]  # (C,)
    poses = memory.poses[chosen].numpy().astype(np.float64)
    views = pose_views(render_poses(poses[:, :2], poses[:, 2]))
    depth = np.empty((len(chosen), len(planes)), dtype=np.float32)
    if len(chosen):
        cast_scans(views, world.numpy().astype(np.int32), np.ascontiguousarray(occupancy), planes, depth)
    return LabelledMemory(memory.images[chosen], torch.from_numpy(np.log(depth)), world)


def _spread(index: torch.Tensor, count: int) -> torch.Tensor:
    """At most `count` entries of `index`, evenly spread over it (deterministic)."""
    if len(index) <= count:
        return index
    return index[torch.linspace(0, len(index) - 1, count).round().long()]


class ScanPerception(Perception):
    name = "scan"
    setting = Setting.PAPER

    def __init__(self, model: DepthScanCNN | None = None, sharpness: float = SCAN_SHARPNESS, std_floor: float = SCAN_STD_FLOOR,
                 offset_std: float = SCAN_OFFSET_STD, appearance_weight: float = APPEARANCE_WEIGHT,
                 adaptation: AdaptationConfig | None = AdaptationConfig()):
        self.model = model if model is not None else DepthScanCNN()
        self.appearance_weight = appearance_weight
        self.appearance = HogPerception() if appearance_weight > 0 else None
        self.sharpness = sharpness
        self.std_floor = std_floor
        self.offset_std = offset_std
        self.adaptation = adaptation  # None: the network as trained in every world
        self.map_scans: np.ndarray | None = None  # (U, S, P, K)
        self.free: torch.Tensor | None = None  # (U, S) bool
        self.world: torch.Tensor | None = None  # (B,) int64
        self.grid: tuple[int, int] = (0, 0)  # H, W
        self.strips: list[nn.Module] | None = None  # (U,) each world's strip layers (the network's own if not adapted)
        self.calibration: torch.Tensor | None = None  # (U, 2) a, b of each world: true = a + b predicted
        # Adapted strip layers by world content: a training world serves several draws, each with its begin().
        self._adapted: OrderedDict[bytes, nn.Module] = OrderedDict()

    def begin(self, known: PaperMap) -> None:
        representatives, self.world = unique_worlds(known)
        occupancy = env_occupancy(known)[representatives]  # (U, H, W)
        self.grid = tuple(occupancy.shape[1:])
        planes = scan_planes(self.model.rays, known.camera.tan_half_fov)
        self.map_scans = map_log_scans(occupancy, planes)
        free = torch.from_numpy(occupancy == 0)  # (U, H, W)
        self.free = free[:, None].expand(-1, NUM_ORIENTATIONS, -1, -1).reshape(len(occupancy), -1)
        memory = known.memory_images(envs=representatives)
        memory_world = self.world[memory.env]  # (M,) the world of each image
        if self.adaptation is None:
            self.strips = [self.model.strips] * len(representatives)
        else:
            self.strips = self.adapt(labelled_memory(memory, memory_world, occupancy, planes, self.adaptation.images),
                                     occupancy)
        self.calibration = self.calibrate(labelled_memory(memory, memory_world, occupancy, planes, CALIBRATION_IMAGES),
                                          len(representatives))
        if self.appearance is not None:
            self.appearance.begin(known)

    def adapt(self, labelled: LabelledMemory, occupancy: np.ndarray) -> list[nn.Module]:
        """(U,) the strip layers of each world, adapted on its labelled memory images
        (anl_ti/perception/adaptation.py); a world without memory images keeps the network's."""
        strips = []
        for w in range(len(occupancy)):
            rows = labelled.world == w
            if not rows.any():
                strips.append(self.model.strips)
                continue
            key = hashlib.sha1(occupancy[w].tobytes() + labelled.images[rows].numpy().tobytes()).digest()
            if key not in self._adapted:
                self._adapted[key] = adapt_strips(self.model, labelled.images[rows], labelled.truth[rows], self.adaptation)
                if len(self._adapted) > ADAPTED_WORLDS_KEPT:
                    self._adapted.popitem(last=False)
            strips.append(self._adapted[key])
        return strips

    def calibrate(self, labelled: LabelledMemory, worlds: int) -> torch.Tensor:
        """(U, 2) the line (a, b) of each world that maps the (adapted) network's log depths on its memory
        images to the true ones the map design gives at their poses (module docstring)."""
        calibration = torch.tensor([IDENTITY] * worlds, dtype=torch.float32)  # (U, 2)
        if not len(labelled.world):
            return calibration
        predicted, _ = self.predict(labelled.images, labelled.world)  # (C, K)
        for w in labelled.world.unique().tolist():
            rows = labelled.world == w
            x, y = predicted[rows].flatten().double(), labelled.truth[rows].flatten().double()
            slope = float(((x - x.mean()) * (y - y.mean())).sum() / ((x - x.mean()) ** 2).sum().clamp_min(1e-12))
            slope = min(max(slope, CALIBRATION_SLOPES[0]), CALIBRATION_SLOPES[1])
            calibration[w] = torch.tensor([float(y.mean()) - slope * float(x.mean()), slope])
        return calibration

    def state_features(self, known: PaperMap) -> StateFeatures:
        """The map design's scan of every state from its cell's centre, (U, S, K) log depths by flat state."""
        representatives, world = unique_worlds(known)
        occupancy = env_occupancy(known)[representatives]
        planes = scan_planes(self.model.rays, known.camera.tan_half_fov)
        scans = torch.from_numpy(map_log_scans(occupancy, planes, CELL_CENTRE)[:, :, 0])  # (U, S, K)
        states = scans.shape[1]
        rows = torch.arange(states).expand(len(representatives), states)
        precision = self.sharpness / self.std_floor**2

        def pair_log_likelihood(seen: torch.Tensor) -> torch.Tensor:
            # Squared distances without the per-ray cap: a (..., K, K, D) difference would not fit a plan's chunk.
            return -0.5 * precision * torch.cdist(seen, seen).square()

        return StateFeatures(scans, rows, world, self.log_likelihood, pair_log_likelihood)

    def predict(self, frames: torch.Tensor, world: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(N, 60, 108, 3) uint8 frames, (N,) int64 world of each -> log depth (N, K) and log std (N, K)
        through each world's strip layers, without autograd."""
        log_depth = torch.empty(len(frames), self.model.rays)
        log_std = torch.empty(len(frames), self.model.rays)
        with torch.no_grad():
            for start in range(0, len(frames), FRAME_CHUNK):
                chunk, chunk_world = frames[start:start + FRAME_CHUNK], world[start:start + FRAME_CHUNK]
                features = self.model.strip_features(chunk)  # (n, C h, K)
                log_depth[start:start + len(chunk)], log_std[start:start + len(chunk)] = read_strips(self.model.strips, features)
                for w in chunk_world.unique().tolist():
                    if self.strips[w] is not self.model.strips:
                        rows = (chunk_world == w).nonzero().squeeze(1)
                        log_depth[start + rows] = read_strips(self.strips[w], features[rows])[0]
        return log_depth, log_std

    def likelihood(self, frames, known: PaperMap) -> torch.Tensor:
        self._require_begun_on(known)
        return self._likelihood(check_frames(frames, known), self.free[self.world], known)

    def likelihood_on(self, frames, known: PaperMap, support: torch.Tensor) -> torch.Tensor:
        self._require_begun_on(known)
        return self._likelihood(check_frames(frames, known), self.free[self.world] & support.flatten(1), known)

    def _require_begun_on(self, known: PaperMap) -> None:
        """A one-line error unless begin() has seen a map of this one's size and batch."""
        self._require_begun(self.map_scans is not None)
        shape = tuple(known.maps.shape)
        if shape != (len(self.world), *self.grid):
            raise AnlError(f"the scan perception began on {len(self.world)} maps of {self.grid[0]} x {self.grid[1]}, "
                           f"asked about {shape[0]} of {shape[1]} x {shape[2]}: call begin() with this map first")

    def _likelihood(self, frames: torch.Tensor, asked: torch.Tensor, known: PaperMap) -> torch.Tensor:
        """frames (B, h, w, 3), asked (B, S) bool -> (B, 4, H, W), peak 1 per environment, 0 off `asked`.
        Everything past the network is computed at the asked states alone: a narrowed belief asks for
        a few hundredths of them."""
        log_depth, log_std = self.predict(frames, self.world)
        line = self.calibration[self.world]  # (B, 2)
        log_depth = line[:, :1] + line[:, 1:] * log_depth
        log_std = log_std + line[:, 1:].log()
        inv_var = self.sharpness / (torch.exp(2.0 * log_std) + self.std_floor**2)  # (B, K)
        env, state = asked.nonzero(as_tuple=True)  # (N,) each
        log_likelihood = torch.empty(len(env), dtype=torch.float32)
        offset_precision = self.sharpness / self.offset_std**2  # math.inf: any offset, the shape alone counts
        scan_log_likelihood(log_depth.contiguous(), inv_var.contiguous(), offset_precision, self.map_scans,
                            self.world.to(torch.int32), env.to(torch.int32), state.to(torch.int32), log_likelihood)
        batch = len(frames)
        peak = torch.full((batch,), -torch.inf).scatter_reduce(0, env, log_likelihood, "amax")  # (B,)
        likelihood = torch.exp(log_likelihood - peak[env])  # (N,)
        if self.appearance is not None:
            appearance, appearance_peak = self.appearance.likelihood_at(frames, known, env, state)  # (N,), (B,)
            appearance = appearance / appearance_peak.clamp_min(torch.finfo(torch.float32).tiny)[env]
            likelihood *= appearance.clamp_min(APPEARANCE_FLOOR) ** self.appearance_weight
        out = torch.zeros(asked.shape, dtype=torch.float32)  # nothing where nothing was asked
        out[env, state] = likelihood.clamp_min_(LIKELIHOOD_FLOOR)
        return out.view(batch, NUM_ORIENTATIONS, *self.grid)
