"""Maze2D environment and its filter: support of the true pose, fall-backs, determinism, rewards."""
import numpy as np
import pytest
import torch

import reference2d as ref
from anl_ti.conventions import NUM_ACTIONS, Action
from anl_ti.envs.maze2d import Maze2D, Maze2DConfig
from anl_ti.envs.registry import env_spec
from anl_ti.errors import AnlError
from anl_ti.evaluate import EvalConfig, evaluate
from anl_ti.filters.maze2d import FusedDepthFilter, uniform_prior
from anl_ti.maze import MazeSet, generate_maze_set
from anl_ti.methods.markov import MarkovLocalization
from anl_ti.metrics import step_reward
from anl_ti.train.objectives import FINAL_REWARD, REWARDS, final_reward, take_step, true_state_mass
from anl_ti.pipeline import flat_state_index

MAZE2D = env_spec("maze2d")


@pytest.mark.parametrize("size", [7, 15])
def test_true_pose_never_leaves_the_support(size):
    length = 25
    env = Maze2D(Maze2DConfig(size=size, episode_length=length), batch_size=32)
    updater = FusedDepthFilter()
    belief = updater.reset(env, env.reset(seed=1))
    rng = np.random.default_rng(2)
    for _ in range(length):
        index = flat_state_index(env.true_states(), size, size)
        assert torch.all(belief.reshape(32, -1).gather(1, index[:, None]) > 0)
        np.testing.assert_allclose(belief.sum(dim=(1, 2, 3)).numpy(), 1.0, atol=1e-5)
        actions = torch.from_numpy(rng.integers(NUM_ACTIONS, size=32))
        observation, _, info = env.step(actions)
        belief = updater.step(belief, actions, observation, env)


def test_first_update_equals_reference():
    mazes = generate_maze_set(7, 8, "kruskal", 5)
    env = Maze2D(Maze2DConfig(size=7, episode_length=3), batch_size=8)
    observation = env.reset(worlds=mazes)
    belief = FusedDepthFilter().reset(env, observation)
    prior = uniform_prior(torch.from_numpy(mazes.designs)).numpy()
    for b in range(8):
        seen = ref.depth(mazes.designs[b], *mazes.starts[b])
        assert observation[b] == seen
        lik = ref.likelihood(ref.depth_map(mazes.designs[b]), seen)
        np.testing.assert_allclose(belief[b].numpy(), ref.correction(prior[b], lik, mazes.designs[b]), rtol=1e-5)


def test_observation_ruled_out_falls_back_to_the_likelihood():
    """A belief that excludes the true pose (possible with noise) must not give NaN."""
    mazes = generate_maze_set(7, 1, "eller", 3)
    env = Maze2D(Maze2DConfig(size=7, episode_length=2), batch_size=1)
    updater = FusedDepthFilter()
    updater.reset(env, env.reset(worlds=mazes))
    design = mazes.designs[0]
    seen_next = ref.depth(design, *ref.move(design, env.true_states()[0].tolist(), Action.TURN_LEFT))
    # A state whose mass, after the turn, is at a state that cannot see `seen_next`.
    wrong = [(r, c, o) for o in range(4) for r in range(7) for c in range(7)
             if design[r, c] == 0 and ref.depth(design, *ref.move(design, (r, c, o), Action.TURN_LEFT)) != seen_next]
    ruled_out = torch.zeros(1, 4, 7, 7)
    r, c, o = wrong[0]
    ruled_out[0, o, r, c] = 1.0
    actions = torch.tensor([Action.TURN_LEFT])
    observation, _, _ = env.step(actions)
    belief = updater.step(ruled_out, actions, observation, env)
    lik = ref.likelihood(ref.depth_map(mazes.designs[0]), int(observation[0]))
    np.testing.assert_allclose(belief[0].numpy(), lik / lik.sum(), rtol=1e-5)


def test_same_seed_same_rollout_and_batch_independence():
    mazes = generate_maze_set(7, 40, "eller", 9)
    results = [
        evaluate(MAZE2D, MarkovLocalization(), mazes, EvalConfig(episode_length=10, episodes=40, seed=4, batch_size=batch))
        for batch in (40, 40, 7)
    ]
    assert results[0].acc == results[1].acc == results[2].acc
    assert results[0].metrics["acc_argmax"] == results[2].metrics["acc_argmax"]
    other = evaluate(MAZE2D, MarkovLocalization(), mazes, EvalConfig(episode_length=10, episodes=40, seed=5))
    env_a, env_b = (Maze2D(Maze2DConfig(size=7, episode_length=4), 5) for _ in range(2))
    belief_a = FusedDepthFilter().reset(env_a, env_a.reset(seed=11))
    belief_b = FusedDepthFilter().reset(env_b, env_b.reset(seed=11))
    assert torch.equal(env_a.designs, env_b.designs) and torch.equal(belief_a, belief_b)
    assert other.metrics != results[0].metrics or other.mean_steps != results[0].mean_steps


def test_reward_is_max_belief_plus_one_when_accurate_at_the_end():
    env = Maze2D(Maze2DConfig(size=7, episode_length=3), batch_size=16)
    updater = FusedDepthFilter()
    belief = updater.reset(env, env.reset(seed=0))
    for step in range(3):
        actions = torch.full((16,), int(Action.FORWARD))
        observation, done, _ = env.step(actions)
        belief = updater.step(belief, actions, observation, env)
        accurate = MAZE2D.measure(env, updater, belief)["acc"] if bool(done.all()) else None
        reward = step_reward(updater.peaks(belief).value, accurate)
        expected = belief.reshape(16, -1).max(dim=1).values + (accurate.float() if step == 2 else 0)
        np.testing.assert_allclose(reward.numpy(), expected.numpy(), rtol=1e-6)
        # Without the step rewards (anl train --final-reward) only the accurate end pays.
        final = final_reward(reward, accurate)
        assert torch.equal(final, accurate.float() if step == 2 else torch.zeros(16))
        assert bool(done.all()) == (step == 2)
    with pytest.raises(AnlError):
        env.step(torch.zeros(16, dtype=torch.int32))


def test_each_reward_pays_what_it_says_on_the_same_rollout():
    """take_step's rewards on one seeded rollout: the belief's max (the paper's), its mass at the true state
    over the episode's length, or the accurate end alone, each with the 1 of an accurate end."""
    paid = {}
    for reward in REWARDS:
        env = Maze2D(Maze2DConfig(size=7, episode_length=4), batch_size=16)
        updater = FusedDepthFilter()
        belief = updater.reset(env, env.reset(seed=4))
        rng = np.random.default_rng(5)
        steps = []
        for step in range(4):
            actions = torch.from_numpy(rng.integers(NUM_ACTIONS, size=16)).to(torch.int32)
            observation, belief, value, accurate = take_step(MAZE2D, env, updater, belief, actions, reward)
            at_truth = belief.reshape(16, -1).gather(1, flat_state_index(env.true_states(), 7, 7)[:, None]).squeeze(1)
            steps.append((value, at_truth, belief.reshape(16, -1).max(dim=1).values, accurate))
        paid[reward] = steps
    for (paper, at_truth, peak, accurate), (true, *_), (final, *_) in zip(*(paid[name] for name in REWARDS)):
        end = accurate.float() if accurate is not None else torch.zeros(16)
        torch.testing.assert_close(paper, peak + end)
        torch.testing.assert_close(true, at_truth / 4 + end)  # the mass over the episode's 4 steps
        assert torch.equal(final, end)
    # Maze2D's depth filter is exact, so the true state holds the max there; a belief that peaks elsewhere:
    class Posed:
        def true_states(self):
            return torch.tensor([[2, 3, 1], [1, 1, 0]])

    belief = torch.zeros(2, 4, 7, 7)
    belief[0, 1, 2, 3], belief[0, 0, 5, 5] = 0.25, 0.75  # the truth holds 0.25, the peak is elsewhere
    belief[1, 0, 1, 1] = 1.0
    assert true_state_mass(Posed(), belief).tolist() == [0.25, 1.0]
    env = Maze2D(Maze2DConfig(size=7, episode_length=4), batch_size=2)
    updater = FusedDepthFilter()
    belief = updater.reset(env, env.reset(seed=4))
    with pytest.raises(AnlError, match="unknown reward"):
        take_step(MAZE2D, env, updater, belief, torch.zeros(2, dtype=torch.int32), "belief")
    assert FINAL_REWARD in REWARDS


def test_reset_rejects_a_maze_without_a_wall_border():
    mazes = generate_maze_set(7, 1, "eller", 0)
    designs = mazes.designs.copy()
    designs[0, 0, 1] = 0
    env = Maze2D(Maze2DConfig(size=7, episode_length=2), 1)
    with pytest.raises(AnlError, match="border"):
        env.reset(worlds=MazeSet(designs, mazes.starts))
