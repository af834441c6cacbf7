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
"""
from dataclasses import dataclass

import numpy as np
import torch

from anl_ti.conventions import Action
from anl_ti.errors import AnlError
from anl_ti.optimal import PlannerCache, exact_supports
from kernels.planner import CAN, BatchPlanner, PlannerCapacity

NOT_CERTAIN = -1  # the steps of a plan whose value is below 1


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
        self._designs = designs.copy()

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

    def _loaded(self) -> BatchPlanner:
        if self._kernel is None:
            raise AnlError("load designs before planning")
        return self._kernel


def optimal_actions(
    designs: np.ndarray, beliefs: np.ndarray, steps_left: np.ndarray, planner: BatchOptimalPlanner
) -> tuple[np.ndarray, np.ndarray]:
    """Label a batch for imitation: (B, H, W) designs, (B, O, H, W) exact beliefs, (B,) steps left ->
    (B,) int64 optimal actions and (B,) float64 values (probability of ending certain)."""
    designs, beliefs = np.asarray(designs), np.asarray(beliefs)
    if beliefs.ndim != 4 or beliefs.shape[:1] + beliefs.shape[2:] != designs.shape:
        raise AnlError(f"beliefs {beliefs.shape} do not match designs {designs.shape}")
    planner.load(designs)
    plans = planner.plan_beliefs(beliefs, steps_left)
    return plans.actions, plans.values


@dataclass(frozen=True)
class OptimalConfig:
    # Designs whose Python planners (the fallback, and their memos) are kept: the 7 x 7 test set repeats designs.
    cache_capacity: int = 1000


class OptimalLocalization:
    """The exact optimal policy as a Maze2D method; `summary` reports the ceiling (mean start value).

    It reads only the designs and the belief (never the true pose).
    """

    name = "optimal"

    def __init__(self, config: OptimalConfig):
        self._planner = BatchOptimalPlanner(config.cache_capacity)
        self._start_values: dict[int, float] = {}  # episode id -> value at the first action

    def begin(self, env, episode_ids: np.ndarray, seed: int) -> None:
        self._planner.load(env.designs.numpy())
        self._episode_ids = episode_ids

    def act(self, env, observation, belief, info) -> torch.Tensor:
        steps_left = np.full(env.batch_size, env.config.episode_length - env.step_count)
        plans = self._planner.plan_beliefs(belief.numpy(), steps_left)
        if env.step_count == 0:
            self._start_values.update(zip(self._episode_ids.tolist(), plans.values.tolist()))
        return torch.from_numpy(plans.actions.astype(np.int32))

    def summary(self) -> dict:
        return {"ceiling": float(np.mean(list(self._start_values.values())))}
