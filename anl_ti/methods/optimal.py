"""Exact optimal active localization in Maze2D: the ceiling of any policy.

Maze2D observations are exact, so the belief is uniform over the start
hypotheses that agree with the history, each hypothesis has one current pose,
and no two ever merge: every pose in the belief observes the same depth, so a
FORWARD either blocks them all (depth 1) or moves them all one cell. A node is
therefore a set of poses (plus the steps left), and its value, the
probability of ending with a certain belief, is 1 once one pose remains, 0
when no step is left, and otherwise the best over the three actions of the
hypothesis-weighted value of the children (the poses after the action, split
by the depth each would observe).

The search runs in two stages, on sets held as Python int bitmasks over the
flat state index o*H*W + row*W + col (each action is a few shifts and masks):

1. "Can every pose be localised within d steps?" is an AND-OR search (some
   action such that every child can be within d - 1), memoised with the
   largest d known too few and the smallest known enough. Iterative deepening
   on d finds the shallowest d, which is the tie rule: among actions of value
   1 the planner takes one that localises soonest in the worst case.
2. Only when that fails within the remaining steps does the full value run:
   the fewest hypotheses any policy leaves unlocalised, by branch and bound
   (a set that cannot be localised loses at least two), with stage 1 deciding
   every child that still can be. Among actions that lose equally few it keeps
   the first in the search order.

Memos live in the planner of one design and are shared by every step and
episode on that design (re-planning after a step reuses them). This is the
reference and the fallback of the compiled batch planner (anl_ti.methods.optimal_batch),
which answers the set stage for many episodes at once.
"""
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from anl_ti.conventions import NUM_ORIENTATIONS, ORIENTATION_STEP, WALL, Action
from anl_ti.errors import AnlError
from kernels.planner import NEVER

# Actions as plain ints inside the search: memo entries of ints only are skipped by the garbage collector.
ACTIONS = tuple(int(action) for action in Action)
# Relative belief masses this close are equal (float32 beliefs of <= 4*H*W states).
MASS_TOLERANCE = 1e-3
# A set of poses that cannot all be localised leaves at least two together.
LEAST_LOST = 2
UNKNOWN_BOUNDS = (0, NEVER, ACTIONS[0])  # (too few steps, enough steps, the action for them) of an unseen set


@dataclass(frozen=True)
class Plan:
    """The planner's answer for one belief."""

    action: Action
    value: float  # probability, under the belief, of ending certain with optimal play
    steps: int | None  # worst-case steps to a certain belief when value is 1, else None


def depth_map(design: np.ndarray) -> np.ndarray:
    """(H, W) design -> (O, H, W) int64 depth of every state (0 on walls), one sweep per direction."""
    height, width = design.shape
    free = design != WALL  # (H, W)
    depths = np.zeros((NUM_ORIENTATIONS, height + 2, width + 2), dtype=np.int64)  # padded: the border reads 0
    for o, (d_row, d_col) in enumerate(ORIENTATION_STEP):
        # Sweep against the direction of view so the cell ahead is done first.
        if d_row != 0:
            for row in (range(height - 1, -1, -1) if d_row > 0 else range(height)):
                ahead = depths[o, row + 1 + d_row, 1:-1]
                depths[o, row + 1, 1:-1] = np.where(free[row], ahead + 1, 0)
        else:
            for col in (range(width - 1, -1, -1) if d_col > 0 else range(width)):
                ahead = depths[o, 1:-1, col + 1 + d_col]
                depths[o, 1:-1, col + 1] = np.where(free[:, col], ahead + 1, 0)
    return depths[:, 1:-1, 1:-1]


def _bits(flags: np.ndarray) -> int:
    """A flat bool array -> the int whose bit i is flags[i]."""
    return int.from_bytes(np.packbits(flags, bitorder="little").tobytes(), "little")


def states_of(mask: int) -> np.ndarray:
    """The (K,) indices of the set bits of `mask`, ascending."""
    raw = np.frombuffer(mask.to_bytes((mask.bit_length() + 7) // 8, "little"), dtype=np.uint8)
    return np.flatnonzero(np.unpackbits(raw, bitorder="little"))


def _score(option: tuple) -> int:
    return option[0]


class ExactPlanner:
    """The optimal policy on one Maze2D design, with memos kept across calls."""

    def __init__(self, design: np.ndarray, depths: np.ndarray | None = None):
        design = np.asarray(design)
        if design.ndim != 2:
            raise AnlError(f"a design is (H, W), got shape {design.shape}")
        self.design = design
        height, width = design.shape
        self._plane = height * width
        self.num_states = NUM_ORIENTATIONS * self._plane
        depths = depth_map(design) if depths is None else np.asarray(depths, dtype=np.int64)  # (O, H, W)
        free = np.broadcast_to(design != WALL, depths.shape)  # (O, H, W)
        flat_depths = depths.reshape(-1)  # (N,)
        values, counts = np.unique(depths[free], return_counts=True)
        # The commonest depth first, so that splitting a set usually ends after a few masks.
        self._depth_masks = tuple(_bits(flat_depths == values[k]) for k in np.argsort(-counts, kind="stable"))
        self._all = (1 << self.num_states) - 1
        self._first_plane = (1 << self._plane) - 1
        self._last_plane_shift = (NUM_ORIENTATIONS - 1) * self._plane
        self._row = width
        # FORWARD moves a state's bit by its orientation's index step unless a wall is ahead.
        self._steps = tuple(d_row * width + d_col for d_row, d_col in ORIENTATION_STEP)
        if self._steps != (1, -width, -1, width):
            raise AnlError("the FORWARD bit shifts assume orientations east, north, west, south")
        self._movers = (self._turn_left, self._turn_right, self._forward)  # by action
        can_move = free & (depths > 1)  # (O, H, W) the states that FORWARD takes one cell on
        movable = []
        for o in range(NUM_ORIENTATIONS):
            plane = np.zeros_like(can_move)
            plane[o] = can_move[o]
            movable.append(_bits(plane.reshape(-1)))
        self._movable = tuple(movable)  # per orientation
        self._stay = _bits((free & (depths == 1)).reshape(-1))
        # set -> (the largest d known not enough, the smallest d known enough, the action for it)
        self._bounds: dict[int, tuple[int, int, int]] = {}
        self._expansions: dict[int, tuple] = {}  # set -> ((action, open children), ...) best first
        self._lost: dict[tuple, tuple] = {}  # (set, steps) -> (poses lost or a lower bound, exact, action)

    # -- the set stage ---------------------------------------------------------------------

    def move(self, states: int, action: int) -> int:
        """The set of poses `states` (a bitmask) after `action`."""
        return self._movers[action](states)

    def _turn_left(self, states: int) -> int:  # o -> o + 1: one plane up, the last wraps to the first
        return ((states << self._plane) & self._all) | (states >> self._last_plane_shift)

    def _turn_right(self, states: int) -> int:
        return (states >> self._plane) | ((states & self._first_plane) << self._last_plane_shift)

    def _forward(self, states: int) -> int:
        east, north, west, south = self._movable  # FORWARD steps: +1, -W, -1, +W in the flat index
        row = self._row
        return (
            (states & self._stay) | ((states & east) << 1) | ((states & north) >> row)
            | ((states & west) >> 1) | ((states & south) << row)
        )

    def split(self, states: int) -> list[int]:
        """The non-empty groups of `states` by the depth they observe."""
        groups = []
        for mask in self._depth_masks:
            group = states & mask
            if group:
                groups.append(group)
                states ^= group
                if not states:
                    break
        return groups

    def _expand(self, states: int) -> list:
        """Per action the children that are not yet localised, the most splitting action first."""
        options = []
        for action, mover in zip(ACTIONS, self._movers):
            children = [g for g in self.split(mover(states)) if g & (g - 1)]
            score = 0  # the sum of squared child sizes: fewest hypotheses left together first
            if children:
                sizes = [g.bit_count() for g in children]
                if len(children) > 1:  # the largest child first: it fails soonest
                    order = sorted(range(len(children)), key=sizes.__getitem__, reverse=True)
                    children = [children[k] for k in order]
                for size in sizes:
                    score += size * size
            options.append((score, action, children))
        options.sort(key=_score)  # stable: equal scores keep the action order
        expansion = [(action, children) for _, action, children in options]
        self._expansions[states] = expansion
        return expansion

    def _localises_in_one(self, states: int) -> int | None:
        """An action after which every pose of `states` observes its own depth, if there is one."""
        for action, mover in zip(ACTIONS, self._movers):
            rest = mover(states)
            if rest.bit_count() > len(self._depth_masks):  # more poses than depths: two must share one
                continue
            for mask in self._depth_masks:
                group = rest & mask
                if group & (group - 1):
                    break
                rest ^= group
                if not rest:
                    return action
        return None

    def can_localise(self, states: int, steps: int) -> bool:
        """Whether some policy makes every pose in `states` (>= 2 of them) certain within `steps`."""
        memo = self._bounds
        bounds = memo.get(states)
        if bounds is not None:
            if steps <= bounds[0]:
                return False
            if steps >= bounds[1]:
                return True
        if steps == 1:  # most calls: decided without building (and keeping) the expansion
            action = self._localises_in_one(states)
            if action is None:
                self._record_failure(states, 1)
                return False
            self._record_success(states, 1, action)
            return True
        expansion = self._expansions.get(states) or self._expand(states)
        below = steps - 1
        for action, children in expansion:
            if not children:
                self._record_success(states, 1, action)
                return True
            # The child known to need the most steps goes first; one known to need more than steps - 1
            # rules the action out at once, and children known to need no more are skipped.
            hardest, hardest_known, open_children = -1, -1, []
            for child in children:
                known = memo.get(child)
                if known is None:
                    open_children.append(child)
                elif known[1] > below:
                    if known[0] > hardest_known:
                        hardest, hardest_known = len(open_children), known[0]
                    open_children.append(child)
            if hardest_known >= below:
                continue
            if hardest > 0:
                open_children[0], open_children[hardest] = open_children[hardest], open_children[0]
            for child in open_children:
                if not self.can_localise(child, below):
                    k = children.index(child)
                    children[0], children[k] = child, children[0]  # the child that failed goes first next time
                    break
            else:
                self._record_success(states, steps, action)
                return True
        self._record_failure(states, steps)
        return False

    # The search below a set may have tightened its bounds meanwhile: update the entry as it is now.
    def _record_failure(self, states: int, steps: int) -> None:
        _, solved, action = self._bounds.get(states, UNKNOWN_BOUNDS)
        self._bounds[states] = (steps, solved, action)

    def _record_success(self, states: int, steps: int, action: int) -> None:
        failed = self._bounds.get(states, UNKNOWN_BOUNDS)[0]
        self._bounds[states] = (failed, steps, action)

    def shallowest(self, states: int, limit: int) -> tuple[int, int] | None:
        """(fewest worst-case steps to localise `states` (>= 2 poses), the action), or None if over `limit`."""
        bounds = self._bounds.get(states)
        for steps in range(1 if bounds is None else bounds[0] + 1, limit + 1):
            if self.can_localise(states, steps):
                solved = self._bounds[states]
                return solved[1], solved[2]
        return None

    def forget_expansions(self) -> None:
        """Drop the cached children (most of the memory); the bounds, which hold the answers, stay."""
        self._expansions.clear()

    # -- the value stage ------------------------------------------------------------------

    def _least_lost(self, states: int, steps: int, cap: int) -> tuple[int, int]:
        """(the fewest poses of `states` that any policy leaves unlocalised after `steps`, its first action),
        exact when below `cap`; otherwise a lower bound of at least `cap` (branch and bound)."""
        count = states.bit_count()
        if steps == 0:
            return count, ACTIONS[0]
        key = (states, steps)
        known = self._lost.get(key)  # (lost or a lower bound of it, exact, action)
        if known is not None and (known[1] or known[0] >= cap):
            return known[0], known[2]
        if self.can_localise(states, steps):
            result = (0, True, self._bounds[states][2])
        elif count == LEAST_LOST:
            result = (count, True, ACTIONS[0])  # two poses that cannot be told apart are both lost
        else:
            result = self._search_lost(states, steps, cap)
        self._lost[key] = result
        return result[0], result[2]

    def _search_lost(self, states: int, steps: int, cap: int) -> tuple[int, bool, int]:
        """`_least_lost` for a set that cannot all be localised: (lost, exact, action)."""
        best, best_action = cap, None  # only losses below `best` are of interest
        for action, children in self._expand(states):  # the most splitting first: meets the floor soonest
            # Children that can still be localised lose nothing; each other loses at least two.
            open_children = [child for child in children if steps == 1 or not self.can_localise(child, steps - 1)]
            still_to_lose = LEAST_LOST * len(open_children)
            lost = 0
            for child in open_children:
                still_to_lose -= LEAST_LOST
                if lost + LEAST_LOST + still_to_lose >= best:  # cannot beat the best: ties keep the earlier action
                    break
                lost += self._least_lost(child, steps - 1, best - lost - still_to_lose)[0]
            else:
                if lost < best:
                    best, best_action = lost, action
                    if lost == LEAST_LOST:
                        break
        if best_action is None:
            return cap, False, ACTIONS[0]
        return best, True, best_action

    # -- the answer ------------------------------------------------------------------------

    def plan_states(self, states: np.ndarray, steps_left: int) -> Plan:
        """The optimal action when the hypotheses' current poses are the flat `states` (K,)."""
        states = np.asarray(states, dtype=np.int64)
        if states.size == 0 or states.min() < 0 or states.max() >= self.num_states:
            raise AnlError(f"hypotheses must be flat state indices in [0, {self.num_states})")
        flags = np.zeros(self.num_states, dtype=bool)
        flags[states] = True
        return self.plan_support(_bits(flags), steps_left)

    def plan_support(self, support: int, steps_left: int) -> Plan:
        """The optimal action when the hypotheses' current poses are the set bits of `support`."""
        if steps_left < 0:
            raise AnlError(f"steps left must be non-negative, got {steps_left}")
        if not support & (support - 1):
            return Plan(Action(ACTIONS[0]), 1.0, 0)
        found = self.shallowest(support, steps_left)
        if found is not None:
            steps, action = found
            return Plan(Action(action), 1.0, steps)
        count = support.bit_count()
        lost, action = self._least_lost(support, steps_left, count + 1)
        return Plan(Action(action), (count - lost) / count, None)


def exact_supports(beliefs: np.ndarray) -> np.ndarray:
    """(B, O, H, W) exact Maze2D beliefs (uniform over their support) -> (B, N) bool supports."""
    beliefs = np.asarray(beliefs)
    if beliefs.ndim != 4 or beliefs.shape[1] != NUM_ORIENTATIONS:
        raise AnlError(f"beliefs are (B, {NUM_ORIENTATIONS}, H, W), got shape {beliefs.shape}")
    flat = beliefs.reshape(beliefs.shape[0], -1)  # (B, N)
    smallest = np.where(flat > 0, flat, np.inf).min(axis=1)  # (B,) least positive mass
    if not np.all(np.isfinite(smallest)):
        raise AnlError("a belief with no support has no hypotheses")
    if np.any(flat.max(axis=1) > smallest * (1 + MASS_TOLERANCE)):
        raise AnlError("not an exact Maze2D belief: its mass differs over its support")
    return flat > 0


class PlannerCache:
    """Planners by design, least recently used dropped first (their memos hold the work done)."""

    def __init__(self, capacity: int):
        if capacity < 1:
            raise AnlError(f"planner cache capacity must be positive, got {capacity}")
        self.capacity = capacity
        self._planners: OrderedDict[tuple, ExactPlanner] = OrderedDict()

    def planner(self, design: np.ndarray, depths: np.ndarray | None = None) -> ExactPlanner:
        key = (design.shape, design.tobytes())
        planner = self._planners.get(key)
        if planner is None:
            planner = ExactPlanner(design, depths)
            self._planners[key] = planner
            if len(self._planners) > self.capacity:
                self._planners.popitem(last=False)
        else:
            self._planners.move_to_end(key)
        return planner
