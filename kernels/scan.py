"""Horizontal depth scans ray-cast on occupancy grids, and the likelihood of a predicted scan at every state.

A scan is the depth of the first occupied cell (a wall, a block of furniture, or the grid's
edge) along `rays` directions spread over the camera's horizontal field of view, as the ray
caster of kernels/raycast.py measures depth: along the view direction, not along the ray
(no fisheye). Ray k looks along dir + u_k * right with u_k the plane factor of the frame
column at the centre of the k-th of `rays` equal strips of the frame (`scan_planes`), so a
scan is what the frame's columns show at eye height, sampled.

  cast_scans(views, world_index, occupancy, planes, out)
      views (N, 4) row, col, dir_row, dir_col (kernels/raycast.py `pose_views`); out (N, K) depth in
      cells; the grid walk is the ray caster's (`dda_start`).
  scan_log_likelihood(mean, inv_var, offset_precision, map_scans, world, env, state, out)
      the log-likelihood of B predicted log-depth scans at the N (environment, state) pairs asked
      for, against their world's map scans (U, S, P, K): S states, each seen from P points of its
      cell; robust per ray (a squared error capped at RAY_COST_CAP), the P points of a state
      averaged. Only the states asked for cost anything (a narrowed belief asks for few).

A frame tells the shape of its scan better than its scale (a near wall's depth is read from
the scale of its texture, which differs between textures), so the predicted scan may be off
by one offset o in log depth, a Gaussian of precision `offset_precision` (0: any offset, the
shape alone counts). At each point the offset that explains the scan best is taken (the
precision-weighted mean residual, shrunk towards 0 by the prior) and the cost is that of the
residuals about it plus the prior's o^2 term.
"""
import numpy as np

from anl_ti.runtime import ti
from kernels.raycast import dda_start

# A ray whose squared standardised error exceeds this counts as an outlier (an occluder, a bad
# prediction): it costs the cap, never more, so one ray cannot rule a state out alone.
RAY_COST_CAP = 9.0


def scan_planes(rays: int, tan_half_fov: float) -> np.ndarray:
    """(rays,) float32 right-vector factors of the rays: the centres of `rays` equal strips of the
    image plane, from the left edge (-tan(fov/2)) to the right (+tan(fov/2))."""
    centres = (np.arange(rays, dtype=np.float64) + 0.5) / rays * 2.0 - 1.0
    return (centres * tan_half_fov).astype(np.float32)


@ti.kernel
def cast_scans(
    views: ti.types.ndarray(dtype=ti.f32, ndim=2),  # (N, 4) row, col, dir_row, dir_col
    world_index: ti.types.ndarray(dtype=ti.i32, ndim=1),  # (N,)
    occupancy: ti.types.ndarray(dtype=ti.u8, ndim=3),  # (U, R, C), nonzero = occupied
    planes: ti.types.ndarray(dtype=ti.f32, ndim=1),  # (K,)
    out: ti.types.ndarray(dtype=ti.f32, ndim=2),  # (N, K) depth along the view direction
):
    grid_rows = occupancy.shape[1]
    grid_cols = occupancy.shape[2]
    max_steps = grid_rows + grid_cols + 2  # a ray leaves the grid after at most this many crossings
    for n, k in ti.ndrange(views.shape[0], planes.shape[0]):
        w = world_index[n]
        pos_row = views[n, 0]
        pos_col = views[n, 1]
        # right = dir turned clockwise on screen (kernels/raycast.py): east -> south, north -> east.
        ray_row = views[n, 2] + views[n, 3] * planes[k]
        ray_col = views[n, 3] - views[n, 2] * planes[k]
        cell_row, cell_col, step_row, step_col, delta_row, delta_col, side_row, side_col = dda_start(
            pos_row, pos_col, ray_row, ray_col)
        depth = 0.0
        for _ in range(max_steps):
            crossed_col_line = side_col < side_row
            if crossed_col_line:
                depth = side_col
                side_col += delta_col
                cell_col += step_col
            else:
                depth = side_row
                side_row += delta_row
                cell_row += step_row
            outside = cell_row < 0 or cell_row >= grid_rows or cell_col < 0 or cell_col >= grid_cols
            if outside:
                break
            if occupancy[w, cell_row, cell_col] != 0:
                break
        out[n, k] = depth


@ti.kernel
def scan_log_likelihood(
    mean: ti.types.ndarray(dtype=ti.f32, ndim=2),  # (B, K) predicted log depth
    inv_var: ti.types.ndarray(dtype=ti.f32, ndim=2),  # (B, K) 1 / variance of each ray's log depth
    offset_precision: ti.f32,  # 1 / variance of the scan's offset in log depth
    map_scans: ti.types.ndarray(dtype=ti.f32, ndim=4),  # (U, S, P, K) log depth seen from each point
    world: ti.types.ndarray(dtype=ti.i32, ndim=1),  # (B,) the map of each environment
    env: ti.types.ndarray(dtype=ti.i32, ndim=1),  # (N,) the environment of each state asked for
    state: ti.types.ndarray(dtype=ti.i32, ndim=1),  # (N,) the state asked for (never a wall)
    out: ti.types.ndarray(dtype=ti.f32, ndim=1),  # (N,) its log-likelihood
):
    points = map_scans.shape[2]
    rays = map_scans.shape[3]
    for n in range(env.shape[0]):
        b, s = env[n], state[n]
        w = world[b]
        # log mean_p exp(-cost_p / 2), as a running log-sum-exp so that it never underflows.
        precision = offset_precision
        for k in range(rays):
            precision += inv_var[b, k]
        peak = -0.5 * _point_cost(mean, inv_var, offset_precision, precision, map_scans, b, w, s, 0, rays)
        total = 1.0
        for p in range(1, points):
            term = -0.5 * _point_cost(mean, inv_var, offset_precision, precision, map_scans, b, w, s, p, rays)
            if term > peak:
                total = total * ti.exp(peak - term) + 1.0
                peak = term
            else:
                total += ti.exp(term - peak)
        out[n] = peak + ti.log(total / points)


@ti.func
def _point_cost(mean: ti.template(), inv_var: ti.template(), offset_precision, precision, map_scans: ti.template(),
                b, w, s, p, rays):
    """The robust cost of point p's scan about its best offset; `precision` = offset_precision + sum_k inv_var."""
    weighted = 0.0
    for k in range(rays):
        weighted += inv_var[b, k] * (mean[b, k] - map_scans[w, s, p, k])
    offset = weighted / precision
    cost = offset_precision * offset * offset
    for k in range(rays):
        error = mean[b, k] - map_scans[w, s, p, k] - offset
        cost += ti.min(error * error * inv_var[b, k], RAY_COST_CAP)
    return cost
