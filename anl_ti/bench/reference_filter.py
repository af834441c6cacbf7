"""A one-environment NumPy Bayes filter for Maze2D, stepped the way the original
release stepped: one environment at a time, whole-array NumPy operations.

It is the side-by-side reference of `anl bench filter`; tests check that it
agrees with the batched kernels, so the comparison is of equal work.
"""
import numpy as np

from anl_ti.conventions import NUM_ORIENTATIONS, ORIENTATION_STEP, WALL, Action


def _depth_map(design: np.ndarray) -> np.ndarray:
    """(O, H, W) depth of every state, by sweeping each direction once."""
    height, width = design.shape
    free = design != WALL
    depths = np.zeros((NUM_ORIENTATIONS, height, width), dtype=np.int64)
    for o, (d_row, d_col) in enumerate(ORIENTATION_STEP):
        rows = range(height - 1, -1, -1) if d_row > 0 else range(height)
        cols = range(width - 1, -1, -1) if d_col > 0 else range(width)
        for row in rows:
            for col in cols:
                if free[row, col]:
                    ahead_row, ahead_col = row + d_row, col + d_col
                    ahead = depths[o, ahead_row, ahead_col] if 0 <= ahead_row < height and 0 <= ahead_col < width else 0
                    depths[o, row, col] = 1 + ahead
    return depths


class ReferenceFilter:
    """One Maze2D episode: design, true pose, belief."""

    def __init__(self, design: np.ndarray, start: np.ndarray):
        self.design = design
        self.pose = [int(v) for v in start]
        self.depths = _depth_map(design)
        free = (design != WALL).astype(np.float32)
        self.free = free
        # Which states are blocked ahead: their FORWARD leaves them in place.
        self.stays = self.depths == 1
        prior = np.broadcast_to(free, (NUM_ORIENTATIONS,) + design.shape).astype(np.float32)
        self.belief = self._correct(prior / prior.sum())

    def _observe(self) -> int:
        row, col, orientation = self.pose
        return int(self.depths[orientation, row, col])

    def _correct(self, belief_bar: np.ndarray) -> np.ndarray:
        likelihood = (self.depths == self._observe()).astype(np.float32)
        belief = belief_bar * likelihood
        total = belief.sum()
        if total > 0:
            return belief / total
        if likelihood.sum() > 0:
            return likelihood / likelihood.sum()
        prior = np.broadcast_to(self.free, belief.shape)
        return prior / prior.sum()

    def step(self, action: int) -> float:
        row, col, orientation = self.pose
        if action == Action.TURN_LEFT:
            belief_bar = np.roll(self.belief, 1, axis=0)
            self.pose[2] = (orientation + 1) % NUM_ORIENTATIONS
        elif action == Action.TURN_RIGHT:
            belief_bar = np.roll(self.belief, -1, axis=0)
            self.pose[2] = (orientation - 1) % NUM_ORIENTATIONS
        else:
            belief_bar = np.where(self.stays, self.belief, 0.0)
            for o, (d_row, d_col) in enumerate(ORIENTATION_STEP):
                moving = np.where(self.stays[o], 0.0, self.belief[o])
                belief_bar[o] += np.roll(moving, (d_row, d_col), axis=(0, 1))
            d_row, d_col = ORIENTATION_STEP[orientation]
            if self.design[row + d_row, col + d_col] != WALL:
                self.pose[0], self.pose[1] = row + d_row, col + d_col
        self.belief = self._correct(belief_bar)
        return float(self.belief.max())
