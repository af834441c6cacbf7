import numpy as np
import pytest
import torch

from anl_ti.datasets import load_maze3d_designs
from anl_ti.envs.maze3d import Maze3D, Maze3DConfig, disc_hits_wall
from anl_ti.errors import AnlError
from anl_ti.world.test_worlds import EPISODES_PER_WORLD, TEST_EPISODES, test_episode_set, test_episodes, test_worlds
from anl_ti.world.textures import make_texture_bank

RADIUS = Maze3DConfig().agent_radius


def _textures(world):
    """(wall, floor, ceiling, landmark textures) of a world."""
    return (world.wall_texture, int(world.floor_texture[0, 0]), int(world.ceiling_texture[0, 0]),
            tuple(lm.texture for lm in world.landmarks))


@pytest.mark.parametrize("landmarks", [0, 5, 10])
def test_test_worlds_are_the_shipped_designs_rebuilt_the_same_way_every_time(landmarks):
    designs = load_maze3d_designs("test").designs
    worlds = test_worlds("seen", landmarks)
    assert len(worlds) == len(designs) == 20
    again = test_worlds("seen", landmarks)
    for world, other, design in zip(worlds, again, designs):
        assert np.array_equal(world.design, design) and len(world.landmarks) == landmarks
        assert _textures(world) == _textures(other) and world.landmarks == other.landmarks
        assert np.array_equal(world.face_texture, other.face_texture)
    assert len({_textures(w)[:3] for w in worlds}) > 1  # the worlds differ from each other


@pytest.mark.parametrize("landmarks", [0, 10])
def test_the_unseen_test_worlds_differ_on_every_surface(landmarks):
    bank = make_texture_bank(0)
    for seen, unseen in zip(test_worlds("seen", landmarks), test_worlds("unseen", landmarks)):
        assert seen.landmarks == () or [lm.face for lm in seen.landmarks] == [lm.face for lm in unseen.landmarks]
        for surface, a, b in zip(("wall", "floor", "ceiling"), _textures(seen)[:3], _textures(unseen)[:3]):
            assert a in bank.pool(surface, "seen") and b in bank.pool(surface, "unseen")
        assert set(_textures(seen)[3]) <= set(bank.pool("landmark", "seen").tolist())
        assert set(_textures(unseen)[3]) <= set(bank.pool("landmark", "unseen").tolist())


def test_any_designs_become_test_worlds_seeded_as_the_shipped_ones():
    shipped = load_maze3d_designs("test").designs
    given = test_worlds("unseen", 5, designs=shipped)
    assert [_textures(w) for w in given] == [_textures(w) for w in test_worlds("unseen", 5)]
    own = test_worlds("unseen", 5, designs=shipped[[3, 4]])
    again = test_worlds("unseen", 5, designs=shipped[[3, 4]])
    assert np.array_equal(own[0].design, shipped[3])
    assert [_textures(w) for w in own] == [_textures(w) for w in again]
    for bad, message in [(shipped[0], "designs"), (np.zeros((2, 15, 15)), "designs")]:
        with pytest.raises(AnlError, match=message):
            test_worlds("seen", 5, designs=bad)
    with pytest.raises(AnlError, match="landmarks"):
        test_worlds("seen", 7)
    with pytest.raises(AnlError, match="split"):
        test_worlds("training", 5)


def test_1000_test_episodes_are_50_feasible_starts_in_each_world():
    worlds = test_worlds("seen", 10)
    episodes = test_episodes(worlds)
    assert len(episodes) == TEST_EPISODES
    assert np.array_equal(np.bincount(episodes.world_index), np.full(20, EPISODES_PER_WORLD))
    assert np.array_equal(episodes.world_index, episodes.episode_ids % 20)
    occupancy = np.stack([w.occupancy for w in worlds])
    assert not disc_hits_wall(occupancy, episodes.world_index, episodes.starts[:, :2], RADIUS).any()
    orientations = episodes.starts[:, 2]
    assert set(orientations.tolist()) == {0.0, 1.0, 2.0, 3.0}
    assert np.all(np.bincount(orientations.astype(int)) > 200)  # uniform: 250 expected each
    # Positions are continuous, not cell centres, and spread over the whole grid.
    assert len(np.unique(episodes.starts[:, :2] % 1)) > 1900
    assert episodes.starts[:, :2].min() < 10 and episodes.starts[:, :2].max() > 60


def test_starts_depend_only_on_seed_and_episode():
    worlds = test_worlds("seen", 5)
    every = test_episodes(worlds, seed=3)
    first = test_episodes(worlds, count=7, seed=3)
    assert np.array_equal(first.starts, every.starts[:7]) and np.array_equal(first.world_index, every.world_index[:7])
    # Starts do not depend on the textures or landmarks either, only on the design.
    assert np.array_equal(test_episodes(test_worlds("unseen", 0), seed=3).starts, every.starts)
    assert not np.array_equal(test_episodes(worlds, seed=4).starts, every.starts)
    with pytest.raises(AnlError, match="episode"):
        test_episodes(worlds, count=0)


def test_an_episode_set_resets_as_its_episodes_and_slices_without_changing_them():
    episodes = test_episode_set("seen", 5, count=6, seed=3)
    assert len(episodes) == 6 and episodes.size == 70
    whole, part = Maze3D(Maze3DConfig(), 6), Maze3D(Maze3DConfig(), 2)
    whole.reset(worlds=episodes)
    part.reset(worlds=episodes[2:4])
    assert torch.equal(whole.true_states()[2:4], part.true_states())
    assert whole.worlds[0] is whole.worlds[0] and whole.worlds[0] is episodes.worlds[0]
    forward = torch.full((6,), 2)
    whole.step(forward)
    part.step(forward[:2])
    # Motion noise is drawn per episode id, so episodes 2 and 3 move alike in either batch.
    assert np.allclose(whole.positions[2:4], part.positions)
    with pytest.raises(AnlError, match="episode set"):
        whole.reset(seed=1, worlds=episodes)
