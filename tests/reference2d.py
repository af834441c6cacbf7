"""Plain NumPy references for the Maze2D filter, one environment at a time."""
import numpy as np

from anl_ti.conventions import NUM_ORIENTATIONS, ORIENTATION_STEP, WALL, Action


def blocked(design, row, col):
    height, width = design.shape
    return not (0 <= row < height and 0 <= col < width) or design[row, col] == WALL


def depth(design, row, col, orientation):
    d_row, d_col = ORIENTATION_STEP[orientation]
    count = 0
    while not blocked(design, row, col):
        count += 1
        row, col = row + d_row, col + d_col
    return count


def depth_map(design):
    height, width = design.shape
    out = np.zeros((NUM_ORIENTATIONS, height, width), dtype=np.uint8)
    for o in range(NUM_ORIENTATIONS):
        for row in range(height):
            for col in range(width):
                out[o, row, col] = depth(design, row, col, o)
    return out


def move(design, pose, action):
    row, col, orientation = pose
    if action == Action.TURN_LEFT:
        return row, col, (orientation + 1) % NUM_ORIENTATIONS
    if action == Action.TURN_RIGHT:
        return row, col, (orientation - 1) % NUM_ORIENTATIONS
    d_row, d_col = ORIENTATION_STEP[orientation]
    if blocked(design, row + d_row, col + d_col):
        return row, col, orientation
    return row + d_row, col + d_col, orientation


def transition(design, belief, action):
    """Push every state's mass to where `action` takes it."""
    out = np.zeros_like(belief)
    height, width = design.shape
    for o in range(NUM_ORIENTATIONS):
        for row in range(height):
            for col in range(width):
                if belief[o, row, col] == 0:
                    continue
                new_row, new_col, new_o = move(design, (row, col, o), action)
                out[new_o, new_row, new_col] += belief[o, row, col]
    return out


def likelihood(depths, observed):
    return (depths == observed).astype(np.float32)


def correction(belief_bar, lik, design):
    product = belief_bar * lik
    if product.sum() > 0:
        return product / product.sum()
    if lik.sum() > 0:
        return lik / lik.sum()
    prior = np.broadcast_to(design == 0, belief_bar.shape).astype(np.float32)
    return prior / prior.sum()
