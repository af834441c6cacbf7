"""Per-episode metrics, one function per environment kind, from the true states and the belief, and the
paper's reward built on them (`step_reward`, what A3C and the Gymnasium adapter both pay).

Each takes (true_states (B, 3) int64 row, col, orientation; belief (B, 4, H, W);
its peaks) and returns (B,) bool flags by name; "acc" is the one a method is
judged by (docs/architecture.md, "Metrics").
"""
import torch

from anl_ti.conventions import CERTAIN_THRESHOLD
from anl_ti.pipeline import BeliefPeaks, flat_state_index

# Cells as close as this (Chebyshev distance) to the true cell count for `acc_within1`.
WITHIN_ONE_CELL = 1


def certain_beliefs(belief: torch.Tensor, peaks: BeliefPeaks) -> torch.Tensor:
    """(B,) bool: the belief's max reaches CERTAIN_THRESHOLD (Maze2D's settled belief)."""
    return peaks.value >= CERTAIN_THRESHOLD


def maze2d_metrics(true_states: torch.Tensor, belief: torch.Tensor, peaks: BeliefPeaks) -> dict[str, torch.Tensor]:
    """certain: max belief >= 1 - 1e-6; acc_argmax: the argmax is the true state; acc: both (exact
    observations make a belief uniform over the states that agree with the history: acc is "localized
    with certainty")."""
    height, width = belief.shape[2:]
    certain = certain_beliefs(belief, peaks)  # (B,)
    on_true_state = peaks.state == flat_state_index(true_states, height, width)  # (B,)
    return {"acc": certain & on_true_state, "acc_argmax": on_true_state, "certain": certain}


def maze3d_metrics(true_states: torch.Tensor, belief: torch.Tensor, peaks: BeliefPeaks) -> dict[str, torch.Tensor]:
    """acc: the argmax cell and orientation are the true ones (a continuous likelihood never makes a belief
    certain); acc_within1: the orientation is right and the cell within Chebyshev distance 1."""
    height, width = belief.shape[2:]
    plane = height * width
    state = peaks.state.to(torch.int64)  # (B,)
    orientation, cell = state // plane, state % plane
    row, col = cell // width, cell % width
    right_orientation = orientation == true_states[:, 2]
    distance = torch.maximum((row - true_states[:, 0]).abs(), (col - true_states[:, 1]).abs())  # (B,) Chebyshev
    return {"acc": right_orientation & (distance == 0), "acc_within1": right_orientation & (distance <= WITHIN_ONE_CELL)}


def belief_entropy(belief: torch.Tensor) -> torch.Tensor:
    """(B,) entropy in nats of (B, 4, H, W) beliefs."""
    flat = belief.flatten(1).double()
    return -(flat * flat.clamp_min(torch.finfo(torch.float64).tiny).log()).sum(dim=1)


def step_reward(peak: torch.Tensor, accurate: torch.Tensor | None) -> torch.Tensor:
    """(B,) reward of a step, a new tensor: the belief's max `peak`, plus 1 where the episode is `accurate`
    (the spec's "acc" flags, given at the episode's end only). A reward is a constant of the loss, also
    where the belief carries a graph (a perception trained through it)."""
    peak = peak.detach()
    return peak.clone() if accurate is None else peak + accurate.to(peak.dtype)
