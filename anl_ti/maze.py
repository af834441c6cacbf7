"""Maze designs: seeded generators, start poses, and the original release's file format.

A design is a uint8 (m, m) array, 1 = wall, 0 = free, m odd. Maze cells sit at
odd (row, col); the even rows and columns between them are walls or passages.
A maze file is a float array (K, m*m + 3): the flattened design row-major, then
the start row, col and orientation.
"""
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from anl_ti.conventions import FREE, NUM_ORIENTATIONS, WALL
from anl_ti.errors import AnlError
from anl_ti.fileio import atomic_write, check_input_file

GENERATORS = ("kruskal", "eller")

# Eller's row-by-row algorithm as the released test mazes were made (docs/architecture.md, "Mazes").
ELLER_JOIN_RIGHT = 2.0 / 3.0
ELLER_OPEN_DOWN = 1.0 / 3.0

POSE_COLUMNS = 3  # row, col, orientation after the flattened design
NPY_MAGIC = b"\x93NUMPY"  # how every .npy file begins
ZIP_MAGIC = b"PK\x03\x04"  # an .npz archive (or a torch checkpoint)


@dataclass(frozen=True)
class MazeSet:
    """K (design, start pose) pairs of one size."""

    designs: np.ndarray  # (K, m, m) uint8
    starts: np.ndarray  # (K, 3) int64: row, col, orientation

    @property
    def size(self) -> int:
        return self.designs.shape[1]

    def __len__(self) -> int:
        return self.designs.shape[0]

    def subset(self, count: int) -> "MazeSet":
        return MazeSet(self.designs[:count], self.starts[:count])

    def __getitem__(self, index: slice) -> "MazeSet":
        return MazeSet(self.designs[index], self.starts[index])


def _check_size(m: int) -> None:
    if not isinstance(m, (int, np.integer)) or m < 5 or m % 2 == 0:
        raise AnlError(f"maze size must be odd and at least 5, got {m}")


def _empty_design(m: int) -> np.ndarray:
    design = np.full((m, m), WALL, dtype=np.uint8)
    design[1::2, 1::2] = FREE
    return design


def _open_between(design: np.ndarray, cell_a: tuple, cell_b: tuple) -> None:
    """Open the wall between two neighbouring cells given in cell coordinates."""
    row = cell_a[0] + cell_b[0] + 1
    col = cell_a[1] + cell_b[1] + 1
    design[row, col] = FREE


def kruskal_design(m: int, rng: np.random.Generator) -> np.ndarray:
    """Randomised Kruskal: remove walls in random order where they join two trees."""
    _check_size(m)
    n = (m - 1) // 2
    design = _empty_design(m)
    parent = list(range(n * n))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    edges = [((r, c), (r, c + 1)) for r in range(n) for c in range(n - 1)]
    edges += [((r, c), (r + 1, c)) for r in range(n - 1) for c in range(n)]
    for index in rng.permutation(len(edges)):
        a, b = edges[index]
        root_a, root_b = find(a[0] * n + a[1]), find(b[0] * n + b[1])
        if root_a != root_b:
            parent[root_a] = root_b
            _open_between(design, a, b)
    return design


def eller_design(m: int, rng: np.random.Generator) -> np.ndarray:
    """Eller's algorithm, row by row, with the probabilities above."""
    _check_size(m)
    n = (m - 1) // 2
    design = _empty_design(m)
    sets = list(range(n))
    next_set = n
    for r in range(n):
        last_row = r == n - 1
        for c in range(n - 1):
            if sets[c] != sets[c + 1] and (last_row or rng.random() < ELLER_JOIN_RIGHT):
                _open_between(design, (r, c), (r, c + 1))
                merged = sets[c + 1]
                sets = [sets[c] if s == merged else s for s in sets]
        if last_row:
            break
        below = [-1] * n
        for set_id in dict.fromkeys(sets):
            members = [c for c in range(n) if sets[c] == set_id]
            went_down = False
            for i, c in enumerate(members):
                no_way_down_otherwise = i == len(members) - 1 and not went_down
                if no_way_down_otherwise or rng.random() < ELLER_OPEN_DOWN:
                    _open_between(design, (r, c), (r + 1, c))
                    below[c] = set_id
                    went_down = True
        for c in range(n):
            if below[c] < 0:
                below[c] = next_set
                next_set += 1
        sets = below
    return design


def is_rotation_symmetric(design: np.ndarray) -> bool:
    """True if the design equals its own 90 or 180 degree rotation."""
    return bool(np.array_equal(design, np.rot90(design, 1)) or np.array_equal(design, np.rot90(design, 2)))


def random_design(m: int, generator: str, rng: np.random.Generator) -> np.ndarray:
    """A design from the named generator, redrawn while it is rotation symmetric."""
    if generator not in GENERATORS:
        raise AnlError(f"unknown maze generator '{generator}' (choose from {', '.join(GENERATORS)})")
    make = eller_design if generator == "eller" else kruskal_design
    while True:
        design = make(m, rng)
        if not is_rotation_symmetric(design):
            return design


def random_start(design: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A uniformly random free cell and orientation: (row, col, orientation)."""
    free_rows, free_cols = np.nonzero(design == FREE)
    index = rng.integers(len(free_rows))
    orientation = rng.integers(NUM_ORIENTATIONS)
    return np.array([free_rows[index], free_cols[index], orientation], dtype=np.int64)


def generate_maze_set(m: int, count: int, generator: str, seed: int) -> MazeSet:
    """`count` seeded (design, start pose) pairs."""
    if count < 1:
        raise AnlError(f"the number of mazes must be positive, got {count}")
    _check_size(m)
    if generator not in GENERATORS:
        raise AnlError(f"unknown maze generator '{generator}' (choose from {', '.join(GENERATORS)})")
    rng = np.random.default_rng(seed)
    designs = np.empty((count, m, m), dtype=np.uint8)
    starts = np.empty((count, POSE_COLUMNS), dtype=np.int64)
    for k in range(count):
        designs[k] = random_design(m, generator, rng)
        starts[k] = random_start(designs[k], rng)
    return MazeSet(designs, starts)


def maze_set_to_array(mazes: MazeSet) -> np.ndarray:
    """The original release's layout: (K, m*m + 3) float."""
    count, m, _ = mazes.designs.shape
    return np.concatenate([mazes.designs.reshape(count, m * m), mazes.starts], axis=1).astype(np.float64)


def save_maze_set(mazes: MazeSet, path: str | Path) -> None:
    array = maze_set_to_array(mazes)
    atomic_write(path, lambda f: np.save(f, array, allow_pickle=False))


def has_wall_border(designs: np.ndarray) -> bool:
    """Every border cell a wall, for one (H, W) design or a stack (..., H, W)."""
    return bool(
        np.all(designs[..., 0, :] == WALL) and np.all(designs[..., -1, :] == WALL)
        and np.all(designs[..., :, 0] == WALL) and np.all(designs[..., :, -1] == WALL)
    )


def reachable_cells(designs: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """(B, H, W) bool: the free cells connected to each map's cell (B, 2) (row, col) by moves between
    neighbouring free cells, that is the cells an agent there can reach (and could have started from)."""
    free = np.asarray(designs) == FREE  # (B, H, W)
    reach = np.zeros_like(free)
    reach[np.arange(len(free)), cells[:, 0], cells[:, 1]] = True
    while True:
        grown = reach.copy()
        grown[:, 1:, :] |= reach[:, :-1, :]
        grown[:, :-1, :] |= reach[:, 1:, :]
        grown[:, :, 1:] |= reach[:, :, :-1]
        grown[:, :, :-1] |= reach[:, :, 1:]
        grown &= free
        if np.array_equal(grown, reach):
            return reach
        reach = grown


def _validate_row(path: str, k: int, design: np.ndarray, pose: np.ndarray) -> None:
    where = f"{path}: row {k}"
    m = design.shape[0]
    if not has_wall_border(design):
        raise AnlError(f"{where}: the border of the map is open")
    if np.any(pose != np.round(pose)):
        raise AnlError(f"{where}: start pose {pose.tolist()} is not integer")
    row, col, orientation = (int(v) for v in pose)
    if not (0 <= row < m and 0 <= col < m):
        raise AnlError(f"{where}: start cell ({row}, {col}) is outside the {m}x{m} map")
    if not 0 <= orientation < NUM_ORIENTATIONS:
        raise AnlError(f"{where}: start orientation {orientation} is outside 0..{NUM_ORIENTATIONS - 1}")
    if design[row, col] != FREE:
        raise AnlError(f"{where}: start cell ({row}, {col}) is on a wall")


def maze_set_from_array(array: np.ndarray, source: str = "<array>") -> MazeSet:
    """Validate an array of the original layout; errors name the source and row."""
    if array.ndim == 2 and array.shape[0] == 0:
        raise AnlError(f"{source}: holds no mazes (0 rows)")
    if array.ndim != 2:
        raise AnlError(f"{source}: expected a 2-D array (K, m*m + 3), got shape {array.shape}")
    cells = array.shape[1] - POSE_COLUMNS
    m = int(round(np.sqrt(max(cells, 0))))
    if cells <= 0 or m * m != cells:
        raise AnlError(f"{source}: {array.shape[1]} columns is not m*m + 3 for any m")
    if m < 5 or m % 2 == 0:
        raise AnlError(f"{source}: map size {m} must be odd and at least 5")
    if not np.all(np.isfinite(array)):
        bad_row = int(np.nonzero(~np.all(np.isfinite(array), axis=1))[0][0])
        raise AnlError(f"{source}: row {bad_row}: values are not finite")
    flat = array[:, :cells]
    bad = ~np.isin(flat, (FREE, WALL))
    if np.any(bad):
        bad_row = int(np.nonzero(bad.any(axis=1))[0][0])
        raise AnlError(f"{source}: row {bad_row}: map values must be 0 (free) or 1 (wall)")
    designs = flat.reshape(-1, m, m).astype(np.uint8)
    poses = array[:, cells:]
    for k in range(len(designs)):
        _validate_row(source, k, designs[k], poses[k])
    return MazeSet(designs, poses.astype(np.int64))


def _check_header(source: str, f) -> None:
    """The array the header announces must be in the file (a forged shape would otherwise allocate it)."""
    f.seek(0)
    readers = {(1, 0): np.lib.format.read_array_header_1_0, (2, 0): np.lib.format.read_array_header_2_0}
    try:
        version = np.lib.format.read_magic(f)
        if version not in readers:  # np.load judges the other versions
            return
        shape, _, dtype = readers[version](f)
    except (ValueError, OSError, EOFError, SyntaxError) as exc:
        raise AnlError(f"{source}: not a readable .npy file ({_first_line(exc)})") from None
    if dtype.hasobject:
        raise AnlError(f"{source}: contains pickled (object) data; a maze file is a numeric array")
    announced = int(np.prod(shape, dtype=object)) * dtype.itemsize
    held = Path(f.name).stat().st_size - f.tell()
    if announced > held:
        raise AnlError(f"{source}: truncated: its header announces shape {tuple(shape)} ({announced} bytes), "
                       f"the file holds {held}")


def _first_line(exc: Exception) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def load_maze_set(path: str | Path, expected_size: int | None = None) -> MazeSet:
    """Read and validate a maze file; every problem is one AnlError line."""
    source = str(path)
    check_input_file(path, "maze file")
    with open(path, "rb") as f:
        head = f.read(len(NPY_MAGIC))
        if head.startswith(ZIP_MAGIC):
            raise AnlError(f"{source}: a zip archive (.npz or a checkpoint); a maze file is one .npy array")
        if not head.startswith(NPY_MAGIC):
            kind = "it is empty" if not head else "no NumPy header: a text file or another format"
            raise AnlError(f"{source}: not a readable .npy file ({kind}); a maze file is a NumPy .npy array")
        _check_header(source, f)
    try:
        array = np.load(path, allow_pickle=False)
    except ValueError as exc:
        if "pickle" in str(exc):
            raise AnlError(f"{source}: contains pickled (object) data; a maze file is a numeric array") from None
        raise AnlError(f"{source}: not a readable .npy file ({_first_line(exc)})") from None
    except (OSError, EOFError, MemoryError) as exc:
        raise AnlError(f"{source}: not a readable .npy file ({_first_line(exc)})") from None
    if array.dtype.kind not in "biuf":
        raise AnlError(f"{source}: expected a real (integer or float) array, got {array.dtype}")
    mazes = maze_set_from_array(np.asarray(array, dtype=np.float64), source)
    if expected_size is not None and mazes.size != expected_size:
        raise AnlError(f"{source}: mazes are {mazes.size}x{mazes.size}, but {expected_size}x{expected_size} ones are "
                       "needed here (maze2d: -m; maze3d: the test designs' size)")
    return mazes
