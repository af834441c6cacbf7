"""Batched Maze3D Bayes-filter kernels: the motion stencil, the transition and its adjoint, the fused step.

FORWARD moves a state's mass by a per-cell stencil of 9 taps in the frame of
its orientation: `across` in {-1, 0, 1} (to the right of the motion is +1) and
`along` in {0, 1, 2} cells; tap k = (across + 1) * 3 + along. Which taps a cell
uses depends on the walls around it, its local pattern: the 11 cells of the
3 x 4 block across {-1, 0, 1} x along {-1, 0, 1, 2} other than the cell itself
(`NEIGHBOURHOOD`, bit n = 1 when that cell is a wall or outside the map). A
pattern's stencil is computed once (`motion_stencils`) by quadrature over the
start position (uniform over the part of the cell where the agent's disc
fits) and the Gaussian step noise, sweeping the disc exactly to its first
contact with a wall, as `anl_ti.envs.maze3d.sweep` does.

Arrays are flat (one dimension), as in kernels/filter2d.py. Logical shapes:
  belief, likelihood  (B, 4, H, W)   float32 (float64 too for the transition and its adjoint)
  pattern_index       (B, 4, H, W)   int16 row of `stencils` for every state (0 = no move: walls)
  stencils            (P, 9)         tap weights, float of the belief's type
  incoming_index      (B, 4, H, W)   int16 row of `incoming` for every state (0 = walls: nothing arrives)
  incoming            (Q, 9)         float32 the weight each of a state's 9 sources sends it (the fused step)
  occupancy           (B, H, W)      uint8, 1 = wall
  actions             (B,)           int32
The outermost loop runs over environments in parallel; one environment's
states are visited serially, so its belief stays in cache for the normalising
pass and one launch finishes its update.
"""
from anl_ti.conventions import NUM_ORIENTATIONS, ORIENTATION_STEP, WALL
from anl_ti.runtime import ti
from kernels.filter2d import TURN_LEFT, TURN_RIGHT, source_orientation, step_of, turned

FLAT = ti.types.ndarray(ndim=1)
FLAT_U8 = ti.types.ndarray(dtype=ti.u8, ndim=1)
FLAT_I16 = ti.types.ndarray(dtype=ti.i16, ndim=1)
FLAT_I32 = ti.types.ndarray(dtype=ti.i32, ndim=1)
FLAT_F32 = ti.types.ndarray(dtype=ti.f32, ndim=1)
FLAT_F64 = ti.types.ndarray(dtype=ti.f64, ndim=1)

ACROSS_TAPS = (-1, 0, 1)
ALONG_TAPS = (0, 1, 2)
ACROSS_COUNT = len(ACROSS_TAPS)
ALONG_COUNT = len(ALONG_TAPS)
TAPS = ACROSS_COUNT * ALONG_COUNT
# (across, along) of the cells whose walls decide a cell's stencil, bit n of its pattern.
NEIGHBOURHOOD = tuple((i, j) for i in (-1, 0, 1) for j in (-1, 0, 1, 2) if (i, j) != (0, 0))
# The farthest a tap reaches, in cells: destinations this far from the border have all sources inside.
REACH = max(max(abs(v) for v in ACROSS_TAPS), max(ALONG_TAPS))
# An entry time that means "no contact during this move".
NO_CONTACT = 2.0


# ---------------------------------------------------------------- motion stencil


@ti.func
def box_entry(y, x, d_y, d_x, low_y, high_y, low_x, high_x):
    """First t >= 0 at which y + t d_y, x + t d_x is inside the open box, else NO_CONTACT."""
    near = ti.cast(0.0, ti.f64)
    far = ti.cast(NO_CONTACT, ti.f64)
    inside = True
    for axis in ti.static(range(2)):
        start, direction, low, high = ti.static((y, d_y, low_y, high_y) if axis == 0 else (x, d_x, low_x, high_x))
        if direction == 0.0:
            if start <= low or start >= high:
                inside = False
        else:
            t_low = (low - start) / direction
            t_high = (high - start) / direction
            near = ti.max(near, ti.min(t_low, t_high))
            far = ti.min(far, ti.max(t_low, t_high))
    result = ti.cast(NO_CONTACT, ti.f64)
    if inside and near < far:
        result = near
    return result


@ti.func
def circle_entry(y, x, d_y, d_x, centre_y, centre_x, radius):
    """First t >= 0 at which the moving point is closer than `radius` to the centre, else NO_CONTACT."""
    o_y = y - centre_y
    o_x = x - centre_x
    a = d_y * d_y + d_x * d_x
    b = o_y * d_y + o_x * d_x
    c = o_y * o_y + o_x * o_x - radius * radius
    result = ti.cast(NO_CONTACT, ti.f64)
    if c < 0.0:
        result = 0.0
    elif b < 0.0 and a > 0.0:
        discriminant = b * b - a * c
        if discriminant > 0.0:
            result = (-b - ti.sqrt(discriminant)) / a
    return result


@ti.func
def square_entry(y, x, d_y, d_x, cell_y, cell_x, radius):
    """First contact time of the moving disc with the unit square at (cell_y, cell_x)."""
    t = box_entry(y, x, d_y, d_x, cell_y - radius, cell_y + 1.0 + radius, cell_x, cell_x + 1.0)
    t = ti.min(t, box_entry(y, x, d_y, d_x, cell_y, cell_y + 1.0, cell_x - radius, cell_x + 1.0 + radius))
    for corner_y, corner_x in ti.static(ti.ndrange(2, 2)):
        t = ti.min(t, circle_entry(y, x, d_y, d_x, cell_y + corner_y, cell_x + corner_x, radius))
    return t


@ti.func
def gap_squared(y, x, cell_y, cell_x):
    """Squared distance from the point to the unit square at (cell_y, cell_x)."""
    gap_y = ti.max(ti.max(cell_y - y, y - (cell_y + 1.0)), 0.0)
    gap_x = ti.max(ti.max(cell_x - x, x - (cell_x + 1.0)), 0.0)
    return gap_y * gap_y + gap_x * gap_x


@ti.kernel
def motion_stencils(
    patterns: FLAT_I32, nodes: FLAT_F64, weights: FLAT_F64, tap_mass: FLAT_F64, fits: FLAT_F64,
    start_points: ti.i32, step_length: ti.f64, step_noise: ti.f64, radius: ti.f64,
):
    """Quadrature of every pattern's stencil, one entry per start point.

    In the frame of the motion (y across, x along, the cell is [0, 1)^2), start
    points are the midpoints of a start_points^2 grid; where the disc fits,
    fits[p, s] = 1 and tap_mass[p, s, k] is the probability, over the noise
    nodes (a quantile rule in each of the two noise components), of ending in tap
    k after sweeping the disc to its first wall contact. Shapes: patterns (P,),
    nodes and weights (G,), tap_mass (P, S, 9), fits (P, S) with S = start_points^2.
    """
    count = start_points * start_points
    for p, s in ti.ndrange(patterns.shape[0], count):
        pattern = patterns[p]
        y = (s // start_points + 0.5) / start_points
        x = (s % start_points + 0.5) / start_points
        fit = True
        for n in ti.static(range(len(NEIGHBOURHOOD))):
            if (pattern >> n) & 1:
                if gap_squared(y, x, ti.static(float(NEIGHBOURHOOD[n][0])), ti.static(float(NEIGHBOURHOOD[n][1]))) < radius * radius:
                    fit = False
        base = (p * count + s) * TAPS
        for k in ti.static(range(TAPS)):
            tap_mass[base + k] = 0.0
        fits[p * count + s] = 0.0
        if fit:
            fits[p * count + s] = 1.0
            for g_along, g_across in ti.ndrange(nodes.shape[0], nodes.shape[0]):
                d_x = step_length * (1.0 + step_noise * nodes[g_along])
                d_y = step_length * step_noise * nodes[g_across]
                t = ti.cast(1.0, ti.f64)
                for n in ti.static(range(len(NEIGHBOURHOOD))):
                    if (pattern >> n) & 1:
                        cell_y, cell_x = ti.static(float(NEIGHBOURHOOD[n][0]), float(NEIGHBOURHOOD[n][1]))
                        t = ti.min(t, square_entry(y, x, d_y, d_x, cell_y, cell_x, radius))
                across = ti.cast(ti.floor(y + t * d_y), ti.i32)
                along = ti.cast(ti.floor(x + t * d_x), ti.i32)
                across = ti.min(ti.max(across, -1), 1)
                along = ti.min(ti.max(along, 0), 2)
                tap_mass[base + (across + 1) * 3 + along] += weights[g_along] * weights[g_across]


# ---------------------------------------------------------------- transition


@ti.func
def moved_in(belief: ti.template(), pattern_index: ti.template(), stencils: ti.template(),
             plane_base, row, col, height, width, a_row, a_col, p_row, p_col, zero: ti.template()):
    """Mass FORWARD brings into (row, col) of the plane at plane_base whose motion is (a_row, a_col)
    and whose right is (p_row, p_col): each tap's source cell times its weight for that tap."""
    value = zero
    for across, along in ti.static(ti.ndrange(ACROSS_COUNT, ALONG_COUNT)):
        source_row = row - (across - 1) * p_row - along * a_row
        source_col = col - (across - 1) * p_col - along * a_col
        if 0 <= source_row < height and 0 <= source_col < width:
            source = plane_base + source_row * width + source_col
            pattern = ti.cast(pattern_index[source], ti.i32)
            value += belief[source] * stencils[pattern * TAPS + across * ALONG_COUNT + along]
    return value


@ti.kernel
def transition(
    belief: FLAT, actions: FLAT_I32, pattern_index: FLAT_I16, stencils: FLAT, belief_bar: FLAT,
    height: ti.i32, width: ti.i32, dtype: ti.template(),
):
    """belief_bar = T(action) belief: turns roll the orientation planes, FORWARD applies the stencils."""
    plane = height * width
    states = NUM_ORIENTATIONS * plane
    for b in actions:
        action = actions[b]
        base = b * states
        for o in range(NUM_ORIENTATIONS):
            plane_base = base + o * plane
            source_base = base + source_orientation(o, action) * plane
            a_row, a_col = step_of(o)
            p_row, p_col = step_of((o + NUM_ORIENTATIONS - 1) % NUM_ORIENTATIONS)
            for row in range(height):
                for col in range(width):
                    cell = row * width + col
                    value = ti.cast(0.0, dtype)
                    if action == TURN_LEFT or action == TURN_RIGHT:
                        value = belief[source_base + cell]
                    else:
                        value = moved_in(belief, pattern_index, stencils, plane_base, row, col, height, width,
                                         a_row, a_col, p_row, p_col, ti.cast(0.0, dtype))
                    belief_bar[plane_base + cell] = value


@ti.kernel
def transition_adjoint(
    grad_bar: FLAT, actions: FLAT_I32, pattern_index: FLAT_I16, stencils: FLAT, grad_belief: FLAT,
    height: ti.i32, width: ti.i32, dtype: ti.template(),
):
    """grad_belief = T(action)^T grad_bar: a state's gradient is its stencil's weighted sum of its
    destinations' gradients (turns: the gradient of the plane it turns into)."""
    plane = height * width
    states = NUM_ORIENTATIONS * plane
    for b in actions:
        action = actions[b]
        base = b * states
        for o in range(NUM_ORIENTATIONS):
            plane_base = base + o * plane
            target_base = base + turned(o, action) * plane
            a_row, a_col = step_of(o)
            p_row, p_col = step_of((o + NUM_ORIENTATIONS - 1) % NUM_ORIENTATIONS)
            for row in range(height):
                for col in range(width):
                    cell = row * width + col
                    value = ti.cast(0.0, dtype)
                    if action == TURN_LEFT or action == TURN_RIGHT:
                        value = grad_bar[target_base + cell]
                    else:
                        pattern = ti.cast(pattern_index[plane_base + cell], ti.i32)
                        for across, along in ti.static(ti.ndrange(ACROSS_COUNT, ALONG_COUNT)):
                            target_row = row + (across - 1) * p_row + along * a_row
                            target_col = col + (across - 1) * p_col + along * a_col
                            if 0 <= target_row < height and 0 <= target_col < width:
                                weight = stencils[pattern * TAPS + across * ALONG_COUNT + along]
                                value += weight * grad_bar[plane_base + target_row * width + target_col]
                    grad_belief[plane_base + cell] = value


# ---------------------------------------------------------------- fused step


@ti.kernel
def stream_product(belief: FLAT_F32, likelihood: FLAT_F32, product: FLAT_F32):
    """product = belief * likelihood, one flat parallel loop: the least a Taichi step can do, the
    benchmark's second floor (anl_ti/bench/filter3d.py)."""
    for i in range(belief.shape[0]):
        product[i] = belief[i] * likelihood[i]


@ti.func
def incoming_mass(belief: ti.template(), incoming: ti.template(), row_base, state, offsets):
    """FORWARD's mass arriving at `state` from its 9 sources, all inside the plane (no bounds checks):
    source k is state - offsets[k], its weight incoming[row_base + k]."""
    value = 0.0
    for k in ti.static(range(TAPS)):
        value += belief[state - offsets[k]] * incoming[row_base + k]
    return value


@ti.kernel
def filter_step(
    belief: FLAT_F32, actions: FLAT_I32, incoming_index: FLAT_I16, incoming: FLAT_F32,
    likelihood: FLAT_F32, occupancy: FLAT_U8, new_belief: FLAT_F32,
    belief_max: FLAT_F32, belief_argmax: FLAT_I32, height: ti.i32, width: ti.i32,
):
    """One filter step for every b: transition, Bel = Bel_bar * Lik / Z on free cells, and the
    new belief's max and flat argmax (the first index of the max).

    FORWARD gathers at each destination from its 9 sources with the weights of its row of
    `incoming` (Q, 9) (`anl_ti.filters.motion3d.incoming_weights`: a few hundred rows, in
    cache); row 0 (walls) is skipped. Destinations at least
    REACH cells from the border read their sources unchecked. If Z == 0 the normalised
    likelihood (on free cells) is the belief, and if that sums to 0 too the uniform prior
    over free states.
    """
    plane = height * width
    states = NUM_ORIENTATIONS * plane
    for b in actions:
        action = actions[b]
        base = b * states
        map_base = b * plane
        total = 0.0
        # The largest unnormalised mass and its first index: the normalised belief's, scaling keeps the order.
        best = -1.0
        best_index = 0
        if action == TURN_LEFT or action == TURN_RIGHT:
            # Cells outer, planes inner (one wall test per cell), each plane with its own max and first
            # index; the planes' maxima are then taken in plane order, so a tie goes to the first flat index.
            sources = ti.Vector([source_orientation(o, action) * plane for o in ti.static(range(NUM_ORIENTATIONS))])
            plane_best = ti.Vector([-1.0] * NUM_ORIENTATIONS)
            plane_best_cell = ti.Vector([0] * NUM_ORIENTATIONS)
            for cell in range(plane):
                free = occupancy[map_base + cell] != WALL
                for o in ti.static(range(NUM_ORIENTATIONS)):
                    value = 0.0
                    if free:
                        value = belief[base + sources[o] + cell] * likelihood[base + o * plane + cell]
                    new_belief[base + o * plane + cell] = value
                    total += value
                    if value > plane_best[o]:
                        plane_best[o] = value
                        plane_best_cell[o] = cell
            for o in ti.static(range(NUM_ORIENTATIONS)):
                if plane_best[o] > best:
                    best = plane_best[o]
                    best_index = o * plane + plane_best_cell[o]
        else:
            for o in ti.static(range(NUM_ORIENTATIONS)):
                plane_base = base + o * plane
                a_row, a_col = ti.static(ORIENTATION_STEP[o])
                p_row, p_col = ti.static(ORIENTATION_STEP[(o + NUM_ORIENTATIONS - 1) % NUM_ORIENTATIONS])
                # Tap k = (across + 1) * 3 + along moves mass by (d_rows[k], d_cols[k]), offsets[k] in flat indices.
                d_rows = ti.static([(i - 1) * p_row + j * a_row for i, j in ti.ndrange(ACROSS_COUNT, ALONG_COUNT)])
                d_cols = ti.static([(i - 1) * p_col + j * a_col for i, j in ti.ndrange(ACROSS_COUNT, ALONG_COUNT)])
                offsets = ti.Vector([d_rows[k] * width + d_cols[k] for k in ti.static(range(TAPS))])
                for row in range(height):
                    inner_row = REACH <= row < height - REACH
                    for col in range(width):
                        state = plane_base + row * width + col
                        row_base = ti.cast(incoming_index[state], ti.i32) * TAPS
                        value = 0.0
                        if row_base != 0:
                            if inner_row and REACH <= col < width - REACH:
                                value = incoming_mass(belief, incoming, row_base, state, offsets)
                            else:
                                for k in ti.static(range(TAPS)):
                                    source_row = row - d_rows[k]
                                    source_col = col - d_cols[k]
                                    if 0 <= source_row < height and 0 <= source_col < width:
                                        value += belief[plane_base + source_row * width + source_col] * incoming[row_base + k]
                            value *= likelihood[state]
                        new_belief[state] = value
                        total += value
                        if value > best:
                            best = value
                            best_index = state - base
        finish_belief(likelihood, occupancy, new_belief, belief_max, belief_argmax, b, states, plane, total, best,
                      best_index)


@ti.func
def finish_belief(likelihood: ti.template(), occupancy: ti.template(), new_belief: ti.template(),
                  belief_max: ti.template(), belief_argmax: ti.template(), b, states, plane, total, best, best_index):
    """Normalise environment b's unnormalised belief (its sum `total`, its max `best` at `best_index`),
    with the fallbacks: if total == 0 the likelihood on free cells, and if that sums to 0 too the
    uniform prior over free states; write its max and argmax."""
    base = b * states
    map_base = b * plane
    if total <= 0.0:
        best = -1.0
        for i in range(states):
            value = 0.0
            if occupancy[map_base + i % plane] != WALL:
                value = likelihood[base + i]
            new_belief[base + i] = value
            total += value
            if value > best:
                best = value
                best_index = i
    if total <= 0.0:
        best = -1.0
        for i in range(states):
            value = 0.0
            if occupancy[map_base + i % plane] != WALL:
                value = 1.0
            new_belief[base + i] = value
            total += value
            if value > best:
                best = value
                best_index = i
    scale = 1.0 / total
    for i in range(states):
        new_belief[base + i] *= scale
    belief_max[b] = best * scale
    belief_argmax[b] = best_index


@ti.kernel
def correct_step(
    belief_bar: FLAT_F32, likelihood: FLAT_F32, occupancy: FLAT_U8, new_belief: FLAT_F32, belief_max: FLAT_F32,
    belief_argmax: FLAT_I32, batch: ti.i32, height: ti.i32, width: ti.i32,
):
    """The correction half of filter_step, for a predicted belief: Bel = Bel_bar * Lik / Z on free cells,
    the same fallbacks, max and first argmax; one pass per environment (the parallel loop)."""
    plane = height * width
    states = NUM_ORIENTATIONS * plane
    for b in range(batch):
        base = b * states
        total = 0.0
        best = -1.0
        best_index = 0
        for i in range(states):
            value = 0.0
            if occupancy[b * plane + i % plane] != WALL:
                value = belief_bar[base + i] * likelihood[base + i]
            new_belief[base + i] = value
            total += value
            if value > best:
                best = value
                best_index = i
        finish_belief(likelihood, occupancy, new_belief, belief_max, belief_argmax, b, states, plane, total, best,
                      best_index)
