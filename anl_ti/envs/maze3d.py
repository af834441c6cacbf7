"""Maze3D: B textured mazes seen in first person, continuous poses, one render launch per step.

Poses are continuous: (row, col) in grid cells (a cell is about 40 cm; cell
(r, c) covers [r, r+1) x [c, c+1)) and an orientation index (0 east, 1 north,
2 west, 3 south); turns are exact 90 degree turns. FORWARD moves one cell
along the orientation plus Gaussian noise of `step_noise` of the step in each
of the two directions (along and across), and stops where the agent, a disc of
`agent_radius`, first touches a wall. The belief cell of a pose is its grid
cell and orientation.

Training mode (`reset()` without worlds): every episode takes a design from the
design pool (the 40 shipped training designs, or a fresh random design) and
draws its wall, floor, ceiling and landmark textures and its landmark placement
again from the configured split (domain randomisation). Evaluation passes fixed
worlds (`anl_ti/world/test_worlds.py`) and, optionally, start poses. Each
environment slot has its own generator, the child `episode_id` of the seed's
SeedSequence, so an episode's draws (design, textures, start, motion noise)
depend only on (seed, episode id), never on the batch it runs in.

Memory images are first-person frames at the centre of every free cell whose
row and column are multiples of `memory_stride`, in all 4 orientations, all
environments in one render launch (about 1/16 of the states for a stride of 4).

Lights: `scenes` are the worlds as their maps are known, lights on; memory images and
every view a perceptual model renders of the map come from them. Observations are
rendered from `observed_scenes`: the same geometry and textures lit as the config's
`lights` says ("off": each world's `lights_off`, the paper's office test without lights;
"random": a lighting drawn per episode, `random_lighting`, for training with dynamic
lighting), so switching the lights off changes the test frames only.
"""
from dataclasses import dataclass, field

import numpy as np
import torch

from anl_ti.conventions import LIGHTS, NUM_ORIENTATIONS, ORIENTATION_STEP, Action
from anl_ti.datasets import MAZE3D_DESIGN_SIZE, load_maze3d_designs
from anl_ti.errors import AnlError
from anl_ti.maze import POSE_COLUMNS, random_design
from anl_ti.perception.known_map import KnownWorld, MemoryImages, PaperMap, Setting, world_keys
from anl_ti.world.episodes import AGENT_RADIUS, EpisodeSet, disc_hits_wall, random_start
from anl_ti.world.maze_world import (
    LANDMARK_COUNTS, World, WorldConfig, build_world, random_lighting, relit, stack_lighting, stack_worlds,
    world_lighting,
)
from anl_ti.world.textures import SPLITS, TEXTURE_SEED, TextureBank, make_texture_bank
from anl_ti.world.views import render_poses, shared_ray_caster
from kernels.raycast import CameraConfig

# Sweeping a move in sub-steps this small (in cells) cannot skip a wall cell or
# a corner; bisection then finds the contact point to CONTACT_TOLERANCE.
SUB_STEP = 0.05
CONTACT_TOLERANCE = 1e-4
DESIGN_POOLS = ("train", "random")  # the shipped training designs, or a fresh design every episode
RANDOM_LIGHTS = "random"  # observations lit by a lighting drawn per episode (lighting augmentation)
OBSERVATION_LIGHTS = (*LIGHTS, RANDOM_LIGHTS)


@dataclass(frozen=True)
class Maze3DConfig:
    world: WorldConfig = field(default_factory=WorldConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    landmarks: int = 10  # K landmark faces per maze
    textures: str = "seen"  # the split every texture of a training world is drawn from
    design_pool: str = "train"  # where training-mode episodes take their designs (DESIGN_POOLS)
    texture_seed: int = TEXTURE_SEED  # the texture bank
    episode_length: int = 30
    step_length: float = 1.0  # cells per FORWARD
    step_noise: float = 0.05  # standard deviation of each displacement component, as a share of the step
    agent_radius: float = AGENT_RADIUS  # cells (10 cm)
    memory_stride: int = 4  # memory images at every 4th cell in row and column
    lights: str = "on"  # observations lit with the worlds' lights on, off, or at random (OBSERVATION_LIGHTS);
    # the map (memory images, rendered views) is always lit

    def __post_init__(self):
        self.world.validate()
        if self.landmarks not in LANDMARK_COUNTS:
            raise AnlError(f"landmarks must be one of {LANDMARK_COUNTS}, got {self.landmarks}")
        if self.textures not in SPLITS:
            raise AnlError(f"unknown texture split '{self.textures}' (choose from {', '.join(SPLITS)})")
        if self.design_pool not in DESIGN_POOLS:
            raise AnlError(f"unknown design pool '{self.design_pool}' (choose from {', '.join(DESIGN_POOLS)})")
        if self.design_pool == "train" and self.world.design_size != MAZE3D_DESIGN_SIZE:
            raise AnlError(f"the shipped training designs are {MAZE3D_DESIGN_SIZE}x{MAZE3D_DESIGN_SIZE}; "
                           f"use design_pool='random' for {self.world.design_size}x{self.world.design_size} designs")
        if not 0 < self.agent_radius < 0.5:
            raise AnlError(f"agent radius must be in (0, 0.5) cells, got {self.agent_radius}")
        if self.lights not in OBSERVATION_LIGHTS:
            raise AnlError(f"unknown lights '{self.lights}' (choose from {', '.join(OBSERVATION_LIGHTS)})")
        if self.episode_length < 1 or self.memory_stride < 1:
            raise AnlError("episode length and memory stride must be positive")


def sweep(occupancy: np.ndarray, start: np.ndarray, displacement: np.ndarray, radius: float) -> np.ndarray:
    """(B, 2) positions after moving each disc along its displacement until it first touches a wall."""
    env = np.arange(len(start))
    samples = max(1, int(np.ceil(np.abs(displacement).max(initial=0.0) / SUB_STEP)))
    free_share = np.zeros(len(start))  # share of the move known to be free
    blocked_share = np.full(len(start), np.inf)
    for k in range(1, samples + 1):
        share = k / samples
        moving = np.isinf(blocked_share)
        if not moving.any():
            break
        hit = disc_hits_wall(occupancy, env[moving], start[moving] + share * displacement[moving], radius)
        index = np.nonzero(moving)[0]
        blocked_share[index[hit]] = share
        free_share[index[~hit]] = share
    # Bisect between the last free and the first blocked sample to stop at contact.
    blocked = np.nonzero(np.isfinite(blocked_share))[0]
    low, high = free_share[blocked], blocked_share[blocked]
    while len(blocked) and np.max(high - low) * np.abs(displacement[blocked]).max() > CONTACT_TOLERANCE:
        middle = (low + high) / 2
        hit = disc_hits_wall(occupancy, blocked, start[blocked] + middle[:, None] * displacement[blocked], radius)
        high = np.where(hit, middle, high)
        low = np.where(hit, low, middle)
    free_share[blocked] = low
    return start + free_share[:, None] * displacement


def slot_rngs(seed: int | None, episode_ids: np.ndarray) -> list[np.random.Generator]:
    """Episode k's generator: the k-th child of the seed's SeedSequence (as `spawn` numbers them)."""
    entropy = np.random.SeedSequence(seed).entropy
    return [np.random.default_rng(np.random.SeedSequence(entropy, spawn_key=(int(k),))) for k in episode_ids]


class Maze3D:
    """B Maze3D environments stepped together; frames are fresh (B, H, W, 3) uint8 tensors."""

    def __init__(self, config: Maze3DConfig, batch_size: int):
        if batch_size < 1:
            raise AnlError(f"batch size must be positive, got {batch_size}")
        self.config = config
        self.batch_size = batch_size
        self.bank: TextureBank = make_texture_bank(config.texture_seed)
        self.renderer = shared_ray_caster(config.texture_seed, config.camera)
        self.worlds: list[World] = []
        self.scenes = None  # the worlds as their maps are known (lights on)
        self.observed_scenes = None  # what observations are rendered from (the config's lights)
        self.positions = np.zeros((batch_size, 2))  # (B, 2) float64 row, col
        self.orientations = np.zeros(batch_size, dtype=np.int64)  # (B,)
        self.step_count = 0
        self._rngs = slot_rngs(None, np.arange(batch_size))
        self._maps = None
        self._training_designs = None  # (P, m, m) loaded on the first training-mode reset

    def reset(
        self,
        seed: int | None = None,
        worlds: "list[World] | EpisodeSet | None" = None,
        starts=None,
        designs: np.ndarray | None = None,
        episode_ids=None,
    ):
        """Start B episodes. Returns the first frames (B, H, W, 3) uint8.

        worlds: B fixed worlds (e.g. test worlds), or None for training mode: a design per
        environment (the given (B, m, m) `designs`, else one from the design pool), textured
        and landmarked afresh from the configured split. starts: optional (B, 3) row, col,
        orientation (in the worlds' free space); else uniform where the agent's disc fits,
        orientation uniform. seed (with optional (B,) `episode_ids`, default 0..B-1) reseeds
        the environments' generators; without a seed they continue. An `EpisodeSet` of B
        episodes brings its worlds, starts, seed and episode ids."""
        if seed is not None:
            ids = np.arange(self.batch_size) if episode_ids is None else np.asarray(episode_ids, dtype=np.int64)
            if ids.shape != (self.batch_size,):
                raise AnlError(f"expected {self.batch_size} episode ids, got shape {ids.shape}")
            self._rngs = slot_rngs(seed, ids)
        elif episode_ids is not None:
            raise AnlError("episode ids select generators of a seed: pass seed= too")
        if isinstance(worlds, EpisodeSet):
            if seed is not None or starts is not None or episode_ids is not None:
                raise AnlError("an episode set brings its own seed, starts and episode ids")
            return self.reset(seed=worlds.seed, worlds=worlds.episode_worlds(), starts=worlds.starts,
                              designs=designs, episode_ids=worlds.episode_ids)
        if worlds is not None and designs is not None:
            raise AnlError("pass worlds or designs, not both")
        worlds = self._training_worlds(designs) if worlds is None else self._checked_worlds(worlds)
        scenes = stack_worlds(worlds, camera=self.config.camera)
        given_starts = None if starts is None else self._checked_starts(starts, scenes.occupancy)
        self.worlds, self.scenes = worlds, scenes
        self._maps = torch.from_numpy(scenes.occupancy)  # (B, H, W) uint8
        if given_starts is None:
            for b, rng in enumerate(self._rngs):
                self.positions[b], self.orientations[b] = random_start(worlds[b], self.config.agent_radius, rng)
        else:
            self.positions[:], self.orientations[:] = given_starts
        self.observed_scenes = self._observed_scenes(scenes, worlds)
        self.step_count = 0
        return self.render()

    def _observed_scenes(self, scenes, worlds: list[World]):
        """The scenes observations are rendered from: lit as the config's lights say (random: a
        lighting per environment from its own generator, drawn after its start)."""
        if self.config.lights == "on":
            return scenes
        camera = self.config.camera
        if self.config.lights == RANDOM_LIGHTS:
            lightings = [random_lighting(world, rng) for world, rng in zip(worlds, self._rngs)]
            return scenes._replace(**stack_lighting(lightings, tuple(scenes.occupancy.shape[1:]), camera))
        return relit(scenes, worlds, self.config.lights, camera)

    def _training_worlds(self, designs: np.ndarray | None) -> list[World]:
        world_config = self.config.world
        if designs is not None and len(designs) != self.batch_size:
            raise AnlError(f"expected {self.batch_size} designs, got {len(designs)}")
        if designs is None and self.config.design_pool == "train" and self._training_designs is None:
            self._training_designs = load_maze3d_designs("train").designs
        worlds = []
        for b, rng in enumerate(self._rngs):
            if designs is not None:
                design = np.asarray(designs[b])
            elif self.config.design_pool == "train":
                design = self._training_designs[rng.integers(len(self._training_designs))]
            else:
                design = random_design(world_config.design_size, world_config.generator, rng)
            worlds.append(
                build_world(design, world_config, self.bank, self.config.landmarks, self.config.textures, rng))
        return worlds

    def _checked_worlds(self, worlds: list[World]) -> list[World]:
        worlds = list(worlds)
        if len(worlds) != self.batch_size:
            raise AnlError(f"expected {self.batch_size} worlds, got {len(worlds)}")
        grid = (self.config.world.grid_size, self.config.world.grid_size)
        if any(world.occupancy.shape != grid for world in worlds):
            raise AnlError(f"every world must be on the {grid[0]}x{grid[1]} grid of the configuration")
        return worlds

    def _checked_starts(self, starts, occupancy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(B, 2) positions and (B,) orientations from (B, 3) start poses, refused if infeasible."""
        starts = np.asarray(starts, dtype=np.float64)
        if starts.shape != (self.batch_size, POSE_COLUMNS):
            raise AnlError(f"expected {self.batch_size} start poses (row, col, orientation), got shape {starts.shape}")
        positions, orientations = starts[:, :2].copy(), starts[:, 2]
        outside = (orientations < 0) | (orientations >= NUM_ORIENTATIONS)
        if np.any(orientations != np.round(orientations)) or np.any(outside):
            raise AnlError(f"start orientations must be integers in 0..{NUM_ORIENTATIONS - 1}")
        if disc_hits_wall(occupancy, np.arange(self.batch_size), positions, self.config.agent_radius).any():
            raise AnlError("a start pose puts the agent's disc inside a wall")
        return positions, orientations.astype(np.int64)

    def step(self, actions):
        """Apply (B,) actions. Returns (frames, done, info)."""
        if self.scenes is None:
            raise AnlError("call reset() before step()")
        if self.step_count >= self.config.episode_length:
            raise AnlError("the episode is over: call reset() first")
        actions = np.asarray(actions, dtype=np.int64).reshape(-1)
        if actions.shape != (self.batch_size,) or np.any((actions < 0) | (actions >= len(Action))):
            raise AnlError(f"expected {self.batch_size} actions in 0..{len(Action) - 1}")
        turn = np.where(actions == Action.TURN_LEFT, 1, np.where(actions == Action.TURN_RIGHT, -1, 0))
        self.orientations = (self.orientations + turn) % NUM_ORIENTATIONS
        forward = np.nonzero(actions == Action.FORWARD)[0]
        if len(forward):
            step = np.array(ORIENTATION_STEP, dtype=np.float64)[self.orientations[forward]]  # (F, 2) d_row, d_col
            noise = np.stack([self._rngs[b].normal(0.0, self.config.step_noise, 2) for b in forward])
            displacement = self.config.step_length * (step + noise)
            occupancy = self.scenes.occupancy[forward]
            self.positions[forward] = sweep(occupancy, self.positions[forward], displacement, self.config.agent_radius)
        self.step_count += 1
        done = torch.full((self.batch_size,), self.step_count == self.config.episode_length, dtype=torch.bool)
        return self.render(), done, self._info()

    def render(self) -> torch.Tensor:
        """(B, H, W, 3) uint8 frames at the current poses."""
        frames = torch.empty(self.batch_size, self.config.camera.height, self.config.camera.width, 3, dtype=torch.uint8)
        poses = render_poses(self.positions, self.orientations)
        return self.renderer.render(poses, self.observed_scenes, out=frames)

    def known_map(self, setting: Setting) -> PaperMap:
        """What a perception of `setting` may know of the current worlds (anl_ti/perception/known_map.py):
        the known world (scenes lit as the map is known, to render views anywhere), or only the paper's
        map design, memory images, camera and lights."""
        if self.scenes is None:
            raise AnlError("call reset() before asking for the known map")
        known = KnownWorld(self._maps, world_keys(self.worlds), self.config.camera,
                           tuple(world_lighting(world, "on") for world in self.worlds), scenes=self.scenes,
                           texture_seed=self.config.texture_seed, memory_stride=self.config.memory_stride)
        return known if setting == Setting.KNOWN_WORLD else known.paper_map()

    def memory_images(self, envs=None) -> MemoryImages:
        """Frames at every `memory_stride`-th free cell centre, 4 orientations, for the given
        environments (default all; about 900 frames, 17 MB, per environment) in one launch."""
        return self.known_map(Setting.KNOWN_WORLD).memory_images(envs)

    def belief_cells(self) -> np.ndarray:
        """(B, 3) int64 belief cell of every environment: row, col, orientation."""
        return np.column_stack([np.floor(self.positions).astype(np.int64), self.orientations])

    def true_states(self) -> torch.Tensor:
        """(B, 3) int64 belief cell of every environment: row, col, orientation."""
        return torch.from_numpy(self.belief_cells())

    @property
    def maps(self) -> torch.Tensor:
        """(B, H, W) uint8 occupancy of the current worlds, 1 = wall."""
        if self._maps is None:
            raise AnlError("call reset() before reading the maps")
        return self._maps

    def _info(self) -> dict:
        pose = np.column_stack([self.positions, self.orientations]).astype(np.float32)
        return {"pose": torch.from_numpy(pose), "cell": torch.from_numpy(self.belief_cells())}
