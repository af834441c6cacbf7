"""Batched Bayes-filter kernels on a grid: depth, likelihood, transition, correction.

Every kernel takes B environments at once, each with its own map. Arrays are
passed flat (one dimension) and indexed with explicit offsets: Taichi's
multi-dimensional ndarray indexing costs several times more per cell on the
CPU. Logical shapes:
  designs      (B, H, W)     uint8, 1 = wall; the border must be all walls
  belief, lik  (B, 4, H, W)  float32
  depths       (B, 4, H, W)  uint8, the depth each state would observe
  poses        (B, 3)        int32 row, col, orientation
  actions      (B,)          int32
The outermost loop runs over environments in parallel; one environment's
planes are then read serially, which keeps its data in cache and lets one
launch normalise its own belief.

`filter_step` fuses the agent's half of a Maze2D step (transition, one-hot
depth likelihood, correction, max/argmax) into one launch, visiting only the
states that can explain the observation (`depth_index`); the environment's
half (motion and observation) is `anl_ti.envs.maze2d`'s. It needs the wall
border: the cell behind a free cell is then always inside the map.
"""
from anl_ti.conventions import BLOCKED_AHEAD_DEPTH, NUM_ORIENTATIONS, WALL, Action
from anl_ti.runtime import ti

FLAT_U8 = ti.types.ndarray(dtype=ti.u8, ndim=1)
FLAT_F32 = ti.types.ndarray(dtype=ti.f32, ndim=1)
FLAT_I32 = ti.types.ndarray(dtype=ti.i32, ndim=1)

TURN_LEFT = int(Action.TURN_LEFT)
TURN_RIGHT = int(Action.TURN_RIGHT)
POSE_ROW, POSE_COL, POSE_ORIENTATION = 0, 1, 2
POSE_SIZE = 3
# A belief buffer whose non-zero states are not known to be of one depth.
UNKNOWN_SUPPORT = -1


@ti.func
def step_of(orientation):
    """(d_row, d_col) of one FORWARD step: 0 east, 1 north, 2 west, 3 south."""
    d_row = 0
    d_col = 0
    if orientation == 0:
        d_col = 1
    elif orientation == 1:
        d_row = -1
    elif orientation == 2:
        d_col = -1
    else:
        d_row = 1
    return d_row, d_col


@ti.func
def turned(orientation, action):
    """The orientation after a turn (unchanged by FORWARD)."""
    result = orientation
    if action == TURN_LEFT:
        result = (orientation + 1) % NUM_ORIENTATIONS
    elif action == TURN_RIGHT:
        result = (orientation + NUM_ORIENTATIONS - 1) % NUM_ORIENTATIONS
    return result


@ti.func
def source_orientation(orientation, action):
    """The orientation plane whose mass a turn brings into `orientation`."""
    result = orientation
    if action == TURN_LEFT:
        result = (orientation + NUM_ORIENTATIONS - 1) % NUM_ORIENTATIONS
    elif action == TURN_RIGHT:
        result = (orientation + 1) % NUM_ORIENTATIONS
    return result


@ti.func
def is_blocked(designs: ti.template(), b, row, col, height, width):
    """A wall or outside the map."""
    blocked = True
    if 0 <= row < height and 0 <= col < width:
        blocked = designs[(b * height + row) * width + col] == WALL
    return blocked


@ti.func
def depth_ahead(designs: ti.template(), b, row, col, orientation, height, width):
    """Free cells from (row, col) inclusive to the first wall ahead; 0 on a wall."""
    d_row, d_col = step_of(orientation)
    depth = 0
    r = row
    c = col
    while not is_blocked(designs, b, r, c, height, width):
        depth += 1
        r += d_row
        c += d_col
    return depth


@ti.func
def normalise(belief: ti.template(), base, count, total):
    scale = 1.0 / total
    for i in range(count):
        belief[base + i] *= scale


@ti.func
def max_and_argmax(belief: ti.template(), base, count):
    best = belief[base]
    best_index = 0
    for i in range(1, count):
        if belief[base + i] > best:
            best = belief[base + i]
            best_index = i
    return best, best_index


@ti.kernel
def depth_maps(designs: FLAT_U8, depths: FLAT_U8, batch: ti.i32, height: ti.i32, width: ti.i32):
    """depths[b, o, row, col]: the depth that state would observe (0 on walls)."""
    for b, o, row, col in ti.ndrange(batch, NUM_ORIENTATIONS, height, width):
        index = ((b * NUM_ORIENTATIONS + o) * height + row) * width + col
        depths[index] = ti.u8(depth_ahead(designs, b, row, col, o, height, width))


@ti.kernel
def depth_observations(designs: FLAT_U8, poses: FLAT_I32, observed: FLAT_I32, height: ti.i32, width: ti.i32):
    for b in observed:
        row = poses[b * POSE_SIZE + POSE_ROW]
        col = poses[b * POSE_SIZE + POSE_COL]
        orientation = poses[b * POSE_SIZE + POSE_ORIENTATION]
        observed[b] = depth_ahead(designs, b, row, col, orientation, height, width)


@ti.kernel
def depth_likelihood(depths: FLAT_U8, observed: FLAT_I32, likelihood: FLAT_F32, states: ti.i32):
    """1 where a state's depth equals the observed depth, else 0 (one-hot depth)."""
    for index in likelihood:
        value = 0.0
        if ti.i32(depths[index]) == observed[index // states]:
            value = 1.0
        likelihood[index] = value


@ti.kernel
def transition(
    designs: FLAT_U8, belief: FLAT_F32, actions: FLAT_I32, belief_bar: FLAT_F32,
    batch: ti.i32, height: ti.i32, width: ti.i32,
):
    """Turns roll the orientation axis; FORWARD shifts each plane one cell in its
    own direction, and mass whose next cell is blocked stays where it is."""
    plane = height * width
    for b, o, row, col in ti.ndrange(batch, NUM_ORIENTATIONS, height, width):
        action = actions[b]
        base = b * NUM_ORIENTATIONS * plane
        cell = row * width + col
        value = 0.0
        if action == TURN_LEFT or action == TURN_RIGHT:
            value = belief[base + source_orientation(o, action) * plane + cell]
        elif not is_blocked(designs, b, row, col, height, width):
            d_row, d_col = step_of(o)
            if not is_blocked(designs, b, row - d_row, col - d_col, height, width):
                value = belief[base + o * plane + cell - d_row * width - d_col]
            if is_blocked(designs, b, row + d_row, col + d_col, height, width):
                value += belief[base + o * plane + cell]
        belief_bar[base + o * plane + cell] = value


@ti.kernel
def correction(
    belief_bar: FLAT_F32, likelihood: FLAT_F32, designs: FLAT_U8, belief: FLAT_F32,
    belief_max: FLAT_F32, plane: ti.i32,
):
    """Bel = Bel_bar * Lik / Z; if Z == 0 the normalised likelihood, and if that
    is zero too the uniform prior over free states."""
    states = NUM_ORIENTATIONS * plane
    for b in belief_max:
        base = b * states
        total = 0.0
        for i in range(states):
            value = belief_bar[base + i] * likelihood[base + i]
            belief[base + i] = value
            total += value
        if total <= 0.0:
            for i in range(states):
                belief[base + i] = likelihood[base + i]
                total += likelihood[base + i]
        if total <= 0.0:
            for i in range(states):
                value = 0.0
                if designs[b * plane + i % plane] != WALL:
                    value = 1.0
                belief[base + i] = value
                total += value
        normalise(belief, base, states, total)
        best, _ = max_and_argmax(belief, base, states)
        belief_max[b] = best


def depth_index_slots(height: int, width: int) -> int:
    """Entries per environment of the (depth, orientation) index's offsets."""
    return (max(height, width) + 1) * NUM_ORIENTATIONS + 1


@ti.kernel
def depth_index(depths: FLAT_U8, order: FLAT_I32, offsets: FLAT_I32, states: ti.i32, slots: ti.i32):
    """Counting-sort each environment's states by (depth, orientation).

    The states of depth d and orientation o are order[offsets[k] : offsets[k+1]]
    (per environment) with k = d * 4 + o; `filter_step` then visits only the
    states whose likelihood is not zero.
    """
    for b in range(depths.shape[0] // states):
        base = b * states
        slot_base = b * slots
        for k in range(slots):
            offsets[slot_base + k] = 0
        plane = states // NUM_ORIENTATIONS
        for i in range(states):
            key = ti.i32(depths[base + i]) * NUM_ORIENTATIONS + i // plane
            offsets[slot_base + key + 1] += 1
        for k in range(1, slots):
            offsets[slot_base + k] += offsets[slot_base + k - 1]
        for i in range(states):
            key = ti.i32(depths[base + i]) * NUM_ORIENTATIONS + i // plane
            # offsets[key] is used as a cursor here and restored below.
            order[base + offsets[slot_base + key]] = i
            offsets[slot_base + key] += 1
        for j in range(slots - 1):
            k = slots - 1 - j
            offsets[slot_base + k] = offsets[slot_base + k - 1]
        offsets[slot_base] = 0


@ti.kernel
def filter_step(
    order: FLAT_I32,
    offsets: FLAT_I32,
    belief: FLAT_F32,
    actions: FLAT_I32,
    observed: FLAT_I32,
    new_belief: FLAT_F32,
    belief_max: FLAT_F32,
    belief_argmax: FLAT_I32,
    stale_depth: FLAT_I32,
    height: ti.i32,
    width: ti.i32,
    move: ti.template(),
):
    """The belief update of one Maze2D step for every b: the transition by the
    action (if `move`), then the one-hot likelihood of the observed depth and
    the correction; reports the new belief's max and flat argmax.

    The likelihood is zero off the observed depth, so only the states of that
    depth (from `depth_index`) are computed. `stale_depth[b]` says which states
    of `new_belief` may be non-zero from its last use (those of one depth, or
    all where it is UNKNOWN_SUPPORT); only they are cleared, and it is updated.
    With move=False this is an episode's first update, of the prior in `belief`.
    The walls are the states of depth 0 in the index, so no map is needed.
    """
    plane = height * width
    states = NUM_ORIENTATIONS * plane
    slots = offsets.shape[0] // observed.shape[0]  # depth_index_slots per environment
    for b in observed:
        action = actions[b]
        base = b * states
        seen = observed[b]
        stale = stale_depth[b]
        if stale == UNKNOWN_SUPPORT:
            for i in range(states):
                new_belief[base + i] = 0.0
        else:
            for k in range(offsets[b * slots + stale * NUM_ORIENTATIONS], offsets[b * slots + (stale + 1) * NUM_ORIENTATIONS]):
                new_belief[base + order[base + k]] = 0.0
        stale_depth[b] = seen
        first = offsets[b * slots + seen * NUM_ORIENTATIONS]
        last = offsets[b * slots + (seen + 1) * NUM_ORIENTATIONS]
        total = 0.0
        best = 0.0
        best_index = 0
        for o in range(NUM_ORIENTATIONS):
            # Where each state's mass comes from: the same cell of another
            # plane (turns), or the cell behind (FORWARD).
            source_shift = 0
            stays = False
            if ti.static(move):
                if action == TURN_LEFT or action == TURN_RIGHT:
                    source_shift = (source_orientation(o, action) - o) * plane
                else:
                    d_row, d_col = step_of(o)
                    source_shift = -(d_row * width + d_col)
                    # All these states observe `seen`; depth 1 = blocked ahead.
                    stays = seen == BLOCKED_AHEAD_DEPTH
            key = b * slots + seen * NUM_ORIENTATIONS + o
            for k in range(offsets[key], offsets[key + 1]):
                state = order[base + k]
                value = belief[base + state + source_shift]
                if stays:
                    value += belief[base + state]
                new_belief[base + state] = value
                total += value
                if value > best:
                    best = value
                    best_index = state
        if total <= 0.0:
            # The belief ruled this observation out: the normalised likelihood.
            for k in range(first, last):
                new_belief[base + order[base + k]] = 1.0
            total = ti.f32(last - first)
            best = 1.0
            if last > first:
                best_index = order[base + first]  # the index is sorted: the first is the smallest
        if total <= 0.0:
            # Not even the map explains it: the uniform prior over free states, those of depth >= 1.
            for k in range(offsets[b * slots + NUM_ORIENTATIONS], states):
                new_belief[base + order[base + k]] = 1.0
                total += 1.0
            best, best_index = max_and_argmax(new_belief, base, states)
            normalise(new_belief, base, states, total)
            stale_depth[b] = UNKNOWN_SUPPORT
        else:
            scale = 1.0 / total
            for k in range(first, last):
                new_belief[base + order[base + k]] *= scale
        belief_max[b] = best / total
        belief_argmax[b] = best_index
