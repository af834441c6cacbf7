"""Random furniture in the depth network's training mazes: blocks on free cells only, lower than the walls,
textured from the world's split; the training source furnishes its share and nothing else."""
import numpy as np
import pytest
from click.testing import CliRunner

from anl_ti.conventions import FREE, WALL
from anl_ti.envs.maze3d_spec import scan_worlds as maze3d_scan_worlds
from anl_ti.envs.office_spec import scan_worlds as office_scan_worlds
from anl_ti.errors import AnlError
from anl_ti.runtime import init_taichi
from anl_ti.train.depth_scan import ScanTrainingConfig
from anl_ti.world.furniture import BLOCK_SURFACES, FurnitureConfig, furnish
from cli import main

WORLDS = 4


@pytest.fixture(scope="module")
def source():
    init_taichi()
    return maze3d_scan_worlds("train", WORLDS, 1.0)


def test_blocks_go_on_free_cells_lower_than_the_walls_with_textures_of_the_split(source):
    env = source.env
    env.reset(seed=3)
    world = env.worlds[0]
    config = FurnitureConfig()
    furnished = furnish(world, env.bank, "seen", np.random.default_rng(1), config)
    blocks = furnished.block_height > 0
    assert blocks.any()
    assert (world.occupancy[blocks] == FREE).all() and (furnished.occupancy[blocks] == WALL).all()
    assert np.array_equal(furnished.occupancy[~blocks], world.occupancy[~blocks])  # walls and the rest as they were
    heights = furnished.block_height[blocks]
    assert (heights >= config.min_height).all() and (heights <= config.max_height).all()
    assert heights.max() < env.config.camera.wall_height
    pools = np.concatenate([env.bank.pool(surface, "seen") for surface in BLOCK_SURFACES])
    assert np.isin(furnished.floor_texture[blocks], pools).all() and np.isin(furnished.face_texture[blocks], pools).all()
    assert np.array_equal(furnished.face_texture[~blocks], world.face_texture[~blocks])
    again = furnish(world, env.bank, "seen", np.random.default_rng(1), config)
    assert np.array_equal(again.occupancy, furnished.occupancy) and np.array_equal(again.block_height,
                                                                                   furnished.block_height)


def test_the_training_source_furnishes_its_share_and_validation_none(source):
    rng = np.random.default_rng(0)
    env = source.draw(rng)
    assert all(world.block_height is not None and (world.block_height > 0).any() for world in env.worlds)
    assert np.array_equal(env.scenes.occupancy, np.stack([world.occupancy for world in env.worlds]))
    # every agent starts where it fits: never on a block
    cells = np.floor(env.positions).astype(int)
    assert (env.scenes.occupancy[np.arange(WORLDS), cells[:, 0], cells[:, 1]] == FREE).all()
    plain = maze3d_scan_worlds("train", WORLDS, 0.0).draw(np.random.default_rng(0))
    assert all(world.block_height is None for world in plain.worlds)
    validation = maze3d_scan_worlds("validation", WORLDS, 1.0).draw(np.random.default_rng(0))
    assert all(world.block_height is None for world in validation.worlds)


def test_a_furnished_share_outside_0_1_and_office_furniture_are_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(AnlError, match="furnished share"):
        ScanTrainingConfig(steps=1, furnished=1.5)
    with pytest.raises(AnlError, match="own furniture"):
        office_scan_worlds("train", 1, 0.5)
    result = CliRunner().invoke(main, ["train-perception", "office", "--steps", "1", "--furnished", "0.5"])
    assert result.exit_code != 0 and result.output.count("\n") == 1 and "own furniture" in result.output
    assert not list(tmp_path.iterdir())  # nothing written
