import dataclasses

import numpy as np
import pytest
import torch

from anl_ti.envs.maze3d import random_start
from anl_ti.world.views import shared_ray_caster
from anl_ti.render.reference import render_reference
from anl_ti.world.maze_world import Lighting, WorldConfig, random_world, stack_worlds
from anl_ti.world.textures import SPLITS, make_texture_bank
from kernels.raycast import CameraConfig, RayCaster, Scenes, mip_chain

CAMERA = CameraConfig()
# Kernel and reference may differ by more than one grey level on this share of
# pixels at most (float rounding at a texel or wall edge). Measured on 512 such
# frames (3.3 million pixels): 5 pixels differ at all, 2 by more than 1 level.
MAX_DISAGREEING_SHARE = 1e-3
RED, GREEN, BLUE = 0, 1, 2


def _random_frames(count, seed):
    """Poses at any angle in several worlds of both texture splits, one of them lit by two point lights."""
    rng = np.random.default_rng(seed)
    bank = make_texture_bank(0)
    worlds = [random_world(WorldConfig(), bank, 10, SPLITS[k % len(SPLITS)], rng) for k in range(4)]
    lights = np.array([[20, 20, 5, 2.0, 6.0], [40, 50, 1, 1.5, 10.0]], dtype=np.float32)
    worlds.append(dataclasses.replace(worlds[0], lighting=Lighting(0.3, lights)))
    world_index = np.arange(count, dtype=np.int32) % len(worlds)
    poses = np.array([(*random_start(worlds[w], 0.25, rng)[0], rng.uniform(0, 2 * np.pi)) for w in world_index])
    return bank, stack_worlds(worlds), poses, world_index


def test_taichi_frames_equal_the_numpy_reference():
    bank, scenes, poses, world_index = _random_frames(40, seed=11)
    frames = shared_ray_caster(0, CAMERA).render(poses, scenes, world_index)
    expected = render_reference(bank.images, CAMERA, poses, scenes, world_index)
    difference = np.abs(frames.astype(np.int16) - expected.astype(np.int16)).max(axis=-1)
    assert (difference > 1).mean() <= MAX_DISAGREEING_SHARE
    assert frames.std() > 10  # not a blank picture that would agree trivially


def _solid_bank():
    """Wall red, floor green, ceiling blue, so every pixel says what it shows."""
    textures = np.zeros((3, 64, 64, 3), dtype=np.uint8)
    for index, channel in enumerate((RED, GREEN, BLUE)):
        textures[index, ..., channel] = 200
    return textures


def _room_scene(wall_col, rows=100, cols=70):
    """A room wide enough that every column of a pose facing east sees the wall at `wall_col`."""
    occupancy = np.zeros((1, rows, cols), dtype=np.uint8)
    occupancy[:, [0, -1]] = 1
    occupancy[:, :, [0, -1]] = 1
    occupancy[:, :, wall_col:] = 1
    return Scenes(
        occupancy=occupancy,
        face_texture=np.zeros((1, rows, cols, 4), dtype=np.int32),
        floor_texture=np.ones((1, rows, cols), dtype=np.int32),
        ceiling_texture=np.full((1, rows, cols), 2, dtype=np.int32),
        ambient=np.ones(1, dtype=np.float32),
        lights=np.zeros((1, 1, 5), dtype=np.float32),
        light_count=np.zeros(1, dtype=np.int32),
    )


@pytest.fixture(scope="module")
def solid_caster():
    return RayCaster(_solid_bank(), CAMERA)


@pytest.mark.parametrize("distance", [3.0, 6.0, 10.0, 20.0, 41.5])
def test_wall_facing_the_agent_has_the_expected_height(solid_caster, distance):
    wall_col = 60
    frame = solid_caster.render([(50.5, wall_col - distance, 0.0)], _room_scene(wall_col))[0]
    shows = frame.argmax(axis=-1)  # (H, W) channel: red wall, green floor, blue ceiling
    expected = min(CAMERA.height, CAMERA.focal_length * CAMERA.wall_height / distance)
    for column in range(CAMERA.width):  # a wall square to the view has one depth in every column
        wall_rows = np.nonzero(shows[:, column] == RED)[0]
        assert abs(len(wall_rows) - expected) <= 1
        assert np.all(np.diff(wall_rows) == 1)  # one unbroken run
        assert np.all(shows[: wall_rows[0], column] == BLUE) and np.all(shows[wall_rows[-1] + 1 :, column] == GREEN)


def test_walls_darken_with_distance(solid_caster):
    near = solid_caster.render([(50.5, 55.0, 0.0)], _room_scene(60))[0]
    far = solid_caster.render([(50.5, 20.0, 0.0)], _room_scene(60))[0]
    centre = CAMERA.height // 2, CAMERA.width // 2
    assert near[centre][RED] > far[centre][RED] > 0


def test_frames_are_written_into_the_given_tensor_without_a_copy():
    bank, scenes, poses, world_index = _random_frames(6, seed=2)
    caster = shared_ray_caster(0, CAMERA)
    out = torch.zeros(6, CAMERA.height, CAMERA.width, 3, dtype=torch.uint8)
    pointer = out.data_ptr()
    result = caster.render(poses, scenes, world_index, out=out)
    assert result is out and out.data_ptr() == pointer
    assert np.array_equal(out.numpy(), caster.render(poses, scenes, world_index))
    with pytest.raises(ValueError):
        caster.render(poses, scenes, world_index, out=np.zeros((6, CAMERA.width, CAMERA.height, 3), np.uint8).transpose(0, 2, 1, 3))


@pytest.mark.slow
def test_a_grey_caster_writes_the_grey_value_of_each_rgb_pixel_exactly():
    """A grey ray caster's int32 pixels are 1000 x the BT.601 grey of the RGB caster's bytes, to the
    integer, with and without point lights; a tensor of the wrong dtype is refused."""
    from kernels.hog import GREY_PER_MILLE

    _, scenes, poses, world_index = _random_frames(20, seed=5)
    frames = shared_ray_caster(0, CAMERA).render(poses, scenes, world_index).astype(np.int32)
    grey = shared_ray_caster(0, CAMERA, grey=True).render(poses, scenes, world_index)
    assert grey.dtype == np.int32 and grey.shape == frames.shape[:3]
    np.testing.assert_array_equal(grey, frames @ np.array(GREY_PER_MILLE, dtype=np.int32))
    with pytest.raises(ValueError, match="int32"):
        shared_ray_caster(0, CAMERA, grey=True).render(poses, scenes, world_index,
                                                        out=torch.empty(grey.shape, dtype=torch.uint8))


def test_lights_are_a_property_of_the_world():
    bank, scenes, poses, world_index = _random_frames(5, seed=4)
    caster = shared_ray_caster(0, CAMERA)
    dark = scenes._replace(ambient=np.full(5, 0.3, np.float32), light_count=np.zeros(5, np.int32))
    lit_lights = np.zeros((5, 1, 5), np.float32)
    lit_lights[:, 0] = np.column_stack([poses[:, 0], poses[:, 1], np.full(5, 3.0), np.ones(5), np.full(5, 8.0)])
    lit = dark._replace(lights=lit_lights, light_count=np.ones(5, np.int32))
    frames_dark = caster.render(poses, dark, world_index).astype(float)
    frames_lit = caster.render(poses, lit, world_index).astype(float)
    frames_full = caster.render(poses, scenes, world_index).astype(float)
    assert frames_dark.mean() < frames_lit.mean() and frames_dark.mean() < frames_full.mean()
    assert np.array_equal(caster.render(poses, lit._replace(light_count=np.zeros(5, np.int32)), world_index), frames_dark)


def test_mip_levels_are_2x2_means():
    textures = make_texture_bank(0).images[:5]
    levels = mip_chain(textures)
    assert [level.shape[1] for level in levels] == [64, 32, 16, 8, 4, 2, 1]
    for finer, coarser in zip(levels, levels[1:]):
        blocks = finer.astype(np.int32).reshape(5, coarser.shape[1], 2, coarser.shape[1], 2, 3).mean(axis=(2, 4))
        assert np.abs(blocks - coarser).max() <= 0.5


def test_world_index_out_of_range_is_refused_before_the_kernel_reads_memory():
    bank, scenes, poses, world_index = _random_frames(5, seed=5)
    with pytest.raises(ValueError, match="world_index"):
        shared_ray_caster(0, CAMERA).render(poses, scenes, world_index + 1)


def test_wall_textures_read_left_to_right_and_top_down_from_every_side():
    """A texture whose red rises to the right and green rises downwards must do so on screen,
    on faces of all four orientations (a mirrored or flipped lookup would make them fall)."""
    ramp = np.zeros((3, 64, 64, 3), dtype=np.uint8)
    ramp[0, ..., RED] = np.arange(64)[None, :] * 4
    ramp[0, ..., GREEN] = np.arange(64)[:, None] * 4
    caster = RayCaster(ramp, CAMERA)
    scenes = _room_scene(wall_col=20, rows=30, cols=30)
    scenes.occupancy[0, :10] = scenes.occupancy[0, 20:] = scenes.occupancy[0, :, :10] = 1  # room rows, cols 10..19
    # Three cells from each of the four walls of a 10 x 10 room, facing it.
    poses = [(15.0, 17.0, 0.0), (13.0, 15.0, np.pi / 2), (15.0, 13.0, np.pi), (17.0, 15.0, 3 * np.pi / 2)]
    for frame in caster.render(poses, scenes, np.zeros(4, np.int32)).astype(int):
        middle_row = frame[CAMERA.height // 2, :, RED]
        assert (np.diff(middle_row) > 0).sum() > 3 * (np.diff(middle_row) < 0).sum()
        middle_column = frame[:, CAMERA.width // 2, GREEN]
        assert (np.diff(middle_column) > 0).sum() > 3 * (np.diff(middle_column) < 0).sum()


# Blocks lower than the walls (furniture): heights in cells; the eye is at 3, the ceiling at 6.
BLOCK_TEXTURE = 3  # white in the solid bank below, so block faces and tops read on screen


def _solid_bank_with_blocks():
    textures = np.zeros((4, 64, 64, 3), dtype=np.uint8)
    textures[:3] = _solid_bank()
    textures[BLOCK_TEXTURE] = 200
    return textures


def _room_with_a_block(block_height, block_col=50, wall_col=60):
    """The east-facing room, with a block two rows wide across every view at `block_col`."""
    scenes = _room_scene(wall_col)
    scenes.occupancy[0, :, block_col] = 1
    scenes.face_texture[0, :, block_col] = BLOCK_TEXTURE
    scenes.floor_texture[0, :, block_col] = BLOCK_TEXTURE  # the block's top
    heights = np.zeros(scenes.occupancy.shape, np.float32)
    heights[0, :, block_col] = block_height
    return scenes._replace(block_height=heights)


@pytest.fixture(scope="module")
def block_caster():
    return RayCaster(_solid_bank_with_blocks(), CAMERA)


def _column_classes(frame, column):
    """What each row of a column shows: 'c' ceiling (blue), 'w' wall (red), 'f' floor (green), 'b' block (white)."""
    pixels = frame[:, column].astype(int)
    return "".join("b" if p.min() > 60 else "cwf"[(BLUE, RED, GREEN).index(int(np.argmax(p)))] for p in pixels)


@pytest.mark.slow
def test_a_block_lower_than_the_eye_shows_its_top_and_the_wall_behind_it(block_caster):
    agent_col, block_col, wall_col = 40.0, 50, 60
    frame = block_caster.render([(50.5, agent_col, 0.0)], _room_with_a_block(1.5, block_col, wall_col))[0]
    classes = _column_classes(frame, CAMERA.width // 2)
    runs = [classes[0]] + [b for a, b in zip(classes, classes[1:]) if a != b]
    assert "".join(runs) == "cwbf"  # ceiling, the wall above the block, the block's top and face, the floor
    horizon = CAMERA.height / 2
    # The wall's foot is hidden: its run ends where the block's top edge (the far edge, at height 1.5) is seen.
    far_edge_row = horizon + CAMERA.focal_length * (CAMERA.eye_height - 1.5) / (block_col + 1 - agent_col)
    near_foot_row = horizon + CAMERA.focal_length * CAMERA.eye_height / (block_col - agent_col)
    assert abs(classes.rindex("w") + 1 - far_edge_row) <= 1
    assert abs(classes.rindex("b") + 1 - near_foot_row) <= 1
    without = block_caster.render([(50.5, agent_col, 0.0)], _room_scene(wall_col))[0]
    top_of_wall = _column_classes(without, CAMERA.width // 2).index("w")
    assert classes.index("w") == top_of_wall  # the wall above the block is where it always was


def test_a_block_taller_than_the_eye_shows_no_top_and_hides_the_wall_below_its_edge(block_caster):
    frame = block_caster.render([(50.5, 40.0, 0.0)], _room_with_a_block(4.0))[0]
    classes = _column_classes(frame, CAMERA.width // 2)
    runs = [classes[0]] + [b for a, b in zip(classes, classes[1:]) if a != b]
    assert "".join(runs) == "cwbf"
    face_top_row = CAMERA.height / 2 - CAMERA.focal_length * (4.0 - CAMERA.eye_height) / 10.0
    assert abs(classes.index("b") - face_top_row) <= 1  # its face alone: the top edge is above the eye
    full = block_caster.render([(50.5, 40.0, 0.0)], _room_with_a_block(CAMERA.wall_height + 2))[0]
    wall = block_caster.render([(50.5, 40.0, 0.0)], _room_scene(50))[0]
    for column in range(CAMERA.width):  # as tall as the walls or taller: a wall (in the block's texture)
        assert _column_classes(full, column).replace("b", "w") == _column_classes(wall, column)


def _block_frames(count, seed):
    """Poses looking over and at blocks: the office (lit, furniture of every height) and a random
    grid of blocks of random heights."""
    from anl_ti.world.office import office_world

    rng = np.random.default_rng(seed)
    bank = make_texture_bank(0)
    office = office_world()
    random = random_world(WorldConfig(), bank, 10, "seen", rng)
    free = random.occupancy == 0
    blocks = free & (rng.random(free.shape) < 0.08)
    heights = np.where(blocks, rng.uniform(0.5, 7.0, free.shape), 0).astype(np.float32)
    random = dataclasses.replace(random, occupancy=np.where(blocks, 1, random.occupancy).astype(np.uint8),
                                 block_height=heights)
    worlds = [office, random]
    world_index = np.arange(count, dtype=np.int32) % len(worlds)
    poses = np.array([(*random_start(worlds[w], 0.25, rng)[0], rng.uniform(0, 2 * np.pi)) for w in world_index])
    return bank, stack_worlds(worlds), poses, world_index


def test_taichi_frames_of_blocks_equal_the_numpy_reference():
    bank, scenes, poses, world_index = _block_frames(40, seed=12)
    assert np.asarray(scenes.block_height).max() > CAMERA.eye_height > np.asarray(scenes.block_height)[
        np.asarray(scenes.block_height) > 0].min()
    frames = shared_ray_caster(0, CAMERA).render(poses, scenes, world_index)
    expected = render_reference(bank.images, CAMERA, poses, scenes, world_index)
    difference = np.abs(frames.astype(np.int16) - expected.astype(np.int16)).max(axis=-1)
    assert (difference > 1).mean() <= MAX_DISAGREEING_SHARE
    # Blocks change the picture: the same poses with every block a full wall look different.
    walls = shared_ray_caster(0, CAMERA).render(poses, scenes._replace(block_height=None), world_index)
    assert (np.abs(walls.astype(np.int16) - frames).max(axis=-1) > 10).mean() > 0.05


def test_light_maps_sample_the_point_lights_and_worlds_share_theirs():
    from anl_ti.world.office import office_world
    from kernels.raycast import LIGHT_MAP_LEVELS, light_maps

    office = office_world()
    scenes = stack_worlds([office, office, office])
    assert np.asarray(scenes.light_map).shape == (1, 71, 71, LIGHT_MAP_LEVELS)  # one map for one lighting
    assert np.array_equal(scenes.light_map_index, [0, 0, 0])
    # At a lattice point the map is the exact sum: ambient + intensity / (1 + d^2 / r^2) over the lights.
    lights = office.lighting.lights
    row, col, level = 30, 12, 2
    height = CAMERA.wall_height * level / (LIGHT_MAP_LEVELS - 1)
    squared = (row - lights[:, 0]) ** 2 + (col - lights[:, 1]) ** 2 + (height - lights[:, 2]) ** 2
    exact = office.lighting.ambient + (lights[:, 3] / (1 + squared / lights[:, 4] ** 2)).sum()
    assert scenes.light_map[0, row, col, level] == pytest.approx(exact, rel=1e-5)
    # Maps made at render time from the lights draw the same frames as the stacked ones.
    rng = np.random.default_rng(3)
    poses = np.array([(*random_start(office, 0.25, rng)[0], rng.uniform(0, 2 * np.pi)) for _ in range(6)])
    caster = shared_ray_caster(0, CAMERA)
    index = np.array([0, 1, 2, 0, 1, 2], np.int32)
    np.testing.assert_array_equal(caster.render(poses, scenes, index),
                                  caster.render(poses, scenes._replace(light_map=None, light_map_index=None), index))
    maps = light_maps([0.5], np.zeros((1, 1, 5), np.float32), [0], (3, 4), CAMERA)
    assert maps.shape == (1, 4, 5, LIGHT_MAP_LEVELS) and np.all(maps == 0.5)  # ambient alone
