"""The planner of generalised Active Markov Localization (docs/architecture.md, "Methods").

The utility of an action sequence is the expected reduction of the belief's
entropy after the sequence and the observations it brings; the expectation is
over the candidate states of the current belief (its states above a small
threshold), each of which, under a perfect world model, follows one
deterministic path and sees one observation per step. Grouping the
candidates by observation history gives the posteriors: a group's posterior is
its members' mass on their final states, members that land on the same state
merged. With w_i the candidate masses (summing to 1), G(i) the mass of i's
group and F(i) the mass of i's group on i's final state,

    E[H] = sum_groups P(g) H(g) = -sum_i w_i log(F(i) / G(i)).

The best sequence has the least expected entropy; ties (frequent: often no
sequence of n_l actions separates any two hypotheses) go to the sequence whose
best one-action extension has the least expected entropy, and only then are
broken at random. Purely random ties (`extend_ties=False`) make n_l = 1 little
better than random actions once no single action is informative.

Everything is batched: all |A|^n sequences of all candidates of all planning
environments are one kernel launch per tree level (`kernels.aml`), and level
d+1 is expanded from level d, so sequences that share a prefix share its
states and observations. A node compares its K candidates pairwise (K^2
work); chunks of environments keep memory bounded, so any number of
candidates (any n_m) stays exact, only slower.

The world is pluggable: the planner reads only a `TabularWorld`, each state's
successor under each action and the observation it brings. Maze2D builds one
from its depth maps (`depth_world`); a 3D environment can build its own from
observations rendered (and discretised) at each state.
"""
from dataclasses import dataclass

import torch

from anl_ti.conventions import NUM_ACTIONS
from anl_ti.envs.maze2d import successor_array
from kernels import aml as kernels

# Largest (environments x sequences x candidates) tree level planned at once;
# larger batches are planned in chunks of environments, so any n_m stays exact.
MAX_PLAN_ELEMENTS = 1 << 24
# Expected entropies closer than this are a tie (float64; distinct values differ by far more).
TIE_TOLERANCE = 1e-9


@dataclass(frozen=True)
class TabularWorld:
    """A perfect world model as tables over flat state indices, for B environments."""

    successors: torch.Tensor  # (B, S, A) int32: the state each action leads to
    observations: torch.Tensor  # (B, S) int32: the (discrete) observation each state brings


def depth_world(depths: torch.Tensor) -> TabularWorld:
    """The exact Maze2D world from its depth maps (B, O, H, W): turns roll the
    orientation, FORWARD moves one cell unless a wall is right ahead."""
    batch = depths.shape[0]
    successors = torch.from_numpy(successor_array(depths.numpy())).transpose(1, 2)  # (B, S, A)
    observations = depths.to(torch.int32).reshape(batch, -1)  # (B, S)
    return TabularWorld(successors.to(torch.int32).contiguous(), observations.contiguous())


def expected_entropies(
    world: TabularWorld, env_rows: torch.Tensor, states: torch.Tensor, weights: torch.Tensor, horizon: int,
    first_level: int | None = None,
) -> list[torch.Tensor]:
    """Expected entropy after every action sequence of each length first_level..horizon.

    env_rows (P,): the world's environments to plan for; states (P, K) candidate states; weights
    (P, K) their masses, summing to 1 per row (padding: any state, weight 0).
    Returns one (P, A^d) float64 tensor per length d (first_level defaults to
    horizon); sequence index sum_i a_i A^(d-1-i), so the first action is the
    most significant digit and sequence j's one-action extensions are j*A + a.
    """
    first_level = horizon if first_level is None else first_level
    rows, count = states.shape
    num_states = world.successors.shape[1]
    weights = weights.to(torch.float64).contiguous()  # (P, K)
    env_rows = env_rows.to(torch.int32).contiguous()  # (P,)
    current = states.to(torch.int32).reshape(rows, 1, count).contiguous()  # (P, N=1, K): the tree's root
    labels = torch.zeros_like(current)  # (P, N, K): at the root every history is the empty one
    levels = []
    for depth in range(1, horizon + 1):
        nodes = current.shape[1]
        child_states = torch.empty(rows, nodes * NUM_ACTIONS, count, dtype=torch.int32)  # (P, N*A, K)
        child_labels = torch.empty_like(child_states)
        kernels.expand_level(
            world.successors.view(-1), world.observations.view(-1), env_rows, current.view(-1), labels.view(-1),
            child_states.view(-1), child_labels.view(-1), rows, nodes, count, num_states,
        )
        current, labels = child_states, child_labels
        if depth >= first_level:
            entropies = torch.empty(rows, nodes * NUM_ACTIONS, dtype=torch.float64)  # (P, N*A)
            kernels.level_entropies(
                current.view(-1), labels.view(-1), weights.view(-1), entropies.view(-1), rows, nodes * NUM_ACTIONS, count,
            )
            levels.append(entropies)
    return levels


def least(scores: torch.Tensor, among: torch.Tensor) -> torch.Tensor:
    """(P, N) scores, (P, N) bool -> (P, N) bool: those of `among` whose score ties the least among them."""
    masked = torch.where(among, scores, torch.inf)
    return among & (masked <= masked.min(dim=1, keepdim=True).values + TIE_TOLERANCE)


def pick_at_random(tied: torch.Tensor, uniforms: torch.Tensor) -> torch.Tensor:
    """(P, N) bool (a True in every row), (P,) uniforms in [0, 1) -> (P,) the index of one True, drawn by the uniform."""
    ties = tied.sum(dim=1)  # (P,)
    pick = torch.minimum((uniforms * ties).to(torch.int64), ties - 1)  # (P,) which of the tied
    position = tied.cumsum(dim=1) - 1  # (P, N) rank of each tied sequence among the tied
    return (tied & (position == pick.unsqueeze(1))).to(torch.int64).argmax(dim=1)


def sequence_actions(index: torch.Tensor, horizon: int) -> torch.Tensor:
    """(P,) sequence indices -> (P, horizon) actions, first action first."""
    powers = NUM_ACTIONS ** torch.arange(horizon - 1, -1, -1)  # (horizon,)
    return (index.unsqueeze(1) // powers) % NUM_ACTIONS


def candidates(belief: torch.Tensor, threshold: float) -> tuple[torch.Tensor, torch.Tensor]:
    """(P, S) beliefs -> the states above `threshold` (P, K) and their renormalised
    masses (P, K), K the largest count; shorter rows are padded with their first
    state at weight 0."""
    count = int((belief > threshold).sum(dim=1).max())
    mass, states = belief.topk(count, dim=1)  # (P, K), largest first
    kept = mass > threshold
    states = torch.where(kept, states, states[:, :1])
    weights = torch.where(kept, mass, 0.0).to(torch.float64)
    return states, weights / weights.sum(dim=1, keepdim=True)


@dataclass(frozen=True)
class PlannerConfig:
    horizon: int  # look-ahead n_l (cut to the steps left in the episode by the caller)
    threshold: float  # states at or below this mass are not candidates
    # Break ties among the best sequences by their best one-action extension
    # before breaking them at random (the caller turns it off at the episode's end).
    extend_ties: bool = True


def best_sequences(
    world: TabularWorld, env_rows: torch.Tensor, states: torch.Tensor, weights: torch.Tensor, uniforms: torch.Tensor,
    config: PlannerConfig,
) -> torch.Tensor:
    """(P,) index of the sequence of least expected entropy for each environment (see `plan`)."""
    horizon = config.horizon
    if config.extend_ties:
        entropies, extended = expected_entropies(world, env_rows, states, weights, horizon + 1, first_level=horizon)
    else:
        (entropies,) = expected_entropies(world, env_rows, states, weights, horizon)
    best = least(entropies, torch.ones_like(entropies, dtype=torch.bool))  # (P, N)
    if config.extend_ties:
        continuation = extended.reshape(*entropies.shape, NUM_ACTIONS).min(dim=-1).values  # (P, N)
        best = least(continuation, best)
    return pick_at_random(best, uniforms)


def plan(
    world: TabularWorld, env_rows: torch.Tensor, belief: torch.Tensor, uniforms: torch.Tensor, config: PlannerConfig,
) -> torch.Tensor:
    """Best action sequences for P environments.

    env_rows (P,): the world's environments to plan for; belief (P, S) their flat
    beliefs; uniforms (P,) for the ties. The best sequence has the least expected entropy after `horizon`
    actions; among equals, the least expected entropy after its best one-action
    extension (with `extend_ties`); among equals still, one at random.
    Returns (P, horizon) int64 actions. Environments are planned in chunks that
    keep the tree tensors under MAX_PLAN_ELEMENTS.
    """
    states, weights = candidates(belief, config.threshold)  # (P, K)
    rows, count = states.shape
    depth = config.horizon + int(config.extend_ties)
    chunk = max(1, MAX_PLAN_ELEMENTS // (NUM_ACTIONS**depth * count))
    chosen = []
    for begin in range(0, rows, chunk):
        part = slice(begin, begin + chunk)
        chosen.append(best_sequences(world, env_rows[part], states[part], weights[part], uniforms[part], config))
    return sequence_actions(torch.cat(chosen), config.horizon)
