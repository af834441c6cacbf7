import numpy as np
import pytest

from anl_ti.conventions import FREE, ORIENTATION_STEP, WALL
from anl_ti.errors import AnlError
from anl_ti.world.textures import make_texture_bank
from anl_ti.world.maze_world import (
    WorldConfig,
    build_world,
    design_spans,
    landmark_candidates,
    landmark_grid_cells,
    random_world,
    stack_worlds,
)


def _connected_share(occupancy):
    """Share of free cells reachable from the first free cell (4-neighbour flood fill)."""
    free = occupancy == FREE
    start = tuple(np.argwhere(free)[0])
    seen = np.zeros_like(free)
    seen[start] = True
    frontier = [start]
    while frontier:
        row, col = frontier.pop()
        for d_row, d_col in ORIENTATION_STEP:
            r, c = row + d_row, col + d_col
            if free[r, c] and not seen[r, c]:
                seen[r, c] = True
                frontier.append((r, c))
    return seen.sum() / free.sum()


@pytest.mark.parametrize("generator", ["kruskal", "eller"])
def test_world_draws_the_design_with_thin_walls_and_wide_corridors(generator):
    config = WorldConfig(generator=generator)
    world = random_world(config, make_texture_bank(0), 10, "seen", np.random.default_rng(3))
    occupancy = world.occupancy
    assert occupancy.shape == (70, 70)
    assert np.all(occupancy[[0, -1]] == WALL) and np.all(occupancy[:, [0, -1]] == WALL)
    starts, lengths = design_spans(config)
    assert set(lengths.tolist()) == {config.wall_cells, config.corridor_cells}
    for row in range(config.design_size):
        for col in range(config.design_size):
            block = occupancy[starts[row] : starts[row] + lengths[row], starts[col] : starts[col] + lengths[col]]
            assert np.all(block == world.design[row, col])
    assert _connected_share(occupancy) == 1.0


def test_landmarks_are_single_faces_visible_from_a_corridor_with_their_own_textures():
    config = WorldConfig()
    bank = make_texture_bank(0)
    for count in (0, 5, 10):
        world = random_world(config, bank, count, "unseen", np.random.default_rng(count))
        assert len(world.landmarks) == count
        textures = [landmark.texture for landmark in world.landmarks]
        assert len(set(textures)) == count
        assert set(textures) <= set(bank.pool("landmark", "unseen").tolist())
        special = world.face_texture != world.wall_texture
        assert special.sum() == count * config.corridor_cells
        for landmark in world.landmarks:
            rows, cols = landmark_grid_cells(landmark, config)
            faces = world.face_texture[rows, cols, landmark.face]
            assert faces.size == config.corridor_cells and np.all(faces == landmark.texture)
            d_row, d_col = ORIENTATION_STEP[landmark.face]
            assert np.all(world.occupancy[rows, cols] == WALL)
            in_front = world.occupancy[rows.start + d_row : rows.stop + d_row, cols.start + d_col : cols.stop + d_col]
            assert np.all(in_front == FREE)


def test_landmark_candidates_face_free_maze_cells():
    design = random_world(WorldConfig(), make_texture_bank(0), 0, "seen", np.random.default_rng(0)).design
    for row, col, face in landmark_candidates(design):
        d_row, d_col = ORIENTATION_STEP[face]
        assert design[row, col] == WALL and design[row + d_row, col + d_col] == FREE


def test_design_too_large_for_the_grid_is_a_clear_error():
    with pytest.raises(AnlError, match="needs"):
        WorldConfig(design_size=31, corridor_cells=6).validate()
    with pytest.raises(AnlError, match="generator"):
        WorldConfig(generator="prim").validate()


def test_stack_worlds_gives_the_renderer_its_arrays():
    bank = make_texture_bank(0)
    worlds = [random_world(WorldConfig(), bank, 5, "seen", np.random.default_rng(k)) for k in range(3)]
    scenes = stack_worlds(worlds)
    assert scenes.occupancy.shape == (3, 70, 70) and scenes.face_texture.shape == (3, 70, 70, 4)
    assert scenes.lights.shape[:2] == (3, 1) and np.all(scenes.light_count == 0)
    assert np.all(scenes.ambient == 1.0)


def _surface_textures(world):
    """The textures of every surface of a maze world: wall, floor, ceiling (one each) and landmarks."""
    landmark_textures = {landmark.texture for landmark in world.landmarks}
    walls = set(np.unique(world.face_texture).tolist()) - landmark_textures
    return {
        "wall": walls,
        "floor": set(np.unique(world.floor_texture).tolist()),
        "ceiling": set(np.unique(world.ceiling_texture).tolist()),
        "landmark": landmark_textures,
    }


@pytest.mark.parametrize("split", ["seen", "unseen"])
def test_every_surface_takes_its_texture_from_the_split(split):
    bank = make_texture_bank(0)
    for seed in range(4):
        world = random_world(WorldConfig(), bank, 10, split, np.random.default_rng(seed))
        surfaces = _surface_textures(world)
        assert surfaces["wall"] == {world.wall_texture}
        for surface, textures in surfaces.items():
            assert len(textures) == (10 if surface == "landmark" else 1)
            assert textures <= set(bank.pool(surface, split).tolist()), surface


def test_the_split_changes_every_surface_but_not_the_placement():
    """One rng state, two splits: the same landmark faces, different textures on every surface,
    of the same families."""
    bank = make_texture_bank(0)
    design = random_world(WorldConfig(), bank, 0, "seen", np.random.default_rng(0)).design
    seen, unseen = (build_world(design, WorldConfig(), bank, 10, split, np.random.default_rng(5))
                    for split in ("seen", "unseen"))
    assert [(lm.design_row, lm.design_col, lm.face) for lm in seen.landmarks] == \
        [(lm.design_row, lm.design_col, lm.face) for lm in unseen.landmarks]
    seen_surfaces, unseen_surfaces = _surface_textures(seen), _surface_textures(unseen)
    for surface in seen_surfaces:
        assert not seen_surfaces[surface] & unseen_surfaces[surface], surface
    pairs = [(seen.wall_texture, unseen.wall_texture), (seen.floor_texture[0, 0], unseen.floor_texture[0, 0]),
             (seen.ceiling_texture[0, 0], unseen.ceiling_texture[0, 0])]
    pairs += [(a.texture, b.texture) for a, b in zip(seen.landmarks, unseen.landmarks)]
    assert all(bank.families[a] == bank.families[b] for a, b in pairs)


def test_textures_are_drawn_again_for_every_world():
    bank = make_texture_bank(0)
    design = random_world(WorldConfig(), bank, 0, "seen", np.random.default_rng(0)).design
    worlds = [build_world(design, WorldConfig(), bank, 5, "seen", np.random.default_rng(seed)) for seed in range(8)]
    for surface in ("wall", "floor", "ceiling"):
        assert len(set().union(*(_surface_textures(w)[surface] for w in worlds))) > 2, surface


def test_unknown_split_is_a_clear_error():
    bank = make_texture_bank(0)
    design = random_world(WorldConfig(), bank, 0, "seen", np.random.default_rng(0)).design
    with pytest.raises(AnlError, match="split"):
        build_world(design, WorldConfig(), bank, 5, "train", np.random.default_rng(0))
