"""What a perceptual model may know of the map at test time: its information setting, as a type.

Two settings, and one known-map type each (what an environment hands a perception, never itself):

  paper        `PaperMap`: the map design as a (B, H, W) occupancy, the memory images (frames at
               every stride-th free cell in 4 orientations, with their poses, lit as the map is
               known), the camera model and the lights the memory images are lit with. No scenes,
               no renderer, no textures, no true pose: the paper's problem.
  known-world  `KnownWorld`: a PaperMap and the world's textured scenes, so that a view can be
               rendered at any pose (`render`, `render-lcn`, AML's world model). A reference of
               what the whole world gives; a real agent seldom has it.

A perception declares its `setting`; `Environment.known_map(setting)` builds the map of that setting
for the environment's current worlds (anl_ti/pipeline.py), and a result's setting is the widest of
what it saw through (`result_setting`).
"""
import weakref
from dataclasses import dataclass, field, replace
from enum import StrEnum
from typing import ClassVar

import numpy as np
import torch

from anl_ti.conventions import FREE, NUM_ORIENTATIONS
from anl_ti.errors import AnlError
from anl_ti.world.views import render_poses, shared_ray_caster
from kernels.raycast import CameraConfig, Scenes


class Setting(StrEnum):
    """What a 3D method may know at test time (docs/architecture.md, "Information settings")."""

    PAPER = "paper"
    KNOWN_WORLD = "known-world"


# How a table row names its setting.
SETTING_LABELS = {Setting.PAPER: "paper", Setting.KNOWN_WORLD: "known world"}


def result_setting(*settings: Setting) -> Setting:
    """The setting of a result: known-world where anything it saw through (a perception, a planner's
    world model) knew the world, else the paper's."""
    return Setting.KNOWN_WORLD if Setting.KNOWN_WORLD in settings else Setting.PAPER


class WorldKey:
    """The identity of one world, and nothing of its content: environments in the same world hold the
    same key, for as long as the world lives (`world_keys`), so that what is per world is computed once."""

    __slots__ = ("__weakref__",)


_KEYS: dict[int, tuple[weakref.ref, WorldKey]] = {}  # id(world) -> (the world, its key)


def world_key(world) -> WorldKey:
    """The key of `world` (any object that takes a weak reference): the same object while it lives."""
    entry = _KEYS.get(id(world))
    if entry is not None and entry[0]() is world:
        return entry[1]
    key = WorldKey()
    ident = id(world)
    _KEYS[ident] = (weakref.ref(world, lambda _: _KEYS.pop(ident, None)), key)
    return key


def world_keys(worlds) -> tuple[WorldKey, ...]:
    return tuple(world_key(world) for world in worlds)


@dataclass(frozen=True)
class MemoryImages:
    images: torch.Tensor  # (M, H, W, 3) uint8
    poses: torch.Tensor  # (M, 3) float32 row, col, orientation
    cells: torch.Tensor  # (M, 3) int64 belief cell: row, col, orientation
    env: torch.Tensor  # (M,) int64 environment each image belongs to
    stride: int


def distinct_worlds(worlds) -> tuple[list[int], torch.Tensor]:
    """The environments that stand for the distinct worlds (first occurrence of each key) and the (B,)
    int64 index of each environment's world among them."""
    first: dict[int, int] = {}  # id(key) -> its index among the distinct worlds
    representatives: list[int] = []
    world = torch.empty(len(worlds), dtype=torch.int64)
    for b, item in enumerate(worlds):
        if id(item) not in first:
            first[id(item)] = len(representatives)
            representatives.append(b)
        world[b] = first[id(item)]
    return representatives, world


@dataclass(frozen=True, slots=True, eq=False)
class PaperMap:
    """The paper's setting: what its agent is given of the map (module docstring). Read-only; no path
    to the environment, its scenes, renderer, textures or poses."""

    setting: ClassVar[Setting] = Setting.PAPER

    maps: torch.Tensor  # (B, H, W) uint8 occupancy, 1 = wall
    worlds: tuple[WorldKey, ...]  # (B,) the world each environment is in; () where worlds have no identity (Maze2D)
    camera: CameraConfig | None = None  # the frames' camera (None: no frames, Maze2D)
    lights: tuple = ()  # (B,) the Lighting the memory images are lit with (the map as known: lights on)
    # The memory images of the distinct worlds (`distinct_worlds` order), `env` their index among them.
    memory: MemoryImages | None = field(default=None, repr=False)

    @property
    def batch_size(self) -> int:
        return self.maps.shape[0]

    def memory_images(self, envs=None) -> MemoryImages:
        """The memory images of the given environments (default all), `env` the environment of each,
        grouped by environment in the order given."""
        if self.memory is None:
            raise AnlError("this map has no memory images (no first-person frames)")
        chosen = self._chosen(envs)
        _, world = distinct_worlds(self.worlds)
        rows = [(self.memory.env == world[b]).nonzero().squeeze(1) for b in chosen]  # (M_b,) each
        index = torch.cat(rows)
        owners = torch.cat([torch.full((len(part),), b, dtype=torch.int64) for b, part in zip(chosen, rows)])
        memory = self.memory
        if not torch.equal(index, torch.arange(len(memory.env))):  # the distinct worlds alone need no copy
            memory = replace(memory, images=memory.images[index], poses=memory.poses[index], cells=memory.cells[index])
        return replace(memory, env=owners)

    def _chosen(self, envs) -> list[int]:
        chosen = list(range(self.batch_size)) if envs is None else [int(b) for b in envs]
        if any(not 0 <= b < self.batch_size for b in chosen):
            raise AnlError(f"environment indices must be in 0..{self.batch_size - 1}")
        return chosen


@dataclass(frozen=True, slots=True, eq=False)
class KnownWorld(PaperMap):
    """The known-world setting: the paper's map and the textured scenes, to render a view at any pose."""

    setting: ClassVar[Setting] = Setting.KNOWN_WORLD

    scenes: Scenes | None = field(default=None, repr=False)  # (B worlds) the worlds as their maps are known, lit
    texture_seed: int = 0  # the texture bank the scenes index
    memory_stride: int = 4  # memory images at every stride-th cell in row and column

    def render_views(self, positions: np.ndarray, orientations: np.ndarray, envs: np.ndarray,
                     camera: CameraConfig | None = None, grey: bool = False, out=None):
        """Views at (K, 2) row, col and (K,) orientations in the worlds of (K,) environments: (K, h, w, 3)
        uint8 frames of `camera` (default the frames' camera), or grey (K, h, w) int32 (kernels/raycast.py).
        Rendered by the environment's own ray caster, so a view at a pose is the frame seen there."""
        renderer = shared_ray_caster(self.texture_seed, camera or self.camera, grey)
        return renderer.render(render_poses(positions, orientations), self.scenes, world_index=envs, out=out)

    def memory_images(self, envs=None) -> MemoryImages:
        """Frames at the centre of every `memory_stride`-th free cell in row and column, 4 orientations,
        for the given environments (default all; about 900 frames, 17 MB, per environment), in one launch."""
        stride = self.memory_stride
        cells, owners = [], []
        for b in self._chosen(envs):
            free = np.argwhere(self.maps[b].numpy() == FREE)  # (F, 2)
            on_grid = free[(free[:, 0] % stride == 0) & (free[:, 1] % stride == 0)]
            cells.append(np.repeat(on_grid, NUM_ORIENTATIONS, axis=0))
            owners.append(np.full(len(on_grid) * NUM_ORIENTATIONS, b))
        cells = np.concatenate(cells)
        owners = np.concatenate(owners)
        orientations = np.tile(np.arange(NUM_ORIENTATIONS), len(cells) // NUM_ORIENTATIONS)
        positions = cells + 0.5
        images = torch.empty(len(cells), self.camera.height, self.camera.width, 3, dtype=torch.uint8)
        self.render_views(positions, orientations, owners, out=images)
        return MemoryImages(
            images=images,
            poses=torch.from_numpy(np.column_stack([positions, orientations]).astype(np.float32)),
            cells=torch.from_numpy(np.column_stack([cells, orientations]).astype(np.int64)),
            env=torch.from_numpy(owners.astype(np.int64)),
            stride=stride,
        )

    def paper_map(self) -> PaperMap:
        """What of this the paper's setting keeps: the memory images of each distinct world, rendered now."""
        representatives, world = distinct_worlds(self.worlds)
        memory = self.memory_images(envs=representatives)
        return PaperMap(self.maps, self.worlds, self.camera, self.lights, replace(memory, env=world[memory.env]))
