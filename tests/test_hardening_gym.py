"""The Gymnasium adapter's inputs (issue 29): each bad one raises GymInputError (a gymnasium.error.Error and a
ValueError, as the project's AnlError) with one line naming it, and the environment sizes are refused before
anything is allocated."""
import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

import anl_ti.gym as anl_gym  # noqa: E402 (after the skip)
from anl_ti import limits  # noqa: E402
from anl_ti.datasets import load_test_set  # noqa: E402

SIZE, LENGTH, BATCH = 7, 5, 3
TOO_BIG = 2**63


def _refused(call, named: str):
    with pytest.raises(anl_gym.GymInputError) as caught:
        call()
    error = caught.value
    assert isinstance(error, gymnasium.error.Error) and isinstance(error, ValueError)
    message = str(error)
    assert "\n" not in message and named in message, message
    return message


@pytest.fixture
def no_allocation(monkeypatch):
    """The batched environment's construction replaced by a failure: a refusal must come before it."""
    def allocated(*args, **kwargs):
        raise AssertionError("the adapter allocated before refusing")

    monkeypatch.setattr(anl_gym, "init_taichi", allocated)


MAKES = [
    (anl_gym.ENV_IDS["maze3d"], {"num_envs": 10**9}, "memory"),  # grew to 4.9 GB in 6 s
    (anl_gym.ENV_IDS["maze3d"], {"num_envs": TOO_BIG}, "memory"),
    (anl_gym.ENV_IDS["maze2d"], {"num_envs": 10**9}, "memory"),
    (anl_gym.ENV_IDS["maze2d"], {"num_envs": 2.5}, "num_envs"),
    (anl_gym.ENV_IDS["maze2d"], {"num_envs": 0}, "num_envs"),
    (anl_gym.ENV_IDS["maze2d"], {"num_envs": True}, "num_envs"),
    (anl_gym.ENV_IDS["maze2d"], {"num_envs": 2, "episode_length": 10**9}, "episode_length"),
    (anl_gym.ENV_IDS["maze2d"], {"num_envs": 2, "size": 8}, "odd"),
    (anl_gym.ENV_IDS["maze2d"], {"num_envs": 2, "size": limits.MAZE_SIZE_MAX + 2}, "size"),
    (anl_gym.ENV_IDS["office"], {"num_envs": 2, "lights": "dim"}, "lights"),
]


@pytest.mark.parametrize("env_id, kwargs, named", MAKES, ids=[f"{e} {k}" for e, k, _ in MAKES])
def test_bad_sizes_are_refused_before_any_allocation(env_id, kwargs, named, no_allocation):
    _refused(lambda: gymnasium.make_vec(env_id, **kwargs), named)


def test_the_single_env_has_the_clis_bounds(no_allocation):
    _refused(lambda: gymnasium.make(anl_gym.ENV_IDS["maze2d"], episode_length=10**9), "episode_length")
    _refused(lambda: gymnasium.make(anl_gym.ENV_IDS["maze2d"], episode_length=0), "episode_length")
    _refused(lambda: gymnasium.make(anl_gym.ENV_IDS["maze2d"], size=7.0), "size")
    _refused(lambda: gymnasium.make(anl_gym.ENV_IDS["maze3d"], landmarks=7), "landmarks")


@pytest.fixture(scope="module")
def single():
    return anl_gym.make("maze2d", size=SIZE, episode_length=LENGTH)


RESETS = [
    ({"seed": TOO_BIG}, "seed"),  # the CLI refuses it
    ({"seed": -1}, "seed"),
    ({"seed": 1.5}, "seed"),
    ({"seed": 0, "options": {"episode_id": -1}}, "episode_id"),
    ({"seed": 0, "options": {"episode_id": TOO_BIG}}, "episode_id"),
    ({"seed": 0, "options": {"episode_id": "a"}}, "episode_id"),
    ({"seed": 0, "options": {"episode_id": None}}, "episode_id"),
    ({"seed": 0, "options": {"episode_id": 1.5}}, "episode_id"),  # was truncated to 1
    ({"options": {"episode_id": 3}}, "seed"),  # was ignored without a seed
    ({"seed": 0, "options": "notadict"}, "options must be a dict"),
    ({"seed": 0, "options": {"worlds": "x"}}, "options['worlds']"),
    ({"seed": 0, "options": {"bogus": 1, 2: 3}}, "unknown reset options"),
]


@pytest.mark.parametrize("kwargs, named", RESETS, ids=[repr(k) for k, _ in RESETS])
def test_bad_reset_arguments_are_refused(single, kwargs, named):
    _refused(lambda: single.reset(**kwargs), named)


def test_worlds_must_be_one_per_environment_and_not_beside_episode_ids(single):
    worlds = load_test_set(SIZE)
    _refused(lambda: single.reset(options={"worlds": worlds.subset(2)}), "1 episodes")
    _refused(lambda: single.reset(seed=0, options={"worlds": worlds.subset(1), "episode_id": 2}), "worlds")
    observation, _ = single.reset(options={"worlds": worlds.subset(1)})
    assert observation["step"] == 0


def test_good_resets_still_play_the_numbered_episode(single):
    first, _ = single.reset(seed=4, options={"episode_id": np.int64(2)})
    again, _ = single.reset(seed=4, options={"episode_id": 2})
    np.testing.assert_array_equal(first["belief"], again["belief"])


VECTOR_IDS = [[0, 1], [0, 1, -1], [0, 1, 2**64], [0.5, 1, 2], ["a", "b", "c"], 7]


@pytest.mark.parametrize("ids", VECTOR_IDS, ids=repr)
def test_bad_vector_episode_ids_are_refused(ids):
    vector = anl_gym.make_vector("maze2d", BATCH, size=SIZE, episode_length=LENGTH)
    _refused(lambda: vector.reset(seed=0, options={"episode_ids": ids}), "episode_ids")
    _refused(lambda: vector.reset(seed=TOO_BIG), "seed")
    _refused(lambda: vector.reset(seed=0, options=[1]), "options")
    vector.reset(seed=0, options={"episode_ids": [4, 5, 6]})
