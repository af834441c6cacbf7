"""The pipeline's interfaces: Maze2D's pieces satisfy them, the fused filter equals the composed one,
the metrics of each env kind, the spec registry, and the checkpoint format's env and architecture."""
import numpy as np
import pytest
import torch

import reference2d as ref
from anl_ti.conventions import NUM_ACTIONS, WALL, Action
from anl_ti.envs.maze2d import Maze2D, Maze2DConfig
from anl_ti.envs.registry import ENV_NAMES, env_spec
from anl_ti.errors import AnlError
from anl_ti.filters.maze2d import FusedDepthFilter, Maze2DFilter
from anl_ti.maze import MazeSet, generate_maze_set
from anl_ti.methods.aml import AML_FAST, ActiveMarkovLocalization
from anl_ti.methods.anl import PolicyAgent
from anl_ti.methods.markov import MarkovLocalization
from anl_ti.methods.optimal_batch import OptimalConfig, OptimalLocalization
from anl_ti.metrics import maze2d_metrics, maze3d_metrics
from anl_ti.models.checkpoint import LEGACY_FORMAT, LEGACY_VERSION, load_policy, read_checkpoint, save_checkpoint
from anl_ti.models.policy2d import Policy2D
from anl_ti.perception.depth import DepthPerception
from anl_ti.pipeline import (
    BeliefPeaks, BeliefUpdater, Environment, Filter, Method, Perception, PerceptionFilter, Policy, belief_peaks,
    flat_state_index, policy_inputs, run_policy, start_history,
)
from helpers import random_designs, random_free_poses

MAZE2D = env_spec("maze2d")


def open_grids(count, size, seed):
    """Random open grids with a wall border: many states share a depth, and dead ends block FORWARD."""
    rng = np.random.default_rng(seed)
    designs = random_designs(count, size, rng, open_share=0.7)
    return MazeSet(designs, random_free_poses(designs, rng).astype(np.int64))


def test_maze2d_pieces_satisfy_the_protocols():
    env = Maze2D(Maze2DConfig(size=7, episode_length=3), batch_size=2)
    assert isinstance(env, Environment)
    assert isinstance(DepthPerception(), Perception)
    assert isinstance(Maze2DFilter(), Filter)
    assert isinstance(FusedDepthFilter(), BeliefUpdater)
    assert isinstance(PerceptionFilter(DepthPerception(), Maze2DFilter()), BeliefUpdater)
    assert isinstance(Policy2D(7, 3), Policy)
    methods = [MarkovLocalization(), ActiveMarkovLocalization(AML_FAST), PolicyAgent(Policy2D(7, 3)),
               OptimalLocalization(OptimalConfig())]
    assert all(isinstance(method, Method) for method in methods)
    assert not isinstance(object(), Environment) and not isinstance(DepthPerception(), Filter)


def test_environment_contract():
    mazes = generate_maze_set(9, 6, "kruskal", 2)
    env = Maze2D(Maze2DConfig(size=9, episode_length=4), batch_size=6)
    observation = env.reset(worlds=mazes)
    assert env.step_count == 0 and env.maps.shape == (6, 9, 9) and env.maps.dtype == torch.uint8
    assert torch.equal(env.maps, torch.from_numpy(mazes.designs))
    rng = np.random.default_rng(0)
    for step in range(1, 5):
        states = env.true_states()
        assert states.shape == (6, 3) and states.dtype == torch.int64
        assert observation.tolist() == [ref.depth(d, *s) for d, s in zip(mazes.designs, states.tolist())]
        actions = torch.from_numpy(rng.integers(NUM_ACTIONS, size=6))
        moved = [ref.move(d, s, Action(int(a))) for d, s, a in zip(mazes.designs, states.tolist(), actions)]
        observation, done, info = env.step(actions)
        assert env.step_count == step and done.dtype == torch.bool and done.shape == (6,)
        assert done.tolist() == [step == 4] * 6
        assert env.true_states().tolist() == [list(m) for m in moved] and info["step"] == step


def test_perception_contract():
    worlds = open_grids(5, 9, 3)
    env = Maze2D(Maze2DConfig(size=9, episode_length=2), batch_size=5)
    observation = env.reset(worlds=worlds)
    perception = DepthPerception()
    known = env.known_map(perception.setting)
    perception.begin(known)
    likelihood = perception.likelihood(observation, known)
    assert likelihood.shape == (5, 4, 9, 9) and likelihood.dtype == torch.float32
    assert bool((likelihood >= 0).all()) and bool((likelihood * (env.maps == WALL).unsqueeze(1) == 0).all())
    for b in range(5):
        np.testing.assert_array_equal(likelihood[b].numpy(), ref.likelihood(ref.depth_map(worlds.designs[b]), int(observation[b])))


@pytest.mark.parametrize("worlds", [generate_maze_set(7, 16, "eller", 4), generate_maze_set(9, 16, "kruskal", 5),
                                    open_grids(16, 9, 6)], ids=["eller7", "kruskal9", "open9"])
def test_composed_perception_and_filter_equal_the_fused_kernel(worlds):
    """The unfused path (one-hot likelihood, transition, correction) gives the fused kernel's beliefs and peaks."""
    length, batch, size = 12, len(worlds), worlds.size
    envs = [Maze2D(Maze2DConfig(size=size, episode_length=length), batch) for _ in range(2)]
    fused, composed = FusedDepthFilter(), PerceptionFilter(DepthPerception(), Maze2DFilter())
    beliefs = [fused.reset(envs[0], envs[0].reset(worlds=worlds)), composed.reset(envs[1], envs[1].reset(worlds=worlds))]
    rng = np.random.default_rng(size)
    for _ in range(length + 1):
        np.testing.assert_allclose(beliefs[0].numpy(), beliefs[1].numpy(), rtol=1e-5, atol=1e-7)
        fused_peaks, composed_peaks = fused.peaks(beliefs[0]), composed.peaks(beliefs[1])
        assert torch.equal(fused_peaks.state.long(), composed_peaks.state)
        np.testing.assert_allclose(fused_peaks.value.numpy(), composed_peaks.value.numpy(), rtol=1e-5)
        if envs[0].step_count == length:
            break
        actions = torch.from_numpy(rng.integers(NUM_ACTIONS, size=batch).astype(np.int32))
        for k, (env, updater) in enumerate(zip(envs, (fused, composed))):
            observation, _, _ = env.step(actions)
            beliefs[k] = updater.step(beliefs[k], actions, observation, env)
    assert torch.equal(envs[0].true_states(), envs[1].true_states())


def test_filter_never_nan_and_falls_back():
    worlds = open_grids(3, 7, 8)
    env = Maze2D(Maze2DConfig(size=7, episode_length=2), batch_size=3)
    env.reset(worlds=worlds)
    belief_filter = Maze2DFilter()
    walls = (env.maps == WALL).unsqueeze(1).expand(-1, 4, -1, -1)
    likelihood = torch.ones(3, 4, 7, 7) * ~walls
    likelihood[1] = 0.0  # nothing explains it: the uniform prior
    belief = belief_filter.reset(env, likelihood)
    assert not torch.isnan(belief).any() and bool((belief[walls] == 0).all())
    np.testing.assert_allclose(belief.sum(dim=(1, 2, 3)).numpy(), 1.0, rtol=1e-5)
    free = (~walls[1]).float()
    assert torch.allclose(belief[1], free / free.sum()) and torch.allclose(belief[0], belief[0].max() * (~walls[0]))
    ruled_out = torch.zeros(3, 4, 7, 7)
    ruled_out[:, 0][~walls[:, 0]] = 1.0
    elsewhere = (torch.ones(3, 4, 7, 7) * ~walls)
    elsewhere[:, 0] = 0.0  # after a FORWARD the mass stays in plane 0, where the likelihood is 0
    after = belief_filter.step(ruled_out, torch.full((3,), int(Action.FORWARD)), elsewhere, env)
    assert torch.allclose(after, elsewhere / elsewhere.sum(dim=(1, 2, 3), keepdim=True))


def test_fused_peaks_are_those_of_its_belief_and_an_older_belief_is_safe_to_pass():
    worlds = generate_maze_set(7, 8, "eller", 9)
    env = Maze2D(Maze2DConfig(size=7, episode_length=3), batch_size=8)
    updater = FusedDepthFilter()
    first = updater.reset(env, env.reset(worlds=worlds))
    peaks, expected = updater.peaks(first), belief_peaks(first)
    assert torch.equal(peaks.state.long(), expected.state) and torch.allclose(peaks.value, expected.value)
    kept = first.clone()
    actions = torch.full((8,), int(Action.TURN_LEFT), dtype=torch.int32)
    observation, _, _ = env.step(actions)
    updater.step(first, actions, observation, env)
    # `first` is the buffer the next step writes: passing it again must read its old content.
    observation, _, _ = env.step(actions)
    again = updater.step(first, actions, observation, env)
    perception = DepthPerception()
    known = env.known_map(perception.setting)
    perception.begin(known)
    assert torch.allclose(again, Maze2DFilter().step(kept, actions, perception.likelihood(observation, known), env),
                          rtol=1e-5, atol=1e-7)


def test_maze2d_metrics():
    belief = torch.zeros(3, 4, 5, 5)
    belief[0, 1, 2, 3] = 1.0  # certain, on the true state
    belief[1, 1, 2, 3] = 0.5  # argmax right (the first of equal maxima), not certain
    belief[1, 2, 2, 3] = 0.5
    belief[2, 0, 1, 1] = 1.0  # certain, elsewhere
    true_states = torch.tensor([[2, 3, 1], [2, 3, 1], [2, 3, 1]])
    metrics = maze2d_metrics(true_states, belief, belief_peaks(belief))
    assert metrics["acc"].tolist() == [True, False, False]
    assert metrics["acc_argmax"].tolist() == [True, True, False]
    assert metrics["certain"].tolist() == [True, False, True]


def test_maze3d_metrics_argmax_and_within_one_cell():
    height, width = 8, 9
    belief = torch.full((6, 4, height, width), 0.001)
    belief[:, 2, 4, 5] = 0.5  # every argmax: row 4, col 5, orientation 2
    truths = torch.tensor([
        [4, 5, 2],  # exact
        [5, 6, 2],  # diagonal neighbour
        [3, 5, 2],  # above
        [6, 5, 2],  # two rows off
        [4, 5, 3],  # the cell, wrong orientation
        [4, 3, 2],  # two columns off
    ])
    metrics = maze3d_metrics(truths, belief, belief_peaks(belief))
    assert metrics["acc"].tolist() == [True, False, False, False, False, False]
    assert metrics["acc_within1"].tolist() == [True, True, True, False, False, False]
    peaks = BeliefPeaks(torch.ones(2), flat_state_index(torch.tensor([[0, 0, 0], [7, 8, 3]]), height, width))
    at_corners = maze3d_metrics(torch.tensor([[0, 0, 0], [7, 8, 3]]), belief[:2], peaks)
    assert at_corners["acc"].tolist() == [True, True]


def test_policy_inputs_and_the_agent_use_the_one_policy_call():
    torch.manual_seed(0)
    worlds = generate_maze_set(7, 4, "eller", 1)
    env = Maze2D(Maze2DConfig(size=7, episode_length=3), batch_size=4)
    observation = env.reset(worlds=worlds)
    belief = FusedDepthFilter().reset(env, observation)
    policy = Policy2D(7, 3)
    inputs = policy_inputs(env, belief, observation, start_history(4))
    assert inputs.time_step.tolist() == [1, 1, 1, 1] and inputs.maps is env.maps
    logits, value = run_policy(policy, inputs)
    direct, _ = policy(belief, env.designs, start_history(4), observation.long(), torch.ones(4, dtype=torch.long))
    assert torch.equal(logits, direct) and value.shape == (4, 1)
    agent = PolicyAgent(policy)
    agent.begin(env, np.arange(4), seed=0)
    assert torch.equal(agent.act(env, observation, belief, {}), logits.argmax(dim=1).to(torch.int32))


def test_spec_registry_and_cli_choice():
    assert ENV_NAMES == ("maze2d", "maze3d", "office") and MAZE2D.name == "maze2d" and MAZE2D.architecture == "policy2d"
    maze3d = env_spec("maze3d", landmarks=10, textures="unseen", perception="render")
    assert maze3d.name == "maze3d" and maze3d.reported == ("acc", "acc_within1", "mean_entropy_final")
    with pytest.raises(AnlError, match="landmarks"):
        env_spec("maze3d", landmarks=3)
    with pytest.raises(AnlError, match="landmarks"):
        env_spec("maze2d", landmarks=5)
    with pytest.raises(AnlError, match="architecture"):
        env_spec("maze2d", arch="nonesuch")
    assert env_spec("maze2d", arch="hypotheses2d").architecture == "hypotheses2d"
    assert MAZE2D.reported_metrics[0] == "acc"
    assert isinstance(MAZE2D.updater(), FusedDepthFilter)
    office = env_spec("office", lights="off", perception="hog")
    assert office.name == "office" and office.policy_envs == ("maze3d",) and office.reported == maze3d.reported
    with pytest.raises(AnlError, match="lights"):
        env_spec("office", lights="dim")
    with pytest.raises(AnlError, match="unknown environment"):
        env_spec("mansion")


def test_checkpoints_name_their_env_and_architecture(tmp_path):
    model = Policy2D(7, 3).state_dict()
    legacy = tmp_path / "legacy.pt"
    torch.save({"format": LEGACY_FORMAT, "version": LEGACY_VERSION, "size": 7, "episode_length": 3, "model": model}, legacy)
    content = read_checkpoint(legacy)
    assert (content["env"], content["architecture"]) == ("maze2d", "policy2d")
    load_policy(legacy, MAZE2D, 7, 3)
    foreign = tmp_path / "foreign.pt"
    save_checkpoint(foreign, {"env": "maze3d", "architecture": "policy3d", "size": 7, "episode_length": 3, "model": model})
    with pytest.raises(AnlError, match="trained on maze3d, but maze2d"):
        load_policy(foreign, MAZE2D, 7, 3)


def test_an_observation_no_state_explains_gives_the_uniform_prior_on_both_paths():
    worlds = generate_maze_set(7, 4, "eller", 10)
    env = Maze2D(Maze2DConfig(size=7, episode_length=2), batch_size=4)
    observation = env.reset(worlds=worlds)
    fused, composed = FusedDepthFilter(), PerceptionFilter(DepthPerception(), Maze2DFilter())
    beliefs = [fused.reset(env, observation), composed.reset(env, observation)]
    actions = torch.full((4,), int(Action.TURN_LEFT), dtype=torch.int32)
    env.step(actions)
    unexplained = torch.full((4,), 7 - 1, dtype=torch.int32)  # inside a wall border no depth reaches m - 1
    after = [fused.step(beliefs[0], actions, unexplained, env), composed.step(beliefs[1], actions, unexplained, env)]
    free = (env.maps != WALL).unsqueeze(1).expand(-1, 4, -1, -1).float()
    prior = free / free.sum(dim=(1, 2, 3), keepdim=True)
    assert torch.allclose(after[0], prior) and torch.allclose(after[1], prior)
    assert torch.equal(fused.peaks(after[0]).state.long(), composed.peaks(after[1]).state)
