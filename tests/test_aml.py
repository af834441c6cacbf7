"""Active Markov Localization: the batched planner against brute force and a plain loop."""
import itertools
import json
import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from anl_ti.methods import aml_planner as aml
from anl_ti.conventions import NUM_ACTIONS, Action, Orientation
from anl_ti.datasets import load_test_set
from anl_ti.envs.maze2d import Maze2D, Maze2DConfig
from anl_ti.filters.maze2d import FusedDepthFilter
from anl_ti.maze import MazeSet
from anl_ti.methods.aml import AMLConfig, ActiveMarkovLocalization
from cli import main
from helpers import random_designs
from reference2d import depth, depth_map, move

THRESHOLD = 1e-5
ONE_ENV = torch.tensor([0])

# Two hypotheses facing east with the same depth ahead (2), the same depth on
# their right (south, 1) and after a step forward (1); only their left (north)
# differs: 2 at A, 1 at B. So only TURN_LEFT separates them in one step.
SEPARABLE = np.array([
    [1, 1, 1, 1, 1, 1, 1],
    [1, 0, 1, 1, 1, 1, 1],
    [1, 0, 0, 1, 0, 0, 1],
    [1, 1, 1, 1, 1, 1, 1],
    [1, 1, 1, 1, 1, 1, 1],
    [1, 1, 1, 1, 1, 1, 1],
    [1, 1, 1, 1, 1, 1, 1],
], dtype=np.uint8)
POSE_A = (2, 1, Orientation.EAST)
POSE_B = (2, 4, Orientation.EAST)


def flat_index(pose, height, width):
    row, col, orientation = pose
    return (orientation * height + row) * width + col


def pose_of(state, height, width):
    orientation, cell = divmod(state, height * width)
    return (cell // width, cell % width, orientation)


def brute_expected_entropy(design, poses, weights, sequence):
    """Enumerate: each candidate's path and observations, group by history, entropy of each group's posterior."""
    groups = {}
    for pose, weight in zip(poses, weights):
        history = []
        for action in sequence:
            pose = move(design, pose, action)
            history.append(depth(design, *pose))
        final = groups.setdefault(tuple(history), {})
        final[pose] = final.get(pose, 0.0) + weight
    expected = 0.0
    for final in groups.values():
        mass = sum(final.values())
        expected += mass * -sum(w / mass * math.log(w / mass) for w in final.values() if w > 0)
    return expected


def world_of(designs):
    depths = torch.from_numpy(np.stack([depth_map(design) for design in designs]))  # (B, O, H, W)
    return aml.depth_world(depths)


def test_depth_world_matches_the_reference_moves():
    rng = np.random.default_rng(1)
    designs = random_designs(3, 7, rng)
    world = world_of(designs)
    _, height, width = designs.shape
    for b, design in enumerate(designs):
        for state in range(world.successors.shape[1]):
            pose = pose_of(state, height, width)
            if design[pose[0], pose[1]]:
                continue
            assert world.observations[b, state] == depth(design, *pose)
            for action in Action:
                assert world.successors[b, state, action] == flat_index(move(design, pose, action), height, width)


def test_expected_entropy_equals_brute_force_enumeration():
    rng = np.random.default_rng(2)
    designs = np.concatenate([random_designs(4, 7, rng), random_designs(2, 7, rng, open_share=0.8)])
    _, height, width = designs.shape
    horizon, count = 3, 6
    states, weights = [], []
    for design in designs:
        free = [s for s in range(4 * height * width) if not design[pose_of(s, height, width)[:2]]]
        chosen = rng.choice(free, size=count, replace=False)
        mass = rng.random(count) * (rng.random(count) > 0.2)  # some padding rows of weight 0
        mass[0] += 0.1
        states.append(chosen)
        weights.append(mass / mass.sum())
    states = torch.tensor(np.array(states))
    weights = torch.tensor(np.array(weights))
    levels = aml.expected_entropies(world_of(designs), torch.arange(len(designs)), states, weights, horizon, first_level=1)
    for depth_of_tree, entropies in enumerate(levels, start=1):
        for b, design in enumerate(designs):
            poses = [pose_of(int(s), height, width) for s in states[b]]
            for index, sequence in enumerate(itertools.product(range(NUM_ACTIONS), repeat=depth_of_tree)):
                expected = brute_expected_entropy(design, poses, weights[b].tolist(), sequence)
                assert entropies[b, index].item() == pytest.approx(expected, abs=1e-9), (b, sequence)


def test_merging_paths_count_as_one_state():
    # Facing a wall one cell ahead and two cells ahead: after FORWARD, FORWARD both stand at the wall.
    design = SEPARABLE
    near, far = (2, 2, Orientation.EAST), (2, 1, Orientation.EAST)
    height, width = design.shape
    states = torch.tensor([[flat_index(near, height, width), flat_index(far, height, width)]])
    (entropies,) = aml.expected_entropies(world_of(design[None]), ONE_ENV, states, torch.tensor([[0.5, 0.5]]), 2)
    forward_twice = Action.FORWARD * NUM_ACTIONS + Action.FORWARD
    assert entropies[0, forward_twice].item() == pytest.approx(0.0, abs=1e-12)
    assert entropies[0, 0].item() == pytest.approx(0.0, abs=1e-12)  # TURN_LEFT first: north depths 1 and 2 differ


def separable_belief():
    height, width = SEPARABLE.shape
    belief = torch.zeros(1, 4 * height * width)
    belief[0, flat_index(POSE_A, height, width)] = 0.5
    belief[0, flat_index(POSE_B, height, width)] = 0.5
    return belief


def test_a_separating_observation_is_preferred():
    world = world_of(SEPARABLE[None])
    belief = separable_belief()
    states, weights = aml.candidates(belief, THRESHOLD)
    (entropies,) = aml.expected_entropies(world, ONE_ENV, states, weights, 1)
    assert entropies[0, Action.TURN_LEFT].item() == pytest.approx(0.0, abs=1e-12)
    for action in (Action.TURN_RIGHT, Action.FORWARD):
        assert entropies[0, action].item() == pytest.approx(math.log(2))
    for ties in (True, False):
        for u in np.linspace(0.0, 0.999, 7):
            config = aml.PlannerConfig(horizon=1, threshold=THRESHOLD, extend_ties=ties)
            assert aml.plan(world, ONE_ENV, belief, torch.tensor([u], dtype=torch.float64), config).tolist() == [[Action.TURN_LEFT]]


def loop_plan(design, poses, weights, horizon, extend, uniform):
    """The planner's rule, one sequence at a time: least expected entropy, then the
    least over one-action extensions, then the uniform picks among the tied."""
    sequences = list(itertools.product(range(NUM_ACTIONS), repeat=horizon))
    scores = [brute_expected_entropy(design, poses, weights, s) for s in sequences]
    tied = [i for i, score in enumerate(scores) if score <= min(scores) + aml.TIE_TOLERANCE]
    if extend:
        further = {i: min(brute_expected_entropy(design, poses, weights, sequences[i] + (a,)) for a in range(NUM_ACTIONS))
                   for i in tied}
        tied = [i for i in tied if further[i] <= min(further.values()) + aml.TIE_TOLERANCE]
    return sequences[tied[min(int(uniform * len(tied)), len(tied) - 1)]]


def filtered_beliefs(size, count, steps, seed):
    """Beliefs of real Maze2D episodes after a few random actions."""
    mazes = load_test_set(size)
    env = Maze2D(Maze2DConfig(size=size, episode_length=steps), count)
    updater = FusedDepthFilter()
    belief = updater.reset(env, env.reset(worlds=MazeSet(mazes.designs[:count], mazes.starts[:count])))
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        actions = torch.from_numpy(rng.integers(NUM_ACTIONS, size=count).astype(np.int32))
        observation, _, _ = env.step(actions)
        belief = updater.step(belief, actions, observation, env)
    return env, belief


@pytest.mark.parametrize("horizon,extend", [(1, True), (2, False), (3, True)])
def test_batched_planner_picks_what_a_plain_loop_picks(horizon, extend):
    env, belief = filtered_beliefs(7, 64, 5, seed=horizon)
    belief = belief.reshape(env.batch_size, -1)  # (B, S)
    counts = (belief > THRESHOLD).sum(dim=1)
    rows = ((counts > 1) & (counts <= 12)).nonzero().squeeze(1)
    assert len(rows) >= 10
    uniforms = torch.from_numpy(np.random.default_rng(horizon).random(len(rows)))
    config = aml.PlannerConfig(horizon=horizon, threshold=THRESHOLD, extend_ties=extend)
    batched = aml.plan(aml.depth_world(env.depths), rows, belief[rows], uniforms, config)
    _, height, width = env.designs.shape
    for k, b in enumerate(rows.tolist()):
        support = (belief[b] > THRESHOLD).nonzero().squeeze(1).tolist()
        poses = [pose_of(s, height, width) for s in support]
        weights = (belief[b, support] / belief[b, support].sum()).double().tolist()
        expected = loop_plan(env.designs[b].numpy(), poses, weights, horizon, extend, uniforms[k].item())
        assert tuple(batched[k].tolist()) == expected, b


def test_planning_in_chunks_changes_nothing(monkeypatch):
    env, belief = filtered_beliefs(7, 48, 4, seed=7)
    belief = belief.reshape(env.batch_size, -1)
    uniforms = torch.from_numpy(np.random.default_rng(0).random(env.batch_size))
    config = aml.PlannerConfig(horizon=2, threshold=THRESHOLD)
    rows = torch.arange(env.batch_size)
    whole = aml.plan(aml.depth_world(env.depths), rows, belief, uniforms, config)
    monkeypatch.setattr(aml, "MAX_PLAN_ELEMENTS", 1)  # one environment per chunk
    assert torch.equal(aml.plan(aml.depth_world(env.depths), rows, belief, uniforms, config), whole)


def fake_env(belief, step, length):
    height, width = SEPARABLE.shape
    depths = torch.from_numpy(depth_map(SEPARABLE))[None]
    return SimpleNamespace(
        depths=depths, batch_size=belief.shape[0], step_count=step,
        config=SimpleNamespace(episode_length=length), belief=belief.reshape(-1, 4, height, width),
    )


def test_gate_and_greediness():
    belief = separable_belief()
    env = fake_env(belief, 0, 10)
    ids = np.arange(1)
    # Two candidates exceed n_m = 1: random actions, the same as the method's random stream.
    gated = ActiveMarkovLocalization(AMLConfig(lookahead=1, greedy=1, max_states=1))
    gated.begin(env, ids, seed=3)
    randoms = [gated.act(fake_env(belief, t, 10), None, env.belief, None).item() for t in range(10)]
    assert randoms == gated._random[0].tolist()
    # n_l = n_g = 2: the plan's second action is taken without re-planning.
    greedy = ActiveMarkovLocalization(AMLConfig(lookahead=2, greedy=2, max_states=5))
    greedy.begin(env, ids, seed=3)
    first = greedy.act(fake_env(belief, 0, 10), None, env.belief, None).item()
    planned = greedy._plans[0].tolist()
    second = greedy.act(fake_env(belief, 1, 10), None, env.belief, None).item()
    assert [first, second] == planned
    # Every best two-action plan separates A and B: it turns left at one of its two steps.
    assert Action.TURN_LEFT in planned


def test_bad_parameters_fail_cleanly():
    runner = CliRunner()
    cases = [
        ["eval", "maze2d", "--method", "aml", "--lookahead", "2", "--greedy", "3"],
        ["eval", "maze2d", "--method", "aml", "--lookahead", "0"],
        ["eval", "maze2d", "--method", "aml", "--max-states", "0"],
        ["eval", "maze2d", "--method", "aml-slow", "--lookahead", "2"],
        ["eval", "maze2d", "--method", "markov", "--ties", "random"],
    ]
    for args in cases:
        result = runner.invoke(main, args)
        assert result.exit_code == 2, (args, result.output)
        assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr


def test_eval_cli_json_keys_match_the_other_methods():
    runner = CliRunner()
    records = []
    for method in (["--method", "markov"], ["--method", "aml-slow"], ["--method", "aml", "--lookahead", "2", "--greedy", "2"]):
        result = runner.invoke(main, ["eval", "maze2d", "-m", "7", "-l", "8", "-n", "20", "--json", *method])
        assert result.exit_code == 0, result.output
        records.append(json.loads(result.stdout))
    assert set(records[0]) == set(records[1]) == set(records[2])
    assert [r["method"] for r in records] == ["markov", "aml-slow", "aml"]
    assert all(0.0 <= r["acc"] <= r["acc_argmax"] <= 1.0 for r in records)
