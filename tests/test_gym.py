"""The Gymnasium adapter: the env checker, seeding, the paper's reward, the vector form against single envs."""
import json

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

import anl_ti.gym as anl_gym  # noqa: E402 (after the skip)
from anl_ti.conventions import Action  # noqa: E402
from anl_ti.envs.maze2d import episode_rngs, numbered_episode_rngs  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

SIZE, LENGTH = 7, 6
BATCH = 5
FRAME_SHAPE = (60, 108, 3)  # a first-person frame: height, width, RGB


def _rollout(env, seed: int, actions, options=None):
    observation, _ = env.reset(seed=seed, options=options)
    beliefs, rewards = [observation["belief"]], []
    for action in actions:
        observation, reward, terminated, truncated, info = env.step(int(action))
        beliefs.append(observation["belief"])
        rewards.append(reward)
    return np.stack(beliefs), np.array(rewards), terminated, truncated, info


def test_check_env_passes_on_maze2d():
    env = gymnasium.make(anl_gym.ENV_IDS["maze2d"], size=SIZE, episode_length=LENGTH, render_mode="rgb_array")
    check_env(env.unwrapped)
    assert env.action_space == gymnasium.spaces.Discrete(3)
    assert env.observation_space["belief"].shape == (4, SIZE, SIZE)
    assert env.observation_space["observation"].dtype == np.int32


@pytest.mark.slow
def test_check_env_passes_on_maze3d():
    env = gymnasium.make(anl_gym.ENV_IDS["maze3d"], episode_length=3, render_mode="rgb_array")
    check_env(env.unwrapped)
    assert env.observation_space["observation"].shape == FRAME_SHAPE


@pytest.mark.slow
def test_check_env_passes_on_the_office_with_the_lights_off():
    env = gymnasium.make(anl_gym.ENV_IDS["office"], lights="off", episode_length=3, render_mode="rgb_array")
    check_env(env.unwrapped)
    observation, info = env.reset(seed=3)
    assert observation["map"].shape == (70, 70) and observation["observation"].shape == FRAME_SHAPE
    from anl_ti.world.office import office_world

    assert np.array_equal(observation["map"], office_world().occupancy)  # a seeded reset is in the office
    vector = gymnasium.make_vec(anl_gym.ENV_IDS["office"], num_envs=2)
    observations, _ = vector.reset(seed=3)
    assert observations["belief"].shape == (2, 4, 70, 70)


def test_same_seed_same_rollout_and_the_papers_reward():
    env = anl_gym.make("maze2d", size=SIZE, episode_length=LENGTH)
    actions = np.random.default_rng(0).integers(3, size=LENGTH)
    first = _rollout(env, 11, actions)
    second = _rollout(env, 11, actions)
    np.testing.assert_array_equal(first[0], second[0])
    np.testing.assert_array_equal(first[1], second[1])
    other = _rollout(env, 12, actions)
    assert not np.array_equal(first[0], other[0])
    beliefs, rewards, terminated, truncated, info = first
    assert terminated and not truncated
    peaks = beliefs[1:].reshape(LENGTH, -1).max(axis=1)
    expected = peaks + np.r_[np.zeros(LENGTH - 1), float(info["acc"])]
    np.testing.assert_allclose(rewards, expected, rtol=1e-6)
    with pytest.raises(Exception):
        env.step(0)  # the episode is over


def test_accurate_episodes_earn_the_bonus():
    # Random actions over 15 steps localize many 7x7 episodes: the last reward is the peak plus 1 exactly there.
    batch, length = 64, 15
    vector = anl_gym.make_vector("maze2d", batch, size=SIZE, episode_length=length)
    vector.reset(seed=0)
    actions = np.random.default_rng(2).integers(3, size=(length, batch))
    for step in range(length):
        observation, reward, terminated, _, info = vector.step(actions[step])
    assert terminated.all() and 0 < info["acc"].sum() < batch
    peaks = observation["belief"].reshape(batch, -1).max(axis=1)
    np.testing.assert_allclose(reward, peaks + info["acc"], rtol=1e-6)
    assert (reward[info["acc"]] == pytest.approx(2.0))


def test_numbered_generators_match_spawned_ones():
    spawned = [rng.integers(1 << 30) for rng in episode_rngs(5, 4)]
    numbered = [rng.integers(1 << 30) for rng in numbered_episode_rngs(5, np.arange(4))]
    assert spawned == numbered


def test_vector_env_agrees_with_single_envs_and_autoresets():
    vector = gymnasium.make_vec(anl_gym.ENV_IDS["maze2d"], num_envs=BATCH, size=SIZE, episode_length=LENGTH)
    assert isinstance(vector, anl_gym.AnlVectorEnv)
    actions = np.random.default_rng(1).integers(3, size=(LENGTH, BATCH))
    observation, _ = vector.reset(seed=7)
    beliefs, rewards = [observation["belief"]], []
    for step in range(LENGTH):
        observation, reward, terminated, truncated, info = vector.step(actions[step])
        beliefs.append(observation["belief"])
        rewards.append(reward)
        assert vector.observation_space.contains(observation)
    assert terminated.all() and not truncated.any()
    beliefs, rewards = np.stack(beliefs, axis=1), np.stack(rewards, axis=1)  # (B, L + 1, ...), (B, L)
    single = anl_gym.make("maze2d", size=SIZE, episode_length=LENGTH)
    for b in range(BATCH):
        single_beliefs, single_rewards, *_ = _rollout(single, 7, actions[:, b], options={"episode_id": b})
        np.testing.assert_allclose(beliefs[b], single_beliefs, atol=1e-6)
        np.testing.assert_allclose(rewards[b], single_rewards, atol=1e-6)
    # NEXT_STEP autoreset: the step after the end starts new episodes, no reward, and ignores the actions.
    observation, reward, terminated, truncated, _ = vector.step(actions[0])
    assert (observation["step"] == 0).all() and not reward.any() and not terminated.any()
    observation, *_ = vector.step(actions[0])
    assert (observation["step"] == 1).all()


def test_observations_are_not_overwritten_by_later_steps():
    vector = anl_gym.make_vector("maze2d", BATCH, size=SIZE, episode_length=LENGTH)
    observation, _ = vector.reset(seed=3)
    kept = observation["belief"].copy()
    for _ in range(3):
        vector.step(np.full(BATCH, Action.FORWARD))
    np.testing.assert_array_equal(observation["belief"], kept)


def test_bad_input_is_refused():
    env = anl_gym.make("maze2d", size=SIZE, episode_length=LENGTH)
    env.reset(seed=0)
    with pytest.raises(anl_gym.AnlError):
        env.step(3)
    with pytest.raises(anl_gym.AnlError):
        env.reset(options={"bogus": 1})
    vector = anl_gym.make_vector("maze2d", 2, size=SIZE, episode_length=LENGTH)
    with pytest.raises(anl_gym.AnlError):
        vector.reset(seed=[1, 2])
    vector.reset(seed=1)
    for actions in ([0, 3], [-1, 0], [0], [0.0, 1.0], [[0, 1]]):
        with pytest.raises(anl_gym.AnlError):
            vector.step(np.array(actions))
    observation, *_ = vector.step(np.array([0, 2], dtype=np.int64))  # any integer type
    assert observation["step"].tolist() == [1, 1]


def test_render_gives_the_episode_frame():
    env = anl_gym.make("maze2d", size=SIZE, episode_length=LENGTH, render_mode="rgb_array")
    env.reset(seed=2)
    first = env.render()
    env.step(int(Action.FORWARD))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape == first.shape
    assert not np.array_equal(first, frame)


def test_cli_bench_gym():
    from click.testing import CliRunner

    from cli import main

    result = CliRunner().invoke(main, ["bench", "gym", "--batch", "4", "-l", "3", "-n", "1", "--json"])
    assert result.exit_code == 0, result.output
    figures = json.loads(result.output)
    assert figures["batch"] == 4 and figures["ratio"] > 0 and figures["ratio_views"] > 0
