"""Supervised training of the depth-scan network (anl_ti/models/depth_scan.py) on the simulator's own depths.

Training may use what the simulator knows (the true pose, the exact geometry): it is
supervision, not test-time information. The frames come from the config's env kind
(anl_ti/envs/scan_worlds.py; Maze3D: training designs, textures and landmarks drawn from the
seen split; the office: its one plan, furniture and all), lit at random (the paper's own
suggestion for robustness to the light). Each chunk of data is `worlds` worlds,
`frames_per_world` frames each at uniformly random poses where the agent fits, and the true
scan of each frame, ray-cast on the world's occupancy from the same pose (kernels/scan.py: the
first occupied cell, a desk as a wall, as the map design has it). A world serves
`chunks_per_world` chunks before new ones are drawn; with `furnished`, that share of the Maze3D
training worlds have random furniture (anl_ti/world/furniture.py). With `augment`, each world is rendered
with one variant of its seen textures (anl_ti/train/texture_variants.py: half scale,
recoloured) and half of every chunk's frames are mirrored, their scans reversed (a mirrored
frame is a frame of the mirrored world). Validation is a fixed set of frames of the kind's
validation source, not augmented (Maze3D: the validation designs, seen textures; the office:
lights on), the figures that choose the best network; the log-depth error of its held-out
source (Maze3D: unseen textures; the office: lights off) is reported beside it, never used
to choose.

The loss is the Gaussian negative log likelihood of the true log depths (`scan_nll`);
reported beside it, the mean absolute error of log depth (0.1 is a 10 % depth error).
A run writes its state (model, optimizer, samples seen, the best validation) to `state_path`
after every validation, atomically, and resumes from it; the best model's weights go to
`output`.
"""
import io
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from anl_ti.envs.maze3d import Maze3D, random_start
from anl_ti.envs.registry import env_spec
from anl_ti import limits
from anl_ti.errors import AnlError
from anl_ti.fileio import atomic_write
from anl_ti.models.checkpoint import SCAN_ARCHITECTURE, load_perception_model, save_checkpoint
from anl_ti.models.depth_scan import DepthScanCNN, scan_nll
from anl_ti.runtime import init_taichi
from anl_ti.train.texture_variants import VARIANTS, texture_variants, with_variants
from anl_ti.world.views import render_poses
from kernels.raycast import RayCaster, pose_views
from kernels.scan import cast_scans, scan_planes

VALIDATION_SEED = 12345
TEXTURE_VARIANT_SEED = 0  # the recolouring of the texture variants, the same in every run
MIRRORED_SHARE = 0.5  # of an augmented chunk's frames
DEFAULT_MINUTES = 120.0  # anl train-perception's budget unless told


@dataclass(frozen=True)
class ScanTrainingConfig:
    env: str = "maze3d"  # the env kind whose frames train the network (its spec's scan_worlds)
    minutes: float | None = None
    steps: int | None = None  # gradient steps
    batch_size: int = 128
    worlds: int = 8  # worlds per chunk of data
    frames_per_world: int = 128
    chunks_per_world: int = 4
    learning_rate: float = 1e-3
    # The learning rate falls along a half cosine from `learning_rate` to this share of it over the
    # budget (steps or minutes, whichever ends it first): late steps refine instead of jumping about.
    final_lr_share: float = 0.05
    validation_frames: int = 1024
    validate_every: int = 500  # gradient steps
    augment: bool = True
    # The share of training worlds with random furniture (anl_ti/world/furniture.py; Maze3D only), so that
    # the network reads a block lower than the walls as occupied, as the map design has it.
    furnished: float = 0.0
    seed: int = 0

    def __post_init__(self):
        if self.minutes is None and self.steps is None:
            raise AnlError("give the scan training a budget: minutes or steps")
        for name in ("batch_size", "worlds", "frames_per_world", "chunks_per_world", "validation_frames",
                     "validate_every"):
            if getattr(self, name) < 1:
                raise AnlError(f"{name.replace('_', ' ')} must be positive, got {getattr(self, name)}")
        if self.worlds * self.frames_per_world > limits.SCAN_CHUNK_FRAMES_MAX:
            raise AnlError(f"a chunk of {self.worlds} worlds x {self.frames_per_world} frames is past "
                           f"{limits.SCAN_CHUNK_FRAMES_MAX} frames: give fewer worlds or frames per world")
        if not 0.0 <= self.furnished <= 1.0:
            raise AnlError(f"the furnished share must be in [0, 1], got {self.furnished}")
        if not 0.0 < self.final_lr_share <= 1.0:
            raise AnlError(f"the final learning-rate share must be in (0, 1], got {self.final_lr_share}")

    def learning_rate_at(self, progress: float) -> float:
        """The learning rate after `progress` (0 to 1) of the budget."""
        fall = 0.5 * (1.0 + math.cos(math.pi * min(max(progress, 0.0), 1.0)))
        return self.learning_rate * (self.final_lr_share + (1.0 - self.final_lr_share) * fall)


@dataclass(frozen=True)
class ScanBatch:
    frames: torch.Tensor  # (N, 60, 108, 3) uint8
    log_depth: torch.Tensor  # (N, K) float32 true log depth of each ray


def true_scans(env: Maze3D, positions: np.ndarray, orientations: np.ndarray, world_index: np.ndarray,
               rays: int) -> np.ndarray:
    """(N, K) float32 depths of the first occupied cell along each ray from each pose, in cells."""
    planes = scan_planes(rays, env.config.camera.tan_half_fov)
    out = np.empty((len(positions), rays), dtype=np.float32)
    views = pose_views(render_poses(positions, orientations))
    cast_scans(views, world_index.astype(np.int32), np.ascontiguousarray(env.scenes.occupancy), planes, out)
    return out


class ScanSampler:
    """Chunks of (frame, true scan) pairs from a source's worlds (anl_ti/envs/scan_worlds.py); with
    `augment`, in texture variants and half of them mirrored."""

    def __init__(self, source, config: ScanTrainingConfig, rays: int, seed: int, augment: bool = False):
        self.rng = np.random.default_rng(seed)
        self.source = source
        self.config = config
        self.rays = rays
        self.augment = augment
        self.texture_count = len(source.env.bank.images)
        self.renderer = (RayCaster(texture_variants(source.env.bank.images, TEXTURE_VARIANT_SEED), source.env.config.camera)
                         if augment else source.env.renderer)
        self.env = None
        self.scenes = None  # the worlds' scenes as rendered (their texture variants)
        self.chunks_left = 0

    def _new_worlds(self) -> None:
        self.env = self.source.draw(self.rng)
        self.scenes = self.env.observed_scenes
        if self.augment:
            variant = self.rng.integers(len(VARIANTS), size=self.env.batch_size)
            self.scenes = with_variants(self.scenes, variant, self.texture_count)
        self.chunks_left = self.config.chunks_per_world

    def chunk(self) -> ScanBatch:
        if self.chunks_left == 0:
            self._new_worlds()
        self.chunks_left -= 1
        env = self.env
        per_world = self.config.frames_per_world
        world_index = np.repeat(np.arange(env.batch_size), per_world)
        positions = np.empty((len(world_index), 2))
        orientations = np.empty(len(world_index), dtype=np.int64)
        for n, w in enumerate(world_index):
            positions[n], orientations[n] = random_start(env.worlds[w], env.config.agent_radius, self.rng)
        camera = env.config.camera
        frames = torch.empty(len(world_index), camera.height, camera.width, 3, dtype=torch.uint8)
        poses = render_poses(positions, orientations)
        self.renderer.render(poses, self.scenes, world_index=world_index.astype(np.int32), out=frames)
        log_depth = torch.from_numpy(np.log(true_scans(env, positions, orientations, world_index, self.rays)))
        if self.augment:
            mirrored = torch.from_numpy(self.rng.random(len(frames)) < MIRRORED_SHARE)
            frames[mirrored] = frames[mirrored].flip(2)
            log_depth[mirrored] = log_depth[mirrored].flip(1)
        return ScanBatch(frames, log_depth)


def scan_source(config: ScanTrainingConfig, split: str):
    """The frames of `split` (train, validation, held-out) of the config's env kind."""
    return env_spec(config.env).scan_worlds(split, config.worlds, config.furnished)


def validation_batch(config: ScanTrainingConfig, rays: int, split: str = "validation") -> ScanBatch:
    """A fixed set of frames of `split` (the same for every run of the config)."""
    sampler = ScanSampler(scan_source(config, split), config, rays, VALIDATION_SEED)
    parts, count = [], 0
    while count < config.validation_frames:
        parts.append(sampler.chunk())
        count += len(parts[-1].frames)
    frames = torch.cat([part.frames for part in parts])[: config.validation_frames]
    log_depth = torch.cat([part.log_depth for part in parts])[: config.validation_frames]
    return ScanBatch(frames, log_depth)


def scan_figures(model: DepthScanCNN, batch: ScanBatch, chunk: int = 512) -> dict[str, float]:
    """The NLL and the mean absolute log-depth error of `model` on `batch`."""
    nll, error = 0.0, 0.0
    with torch.no_grad():
        for start in range(0, len(batch.frames), chunk):
            frames, target = batch.frames[start:start + chunk], batch.log_depth[start:start + chunk]
            log_depth, log_std = model(frames)
            nll += float(scan_nll(log_depth, log_std, target)) * len(frames)
            error += float((log_depth - target).abs().mean()) * len(frames)
    return {"nll": nll / len(batch.frames), "log_depth_error": error / len(batch.frames)}


def save_scan_model(path: str | Path, model: DepthScanCNN, figures: dict, config: ScanTrainingConfig,
                    command: str) -> None:
    """The network alone, in the checkpoint format (architecture depth-scan), with how it was trained."""
    save_checkpoint(path, {"env": config.env, "architecture": SCAN_ARCHITECTURE, "rays": model.rays,
                           "model": model.state_dict(),
                           # The figures after the config: their `steps` (done) replaces its budget's.
                           "training": {**asdict(config), **figures, "command": command}})


LOG_COLUMNS = ("steps", "seconds", "train_nll", "nll", "log_depth_error", "held_out_log_depth_error")


def state_path_for(output: str | Path) -> Path:
    """Where a run that writes `output` keeps its training state (model, optimizer, steps), for --resume."""
    output = Path(output)
    return output.with_name(output.stem + ".state.pt")


def run_scan_training(config: ScanTrainingConfig, output: str | Path, resume: bool, command: str,
                      report: Callable[[dict], None] | None = None, init: str | Path | None = None) -> dict:
    """`anl train-perception`: train (or with `resume` continue) for the budget; the best network by
    validation NLL goes to `output` (checkpoint format), every validation to the CSV beside it. `init`:
    a depth-scan network (or a policy seeing through one) to start from instead of random weights."""
    output = Path(output)
    state = state_path_for(output)
    if not output.parent.is_dir():
        raise AnlError(f"-o {output}: directory {output.parent} does not exist")
    if resume and not state.is_file():
        raise AnlError(f"--resume: no training state {state} beside -o {output}")
    if resume and init is not None:
        raise AnlError("--init starts a new run; --resume continues one from its own state: give one of them")
    if not resume and (state.exists() or output.exists()):
        raise AnlError(f"-o {output}: a run's file exists; pass --resume to continue it or choose another -o")
    model = None
    if init is not None:
        model = load_perception_model(init, "scan").train()
    init_taichi()
    log = output.with_suffix(".csv")
    rows = log.read_text().splitlines()[1:] if resume and log.is_file() else []

    def on_validation(figures: dict) -> None:
        rows.append(",".join(f"{figures[column]:.6g}" for column in LOG_COLUMNS))
        atomic_write(log, lambda f: f.write(("\n".join([",".join(LOG_COLUMNS), *rows]) + "\n").encode()))
        if report is not None:
            report(figures)

    figures = train_depth_scan(config, state, lambda model, best: save_scan_model(output, model, best, config, command),
                               on_validation, model)
    return {**figures, "output": str(output)}


def _without_budget(config: dict) -> dict:
    """A run's settings less its budget, which a resumed run may extend."""
    return {key: value for key, value in config.items() if key not in ("minutes", "steps")}


def _save_state(path: Path, state: dict) -> None:
    buffer = io.BytesIO()
    torch.save(state, buffer)
    atomic_write(path, lambda f: f.write(buffer.getvalue()))


def train_depth_scan(
    config: ScanTrainingConfig, state_path: str | Path, save_best: Callable[[DepthScanCNN, dict], None],
    report: Callable[[dict], None] | None = None, model: DepthScanCNN | None = None,
) -> dict:
    """Train (or resume from `state_path`) for the budget; `save_best(model, figures)` on every new
    best validation NLL. Returns the last validation's figures."""
    torch.manual_seed(config.seed)
    model = model if model is not None else DepthScanCNN()
    optimizer = torch.optim.Adam(model.parameters(), lr=config.learning_rate)
    state_path = Path(state_path)
    steps, seconds_before, best = 0, 0.0, math.inf
    if state_path.exists():
        state = torch.load(state_path, weights_only=True)
        if _without_budget(state["config"]) != _without_budget(asdict(config)):
            raise AnlError(f"{state_path}: a run of another configuration; remove it or use its settings")
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        steps, seconds_before, best = state["steps"], state["seconds"], state["best_nll"]
    # A resumed run draws new data.
    sampler = ScanSampler(scan_source(config, "train"), config, model.rays, config.seed + steps, augment=config.augment)
    validation = validation_batch(config, model.rays)
    held_out = validation_batch(config, model.rays, "held-out")
    start = time.perf_counter()
    figures: dict = {}

    def elapsed() -> float:
        return seconds_before + time.perf_counter() - start

    def progress() -> float:
        """The share of the budget spent: of its steps or its minutes, whichever is further."""
        return max(steps / config.steps if config.steps is not None else 0.0,
                   elapsed() / (config.minutes * 60.0) if config.minutes is not None else 0.0)

    def budget_left() -> bool:
        return progress() < 1.0

    train_loss, since_validation = 0.0, 0  # the summed loss of the steps since the last validation
    while budget_left():
        chunk = sampler.chunk()
        order = torch.randperm(len(chunk.frames))
        for batch_start in range(0, len(order), config.batch_size):
            index = order[batch_start:batch_start + config.batch_size]
            for group in optimizer.param_groups:
                group["lr"] = config.learning_rate_at(progress())
            log_depth, log_std = model(chunk.frames[index])
            loss = scan_nll(log_depth, log_std, chunk.log_depth[index])
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            train_loss += float(loss.detach())
            since_validation += 1
            steps += 1
            if steps % config.validate_every == 0 or not budget_left():
                figures = {"steps": steps, "seconds": round(elapsed(), 1), "train_nll": train_loss / since_validation,
                           **scan_figures(model, validation),
                           "held_out_log_depth_error": scan_figures(model, held_out)["log_depth_error"]}
                train_loss, since_validation = 0.0, 0
                if figures["nll"] < best:
                    best = figures["nll"]
                    save_best(model, figures)
                _save_state(state_path, {"config": asdict(config), "model": model.state_dict(),
                                         "optimizer": optimizer.state_dict(), "steps": steps,
                                         "seconds": elapsed(), "best_nll": best})
                if report is not None:
                    report(figures)
            if not budget_left():
                break
    return figures
