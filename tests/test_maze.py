"""Maze generators and the original release's file format."""
import numpy as np
import pytest

from anl_ti.conventions import FREE, WALL
from anl_ti.datasets import TEST_SET_GENERATOR, TEST_SET_SEEDS, TEST_SET_SIZE, load_test_set
from anl_ti.errors import AnlError
from anl_ti.maze import (
    eller_design, generate_maze_set, is_rotation_symmetric, kruskal_design, load_maze_set,
    maze_set_to_array, random_design, save_maze_set,
)


def passages_form_a_spanning_tree(design):
    """Every cell reachable and no cycles: a perfect maze."""
    m = design.shape[0]
    n = (m - 1) // 2
    openings = sum(
        design[2 * r + 1 + dr, 2 * c + 1 + dc] == FREE
        for r in range(n) for c in range(n) for dr, dc in ((0, 1), (1, 0))
        if 2 * r + 1 + 2 * dr < m and 2 * c + 1 + 2 * dc < m
    )
    seen = {(1, 1)}
    stack = [(1, 1)]
    while stack:
        r, c = stack.pop()
        for dr, dc in ((0, 1), (1, 0), (0, -1), (-1, 0)):
            if design[r + dr, c + dc] == FREE and (r + 2 * dr, c + 2 * dc) not in seen:
                seen.add((r + 2 * dr, c + 2 * dc))
                stack.append((r + 2 * dr, c + 2 * dc))
    return len(seen) == n * n and openings == n * n - 1


@pytest.mark.parametrize("make", [eller_design, kruskal_design])
@pytest.mark.parametrize("size", [5, 7, 15, 21])
def test_generators_make_perfect_mazes_with_a_solid_border(make, size):
    rng = np.random.default_rng(size)
    for _ in range(20):
        design = make(size, rng)
        assert design.shape == (size, size) and design.dtype == np.uint8
        assert np.all(design[[0, -1]] == WALL) and np.all(design[:, [0, -1]] == WALL)
        assert np.all(design[0::2, 0::2] == WALL)  # lattice corners are always walls
        assert passages_form_a_spanning_tree(design)


def test_generators_are_seeded_and_reject_symmetric_designs():
    a = generate_maze_set(7, 300, "eller", 1)
    b = generate_maze_set(7, 300, "eller", 1)
    c = generate_maze_set(7, 300, "eller", 2)
    assert np.array_equal(a.designs, b.designs) and np.array_equal(a.starts, b.starts)
    assert not np.array_equal(a.designs, c.designs)
    assert not any(is_rotation_symmetric(d) for d in a.designs)
    assert all(a.designs[k][tuple(a.starts[k][:2])] == FREE for k in range(len(a)))
    assert is_rotation_symmetric(np.ones((7, 7), dtype=np.uint8))


def test_eller_differs_from_kruskal_in_distribution():
    """Eller's rows join with probability 2/3: far more horizontal runs than Kruskal."""
    rng = np.random.default_rng(0)

    def horizontal_share(make):
        designs = [make(21, rng) for _ in range(50)]
        horizontal = sum(int((d[1::2, 2:-1:2] == FREE).sum()) for d in designs)
        vertical = sum(int((d[2:-1:2, 1::2] == FREE).sum()) for d in designs)
        return horizontal / (horizontal + vertical)

    assert horizontal_share(eller_design) > horizontal_share(kruskal_design) + 0.05


def test_unknown_generator_and_bad_size():
    with pytest.raises(AnlError, match="generator"):
        random_design(7, "prim", np.random.default_rng(0))
    with pytest.raises(AnlError, match="odd"):
        eller_design(8, np.random.default_rng(0))


def test_maze_files_round_trip(tmp_path):
    mazes = generate_maze_set(15, 12, "kruskal", 3)
    path = tmp_path / "mazes.npy"
    save_maze_set(mazes, path)
    array = np.load(path)
    assert array.shape == (12, 15 * 15 + 3)
    loaded = load_maze_set(path)
    assert np.array_equal(loaded.designs, mazes.designs) and np.array_equal(loaded.starts, mazes.starts)
    assert not list(tmp_path.glob("*.tmp"))


def _write(tmp_path, array, name="bad.npy"):
    path = tmp_path / name
    np.save(path, array)
    return path


BAD_CASES = {
    "shape": (lambda a: a[:, :-1], "columns"),
    "values": (lambda a: _set(a, (1, 8), 2.0), "row 1: map values"),
    "border": (lambda a: _set(a, (2, 1), 0.0), "row 2: the border"),
    "on_wall": (lambda a: _set(_set(a, (3, 49), 0.0), (3, 50), 0.0), "row 3: start cell (0, 0) is on a wall"),
    "out_of_range": (lambda a: _set(a, (0, 49), 7.0), "row 0: start cell (7"),
    "orientation": (lambda a: _set(a, (4, 51), 4.0), "row 4: start orientation 4"),
    "not_2d": (lambda a: a[0], "2-D"),
}


def _set(array, index, value):
    array = array.copy()
    array[index] = value
    return array


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_malformed_files_give_one_line_errors_naming_file_and_row(tmp_path, case):
    mazes = generate_maze_set(7, 5, "eller", 0)
    array = maze_set_to_array(mazes)
    corrupt, message = BAD_CASES[case]
    path = _write(tmp_path, corrupt(array))
    with pytest.raises(AnlError) as error:
        load_maze_set(path)
    text = str(error.value)
    assert str(path) in text and message in text and "\n" not in text


def test_unreadable_and_missing_files(tmp_path):
    garbage = tmp_path / "garbage.npy"
    garbage.write_bytes(b"not a numpy file")
    with pytest.raises(AnlError, match="not a readable"):
        load_maze_set(garbage)
    with pytest.raises(AnlError, match="no such"):
        load_maze_set(tmp_path / "missing.npy")


@pytest.mark.parametrize("size", sorted(TEST_SET_SEEDS))
def test_shipped_test_sets_equal_their_recorded_command(size):
    shipped = load_test_set(size)
    regenerated = generate_maze_set(size, TEST_SET_SIZE, TEST_SET_GENERATOR, TEST_SET_SEEDS[size])
    assert np.array_equal(shipped.designs, regenerated.designs)
    assert np.array_equal(shipped.starts, regenerated.starts)
