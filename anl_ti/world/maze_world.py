"""Maze3D worlds: a maze design drawn as thin walls and wide corridors on a 70x70 grid.

A grid cell is about 40 cm. The design (uint8 (m, m), 1 = wall, maze cells at odd
(row, col)) is scaled by drawing every even design row or column as a wall line
`wall_cells` thick and every odd one as a corridor `corridor_cells` wide; the
drawn maze sits in the middle of the grid and the margin around it is solid.

Default choice (documented in README): a 19x19 design (9x9 maze cells), corridors
6 cells (2.4 m), walls 1 cell (40 cm); 10 * 1 + 9 * 6 = 64 cells plus a solid
margin of 3 on each side = 70. Why: with one shared wall texture a 9x9 maze has
many junctions and corridor stretches that look alike (ambiguous), while a
6-cell corridor leaves room to turn and a maze cell is crossed in 7 FORWARD
steps, so a 30-action episode reaches two or three junctions (navigable). The
memory grid (every 4th cell) puts one or two memory rows across every corridor.

Every wall face of every grid cell has a texture index into a `TextureBank`
(faces indexed by the orientation of their outward normal: 0 east, 1 north,
2 west, 3 south); floor and ceiling have one texture index per grid cell, so an
office can give each room its own floor. A maze world takes all of its textures
(common wall, floor, ceiling, landmarks) from one split of the bank, so the
`unseen` split changes the look of the whole maze. Lighting is per world: an ambient level
plus a list of point lights (row, col, height, intensity, radius), so "lights
off" is a parameter of the world, not of the renderer: `World.lighting` is the world with its
lights on (as its map is known), `World.lights_off` the same world with them off (a maze
world: a dim ambient; the office: its windows' light, anl_ti/world/office.py).
"""
from dataclasses import dataclass, field

import numpy as np

from anl_ti.conventions import FREE, LIGHTS, NUM_ORIENTATIONS, WALL, Orientation
from anl_ti.errors import AnlError
from anl_ti.maze import GENERATORS, random_design
from anl_ti.world.textures import TextureBank
from kernels.raycast import LIGHT_FIELDS, CameraConfig, Scenes, light_maps

LANDMARK_COUNTS = (0, 5, 10)
LIGHTS_OFF_AMBIENT = 0.3  # a maze world with its lights off: ambient light only, dimmed
BASE_SURFACES = ("wall", "floor", "ceiling")  # one texture each per maze world


@dataclass(frozen=True)
class WorldConfig:
    """How a maze design becomes a grid; the defaults are the documented choice."""

    grid_size: int = 70
    design_size: int = 19
    corridor_cells: int = 6
    wall_cells: int = 1
    generator: str = "kruskal"

    @property
    def maze_cells(self) -> int:
        """Maze cells along one side of the design."""
        return (self.design_size - 1) // 2

    @property
    def drawn_extent(self) -> int:
        """Grid cells the drawn maze spans along one side."""
        return (self.maze_cells + 1) * self.wall_cells + self.maze_cells * self.corridor_cells

    @property
    def margin(self) -> int:
        return (self.grid_size - self.drawn_extent) // 2

    def validate(self) -> None:
        if self.generator not in GENERATORS:
            raise AnlError(f"unknown maze generator '{self.generator}' (choose from {', '.join(GENERATORS)})")
        if self.design_size < 5 or self.design_size % 2 == 0:
            raise AnlError(f"design size must be odd and at least 5, got {self.design_size}")
        if self.corridor_cells < 1 or self.wall_cells < 1:
            raise AnlError("corridor and wall widths must be at least one cell")
        if self.drawn_extent > self.grid_size:
            raise AnlError(
                f"a {self.design_size}x{self.design_size} design with {self.corridor_cells}-cell corridors "
                f"needs {self.drawn_extent} cells, more than the {self.grid_size}-cell grid"
            )


@dataclass(frozen=True)
class Lighting:
    """Ambient level plus point lights, one row per light in LIGHT_FIELDS order."""

    ambient: float = 1.0
    lights: np.ndarray = field(default_factory=lambda: np.zeros((0, len(LIGHT_FIELDS)), dtype=np.float32))


@dataclass(frozen=True)
class Landmark:
    """One wall face of one design wall cell, seen from the free maze cell beside it."""

    design_row: int
    design_col: int
    face: Orientation  # outward normal of the face, towards the maze cell that sees it
    texture: int  # index into the texture bank


@dataclass(frozen=True)
class World:
    design: np.ndarray  # (m, m) uint8, 1 = wall: the maze design (the office: its floor plan)
    occupancy: np.ndarray  # (G, G) uint8, 1 = wall
    face_texture: np.ndarray  # (G, G, 4) int32, by face normal orientation
    floor_texture: np.ndarray  # (G, G) int32
    ceiling_texture: np.ndarray  # (G, G) int32
    landmarks: tuple[Landmark, ...]
    lighting: Lighting
    wall_texture: int  # the common wall texture: every face that is no landmark
    lights_off: Lighting = field(default_factory=lambda: Lighting(ambient=LIGHTS_OFF_AMBIENT))
    # (G, G) float32 height in cells of the block on each occupied cell (furniture), 0 for a full-height
    # wall; None: every occupied cell is a wall. A block is an obstacle like a wall; only the renderer
    # draws it lower (with a top face, and the view past it).
    block_height: np.ndarray | None = None

    def free_cells(self) -> np.ndarray:
        """(F, 2) int64 (row, col) of every free grid cell."""
        return np.argwhere(self.occupancy == FREE)


def design_spans(config: WorldConfig) -> tuple[np.ndarray, np.ndarray]:
    """Grid start and length of every design row (or column) index: (m,), (m,)."""
    index = np.arange(config.design_size)
    lengths = np.where(index % 2 == 0, config.wall_cells, config.corridor_cells)
    starts = config.margin + np.concatenate([[0], np.cumsum(lengths)[:-1]])
    return starts, lengths


def design_to_occupancy(design: np.ndarray, config: WorldConfig) -> np.ndarray:
    """(G, G) uint8 occupancy: the design scaled to thin walls and wide corridors."""
    if design.shape != (config.design_size, config.design_size):
        raise AnlError(f"expected a {config.design_size}x{config.design_size} design, got {design.shape}")
    starts, lengths = design_spans(config)
    to_grid = np.repeat(np.arange(config.design_size), lengths)  # design index of each drawn grid line
    occupancy = np.full((config.grid_size, config.grid_size), WALL, dtype=np.uint8)
    drawn = slice(config.margin, config.margin + config.drawn_extent)
    occupancy[drawn, drawn] = design[np.ix_(to_grid, to_grid)]
    return occupancy


def landmark_candidates(design: np.ndarray) -> list[tuple[int, int, Orientation]]:
    """Every (design wall row, col, face) where a wall segment faces a free maze cell."""
    m = design.shape[0]
    candidates = []
    for row in range(m):
        for col in range(m):
            is_segment = (row % 2 == 0) != (col % 2 == 0)  # pillars (even, even) are no faces of a cell
            if not is_segment or design[row, col] != WALL:
                continue
            for face in Orientation:
                d_row, d_col = _face_normal(face)
                seen_row, seen_col = row + d_row, col + d_col
                if 0 <= seen_row < m and 0 <= seen_col < m and design[seen_row, seen_col] == FREE:
                    candidates.append((row, col, face))
    return candidates


def _face_normal(face: Orientation) -> tuple[int, int]:
    """(d_row, d_col) of a face's outward normal."""
    return {Orientation.EAST: (0, 1), Orientation.NORTH: (-1, 0), Orientation.WEST: (0, -1), Orientation.SOUTH: (1, 0)}[
        face
    ]


def landmark_grid_cells(landmark: Landmark, config: WorldConfig) -> tuple[slice, slice]:
    """Rows and columns of the grid cells whose `landmark.face` shows the landmark."""
    starts, lengths = design_spans(config)
    rows = slice(starts[landmark.design_row], starts[landmark.design_row] + lengths[landmark.design_row])
    cols = slice(starts[landmark.design_col], starts[landmark.design_col] + lengths[landmark.design_col])
    # Only the outermost line of a thick wall carries the face.
    if landmark.face == Orientation.NORTH:
        rows = slice(rows.start, rows.start + 1)
    elif landmark.face == Orientation.SOUTH:
        rows = slice(rows.stop - 1, rows.stop)
    elif landmark.face == Orientation.WEST:
        cols = slice(cols.start, cols.start + 1)
    else:
        cols = slice(cols.stop - 1, cols.stop)
    return rows, cols


def build_world(
    design: np.ndarray,
    config: WorldConfig,
    bank: TextureBank,
    landmark_count: int,
    texture_split: str,
    rng: np.random.Generator,
    lighting: Lighting | None = None,
) -> World:
    """A textured world, every texture drawn from the named split: one common wall, one floor
    and one ceiling texture, and `landmark_count` landmark faces with textures of their own.

    The draws depend on the split only through the pools' contents, and the two splits'
    pools have equal sizes, so one rng state gives both splits the same landmark
    placement and textures at the same pool positions (same families)."""
    config.validate()
    occupancy = design_to_occupancy(design, config)
    shape = occupancy.shape
    wall, floor, ceiling = (int(rng.choice(bank.pool(surface, texture_split))) for surface in BASE_SURFACES)
    face_texture = np.full(shape + (NUM_ORIENTATIONS,), wall, dtype=np.int32)
    landmark_pool = bank.pool("landmark", texture_split)
    candidates = landmark_candidates(design)
    if not 0 <= landmark_count <= min(len(candidates), len(landmark_pool)):
        raise AnlError(
            f"cannot place {landmark_count} landmarks: the design has {len(candidates)} wall faces "
            f"and the texture pool {len(landmark_pool)} textures"
        )
    chosen = rng.choice(len(candidates), size=landmark_count, replace=False)
    textures = rng.choice(landmark_pool, size=landmark_count, replace=False)
    landmarks = []
    for index, texture in zip(chosen, textures):
        row, col, face = candidates[index]
        landmark = Landmark(int(row), int(col), Orientation(face), int(texture))
        rows, cols = landmark_grid_cells(landmark, config)
        face_texture[rows, cols, landmark.face] = landmark.texture
        landmarks.append(landmark)
    return World(
        design=design.astype(np.uint8),
        occupancy=occupancy,
        face_texture=face_texture,
        floor_texture=np.full(shape, floor, dtype=np.int32),
        ceiling_texture=np.full(shape, ceiling, dtype=np.int32),
        landmarks=tuple(landmarks),
        lighting=lighting if lighting is not None else Lighting(),
        wall_texture=wall,
    )


def random_world(
    config: WorldConfig,
    bank: TextureBank,
    landmark_count: int,
    texture_split: str,
    rng: np.random.Generator,
) -> World:
    """A world on a fresh random design, every texture from the named split."""
    design = random_design(config.design_size, config.generator, rng)
    return build_world(design, config, bank, landmark_count, texture_split, rng)


def world_lighting(world: World, lights: str) -> Lighting:
    """The world's lighting with its lights on or off (LIGHTS)."""
    if lights not in LIGHTS:
        raise AnlError(f"unknown lights '{lights}' (choose from {', '.join(LIGHTS)})")
    return world.lighting if lights == "on" else world.lights_off


# Lighting augmentation (`Maze3DConfig(lights="random")`): an ambient level, and half the time a few
# point lights under the ceiling of random intensity and reach, at random free cells; heights in cells.
RANDOM_AMBIENT = (0.15, 1.0)
RANDOM_POINT_LIGHTS_SHARE = 0.5
RANDOM_POINT_LIGHTS = (1, 4)
RANDOM_LIGHT_HEIGHT = 5.5  # just under the 6-cell ceiling (kernels/raycast.py CameraConfig)
RANDOM_LIGHT_INTENSITY = (0.3, 1.2)
RANDOM_LIGHT_RADIUS = (4.0, 12.0)


def random_lighting(world: World, rng: np.random.Generator) -> Lighting:
    """A lighting for one episode in `world`: the ambient level, point lights on or off, their intensity."""
    ambient = float(rng.uniform(*RANDOM_AMBIENT))
    count = int(rng.integers(RANDOM_POINT_LIGHTS[0], RANDOM_POINT_LIGHTS[1] + 1))
    if rng.random() >= RANDOM_POINT_LIGHTS_SHARE:
        count = 0
    free = world.free_cells()
    cells = free[rng.integers(len(free), size=count)] + 0.5  # (count, 2) cell centres
    lights = np.column_stack([cells, np.full(count, RANDOM_LIGHT_HEIGHT), rng.uniform(*RANDOM_LIGHT_INTENSITY, count),
                              rng.uniform(*RANDOM_LIGHT_RADIUS, count)]).astype(np.float32)
    return Lighting(ambient, lights.reshape(count, len(LIGHT_FIELDS)))


def stack_lighting(lightings: list[Lighting], grid_shape: tuple[int, int],
                   camera: CameraConfig = CameraConfig()) -> dict:
    """The renderer's lighting arrays for one lighting per world: ambient, lights, light_count, and the
    light maps (kernels/raycast.py `light_maps`), one per distinct lighting object (the worlds of an
    evaluation batch share theirs) with the index of each world's."""
    light_capacity = max(1, max(len(lighting.lights) for lighting in lightings))
    lights = np.zeros((len(lightings), light_capacity, len(LIGHT_FIELDS)), dtype=np.float32)
    for index, lighting in enumerate(lightings):
        lights[index, : len(lighting.lights)] = lighting.lights
    ambient = np.array([lighting.ambient for lighting in lightings], dtype=np.float32)
    light_count = np.array([len(lighting.lights) for lighting in lightings], dtype=np.int32)
    first: dict[int, int] = {}  # id(lighting) -> its light map
    for index, lighting in enumerate(lightings):
        if lighting.lights.size:
            first.setdefault(id(lighting), index)
    position = {key: number for number, key in enumerate(first)}
    map_index = np.array([position.get(id(lighting), 0) for lighting in lightings], dtype=np.int32)
    chosen = list(first.values()) or [0]  # one map at least (unread where no world has point lights)
    maps = light_maps(ambient[chosen], lights[chosen], light_count[chosen], grid_shape, camera)
    return {"ambient": ambient, "lights": lights, "light_count": light_count, "light_map": maps,
            "light_map_index": map_index}


def stack_worlds(worlds: list[World], lights: str = "on", camera: CameraConfig = CameraConfig()) -> Scenes:
    """The renderer's arrays for a list of worlds of one grid shape, lit with their lights on or off."""
    return Scenes(
        occupancy=np.stack([w.occupancy for w in worlds]),
        face_texture=np.stack([w.face_texture for w in worlds]),
        floor_texture=np.stack([w.floor_texture for w in worlds]),
        ceiling_texture=np.stack([w.ceiling_texture for w in worlds]),
        **stack_lighting([world_lighting(w, lights) for w in worlds], worlds[0].occupancy.shape, camera),
        block_height=np.stack([np.zeros(w.occupancy.shape, np.float32) if w.block_height is None else w.block_height
                               for w in worlds]).astype(np.float32, copy=False),
    )


def relit(scenes: Scenes, worlds: list[World], lights: str, camera: CameraConfig = CameraConfig()) -> Scenes:
    """`scenes` of these worlds (sharing their geometry and texture arrays) lit with their lights on or off."""
    return scenes._replace(**stack_lighting([world_lighting(w, lights) for w in worlds],
                                            tuple(scenes.occupancy.shape[1:]), camera))
