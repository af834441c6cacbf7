"""The compiled batch planner (kernels.planner, anl_ti.methods.optimal_batch) against the Python ExactPlanner."""
import numpy as np
import pytest

from anl_ti.bench.optimal import advance_hypotheses
from anl_ti.maze import random_design
from anl_ti.envs.maze2d import successor_array
from anl_ti.methods.optimal import ExactPlanner, depth_map
from anl_ti.methods.optimal_batch import NOT_CERTAIN, TOO_MANY, BatchOptimalPlanner, teacher_labels
from kernels.planner import CAN, CANNOT, OVERFLOWED, BatchPlanner, PlannerCapacity

GENERATORS = ("eller", "kruskal")
# (maze size, slots): the three Maze2D sizes, fewer slots where the Python side is slower.
SIZES = ((7, 24), (15, 12), (21, 8))
MAX_STEPS = 20
# Pools far too small for a 7 x 7 root of many poses: forces the overflow path.
TINY = PlannerCapacity(entries=1, pool=1, expansions=1)


def designs_of(size, count, rng):
    return np.stack([random_design(size, GENERATORS[k % 2], rng) for k in range(count)])


def random_supports(depths, rng):
    """Per slot a random support: two or more states of one observed depth (the whole class or a subset)."""
    rows, states = [], []
    for b, slot_depths in enumerate(depths):
        classes = [np.flatnonzero(slot_depths == v) for v in np.unique(slot_depths[slot_depths > 0])]
        chosen = [c for c in classes if len(c) >= 2]
        members = chosen[int(rng.integers(len(chosen)))]
        count = len(members) if rng.random() < 0.3 else int(rng.integers(2, len(members) + 1))
        support = np.sort(rng.choice(members, count, replace=False))
        rows.append(np.full(count, b))
        states.append(support)
    return np.concatenate(rows), np.concatenate(states)


def bitmask(states):
    return sum(1 << int(s) for s in states)


def localises_within(planner, support, action, steps):
    """Whether every child of `support` after `action` can be localised within steps - 1 (Python planner)."""
    return all(planner.can_localise(g, steps - 1) for g in planner.split(planner.move(support, action)) if g & (g - 1))


def worst_case_steps(planner, support, action, limit):
    """Fewest worst-case steps to localise `support` when its first action is `action` (Python planner), or
    None when that takes more than `limit`."""
    children = [g for g in planner.split(planner.move(support, action)) if g & (g - 1)]
    if not children:
        return 1
    if limit <= 1:
        return None
    steps = [planner.shallowest(child, limit - 1) for child in children]
    return None if None in steps else 1 + max(found[0] for found in steps)


@pytest.mark.parametrize("size, slots", SIZES)
def test_action_steps_are_the_python_planner_s_worst_case_per_action(size, slots):
    rng = np.random.default_rng(size + 1)
    designs = designs_of(size, slots, rng)
    planner = BatchOptimalPlanner(fallback_designs=slots)
    planner.load(designs)
    pythons = [ExactPlanner(design) for design in designs]
    seen_ties = seen_unsafe = seen_uncertain = 0
    for _ in range(3):
        rows, states = random_supports(planner.depths, rng)
        rows, states = rows[rows != 0], states[rows != 0]  # slot 0 holds one pose: already certain
        rows, states = np.r_[0, rows], np.r_[int(np.flatnonzero(planner.depths[0])[0]), states]
        limits = rng.integers(1, MAX_STEPS + 1, slots)
        plans = planner.plan(rows, states, limits)
        steps = planner.action_steps(rows, states, limits, plans)
        assert steps[0].tolist() == [0, 0, 0]
        for b in range(1, slots):
            planned = int(plans.actions[b])
            if plans.steps[b] == NOT_CERTAIN:
                seen_uncertain += 1
                assert steps[b].tolist() == [limits[b] if a == planned else TOO_MANY for a in range(3)]
                continue
            support = bitmask(states[rows == b])
            expected = [worst_case_steps(pythons[b], support, a, int(limits[b])) for a in range(3)]
            assert steps[b].tolist() == [TOO_MANY if e is None else e for e in expected]
            assert steps[b, planned] == plans.steps[b] == steps[b].min()
            seen_ties += int((steps[b] == plans.steps[b]).sum() > 1)
            seen_unsafe += int(None in expected)
    assert seen_ties > 0 and seen_unsafe > 0 and seen_uncertain > 0


def test_teacher_labels_mark_the_optimal_and_the_safe_actions():
    rng = np.random.default_rng(5)
    designs = designs_of(15, 12, rng)
    planner = BatchOptimalPlanner(fallback_designs=12)
    planner.load(designs)
    rows, states = random_supports(planner.depths, rng)
    beliefs = np.zeros((12, planner.depths.shape[1]), dtype=np.float32)
    beliefs[rows, states] = 1.0
    beliefs = beliefs.reshape(12, 4, 15, 15) / beliefs.sum(axis=1).reshape(12, 1, 1, 1)
    limits = rng.integers(1, MAX_STEPS + 1, 12)
    labels = teacher_labels(designs, beliefs, limits, planner)
    plans = planner.plan(rows, states, limits)
    steps = planner.action_steps(rows, states, limits, plans)
    for b in range(12):
        assert labels.optimal[b, labels.planned[b]] and labels.safe[b, labels.planned[b]]
        if plans.steps[b] == NOT_CERTAIN:
            assert labels.optimal[b].sum() == labels.safe[b].sum() == 1
        else:
            assert labels.optimal[b].tolist() == (steps[b] == steps[b].min()).tolist()
            assert labels.safe[b].tolist() == (steps[b] <= limits[b]).tolist()
    assert np.all(labels.safe >= labels.optimal)


@pytest.mark.parametrize("size, slots", SIZES)
def test_kernel_steps_equal_the_python_planner_s_shallowest(size, slots):
    rng = np.random.default_rng(size)
    designs = designs_of(size, slots, rng)
    kernel = BatchPlanner(slots, size, size)
    kernel.load(designs, np.ones(slots, dtype=bool))
    pythons = [ExactPlanner(design) for design in designs]
    for _ in range(3):  # later rounds re-use the memos of the first
        rows, states = random_supports(kernel.depths, rng)
        limits = rng.integers(1, MAX_STEPS + 1, slots)
        outcomes, steps, actions = kernel.plan(rows, states, limits)
        for b, planner in enumerate(pythons):
            support = bitmask(states[rows == b])
            expected = planner.shallowest(support, int(limits[b]))
            assert outcomes[b] == (CANNOT if expected is None else CAN)
            if expected is not None:
                assert steps[b] == expected[0]
                assert localises_within(planner, support, int(actions[b]), int(steps[b]))


def test_depth_maps_match_the_python_ones():
    rng = np.random.default_rng(1)
    designs = designs_of(15, 4, rng)
    kernel = BatchPlanner(4, 15, 15)
    kernel.load(designs, np.ones(4, dtype=bool))
    for b, design in enumerate(designs):
        assert np.array_equal(kernel.depths[b], depth_map(design).reshape(-1))


def play(planner, designs, starts, length):
    """Episodes in lockstep from their first observation -> the plans of every step, and which ended certain."""
    planner.load(designs)
    depths = planner.depths
    height, width = designs.shape[1:]
    successors = successor_array(depths.reshape(len(designs), -1, height, width))
    truth = (starts[:, 2] * height + starts[:, 0]) * width + starts[:, 1]
    rows, states = np.nonzero(depths == depths[np.arange(len(designs)), truth][:, None])
    history = []
    for step in range(length):
        plans = planner.plan(rows, states, length - step)
        history.append(plans)
        truth, rows, states = advance_hypotheses(truth, rows, states, plans.actions, successors, depths)
    return history, np.bincount(rows, minlength=len(designs)) == 1


def random_starts(designs, rng):
    starts = []
    for design in designs:
        free_rows, free_cols = np.nonzero(design == 0)
        k = int(rng.integers(len(free_rows)))
        starts.append((free_rows[k], free_cols[k], int(rng.integers(4))))
    return np.array(starts, dtype=np.int64)


def test_replanning_keeps_the_promise_and_values_match_python():
    rng = np.random.default_rng(7)
    designs = designs_of(15, 8, rng)
    starts = random_starts(designs, rng)
    length = 12  # short enough that some starts cannot be localised in time: the Python value stage answers
    history, localised = play(BatchOptimalPlanner(fallback_designs=8), designs, starts, length)
    first = history[0]
    for b, (design, start) in enumerate(zip(designs, starts)):
        python = ExactPlanner(design).plan_states(first_support(design, start), length)
        assert first.values[b] == pytest.approx(python.value)
        assert first.steps[b] == (NOT_CERTAIN if python.steps is None else python.steps)
        if first.values[b] == 1.0:
            promised = first.steps[b]
            for step, plans in enumerate(history[1:promised], start=1):
                assert plans.values[b] == 1.0 and plans.steps[b] <= promised - step
            assert localised[b]
    assert (first.values == 1.0).any() and (first.values < 1.0).any()


def first_support(design, start):
    depths = depth_map(design)
    row, col, orientation = start
    return np.flatnonzero(depths.reshape(-1) == depths[orientation, row, col])


def largest_classes(depths):
    """Per slot every state of its commonest observed depth: roots of many poses."""
    rows, states = [], []
    for b, slot_depths in enumerate(depths):
        values, counts = np.unique(slot_depths[slot_depths > 0], return_counts=True)
        members = np.flatnonzero(slot_depths == values[np.argmax(counts)])
        rows.append(np.full(len(members), b))
        states.append(members)
    return np.concatenate(rows), np.concatenate(states)


def test_overflowing_slots_fall_back_to_the_python_planner():
    rng = np.random.default_rng(3)
    designs = designs_of(7, 6, rng)
    planner = BatchOptimalPlanner(fallback_designs=6, capacity=TINY)
    planner.load(designs)
    rows, states = largest_classes(planner.depths)
    kernel = BatchPlanner(6, 7, 7, TINY)
    kernel.load(designs, np.ones(6, dtype=bool))
    outcomes, _, _ = kernel.plan(rows, states, np.full(6, MAX_STEPS))
    assert (outcomes == OVERFLOWED).sum() >= 3
    plans = planner.plan(rows, states, MAX_STEPS)
    for b, design in enumerate(designs):
        python = ExactPlanner(design).plan_states(states[rows == b], MAX_STEPS)
        assert plans.values[b] == python.value
        assert plans.steps[b] == (NOT_CERTAIN if python.steps is None else python.steps)
        if outcomes[b] == OVERFLOWED:
            assert plans.actions[b] == python.action


def test_memos_persist_per_slot_until_its_design_changes():
    rng = np.random.default_rng(5)
    designs = designs_of(7, 3, rng)
    planner = BatchOptimalPlanner(fallback_designs=3)
    planner.load(designs)
    rows, states = random_supports(planner.depths, rng)
    first = planner.plan(rows, states, MAX_STEPS)
    used = planner.memo_usage()
    again = planner.plan(rows, states, MAX_STEPS)
    assert np.array_equal(planner.memo_usage(), used)  # answered from the memo
    assert np.array_equal(first.steps, again.steps)
    changed = designs.copy()
    changed[1] = designs_of(7, 1, rng)[0]
    planner.load(changed)
    usage = planner.memo_usage()
    assert np.array_equal(usage[[0, 2]], used[[0, 2]]) and not usage[1].any()
