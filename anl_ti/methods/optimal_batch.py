"""The exact optimal planner for a batch of episodes, and its two users: `--method optimal` and the
imitation teacher's labels.

`kernels.planner` answers the set stage for every episode at once: the fewest
worst-case steps that localise every hypothesis, when that fits in the steps
left (value 1, nearly every plan). Where it does not (the value stage, about
one episode in a thousand at m=15, L=20), or where an episode's memo overflowed
its pools, the Python `ExactPlanner` of that design answers. The values and
steps are therefore the Python planner's; among actions that localise equally
soon the kernel may pick another one.

Each episode slot keeps its memo while it keeps its design, so re-planning on
the next step of an episode is mostly a lookup.

For the teacher, `action_steps` gives every action's worst-case steps (the
kernel plans each child of it), so that the labels name all the optimal
actions and all the safe ones, not only the one the tie rule picks.
"""
from dataclasses import dataclass

import numpy as np
import torch

from anl_ti.conventions import NUM_ACTIONS, NUM_ORIENTATIONS, Action
from anl_ti.errors import AnlError
from anl_ti.envs.maze2d import successor_array
from anl_ti.maze import reachable_cells
from anl_ti.methods.optimal import PlannerCache, exact_supports
from anl_ti.perception.known_map import Setting
from kernels.planner import CAN, BatchPlanner, PlannerCapacity

NOT_CERTAIN = -1  # the steps of a plan whose value is below 1
TOO_MANY = np.iinfo(np.int32).max  # the steps of an action after which the steps left do not suffice


@dataclass(frozen=True)
class BatchPlans:
    """The planner's answers for B beliefs."""

    actions: np.ndarray  # (B,) int64 Action values
    values: np.ndarray  # (B,) float64 probability, under each belief, of ending certain with optimal play
    steps: np.ndarray  # (B,) int64 worst-case steps to a certain belief when the value is 1, else NOT_CERTAIN


class BatchOptimalPlanner:
    """The optimal policy for B episodes, one kernel slot each; `fallback_designs` Python planners are kept."""

    def __init__(self, fallback_designs: int, capacity: PlannerCapacity = PlannerCapacity()):
        self._fallback = PlannerCache(fallback_designs)
        self._capacity = capacity
        self._kernel: BatchPlanner | None = None
        self._designs: np.ndarray | None = None  # (B, H, W) the design each slot holds
        self._successors: np.ndarray | None = None  # (B, A, N) every flat state's successor per action

    def load(self, designs: np.ndarray) -> None:
        """(B, H, W) designs for the B slots; a slot whose design changed starts with an empty memo."""
        designs = np.ascontiguousarray(designs, dtype=np.uint8)
        if designs.ndim != 3:
            raise AnlError(f"designs are (B, H, W), got shape {designs.shape}")
        if self._designs is None or self._designs.shape != designs.shape:
            self._kernel = BatchPlanner(*designs.shape, self._capacity)
            reload = np.ones(designs.shape[0], dtype=bool)
        else:
            reload = np.any(designs != self._designs, axis=(1, 2))
        if reload.any():
            self._kernel.load(designs, reload)
            height, width = designs.shape[1:]
            self._successors = successor_array(self._kernel.depths.reshape(-1, NUM_ORIENTATIONS, height, width))
        self._designs = designs.copy()

    @property
    def designs(self) -> np.ndarray:
        """(B, H, W) the design each slot holds."""
        if self._designs is None:
            raise AnlError("load designs before planning")
        return self._designs

    @property
    def depths(self) -> np.ndarray:
        """(B, N) the depth each flat state of each slot's design observes."""
        return self._loaded().depths

    def memo_usage(self) -> np.ndarray:
        """(B, 3) entries, pool and expansion space each slot's memo holds."""
        return self._loaded().usage()

    def plan_beliefs(self, beliefs: np.ndarray, steps_left: np.ndarray) -> BatchPlans:
        """(B, O, H, W) exact beliefs over the loaded designs, with (B,) steps left."""
        rows, states = np.nonzero(exact_supports(beliefs))  # (K,) each, ascending within each row
        return self.plan(rows, states, steps_left)

    def label_beliefs(self, beliefs: np.ndarray, steps_left: np.ndarray) -> tuple[BatchPlans, np.ndarray]:
        """`plan_beliefs`, and its (B, A) `action_steps`."""
        rows, states = np.nonzero(exact_supports(beliefs))
        plans = self.plan(rows, states, steps_left)
        return plans, self.action_steps(rows, states, steps_left, plans)

    def plan(self, rows: np.ndarray, states: np.ndarray, steps_left: np.ndarray) -> BatchPlans:
        """The supports as (K,) flat `states` of (K,) slot `rows`, ascending, at least one per slot, each slot's
        all of one depth (as every Maze2D belief's are), with (B,) steps left."""
        kernel = self._loaded()
        rows, states = np.asarray(rows, dtype=np.int64), np.asarray(states, dtype=np.int64)
        steps_left = np.broadcast_to(np.asarray(steps_left, dtype=np.int64), (kernel.slots,))
        if np.any(steps_left < 0):
            raise AnlError("steps left must be non-negative")
        order = rows * kernel.num_states + states  # (K,) strictly rising when the states are ascending per slot
        if rows.shape != states.shape or np.any(np.diff(order) <= 0) or np.any(states < 0) or np.any(states >= kernel.num_states):
            raise AnlError("supports must be ascending flat state indices, slot by slot")
        sizes = np.bincount(rows, minlength=kernel.slots)  # (B,)
        if len(sizes) != kernel.slots or np.any(sizes == 0):
            raise AnlError(f"every one of the {kernel.slots} slots needs a support")
        observed = kernel.depths[rows, states]  # (K,)
        if np.any(observed < 1) or np.any(observed != observed[np.cumsum(sizes)[rows] - sizes[rows]]):
            raise AnlError("a support must be free states that all observe the same depth")
        values = np.ones(kernel.slots)
        if np.all(sizes == 1):  # every belief certain: nothing to search
            return BatchPlans(np.full(kernel.slots, int(Action.TURN_LEFT)), values, np.zeros(kernel.slots, dtype=np.int64))
        outcomes, steps, actions = kernel.plan(rows, states, steps_left)  # (B,) each
        actions, steps = actions.astype(np.int64), steps.astype(np.int64)
        for b in np.flatnonzero(outcomes != CAN).tolist():
            planner = self._fallback.planner(self._designs[b])
            plan = planner.plan_states(states[rows == b], int(steps_left[b]))
            planner.forget_expansions()  # re-planning needs only the bounds; the children are most of the memory
            actions[b], values[b] = plan.action, plan.value
            steps[b] = NOT_CERTAIN if plan.steps is None else plan.steps
        return BatchPlans(actions, values, steps)

    def action_steps(self, rows: np.ndarray, states: np.ndarray, steps_left: np.ndarray, plans: BatchPlans) -> np.ndarray:
        """(B, A) int64: per action, the fewest worst-case steps to a certain belief when the episode starts with
        it, for the supports and (B,) steps left that `plans` answered (as `plan` takes them); TOO_MANY where that
        is more than the steps left. A certain belief needs 0 whatever the action. Where the value is below 1
        only the planned action is known: it gets `steps_left`, the others TOO_MANY.

        An action's steps are 1 + the most that any child of it (its poses split by the depth they observe)
        needs: the kernel answers that for one child per slot and call, within steps left - 1."""
        kernel = self._loaded()
        slots = kernel.slots
        rows, states = np.asarray(rows, dtype=np.int64), np.asarray(states, dtype=np.int64)
        steps_left = np.broadcast_to(np.asarray(steps_left, dtype=np.int64), (slots,))
        sizes = np.bincount(rows, minlength=slots)  # (B,)
        tested = (sizes > 1) & (plans.steps != NOT_CERTAIN)  # (B,)
        every_slot = np.arange(slots)
        result = np.full((slots, NUM_ACTIONS), TOO_MANY, dtype=np.int64)
        result[sizes == 1] = 0
        result[every_slot, plans.actions] = np.where(sizes == 1, 0, np.where(tested, plans.steps, steps_left))
        if not tested.any():
            return result
        actions = np.arange(NUM_ACTIONS)
        keep = tested[rows][:, None] & (actions[None, :] != plans.actions[rows][:, None])  # (K, A)
        child_rows = np.broadcast_to(rows[:, None], keep.shape)[keep]  # (C,) one entry per pose of every child
        child_actions = np.broadcast_to(actions[None, :], keep.shape)[keep]
        moved = self._successors[child_rows, child_actions, np.broadcast_to(states[:, None], keep.shape)[keep]]
        observed = kernel.depths[child_rows, moved]
        # Sorting by (slot, action, depth, state) puts each child's poses together and in ascending order.
        group = (child_rows * NUM_ACTIONS + child_actions) * (int(kernel.depths.max()) + 1) + observed
        order = np.lexsort((moved, group))
        moved, group = moved[order], group[order]
        starts = np.flatnonzero(np.r_[True, group[1:] != group[:-1]])  # (G,) where each child begins
        counts = np.diff(np.r_[starts, len(group)])
        task_slot, task_action = child_rows[order][starts], child_actions[order][starts]  # (G,) slots ascending
        worst = np.zeros((slots, NUM_ACTIONS), dtype=np.int64)  # (B, A) the most steps any child needs so far
        open_children = counts > 1  # a single pose is already localised
        starts, counts = starts[open_children], counts[open_children]
        task_slot, task_action = task_slot[open_children], task_action[open_children]
        limits = steps_left - 1  # (B,) the steps a child may take
        worst[task_slot[limits[task_slot] == 0], task_action[limits[task_slot] == 0]] = TOO_MANY
        pending = limits[task_slot] > 0  # (T,)
        first_states = states[np.cumsum(sizes) - sizes]  # (B,) a single pose per slot, for slots with nothing to ask
        while True:
            live = np.flatnonzero(pending & (worst[task_slot, task_action] < TOO_MANY))
            if live.size == 0:
                break
            _, first = np.unique(task_slot[live], return_index=True)
            chosen = live[first]  # (S,) one child per slot that has one
            pending[chosen] = False
            asking = task_slot[chosen]
            lengths = np.ones(slots, dtype=np.int64)
            lengths[asking] = counts[chosen]
            offsets = np.cumsum(lengths) - lengths
            ask_rows = np.repeat(every_slot, lengths)
            child_start = np.full(slots, -1, dtype=np.int64)
            child_start[asking] = starts[chosen]
            index = child_start[ask_rows] + np.arange(len(ask_rows)) - offsets[ask_rows]
            ask_states = np.where(index < 0, first_states[ask_rows], moved[np.maximum(index, 0)])
            ask_limits = np.zeros(slots, dtype=np.int64)
            ask_limits[asking] = limits[asking]
            outcomes, child_steps, _ = kernel.plan(ask_rows, ask_states, ask_limits)
            found = outcomes[asking] == CAN  # an overflowed search counts as too many: the label stays safe
            pair = (asking, task_action[chosen])
            worst[pair] = np.where(found, np.maximum(worst[pair], child_steps[asking]), TOO_MANY)
        others = tested[:, None] & (actions[None, :] != plans.actions[:, None])
        result[others] = np.where(worst[others] < TOO_MANY, 1 + worst[others], TOO_MANY)
        return result

    def _loaded(self) -> BatchPlanner:
        if self._kernel is None:
            raise AnlError("load designs before planning")
        return self._kernel


@dataclass(frozen=True)
class TeacherLabels:
    planned: np.ndarray  # (B,) int64 the planner's action, the teacher's move
    optimal: np.ndarray  # (B, A) bool every action that localises as soon as the planned one (any is as good)
    safe: np.ndarray  # (B, A) bool every action after which optimal play still localises within the steps left


def teacher_labels(
    designs: np.ndarray, beliefs: np.ndarray, steps_left: np.ndarray, planner: BatchOptimalPlanner
) -> TeacherLabels:
    """Label a batch for imitation: (B, H, W) designs, (B, O, H, W) exact beliefs, (B,) steps left. Where the
    value is below 1 the planned action is the only optimal and the only safe one."""
    designs, beliefs = np.asarray(designs), np.asarray(beliefs)
    if beliefs.ndim != 4 or beliefs.shape[:1] + beliefs.shape[2:] != designs.shape:
        raise AnlError(f"beliefs {beliefs.shape} do not match designs {designs.shape}")
    steps_left = np.broadcast_to(np.asarray(steps_left, dtype=np.int64), (len(designs),))
    planner.load(designs)
    plans, steps = planner.label_beliefs(beliefs, steps_left)  # (B, A) steps
    planned_only = np.eye(NUM_ACTIONS, dtype=bool)[plans.actions]
    sure = (plans.steps != NOT_CERTAIN)[:, None]  # (B, 1) value 1
    optimal = np.where(sure, steps == plans.steps[:, None], planned_only)
    safe = np.where(sure, steps <= steps_left[:, None], planned_only)
    return TeacherLabels(plans.actions, optimal, safe)


@dataclass(frozen=True)
class OptimalConfig:
    # Designs whose Python planners (the fallback, and their memos) are kept: the 7 x 7 test set repeats designs.
    cache_capacity: int = 1000


def start_region_values(planner: BatchOptimalPlanner, beliefs: np.ndarray, poses: np.ndarray, values: np.ndarray,
                        steps_left: np.ndarray) -> np.ndarray:
    """The ceiling's (B,) start values: each first belief (B, O, H, W) restricted to the poses its episode can
    start from, the free cells connected to its start (B, 3); a map with an unreachable pocket would otherwise
    count the pocket's hypotheses, which no episode starting outside it meets. `values` are the plans' own
    values, kept where the restriction changes nothing (every connected map)."""
    supports = exact_supports(beliefs)  # (B, N)
    reachable = reachable_cells(planner.designs, poses[:, :2].astype(np.int64))  # (B, H, W)
    restricted = supports & np.repeat(reachable[:, None], NUM_ORIENTATIONS, axis=1).reshape(supports.shape)
    if np.array_equal(restricted, supports):
        return values
    rows, states = np.nonzero(restricted)
    return planner.plan(rows, states, steps_left).values


class OptimalLocalization:
    """The exact optimal policy as a Maze2D method; `summary` reports the ceiling (mean start value over
    the poses each episode can start from, `start_region_values`).

    Its actions read only the designs and the belief (never the true pose); the ceiling reads the start's
    cell, to know which part of the map the episode is in.
    """

    name = "optimal"
    setting = Setting.PAPER  # plans on the map designs

    def __init__(self, config: OptimalConfig):
        self._planner = BatchOptimalPlanner(config.cache_capacity)
        self._start_values: dict[int, float] = {}  # episode id -> value at the first action

    def begin(self, env, episode_ids: np.ndarray, seed: int) -> None:
        self._planner.load(env.maps.numpy())
        self._episode_ids = episode_ids

    def act(self, env, observation, belief, info) -> torch.Tensor:
        steps_left = np.full(env.batch_size, env.config.episode_length - env.step_count)
        plans = self._planner.plan_beliefs(belief.numpy(), steps_left)
        if env.step_count == 0:
            values = start_region_values(self._planner, belief.numpy(), env.true_states().numpy(), plans.values, steps_left)
            self._start_values.update(zip(self._episode_ids.tolist(), values.tolist()))
        return torch.from_numpy(plans.actions.astype(np.int32))

    def summary(self) -> dict:
        return {"ceiling": float(np.mean(list(self._start_values.values())))}
