"""The office: one floor plan designed in code, 70 x 50 cells of 40 cm, on the 70 x 70 Maze3D grid.

The plan is 50 rows by 70 columns (20 m x 28 m) and sits in rows PLAN_TOP..PLAN_TOP + 49 of a
70 x 70 grid whose other cells are walls, so the belief stays 70 x 70 and a Maze3D policy
runs on it unchanged. It holds, north to south: four private offices and a meeting room,
a corridor across the floor, then a kitchen and an open-plan area with desk islands. Walls
are one cell (40 cm) thick; doorways are 3 to 5 cells wide.

Furniture is blocks lower than the walls (`FURNITURE_HEIGHTS`, metres: desks and tables 0.75,
counters 0.9, partitions 1.5, shelves 1.8, cabinets 2.0; `World.block_height` in cells): the
ray caster draws their faces and top faces and keeps casting past them, so the eye (1.2 m)
sees over desks, tables and counters, not over partitions, shelves and cabinets (the part of
the room above those still shows). For the agent and the belief a block cell is a wall cell:
collisions, the map, the filter and the memory grid are unchanged.

Textures all come from the seen split of the texture bank (anl_ti/world/textures.py), chosen
by family with a fixed seed: carpet in the private offices, the meeting room and the open
plan (each its own), tiles in the kitchen, terrazzo in the corridor; acoustic ceiling tiles
(plaster over the kitchen); painted (plaster), papered or concrete walls per room; wood for desks and
tables, wood panelling for shelves, concrete for cabinets and counters, carpet (fabric) for
the desk partitions; a block's top face shows its faces' texture (the floor texture of its
cell). Posters and whiteboards are landmark textures on a few wall faces,
windows (landmark panels) on the outer walls. A wall face takes the texture of the room it
faces.

Lighting: lights on is a moderate ambient plus ceiling panels as point lights (one to six
per room); lights off is a dim ambient plus the daylight of the windows (a point light just
inside each window). `World.lighting` is lights on (the map as it is known: memory images
and rendered views), `World.lights_off` the lights-off one (anl_ti/envs/maze3d.py renders
observations with it when its config says lights off).
"""
import functools
from dataclasses import dataclass

import numpy as np

from anl_ti.conventions import FREE, NUM_ORIENTATIONS, ORIENTATION_STEP, WALL, Orientation
from anl_ti.world.maze_world import Lighting, World
from anl_ti.world.textures import TextureBank, make_texture_bank
from kernels.raycast import LIGHT_FIELDS, CameraConfig

GRID_SIZE = 70
PLAN_ROWS, PLAN_COLS = 50, 70
PLAN_TOP = (GRID_SIZE - PLAN_ROWS) // 2  # grid row of the plan's first row
OFFICE_TEXTURE_SEED = 15_000_015
OFFICE_SPLIT = "seen"  # the office is trained and tested on (the paper's split)
CELL_METRES = 0.4
# Heights in metres of each kind of furniture (a grid cell is 40 cm).
FURNITURE_HEIGHTS = {"desk": 0.75, "table": 0.75, "counter": 0.9, "partition": 1.5, "shelf": 1.8, "cabinet": 2.0}
# Lighting, as factors of a texel's brightness; heights in cells.
_CEILING = CameraConfig().wall_height
LIGHTS_ON_AMBIENT = 0.45
PANEL_HEIGHT = _CEILING - 0.5
PANEL_INTENSITY = 0.6
PANEL_RADIUS = 7.0
LIGHTS_OFF_AMBIENT = 0.1
WINDOW_LIGHT_HEIGHT = _CEILING / 2
WINDOW_LIGHT_INTENSITY = 1.0
WINDOW_LIGHT_RADIUS = 4.0
WINDOW_LIGHT_INSET = 1.0  # cells from the window into the room


@dataclass(frozen=True)
class Rect:
    """Plan cells rows [top, bottom) x cols [left, right)."""

    top: int
    bottom: int
    left: int
    right: int

    def slices(self, row_offset: int = 0) -> tuple[slice, slice]:
        return slice(self.top + row_offset, self.bottom + row_offset), slice(self.left, self.right)

    @property
    def centre(self) -> tuple[float, float]:
        return (self.top + self.bottom) / 2, (self.left + self.right) / 2


@dataclass(frozen=True)
class Room:
    name: str
    kind: str  # a key of ROOM_STYLES
    area: Rect
    panels: tuple[tuple[float, float], ...]  # ceiling lights, plan (row, col)


@dataclass(frozen=True)
class Furniture:
    kind: str  # a key of FURNITURE_HEIGHTS
    area: Rect

    @property
    def height_metres(self) -> float:
        return FURNITURE_HEIGHTS[self.kind]


@dataclass(frozen=True)
class Decoration:
    """A texture on the faces of some wall cells: a poster, a whiteboard, a window."""

    kind: str  # "poster", "whiteboard" or "window"
    area: Rect  # the wall cells
    face: Orientation  # outward normal of the faces, towards the room


def _offices() -> tuple[Room, ...]:
    rooms = tuple(Room(f"office {k + 1}", "office", Rect(1, 15, 1 + 12 * k, 12 + 12 * k),
                       ((8.0, 6.5 + 12 * k),)) for k in range(4))
    return rooms + (Room("meeting room", "meeting", Rect(1, 15, 49, 69), ((8.0, 54.0), (8.0, 64.0))),)


ROOMS = _offices() + (
    Room("corridor", "corridor", Rect(16, 21, 1, 69), ((18.5, 12.0), (18.5, 35.0), (18.5, 58.0))),
    Room("kitchen", "kitchen", Rect(22, 49, 1, 18), ((29.0, 9.0), (42.0, 9.0))),
    Room("open plan", "open-plan", Rect(22, 49, 19, 69),
         ((28.0, 30.0), (28.0, 46.0), (28.0, 61.0), (42.0, 30.0), (42.0, 46.0), (42.0, 61.0))),
)
# Openings in the walls (their cells take the corridor's floor).
DOORWAYS = (
    Rect(15, 16, 5, 8), Rect(15, 16, 17, 20), Rect(15, 16, 29, 32), Rect(15, 16, 41, 44),  # private offices
    Rect(15, 16, 52, 55), Rect(15, 16, 63, 66),  # meeting room
    Rect(21, 22, 8, 11),  # kitchen
    Rect(21, 22, 28, 33), Rect(21, 22, 56, 60),  # open plan
    Rect(40, 43, 18, 19),  # kitchen to open plan
)


def _desk_islands() -> tuple[Furniture, ...]:
    """Open-plan islands: two rows of desks back to back with a partition between them."""
    pieces = []
    for top in (25, 35):
        for left in (22, 36, 50):
            pieces += [Furniture("desk", Rect(top, top + 2, left, left + 10)),
                       Furniture("partition", Rect(top + 2, top + 3, left, left + 10)),
                       Furniture("desk", Rect(top + 3, top + 5, left, left + 10))]
    return tuple(pieces)


FURNITURE = (
    # office 1 (cols 1..11): a desk, a cabinet in the north-east corner, a shelf on the west wall
    Furniture("desk", Rect(3, 5, 3, 8)), Furniture("cabinet", Rect(1, 2, 9, 12)), Furniture("shelf", Rect(8, 13, 1, 2)),
    # office 2 (cols 13..23): a desk near the door, a shelf on the north wall, a cabinet in the south-east corner
    Furniture("desk", Rect(9, 11, 15, 20)), Furniture("shelf", Rect(1, 2, 14, 20)),
    Furniture("cabinet", Rect(11, 14, 22, 24)),
    # office 3 (cols 25..35): two desks, a cabinet in the north-east corner
    Furniture("desk", Rect(4, 6, 27, 32)), Furniture("desk", Rect(10, 12, 27, 32)),
    Furniture("cabinet", Rect(1, 3, 34, 36)),
    # office 4 (cols 37..47): an L-shaped desk, a shelf in the south-west corner
    Furniture("desk", Rect(3, 5, 39, 44)), Furniture("desk", Rect(5, 9, 43, 45)),
    Furniture("shelf", Rect(11, 14, 37, 38)),
    # meeting room (cols 49..68): a long table, a shelf on the north wall, a cabinet in the south-east corner
    Furniture("table", Rect(5, 11, 54, 64)), Furniture("shelf", Rect(1, 2, 50, 58)),
    Furniture("cabinet", Rect(12, 14, 66, 68)),
    # corridor: cabinets against its walls
    Furniture("cabinet", Rect(16, 17, 23, 27)), Furniture("shelf", Rect(20, 21, 40, 46)),
    # kitchen (cols 1..17): a fridge and a counter on the west wall, a table, a shelf on the south wall
    Furniture("cabinet", Rect(22, 24, 1, 3)), Furniture("counter", Rect(24, 40, 1, 3)),
    Furniture("table", Rect(30, 34, 8, 13)), Furniture("shelf", Rect(47, 49, 10, 17)),
    # open plan: desk islands, cabinets on the south wall, shelves on the east wall, a printer
) + _desk_islands() + (
    Furniture("cabinet", Rect(47, 49, 24, 30)), Furniture("cabinet", Rect(47, 49, 44, 50)),
    Furniture("shelf", Rect(24, 32, 67, 69)), Furniture("cabinet", Rect(42, 44, 62, 64)),
)
DECORATIONS = (
    # windows on the outer walls: the private offices' and the meeting room's north wall, the open plan's south wall
    *(Decoration("window", Rect(0, 1, 3 + 12 * k, 7 + 12 * k), Orientation.SOUTH) for k in range(4)),
    Decoration("window", Rect(0, 1, 59, 65), Orientation.SOUTH),
    *(Decoration("window", Rect(49, 50, left, left + 4), Orientation.NORTH) for left in (33, 52, 64)),
    # a whiteboard in the meeting room, posters in the corridor, the kitchen and the open plan
    Decoration("whiteboard", Rect(3, 11, 69, 70), Orientation.WEST),
    Decoration("poster", Rect(15, 16, 10, 13), Orientation.SOUTH),
    Decoration("poster", Rect(15, 16, 46, 49), Orientation.SOUTH),
    Decoration("poster", Rect(21, 22, 14, 17), Orientation.NORTH),
    Decoration("poster", Rect(21, 22, 62, 66), Orientation.NORTH),
    Decoration("poster", Rect(28, 32, 0, 1), Orientation.EAST),
    Decoration("poster", Rect(34, 38, 69, 70), Orientation.WEST),
)
# Each room kind's (surface family) of its floor, walls and ceiling; furniture's and decorations' families.
ROOM_STYLES = {
    "office": ("floor/carpet", "wall/plaster", "ceiling/acoustic tiles"),
    "meeting": ("floor/carpet", "wall/wallpaper", "ceiling/acoustic tiles"),
    "corridor": ("floor/terrazzo", "wall/plaster", "ceiling/acoustic tiles"),
    "kitchen": ("floor/tiles", "wall/plaster", "ceiling/plaster"),
    "open-plan": ("floor/carpet", "wall/concrete", "ceiling/acoustic tiles"),
}
FURNITURE_FAMILIES = {"desk": "floor/wood planks", "table": "floor/wood planks", "counter": "wall/concrete",
                      "partition": "floor/carpet", "shelf": "wall/wood panelling", "cabinet": "wall/concrete"}
DECORATION_FAMILIES = {"window": "landmark/panels", "whiteboard": "landmark/colours", "poster": "landmark/glyphs"}


def plan_occupancy() -> np.ndarray:
    """(50, 70) uint8 plan, 1 = wall or furniture."""
    plan = np.full((PLAN_ROWS, PLAN_COLS), WALL, dtype=np.uint8)
    for area in [room.area for room in ROOMS] + list(DOORWAYS):
        plan[area.slices()] = FREE
    for piece in FURNITURE:
        plan[piece.area.slices()] = WALL
    return plan


def office_occupancy() -> np.ndarray:
    """(70, 70) uint8: the plan in rows PLAN_TOP.., walls elsewhere."""
    occupancy = np.full((GRID_SIZE, GRID_SIZE), WALL, dtype=np.uint8)
    occupancy[PLAN_TOP : PLAN_TOP + PLAN_ROWS] = plan_occupancy()
    return occupancy


def room_map() -> np.ndarray:
    """(70, 70) int64 index into ROOMS of every room cell (doorways: the corridor's), -1 elsewhere."""
    rooms = np.full((GRID_SIZE, GRID_SIZE), -1, dtype=np.int64)
    corridor = next(k for k, room in enumerate(ROOMS) if room.kind == "corridor")
    for index, room in enumerate(ROOMS):
        rooms[room.area.slices(PLAN_TOP)] = index
    for area in DOORWAYS:
        rooms[area.slices(PLAN_TOP)] = corridor
    return rooms


class _Chooser:
    """Textures of the office's split by family name, drawn without repeats from a fixed seed."""

    def __init__(self, bank: TextureBank):
        self.bank = bank
        self.rng = np.random.default_rng(OFFICE_TEXTURE_SEED)
        surface_families = np.array(bank.families)
        self.split_pools = {}
        for surface in ("wall", "floor", "ceiling", "landmark"):
            for index in bank.pool(surface, OFFICE_SPLIT):
                self.split_pools.setdefault(surface_families[index], []).append(int(index))
        self.used: set[int] = set()

    def draw(self, family: str) -> int:
        left = [index for index in self.split_pools[family] if index not in self.used] or self.split_pools[family]
        texture = int(self.rng.choice(left))
        self.used.add(texture)
        return texture


def _lighting() -> tuple[Lighting, Lighting]:
    """(lights on, lights off) in grid coordinates."""
    panels = [(row + PLAN_TOP, col, PANEL_HEIGHT, PANEL_INTENSITY, PANEL_RADIUS)
              for room in ROOMS for row, col in room.panels]
    windows = []
    for decoration in DECORATIONS:
        if decoration.kind != "window":
            continue
        d_row, d_col = ORIENTATION_STEP[decoration.face]
        row, col = decoration.area.centre
        # The window's face is the wall cell's edge on the room side: half a cell from its centre.
        windows.append((row + PLAN_TOP + d_row * (0.5 + WINDOW_LIGHT_INSET), col + d_col * (0.5 + WINDOW_LIGHT_INSET),
                        WINDOW_LIGHT_HEIGHT, WINDOW_LIGHT_INTENSITY, WINDOW_LIGHT_RADIUS))
    return Lighting(LIGHTS_ON_AMBIENT, _light_rows(panels)), Lighting(LIGHTS_OFF_AMBIENT, _light_rows(windows))


def _light_rows(rows: list) -> np.ndarray:
    """(L, 5) float32 rows of LIGHT_FIELDS."""
    return np.array(rows, dtype=np.float32).reshape(-1, len(LIGHT_FIELDS))


def build_office(bank: TextureBank) -> World:
    """The office as a `World` (lights on; `lights_off` holds the lights-off lighting)."""
    occupancy = office_occupancy()
    rooms = room_map()
    chooser = _Chooser(bank)
    # One style per room kind: the private offices look alike (only their furniture tells them apart).
    styles = {kind: tuple(chooser.draw(family) for family in families) for kind, families in ROOM_STYLES.items()}
    room_floor = np.array([styles[room.kind][0] for room in ROOMS])
    room_wall = np.array([styles[room.kind][1] for room in ROOMS])
    room_ceiling = np.array([styles[room.kind][2] for room in ROOMS])
    corridor = styles["corridor"]
    outside = rooms < 0
    floor = np.where(outside, corridor[0], room_floor[rooms]).astype(np.int32)
    ceiling = np.where(outside, corridor[2], room_ceiling[rooms]).astype(np.int32)
    # A wall face shows the paint of the room its normal points into.
    face = np.full((GRID_SIZE, GRID_SIZE, NUM_ORIENTATIONS), corridor[1], dtype=np.int32)
    for orientation, (d_row, d_col) in enumerate(ORIENTATION_STEP):
        facing = np.roll(rooms, (-d_row, -d_col), axis=(0, 1))  # the room of the neighbour along the normal
        face[..., orientation] = np.where(facing >= 0, room_wall[np.maximum(facing, 0)], corridor[1])
    block_height = np.zeros((GRID_SIZE, GRID_SIZE), dtype=np.float32)
    for piece in FURNITURE:
        rows, cols = piece.area.slices(PLAN_TOP)
        texture = chooser.draw(FURNITURE_FAMILIES[piece.kind])
        face[rows, cols] = texture
        floor[rows, cols] = texture  # the block's top face
        block_height[rows, cols] = piece.height_metres / CELL_METRES
    for decoration in DECORATIONS:
        rows, cols = decoration.area.slices(PLAN_TOP)
        face[rows, cols, decoration.face] = chooser.draw(DECORATION_FAMILIES[decoration.kind])
    lights_on, lights_off = _lighting()
    return World(
        design=plan_occupancy(),
        occupancy=occupancy,
        face_texture=face,
        floor_texture=floor,
        ceiling_texture=ceiling,
        landmarks=(),
        lighting=lights_on,
        wall_texture=int(corridor[1]),
        lights_off=lights_off,
        block_height=block_height,
    )


@functools.lru_cache(maxsize=2)
def office_world(texture_seed: int = 0) -> World:
    """The shipped office on the texture bank of `texture_seed` (one object per process, so that the
    episodes of an evaluation share it and its memory is computed once)."""
    return build_office(make_texture_bank(texture_seed))
