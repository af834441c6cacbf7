"""The exact planner against brute force on small mazes, and as a Maze2D method."""
import itertools
import json
from fractions import Fraction

import numpy as np
import pytest
from click.testing import CliRunner

from anl_ti.bench.optimal import ReferenceDFS
from anl_ti.conventions import FREE, NUM_ORIENTATIONS, Action
from anl_ti.envs.maze2d import Maze2D, Maze2DConfig
from anl_ti.filters.maze2d import FusedDepthFilter
from anl_ti.metrics import maze2d_metrics
from anl_ti.errors import AnlError
from anl_ti.maze import MazeSet, eller_design
from anl_ti.methods.optimal import ExactPlanner, depth_map, states_of
from anl_ti.methods.optimal_batch import BatchOptimalPlanner, OptimalConfig, OptimalLocalization, teacher_labels
from cli import main
from helpers import random_designs
from reference2d import depth, depth_map as reference_depth_map, move

# A straight corridor is mirror symmetric: the two ends facing inwards can never be told apart.
CORRIDOR = np.array([[1] * 7, [1, 0, 0, 0, 0, 0, 1], [1] * 7], dtype=np.uint8)
# A small room with a notch: not symmetric, so every start can be localised given time.
NOTCHED_ROOM = np.array(
    [[1, 1, 1, 1, 1], [1, 0, 0, 0, 1], [1, 0, 1, 0, 1], [1, 0, 0, 0, 1], [1, 0, 0, 1, 1], [1, 1, 1, 1, 1]],
    dtype=np.uint8,
)
HORIZON = 5  # brute force enumerates 3^HORIZON action sequences


def small_designs():
    rng = np.random.default_rng(4)
    return [CORRIDOR, NOTCHED_ROOM, eller_design(5, rng), eller_design(5, rng), *random_designs(3, 6, rng, open_share=0.6)]


def flat(design, pose):
    row, col, orientation = pose
    return (orientation * design.shape[0] + row) * design.shape[1] + col


def free_poses(design):
    return [(int(row), int(col), o) for o in range(NUM_ORIENTATIONS) for row, col in zip(*np.nonzero(design == FREE))]


def poses_observing(design, observed):
    return [pose for pose in free_poses(design) if depth(design, *pose) == observed]


def children(design, poses, action):
    """The hypotheses after `action`, grouped by the depth they observe (plain Python)."""
    groups = {}
    for pose in poses:
        after = move(design, pose, action)
        groups.setdefault(depth(design, *after), []).append(after)
    return list(groups.values())


def adaptive_value(design, poses, steps):
    """Exhaustive enumeration of adaptive policies: the best probability of ending certain (exact)."""
    if len(set(poses)) == 1:
        return Fraction(1)
    if steps == 0:
        return Fraction(0)
    return max(action_value(design, poses, action, steps) for action in Action)


def action_value(design, poses, action, steps):
    return sum(
        Fraction(len(group), len(poses)) * adaptive_value(design, group, steps - 1) for group in children(design, poses, action)
    )


def worst_case_steps(design, poses, limit):
    """Brute force: the fewest steps after which every hypothesis is certain, or None."""
    return next((steps for steps in range(limit + 1) if adaptive_value(design, poses, steps) == 1), None)


def open_loop_value(design, poses, steps):
    """The best fixed action sequence: the share of hypotheses whose observations single them out."""
    best = Fraction(0)
    for sequence in itertools.product(Action, repeat=steps):
        histories = [history(design, pose, sequence) for pose in poses]
        alone = sum(1 for seen in histories if histories.count(seen) == 1)
        best = max(best, Fraction(alone, len(poses)))
    return best


def history(design, pose, sequence):
    seen = []
    for action in sequence:
        pose = move(design, pose, action)
        seen.append(depth(design, *pose))
    return tuple(seen)


def root_sets(design):
    """The hypotheses after the first observation, one set per depth that can be observed."""
    depths = reference_depth_map(design)
    return [poses_observing(design, int(value)) for value in np.unique(depths[depths > 0])]


def plan(planner, design, poses, steps):
    return planner.plan_states(np.array([flat(design, pose) for pose in poses]), steps)


def test_moves_and_depths_match_the_plain_reference():
    for design in small_designs():
        planner = ExactPlanner(design)
        assert np.array_equal(depth_map(design), reference_depth_map(design))
        for pose in free_poses(design):
            for action in Action:
                assert planner.move(1 << flat(design, pose), action) == 1 << flat(design, move(design, pose, action))


def test_value_equals_exhaustive_adaptive_enumeration_and_bounds_the_open_loop_one():
    for design in small_designs():
        planner = ExactPlanner(design)
        for poses in root_sets(design):
            for steps in range(HORIZON + 1):
                value = plan(planner, design, poses, steps).value
                assert value == pytest.approx(adaptive_value(design, poses, steps), abs=1e-12)
                if steps <= 3:  # open loop enumerates 3^steps sequences per hypothesis
                    assert value >= open_loop_value(design, poses, steps) - 1e-12


def test_the_corridor_cannot_be_localised_at_its_mirrored_ends():
    planner = ExactPlanner(CORRIDOR)
    facing_in = [(1, 1, 0), (1, 5, 2)]  # both see 5 free cells ahead, forever mirrored
    assert plan(planner, CORRIDOR, facing_in, 10).value == 0.0
    facing_walls = poses_observing(CORRIDOR, 1)  # each has a mirror twin
    assert plan(planner, CORRIDOR, facing_walls, 6).value == adaptive_value(CORRIDOR, facing_walls, 6) == 0.0


def test_worst_case_steps_are_the_fewest_that_localise():
    for design in small_designs():
        planner = ExactPlanner(design)
        for poses in root_sets(design):
            result = plan(planner, design, poses, HORIZON)
            assert result.steps == (worst_case_steps(design, poses, HORIZON) if result.value == 1.0 else None)


def test_the_chosen_action_is_never_worse_and_ties_go_to_the_sooner():
    rng = np.random.default_rng(11)
    for design in small_designs():
        planner = ExactPlanner(design)
        for poses in root_sets(design):
            # The root, and the node reached after a random action and observation.
            group = children(design, poses, Action(int(rng.integers(3))))
            for node, steps in ((poses, HORIZON), (group[int(rng.integers(len(group)))], HORIZON - 1)):
                if len(set(node)) == 1:
                    continue
                chosen = plan(planner, design, node, steps)
                values = {action: action_value(design, node, action, steps) for action in Action}
                assert values[chosen.action] == pytest.approx(max(values.values()), abs=1e-12)
                assert chosen.value == pytest.approx(max(values.values()), abs=1e-12)
                if chosen.value == 1.0:
                    soonest = {
                        action: 1 + max(worst_case_steps(design, g, steps - 1) for g in children(design, node, action))
                        for action, value in values.items() if value == 1
                    }
                    assert soonest[chosen.action] == min(soonest.values()) == chosen.steps


def test_the_planner_matches_the_reference_dfs_on_eller_mazes():
    rng = np.random.default_rng(2)
    for _ in range(3):
        design = eller_design(7, rng)
        planner, reference = ExactPlanner(design), ReferenceDFS(design)
        for poses in root_sets(design):
            states = sorted(flat(design, pose) for pose in poses)
            assert planner.plan_states(np.array(states), 8).value == pytest.approx(reference.value(tuple(states), 8)[0])


def test_no_two_hypotheses_ever_merge():
    """Every pose of a belief observes the same depth, so FORWARD blocks all of them or moves all."""
    rng = np.random.default_rng(5)
    for design in random_designs(6, 7, rng, open_share=0.7):
        planner = ExactPlanner(design)
        depths = depth_map(design).reshape(-1)
        for value in np.unique(depths[depths > 0]):
            states = sum(1 << int(s) for s in np.flatnonzero(depths == value))
            assert planner.move(states, Action.FORWARD).bit_count() == states.bit_count()


def run_episodes(mazes, length):
    env = Maze2D(Maze2DConfig(size=mazes.size, episode_length=length), len(mazes))
    updater = FusedDepthFilter()
    method = OptimalLocalization(OptimalConfig())
    observation = env.reset(worlds=mazes)
    belief = updater.reset(env, observation)
    method.begin(env, np.arange(len(mazes)), seed=0)
    info = {}
    for _ in range(length):
        actions = method.act(env, observation, belief, info)
        observation, _, info = env.step(actions)
        belief = updater.step(belief, actions, observation, env)
    accurate = maze2d_metrics(env.true_states(), belief, updater.peaks(belief))["acc"]
    return accurate.numpy(), method.summary()


def test_value_one_means_the_simulated_episode_localises():
    rng = np.random.default_rng(8)
    designs = np.stack([eller_design(7, rng) for _ in range(24)])
    starts = np.array([(1 + 2 * rng.integers(3), 1 + 2 * rng.integers(3), rng.integers(4)) for _ in designs])
    mazes = MazeSet(designs, starts)
    length = 6  # short enough that some starts cannot be localised
    accurate, summary = run_episodes(mazes, length)
    values = []
    for design, (row, col, o) in zip(designs, starts):
        depths = depth_map(design)
        values.append(ExactPlanner(design).plan_states(np.flatnonzero(depths.reshape(-1) == depths[o, row, col]), length).value)
    values = np.array(values)
    assert np.all(accurate[values == 1.0])
    assert (values == 1.0).any() and (values < 1.0).any() and summary["ceiling"] == pytest.approx(values.mean())


def test_beliefs_are_planned_and_labelled_as_a_batch_and_inexact_ones_refused():
    rng = np.random.default_rng(3)
    designs = np.stack([eller_design(7, rng) for _ in range(4)])
    beliefs = np.zeros((4, NUM_ORIENTATIONS, 7, 7), dtype=np.float32)
    for b, design in enumerate(designs):
        support = depth_map(design) == 1
        beliefs[b][support] = 1.0 / support.sum()
    planner = BatchOptimalPlanner(fallback_designs=2)
    planner.load(designs)
    plans = planner.plan_beliefs(beliefs, np.array([10, 10, 3, 0]))
    actions, values = plans.actions, plans.values
    labels = teacher_labels(designs, beliefs, np.array([10, 10, 3, 0]), planner)
    assert np.array_equal(labels.planned, actions)
    assert actions.shape == values.shape == (4,) and set(actions) <= {int(a) for a in Action}
    for b in range(4):
        expected = ExactPlanner(designs[b]).plan_states(np.flatnonzero(beliefs[b].reshape(-1)), [10, 10, 3, 0][b])
        assert values[b] == pytest.approx(expected.value)
        if expected.value < 1.0:  # the Python planner's own answer; among equally soon actions the kernel may differ
            assert actions[b] == expected.action
    assert values[3] == 0.0
    skewed = beliefs.copy()
    skewed[0][depth_map(designs[0]) == 1] *= np.linspace(1, 2, int((depth_map(designs[0]) == 1).sum()))
    with pytest.raises(AnlError):
        teacher_labels(designs, skewed, 5, planner)


def test_states_of_inverts_the_bitmask():
    assert states_of((1 << 3) | (1 << 70) | 1).tolist() == [0, 3, 70]


def test_eval_optimal_json_reports_the_ceiling():
    result = CliRunner().invoke(main, ["eval", "maze2d", "-m", "7", "-l", "15", "--method", "optimal", "-n", "40", "--json"])
    assert result.exit_code == 0, result.output
    record = json.loads(result.stdout)
    assert record["method"] == "optimal" and record["ceiling"] == 1.0 and record["acc"] == 1.0


def test_bench_optimal_runs_both_searches_on_the_same_episodes():
    result = CliRunner().invoke(main, ["bench", "optimal", "-n", "6", "--setting", "7", "15", "--json"])
    assert result.exit_code == 0, result.output
    (row,) = json.loads(result.stdout)["optimal"]
    assert row["agree"] and row["episodes"] == 6 and row["ratio_to_reference"] > 0


def test_replanning_each_step_keeps_to_the_promised_number_of_steps():
    """With memos shared across an episode's steps, each plan of value 1 promises at least one step fewer,
    and the episode is certain within the first promise."""
    rng = np.random.default_rng(6)
    for _ in range(12):
        design = eller_design(7, rng)
        planner = ExactPlanner(design)
        depths = depth_map(design).reshape(-1)
        state = int(rng.choice(np.flatnonzero(depths > 0)))
        truth, support = 1 << state, sum(1 << int(s) for s in np.flatnonzero(depths == depths[state]))
        promised = planner.plan_support(support, 15).steps
        if promised is None:  # this start cannot be localised within 15 steps
            continue
        for step in range(promised):
            chosen = planner.plan_support(support, 15 - step)
            assert chosen.value == 1.0 and chosen.steps <= promised - step
            promised = step + chosen.steps
            planner.forget_expansions()
            truth = planner.move(truth, chosen.action)
            support = next(group for group in planner.split(planner.move(support, chosen.action)) if group & truth)
            if support == truth:
                break
        assert support == truth
