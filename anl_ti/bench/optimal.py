"""`anl bench optimal`: the exact planner against a plain-Python memoised DFS, side by side.

The reference is the planner's definition written directly: the value of a
node (a sorted tuple of the hypotheses' current poses, steps left) is the best
over the actions of the hypothesis-weighted value of its children, 1 once one
pose remains, 0 at the end; memoised on the node, with early exit at 1. Both
play the same episodes (the shipped test mazes, from the first observation),
re-planning every step with memos shared across the episode, and both must
reach the same accuracy and the same start values.

The planner (anl_ti.methods.optimal_batch) plays a chunk's episodes in lockstep, one
batch per step; its timing counts everything it does, the depth maps
included. Its kernels are compiled (or loaded from Taichi's cache) once
before any timing, and those seconds are reported apart.
"""
import time
from dataclasses import dataclass

import numpy as np

from anl_ti.conventions import NUM_ORIENTATIONS, Action
from anl_ti.datasets import TEST_SET_SEEDS, TEST_SET_SIZE, load_test_set
from anl_ti.errors import AnlError
from anl_ti.maze import MazeSet
from anl_ti.envs.maze2d import successor_array
from anl_ti.methods.optimal import depth_map
from anl_ti.methods.optimal_batch import BatchOptimalPlanner
from anl_ti.paper import MAZE2D_SETTINGS
from anl_ti.runtime import init_taichi

# Seconds for 1000 episodes of a plain-Python memoised DFS on this machine class, as issue #6 quotes them.
QUOTED_REFERENCE_SECONDS = {(7, 15): 2.0, (15, 20): 23.0, (15, 40): 27.0, (21, 30): 85.0, (21, 60): 106.0}
# Episodes run by one side before the other takes the same ones, so both see the same machine load.
CHUNK = 50


@dataclass(frozen=True)
class OptimalBenchConfig:
    episodes: int = 1000
    settings: tuple = MAZE2D_SETTINGS  # (m, L) pairs
    cache_capacity: int = 1000  # the Python fallback's designs kept between episodes, as `--method optimal` keeps them


class ReferenceDFS:
    """The plain memoised depth-first search on one design (the benchmark's reference)."""

    def __init__(self, design: np.ndarray):
        depths = depth_map(design)  # (O, H, W)
        self.successors = successor_array(depths).tolist()
        self.observed = depths.reshape(-1).tolist()
        self.memo: dict[tuple, tuple[float, Action]] = {}

    def value(self, hypotheses: tuple, steps: int) -> tuple[float, Action]:
        """(probability of ending certain, best action) for a sorted tuple of the hypotheses' current poses."""
        if len(hypotheses) == 1:
            return 1.0, Action.TURN_LEFT
        if steps == 0:
            return 0.0, Action.TURN_LEFT
        key = (hypotheses, steps)
        if key in self.memo:
            return self.memo[key]
        best = (-1.0, Action.TURN_LEFT)
        for action in Action:
            groups: dict[int, list[int]] = {}
            for state in hypotheses:
                after = self.successors[action][state]
                groups.setdefault(self.observed[after], []).append(after)
            value = sum(
                len(group) / len(hypotheses) * self.value(tuple(sorted(group)), steps - 1)[0]
                for group in groups.values()
            )
            if value > best[0]:
                best = (value, action)
            if value == 1.0:
                break
        self.memo[key] = best
        return best


def _start(design: np.ndarray, pose: np.ndarray, depths: np.ndarray) -> tuple[int, np.ndarray]:
    """(the true flat state, (K,) the flat states agreeing with the first observation)."""
    row, col, orientation = (int(v) for v in pose)
    height, width = design.shape
    states = np.flatnonzero(depths.reshape(-1) == depths[orientation, row, col])
    return (orientation * height + row) * width + col, states


def run_reference(mazes: MazeSet, length: int) -> tuple[float, float, float]:
    """(accuracy, mean start value, seconds) of the reference DFS, re-planning every step."""
    localised, start_values = 0, []
    start = time.perf_counter()
    for design, pose in zip(mazes.designs, mazes.starts):
        search = ReferenceDFS(design)
        true_state, states = _start(design, pose, depth_map(design))
        hypotheses = tuple(states.tolist())
        for step in range(length):
            value, action = search.value(hypotheses, length - step)
            if step == 0:
                start_values.append(value)
            true_state = search.successors[action][true_state]
            seen = search.observed[true_state]
            moved = (search.successors[action][s] for s in hypotheses)
            hypotheses = tuple(sorted(s for s in moved if search.observed[s] == seen))
        localised += len(hypotheses) == 1
    return localised / len(mazes), float(np.mean(start_values)), time.perf_counter() - start


def advance_hypotheses(truth: np.ndarray, rows: np.ndarray, states: np.ndarray, actions: np.ndarray,
                       successors: np.ndarray, depths: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every episode's true state and hypotheses after its action and the observation there.

    (B,) flat true states, the hypotheses as (K,) flat `states` of (K,) episode `rows` (ascending), (B,) actions,
    (B, A, N) successors, (B, N) depths -> the true states and the hypotheses (rows, states) that agree with the
    new observation."""
    num_states = depths.shape[1]
    episodes = np.arange(len(truth))
    truth = successors[episodes, actions, truth]
    states = successors[rows, actions[rows], states]
    agree = depths[rows, states] == depths[episodes, truth][rows]
    order = np.sort(rows[agree] * num_states + states[agree])  # turns reorder the planes: ascending again
    return truth, order // num_states, order % num_states


def run_planner(mazes: MazeSet, length: int, planner: BatchOptimalPlanner) -> tuple[float, float, float]:
    """(accuracy, mean start value, seconds) of the exact planner, re-planning every step, all the episodes
    in lockstep as one batch (its tables, the depth maps, are built inside the timing)."""
    start = time.perf_counter()
    planner.load(mazes.designs)
    depths = planner.depths  # (B, N)
    height, width = mazes.designs.shape[1:]
    successors = successor_array(depths.reshape(len(mazes), NUM_ORIENTATIONS, height, width))  # (B, A, N)
    start_rows, start_cols, start_orientations = mazes.starts.astype(np.int64).T  # (B,) each
    truth = (start_orientations * height + start_rows) * width + start_cols  # (B,) flat true states
    # The hypotheses after the first observation: (K,) episode rows and flat states.
    rows, states = np.nonzero(depths == depths[np.arange(len(mazes)), truth][:, None])
    for step in range(length):
        plans = planner.plan(rows, states, length - step)
        if step == 0:
            start_values = plans.values
        truth, rows, states = advance_hypotheses(truth, rows, states, plans.actions, successors, depths)
    localised = np.bincount(rows, minlength=len(mazes)) == 1
    return float(localised.mean()), float(start_values.mean()), time.perf_counter() - start


def check_settings(config: OptimalBenchConfig) -> None:
    """Every setting on a shipped test set with a positive length, and the episodes within it, before any work."""
    if not config.settings:
        raise AnlError("no settings given")
    for size, length in config.settings:
        if size not in TEST_SET_SEEDS:
            raise AnlError(f"--setting {size} {length}: no shipped test set for m={size} "
                           f"(shipped: {', '.join(map(str, TEST_SET_SEEDS))})")
        if length < 1:
            raise AnlError(f"--setting {size} {length}: the episode length must be positive")
    if not 1 <= config.episodes <= TEST_SET_SIZE:
        raise AnlError(f"episodes must be between 1 and {TEST_SET_SIZE}, got {config.episodes}")


def warm_up(config: OptimalBenchConfig) -> float:
    """Seconds to compile (or load from Taichi's cache) the planner's kernels, on one episode."""
    init_taichi()
    size, length = config.settings[0]
    start = time.perf_counter()
    run_planner(load_test_set(size).subset(1), length, BatchOptimalPlanner(config.cache_capacity))
    return time.perf_counter() - start


def bench_optimal(config: OptimalBenchConfig) -> dict:
    """Per setting: both searches on the same episodes, in alternating chunks; seconds and their ratio
    (the planner's kernels compiled first, their seconds reported apart)."""
    check_settings(config)
    compile_seconds = warm_up(config)
    rows = []
    for size, length in config.settings:
        mazes = load_test_set(size)
        if not 1 <= config.episodes <= len(mazes):
            raise AnlError(f"episodes must be between 1 and {len(mazes)}, got {config.episodes}")
        planner = BatchOptimalPlanner(config.cache_capacity)
        totals = {"planner": [0, 0.0, 0.0], "reference": [0, 0.0, 0.0]}  # localised, sum of start values, seconds
        for begin in range(0, config.episodes, CHUNK):
            chunk = MazeSet(mazes.designs[begin:begin + CHUNK], mazes.starts[begin:begin + CHUNK])
            chunk = chunk.subset(min(CHUNK, config.episodes - begin))
            for name, result in (("planner", run_planner(chunk, length, planner)), ("reference", run_reference(chunk, length))):
                accuracy, start_value, seconds = result
                totals[name][0] += round(accuracy * len(chunk))
                totals[name][1] += start_value * len(chunk)
                totals[name][2] += seconds
        planner, reference = totals["planner"], totals["reference"]
        quoted = QUOTED_REFERENCE_SECONDS.get((size, length))
        per_thousand = 1000 / config.episodes
        rows.append({
            "m": size, "l": length, "episodes": config.episodes,
            "acc": planner[0] / config.episodes, "ceiling": planner[1] / config.episodes,
            "agree": planner[0] == reference[0] and abs(planner[1] - reference[1]) < 1e-9 * config.episodes,
            "seconds": planner[2], "reference_seconds": reference[2],
            "ratio_to_reference": reference[2] / planner[2],
            "ratio_to_quoted": None if quoted is None else quoted / (planner[2] * per_thousand),
        })
    return {"optimal": rows, "compile_seconds": compile_seconds}
