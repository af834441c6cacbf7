"""The exact planner's set stage, batched: one launch plans every episode slot (Taichi, CPU).

For each slot the kernel answers what `anl_ti.optimal.ExactPlanner.shallowest`
answers for a support (a set of >= 2 poses that all observe one depth): the
fewest worst-case steps within which some policy makes every pose certain, and
a first action for them, or that the steps left are too few. A node is a set
of poses, kept as its ascending flat state indices o*H*W + row*W + col; its
children under an action are the moved poses grouped by the depth they
observe, less the single poses (those are localised). FORWARD never splits a
node (every pose moves, or all face a wall and stay), so only turns do.

"Can a set be localised within d steps?" is an AND-OR depth-first search with
an explicit stack (frames), and iterative deepening on d finds the shallowest
d. Each slot keeps a memo across launches, so re-planning on the next step of
an episode is mostly a lookup: a hash table (XOR of per-state random keys,
then a compare of the contents) over entries that hold a set, the largest d
known too few, the smallest d known enough with its action, and the set's
expansion (its children per action, the most splitting action first, the
largest child first). Pools have fixed capacities; when one is full the slot's
memo is cleared and the search runs again, and a search that overflows even a
cleared memo reports OVERFLOWED (the caller falls back to the Python planner).

The outermost loop runs over slots in parallel; one slot's search is serial.
Arrays are flat (one dimension) and indexed with explicit offsets, as in
filter2d. Logical shapes, per slot b a contiguous block:
  designs     (B, H, W)             uint8, with a wall border
  depths      (B, N)                int32 depth each state observes (N = 4*H*W)
  keys        (N,)                  int32 random key of each state
  table       (B, T)                int32 hash buckets: entry + 1, or EMPTY_BUCKET (T a power of two)
  entries     (B, E, ENTRY_FIELDS)  int32
  pool        (B, P)                int32 the entries' sets, back to back
  expansions  (B, C)                int32 per expanded entry: EXPANSION_HEADER (action, count) pairs
                                    best first, then each option's children (entries)
  usage       (B, USAGE_FIELDS)     int32 entries, pool and expansions used
  scratch     (B, S)                int32 work space of one expansion (see Layout)
  frames      (B, F, FRAME_FIELDS)  int32 the search stack
  states      (K,)                  int32 the supports, ascending within each slot's range
  offsets     (B + 1,)              int32 slot b's support is states[offsets[b] : offsets[b + 1]]
  limits      (B,)                  int32 steps left
  results     (B, RESULT_FIELDS)    int32 outcome, steps, action
"""
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import taichi as ti

from anl_ti.conventions import NUM_ACTIONS, NUM_ORIENTATIONS, Action
from anl_ti.errors import AnlError
from kernels.filter2d import BLOCKED_AHEAD_DEPTH, depth_ahead, step_of

FLAT_U8 = ti.types.ndarray(dtype=ti.u8, ndim=1)
FLAT_I32 = ti.types.ndarray(dtype=ti.i32, ndim=1)

TURN_LEFT, TURN_RIGHT, FORWARD = int(Action.TURN_LEFT), int(Action.TURN_RIGHT), int(Action.FORWARD)
NO_ACTION = -1

# A search's outcome for one set and number of steps.
UNDECIDED, CANNOT, CAN, OVERFLOWED = range(4)

ENTRY_START, ENTRY_SIZE, ENTRY_HASH, ENTRY_FAILED, ENTRY_SOLVED, ENTRY_ACTION, ENTRY_EXPANSION = range(7)
ENTRY_FIELDS = 7
NEVER = 1 << 30  # "no number of steps known to be enough"
NO_EXPANSION = -1
EMPTY_BUCKET = 0
FULL = -1  # what adding an entry returns when a pool is full

OPTION_FIELDS = 2  # (action, number of children)
EXPANSION_HEADER = NUM_ACTIONS * OPTION_FIELDS
UNAVAILABLE = -1  # the children count of FORWARD into a wall: the set stays as it is, never worth a step
UNAVAILABLE_SCORE = 1 << 30  # sorts such an option last

USAGE_ENTRIES, USAGE_POOL, USAGE_EXPANSIONS = range(3)
USAGE_FIELDS = 3

FRAME_ENTRY, FRAME_STEPS, FRAME_OPTION, FRAME_CHILD = range(4)
FRAME_FIELDS = 4
NO_REQUEST = -1  # no set waits to be decided
UNSCREENED = -1  # a frame's child cursor before its option's children were screened against the memo

RESULT_OUTCOME, RESULT_STEPS, RESULT_ACTION = range(3)
RESULT_FIELDS = 3

ATTEMPTS = 2  # the second on a cleared memo, after a pool overflowed
MAX_DEPTH_BITS = 64  # one-step checks mark the depths seen in a u64
ZOBRIST_SEED = 20240521
LOAD_FACTOR = 2  # hash buckets per entry, at least


@dataclass(frozen=True)
class PlannerCapacity:
    """Per slot pool sizes in multiples of the number of states N = 4*H*W.

    An episode of the six Maze2D settings touches at most ~1.4 N sets of ~10 N
    poses in all (21 x 21); the margins keep overflows (a cleared memo) rare.
    """

    entries: int = 8
    pool: int = 64
    expansions: int = 32


Layout = ti.types.struct(
    states=ti.i32, plane=ti.i32, width=ti.i32,
    buckets=ti.i32, entries=ti.i32, pool=ti.i32, expansions=ti.i32, frames=ti.i32,
    depth_values=ti.i32, scratch=ti.i32,
)


class Memory(NamedTuple):
    """The kernel's arrays, handed to the helpers as one compile-time bundle."""

    depths: object
    keys: object
    table: object
    entries: object
    pool: object
    expansions: object
    usage: object
    scratch: object
    frames: object


# -- scratch of one expansion: moved poses, the same grouped by depth, a counting sort, per option children, scores ---

@ti.func
def moved_at(layout, b):
    return b * layout.scratch


@ti.func
def grouped_at(layout, b):
    return moved_at(layout, b) + layout.states


@ti.func
def counts_at(layout, b):
    return grouped_at(layout, b) + layout.states


@ti.func
def cursors_at(layout, b):
    return counts_at(layout, b) + layout.depth_values


@ti.func
def option_children_at(layout, b, option):
    return cursors_at(layout, b) + layout.depth_values + option * layout.depth_values


@ti.func
def option_sizes_at(layout, b, option):
    return option_children_at(layout, b, NUM_ACTIONS) + option * layout.depth_values


@ti.func
def option_counts_at(layout, b):
    return option_sizes_at(layout, b, NUM_ACTIONS)


@ti.func
def option_scores_at(layout, b):
    return option_counts_at(layout, b) + NUM_ACTIONS


def scratch_size(states: int, depth_values: int) -> int:
    """Entries of `scratch` per slot (the layout above)."""
    return 2 * states + 2 * depth_values + 2 * NUM_ACTIONS * depth_values + 2 * NUM_ACTIONS


# -- entries ----------------------------------------------------------------------------------------------------------

@ti.func
def field_of(layout, b, entry, field):
    return (b * layout.entries + entry) * ENTRY_FIELDS + field


@ti.func
def record_failure(mem: ti.template(), layout, b, entry, steps):
    index = field_of(layout, b, entry, ENTRY_FAILED)
    mem.entries[index] = ti.max(mem.entries[index], steps)


@ti.func
def record_success(mem: ti.template(), layout, b, entry, steps, action):
    index = field_of(layout, b, entry, ENTRY_SOLVED)
    if steps < mem.entries[index]:
        mem.entries[index] = steps
        mem.entries[field_of(layout, b, entry, ENTRY_ACTION)] = action


@ti.func
def same_set(mem: ti.template(), layout, b, entry, source: ti.template(), begin, size, key):
    same = mem.entries[field_of(layout, b, entry, ENTRY_HASH)] == key and mem.entries[field_of(layout, b, entry, ENTRY_SIZE)] == size
    if same:
        start = b * layout.pool + mem.entries[field_of(layout, b, entry, ENTRY_START)]
        for i in range(size):
            if mem.pool[start + i] != source[begin + i]:
                same = False
                break
    return same


@ti.func
def add_entry(mem: ti.template(), layout, b, source: ti.template(), begin, size, key, bucket):
    used = mem.usage[b * USAGE_FIELDS + USAGE_ENTRIES]
    filled = mem.usage[b * USAGE_FIELDS + USAGE_POOL]
    entry = FULL
    if used < layout.entries and filled + size <= layout.pool:
        entry = used
        for i in range(size):
            mem.pool[b * layout.pool + filled + i] = source[begin + i]
        mem.entries[field_of(layout, b, entry, ENTRY_START)] = filled
        mem.entries[field_of(layout, b, entry, ENTRY_SIZE)] = size
        mem.entries[field_of(layout, b, entry, ENTRY_HASH)] = key
        mem.entries[field_of(layout, b, entry, ENTRY_FAILED)] = 0
        mem.entries[field_of(layout, b, entry, ENTRY_SOLVED)] = NEVER
        mem.entries[field_of(layout, b, entry, ENTRY_ACTION)] = TURN_LEFT
        mem.entries[field_of(layout, b, entry, ENTRY_EXPANSION)] = NO_EXPANSION
        mem.table[b * layout.buckets + bucket] = entry + 1
        mem.usage[b * USAGE_FIELDS + USAGE_ENTRIES] = used + 1
        mem.usage[b * USAGE_FIELDS + USAGE_POOL] = filled + size
    return entry


@ti.func
def intern(mem: ti.template(), layout, b, source: ti.template(), begin, size):
    """The entry of the set source[begin : begin + size] (ascending), added if new; FULL if it cannot be."""
    key = 0
    for i in range(size):
        key ^= mem.keys[source[begin + i]]
    mask = layout.buckets - 1
    bucket = key & mask
    entry = FULL
    searching = True
    while searching:
        held = mem.table[b * layout.buckets + bucket]
        if held == EMPTY_BUCKET:
            entry = add_entry(mem, layout, b, source, begin, size, key, bucket)
            searching = False
        elif same_set(mem, layout, b, held - 1, source, begin, size, key):
            entry = held - 1
            searching = False
        else:
            bucket = (bucket + 1) & mask
    return entry


@ti.func
def clear_memo(mem: ti.template(), layout, b):
    for k in range(layout.buckets):
        mem.table[b * layout.buckets + k] = EMPTY_BUCKET
    for k in ti.static(range(USAGE_FIELDS)):
        mem.usage[b * USAGE_FIELDS + k] = 0


# -- moves ------------------------------------------------------------------------------------------------------------

@ti.func
def depth_of(mem: ti.template(), layout, b, state):
    return mem.depths[b * layout.states + state]


@ti.func
def turned_state(layout, state, action):
    """TURN_LEFT takes orientation o to o + 1 (one plane up), TURN_RIGHT to o - 1; the last and first wrap."""
    result = state + layout.plane
    if action == TURN_RIGHT:
        result = state - layout.plane
    if result >= layout.states:
        result -= layout.states
    elif result < 0:
        result += layout.states
    return result


@ti.func
def forward_state(mem: ti.template(), layout, b, state):
    """One cell ahead, or the state itself when a wall is right ahead."""
    result = state
    if depth_of(mem, layout, b, state) > BLOCKED_AHEAD_DEPTH:
        d_row, d_col = step_of(state // layout.plane)
        result = state + d_row * layout.width + d_col
    return result


@ti.func
def move_into_scratch(mem: ti.template(), layout, b, start, size, action):
    """The set pool[start : start + size] after `action`, ascending, at moved_at. FORWARD keeps the order (each
    plane shifts by its own step); a turn takes the states of one plane past the end (or the start) and shifts
    the rest the other way, so the states it takes to a lower index come first, each run keeping its order."""
    out = moved_at(layout, b)
    count = 0
    for run in range(2):
        for i in range(size):
            state = mem.pool[start + i]
            if action == FORWARD:
                if run == 0:
                    mem.scratch[out + count] = forward_state(mem, layout, b, state)
                    count += 1
            else:
                after = turned_state(layout, state, action)
                if (run == 0 and after < state) or (run == 1 and after > state):
                    mem.scratch[out + count] = after
                    count += 1


@ti.func
def group_by_depth(mem: ti.template(), layout, b, size):
    """Stable counting sort of the `size` moved states by their depth: group v ends at cursors[v] in `grouped`."""
    moved, grouped = moved_at(layout, b), grouped_at(layout, b)
    counts, cursors = counts_at(layout, b), cursors_at(layout, b)
    for v in range(layout.depth_values):
        mem.scratch[counts + v] = 0
    for i in range(size):
        mem.scratch[counts + depth_of(mem, layout, b, mem.scratch[moved + i])] += 1
    running = 0
    for v in range(layout.depth_values):
        mem.scratch[cursors + v] = running
        running += mem.scratch[counts + v]
    for i in range(size):
        state = mem.scratch[moved + i]
        v = depth_of(mem, layout, b, state)
        mem.scratch[grouped + mem.scratch[cursors + v]] = state
        mem.scratch[cursors + v] += 1


# -- expansions -------------------------------------------------------------------------------------------------------

@ti.func
def add_child(mem: ti.template(), layout, b, option, count, child, size):
    """Insert a child among the option's first `count`, largest first (stable: it fails soonest)."""
    children, sizes = option_children_at(layout, b, option), option_sizes_at(layout, b, option)
    k = count
    while k > 0 and mem.scratch[sizes + k - 1] < size:
        mem.scratch[children + k] = mem.scratch[children + k - 1]
        mem.scratch[sizes + k] = mem.scratch[sizes + k - 1]
        k -= 1
    mem.scratch[children + k] = child
    mem.scratch[sizes + k] = size


@ti.func
def expand(mem: ti.template(), layout, b, entry):
    """Give `entry` its expansion unless it has one; False when a pool is full."""
    ok = True
    if mem.entries[field_of(layout, b, entry, ENTRY_EXPANSION)] == NO_EXPANSION:
        start = b * layout.pool + mem.entries[field_of(layout, b, entry, ENTRY_START)]
        size = mem.entries[field_of(layout, b, entry, ENTRY_SIZE)]
        counts, scores = option_counts_at(layout, b), option_scores_at(layout, b)
        blocked = depth_of(mem, layout, b, mem.pool[start]) == BLOCKED_AHEAD_DEPTH
        total = 0
        for action in range(NUM_ACTIONS):
            count = 0
            score = 0  # the sum of squared child sizes: fewest poses left together first
            if action == FORWARD and blocked:
                count, score = UNAVAILABLE, UNAVAILABLE_SCORE
            else:  # FORWARD moves every pose one cell, to one depth less: one child of the same size
                move_into_scratch(mem, layout, b, start, size, action)
                group_by_depth(mem, layout, b, size)
                for v in range(layout.depth_values):
                    group = mem.scratch[counts_at(layout, b) + v]
                    if group >= 2 and ok:
                        end = mem.scratch[cursors_at(layout, b) + v]
                        child = intern(mem, layout, b, mem.scratch, grouped_at(layout, b) + end - group, group)
                        ok = child != FULL
                        add_child(mem, layout, b, action, count, child, group)
                        count += 1
                        score += group * group
                total += count
            mem.scratch[counts + action] = count
            mem.scratch[scores + action] = score
        filled = mem.usage[b * USAGE_FIELDS + USAGE_EXPANSIONS]
        if ok and filled + EXPANSION_HEADER + total > layout.expansions:
            ok = False
        if ok:
            base = b * layout.expansions + filled
            cursor = base + EXPANSION_HEADER
            for rank in range(NUM_ACTIONS):
                for action in range(NUM_ACTIONS):
                    # The option of this rank: lower scores first, equal ones in action order.
                    ahead = 0
                    for other in range(NUM_ACTIONS):
                        if mem.scratch[scores + other] < mem.scratch[scores + action] or (
                            mem.scratch[scores + other] == mem.scratch[scores + action] and other < action
                        ):
                            ahead += 1
                    if ahead == rank:
                        count = mem.scratch[counts + action]
                        mem.expansions[base + rank * OPTION_FIELDS] = action
                        mem.expansions[base + rank * OPTION_FIELDS + 1] = count
                        children = option_children_at(layout, b, action)
                        for k in range(ti.max(count, 0)):
                            mem.expansions[cursor + k] = mem.scratch[children + k]
                        cursor += ti.max(count, 0)
            mem.entries[field_of(layout, b, entry, ENTRY_EXPANSION)] = filled
            mem.usage[b * USAGE_FIELDS + USAGE_EXPANSIONS] = filled + EXPANSION_HEADER + total
    return ok


@ti.func
def option_of(mem: ti.template(), layout, b, entry, rank):
    """(action, number of children or UNAVAILABLE, where its children begin) of an expanded entry's option."""
    base = b * layout.expansions + mem.entries[field_of(layout, b, entry, ENTRY_EXPANSION)]
    children = base + EXPANSION_HEADER
    for earlier in range(rank):
        children += ti.max(mem.expansions[base + earlier * OPTION_FIELDS + 1], 0)
    return mem.expansions[base + rank * OPTION_FIELDS], mem.expansions[base + rank * OPTION_FIELDS + 1], children


# -- the search -------------------------------------------------------------------------------------------------------

@ti.func
def localising_turn(mem: ti.template(), layout, b, entry):
    """A turn after which every pose of the set observes a depth of its own, or NO_ACTION (FORWARD never splits)."""
    start = b * layout.pool + mem.entries[field_of(layout, b, entry, ENTRY_START)]
    size = mem.entries[field_of(layout, b, entry, ENTRY_SIZE)]
    result = NO_ACTION
    if size <= layout.depth_values:  # more poses than depths: two must share one
        for action in range(TURN_RIGHT + 1):  # the turns
            if result == NO_ACTION:
                seen = ti.u64(0)
                distinct = True
                for i in range(size):
                    bit = ti.u64(1) << ti.u64(depth_of(mem, layout, b, turned_state(layout, mem.pool[start + i], action)))
                    if seen & bit:
                        distinct = False
                        break
                    seen |= bit
                if distinct:
                    result = action
    return result


@ti.func
def known_outcome(mem: ti.template(), layout, b, entry, steps):
    """CAN or CANNOT when the memo (or, for one step, a direct check) decides the set within `steps`."""
    outcome = UNDECIDED
    if steps <= mem.entries[field_of(layout, b, entry, ENTRY_FAILED)]:
        outcome = CANNOT
    elif steps >= mem.entries[field_of(layout, b, entry, ENTRY_SOLVED)]:
        outcome = CAN
    elif steps == 1:
        action = localising_turn(mem, layout, b, entry)
        if action == NO_ACTION:
            record_failure(mem, layout, b, entry, 1)
            outcome = CANNOT
        else:
            record_success(mem, layout, b, entry, 1, action)
            outcome = CAN
    return outcome


@ti.func
def frame_of(layout, b, top, field):
    return (b * layout.frames + top) * FRAME_FIELDS + field


@ti.func
def push(mem: ti.template(), layout, b, top, entry, steps, option, child):
    mem.frames[frame_of(layout, b, top, FRAME_ENTRY)] = entry
    mem.frames[frame_of(layout, b, top, FRAME_STEPS)] = steps
    mem.frames[frame_of(layout, b, top, FRAME_OPTION)] = option
    mem.frames[frame_of(layout, b, top, FRAME_CHILD)] = child


@ti.func
def swap_children(mem: ti.template(), first, other):
    held = mem.expansions[first]
    mem.expansions[first] = mem.expansions[other]
    mem.expansions[other] = held


@ti.func
def screen(mem: ti.template(), layout, b, children, count, below):
    """Before an option's children are searched: False if one is known to need more than `below` steps;
    else the one known to need the most goes first (it fails soonest)."""
    hopeful = True
    hardest, hardest_failed = 0, 0
    for k in range(count):
        child = mem.expansions[children + k]
        if mem.entries[field_of(layout, b, child, ENTRY_SOLVED)] > below:
            failed = mem.entries[field_of(layout, b, child, ENTRY_FAILED)]
            if failed >= below:
                hopeful = False
            elif failed > hardest_failed:
                hardest, hardest_failed = k, failed
    if hopeful and hardest > 0:
        swap_children(mem, children, children + hardest)
    return hopeful


@ti.func
def can_localise(mem: ti.template(), layout, b, root, steps):
    """Whether some policy makes every pose of `root` certain within `steps` (CAN, CANNOT, or OVERFLOWED).

    A frame is (entry, steps, the rank of the option being tried, its child being searched); a child is
    asked for by `request` and answers in `returned`. A child that fails goes first in its option next time.
    """
    outcome = UNDECIDED
    top = -1
    request, request_steps = root, steps
    returned = UNDECIDED
    while outcome == UNDECIDED:
        if request != NO_REQUEST:
            returned = known_outcome(mem, layout, b, request, request_steps)
            if returned == UNDECIDED:
                if expand(mem, layout, b, request):
                    top += 1
                    push(mem, layout, b, top, request, request_steps, 0, UNSCREENED)
                else:
                    returned = OVERFLOWED
            request = NO_REQUEST
        if returned == OVERFLOWED or (top < 0 and returned != UNDECIDED):
            outcome = returned
        else:
            entry = mem.frames[frame_of(layout, b, top, FRAME_ENTRY)]
            depth = mem.frames[frame_of(layout, b, top, FRAME_STEPS)]
            rank = mem.frames[frame_of(layout, b, top, FRAME_OPTION)]
            cursor = mem.frames[frame_of(layout, b, top, FRAME_CHILD)]
            if returned == CAN:
                cursor += 1
            elif returned == CANNOT:
                _action, _count, failed_children = option_of(mem, layout, b, entry, rank)
                swap_children(mem, failed_children, failed_children + cursor)
                rank, cursor = rank + 1, UNSCREENED
            returned = UNDECIDED
            while returned == UNDECIDED and request == NO_REQUEST:
                if rank == NUM_ACTIONS:
                    returned = CANNOT
                    record_failure(mem, layout, b, entry, depth)
                else:
                    action, count, children = option_of(mem, layout, b, entry, rank)
                    if count == UNAVAILABLE:
                        rank += 1
                    elif count == 0:
                        record_success(mem, layout, b, entry, 1, action)
                        returned = CAN
                    elif cursor == UNSCREENED:
                        if screen(mem, layout, b, children, count, depth - 1):
                            cursor = 0
                        else:
                            rank += 1
                    elif cursor == count:
                        record_success(mem, layout, b, entry, depth, action)
                        returned = CAN
                    else:
                        mem.frames[frame_of(layout, b, top, FRAME_OPTION)] = rank
                        mem.frames[frame_of(layout, b, top, FRAME_CHILD)] = cursor
                        request, request_steps = mem.expansions[children + cursor], depth - 1
            if returned != UNDECIDED:
                top -= 1  # the frame is decided: its parent (if any) takes the answer
    return outcome


@ti.func
def plan_slot(mem: ti.template(), layout, b, states: ti.template(), begin, size, limit):
    """(CAN, steps, action) with the fewest worst-case steps for the support, (CANNOT, ...) beyond `limit`,
    or (OVERFLOWED, ...): iterative deepening from the largest number of steps known too few."""
    outcome = CANNOT
    steps, action = 0, TURN_LEFT
    root = intern(mem, layout, b, states, begin, size)
    if root == FULL:
        outcome = OVERFLOWED
    else:
        if mem.entries[field_of(layout, b, root, ENTRY_SOLVED)] <= limit:
            outcome = CAN
        depth = mem.entries[field_of(layout, b, root, ENTRY_FAILED)] + 1
        while outcome == CANNOT and depth <= limit:
            found = can_localise(mem, layout, b, root, depth)
            if found != CANNOT:
                outcome = found
            depth += 1
        if outcome == CAN:
            steps = mem.entries[field_of(layout, b, root, ENTRY_SOLVED)]
            action = mem.entries[field_of(layout, b, root, ENTRY_ACTION)]
    return outcome, steps, action


@ti.kernel
def plan_supports(
    depths: FLAT_I32, keys: FLAT_I32, table: FLAT_I32, entries: FLAT_I32, pool: FLAT_I32, expansions: FLAT_I32,
    usage: FLAT_I32, scratch: FLAT_I32, frames: FLAT_I32, states: FLAT_I32, offsets: FLAT_I32, limits: FLAT_I32,
    results: FLAT_I32, layout: Layout,
):
    mem = ti.static(Memory(depths, keys, table, entries, pool, expansions, usage, scratch, frames))
    for b in range(limits.shape[0]):
        begin = offsets[b]
        size = offsets[b + 1] - begin
        outcome, steps, action = CAN, 0, TURN_LEFT  # one pose is certain already
        if size >= 2:
            outcome = OVERFLOWED
            for attempt in range(ATTEMPTS):
                if outcome == OVERFLOWED:
                    if attempt > 0:
                        clear_memo(mem, layout, b)
                    outcome, steps, action = plan_slot(mem, layout, b, states, begin, size, limits[b])
        results[b * RESULT_FIELDS + RESULT_OUTCOME] = outcome
        results[b * RESULT_FIELDS + RESULT_STEPS] = steps
        results[b * RESULT_FIELDS + RESULT_ACTION] = action


@ti.kernel
def load_designs(designs: FLAT_U8, reload: FLAT_I32, depths: FLAT_I32, table: FLAT_I32, usage: FLAT_I32,
                 height: ti.i32, width: ti.i32, buckets: ti.i32):
    """For every slot with reload[b]: the depth map of its design, and an empty memo."""
    states = NUM_ORIENTATIONS * height * width
    for b in range(reload.shape[0]):
        if reload[b]:
            for o, row, col in ti.ndrange(NUM_ORIENTATIONS, height, width):
                depths[b * states + (o * height + row) * width + col] = depth_ahead(designs, b, row, col, o, height, width)
            for k in range(buckets):
                table[b * buckets + k] = EMPTY_BUCKET
            for k in ti.static(range(USAGE_FIELDS)):
                usage[b * USAGE_FIELDS + k] = 0


def _power_of_two_at_least(count: int) -> int:
    return 1 << max(count - 1, 1).bit_length()


class BatchPlanner:
    """The set stage for `slots` episodes on (height, width) designs, each slot with its own memo.

    `load` gives slots their designs (and empty memos); `plan` answers a support per slot, keeping
    what it learns for the next call on the same slot.
    """

    def __init__(self, slots: int, height: int, width: int, capacity: PlannerCapacity = PlannerCapacity()):
        if slots < 1:
            raise AnlError(f"a batch planner needs at least one slot, got {slots}")
        if max(height, width) >= MAX_DEPTH_BITS:
            raise AnlError(f"designs up to {MAX_DEPTH_BITS - 1} cells a side, got {height} x {width}")
        self.slots, self.height, self.width = slots, height, width
        self.num_states = NUM_ORIENTATIONS * height * width
        states = self.num_states
        entries = capacity.entries * states
        depth_values = max(height, width) + 1  # depths 0 (walls) to the longest free run
        self._layout = dict(
            states=states, plane=height * width, width=width,
            buckets=_power_of_two_at_least(LOAD_FACTOR * entries), entries=entries,
            pool=capacity.pool * states, expansions=capacity.expansions * states, frames=1,
            depth_values=depth_values, scratch=scratch_size(states, depth_values),
        )
        rng = np.random.default_rng(ZOBRIST_SEED)
        self._keys = rng.integers(np.iinfo(np.int32).min, np.iinfo(np.int32).max, states, dtype=np.int32, endpoint=True)
        self._depths = np.zeros(slots * states, dtype=np.int32)  # (B, N)
        self._table = np.zeros(slots * self._layout["buckets"], dtype=np.int32)  # (B, T)
        self._entries = np.zeros(slots * entries * ENTRY_FIELDS, dtype=np.int32)  # (B, E, ENTRY_FIELDS)
        self._pool = np.zeros(slots * self._layout["pool"], dtype=np.int32)  # (B, P)
        self._expansions = np.zeros(slots * self._layout["expansions"], dtype=np.int32)  # (B, C)
        self._usage = np.zeros(slots * USAGE_FIELDS, dtype=np.int32)  # (B, USAGE_FIELDS)
        self._scratch = np.zeros(slots * self._layout["scratch"], dtype=np.int32)  # (B, S)
        self._frames = np.zeros(slots * FRAME_FIELDS, dtype=np.int32)  # (B, F, FRAME_FIELDS)
        self._results = np.zeros(slots * RESULT_FIELDS, dtype=np.int32)  # (B, RESULT_FIELDS)

    @property
    def depths(self) -> np.ndarray:
        """(B, N) the depth each state of each slot's design observes (valid after `load`)."""
        return self._depths.reshape(self.slots, self.num_states)

    def usage(self) -> np.ndarray:
        """(B, 3) entries, pool and expansions in use per slot."""
        return self._usage.reshape(self.slots, USAGE_FIELDS).copy()

    def load(self, designs: np.ndarray, reload: np.ndarray) -> None:
        """(B, H, W) uint8 designs: slots with (B,) `reload` set take theirs, with empty memos."""
        designs = np.ascontiguousarray(designs, dtype=np.uint8)
        if designs.shape != (self.slots, self.height, self.width):
            raise AnlError(f"expected designs of shape {(self.slots, self.height, self.width)}, got {designs.shape}")
        load_designs(
            designs.reshape(-1), np.ascontiguousarray(reload, dtype=np.int32), self._depths, self._table, self._usage,
            self.height, self.width, self._layout["buckets"],
        )

    def plan(self, states: np.ndarray, offsets: np.ndarray, limits: np.ndarray) -> np.ndarray:
        """Slot b's support is states[offsets[b] : offsets[b + 1]] (ascending, one depth, not empty) with
        limits[b] steps left -> (B, RESULT_FIELDS) outcome (CAN, CANNOT, OVERFLOWED), steps, action."""
        limits = np.ascontiguousarray(limits, dtype=np.int32)
        frames = max(int(limits.max()), 1)  # a frame per step below the root's
        if frames > self._layout["frames"]:
            self._layout["frames"] = frames
            self._frames = np.zeros(self.slots * frames * FRAME_FIELDS, dtype=np.int32)
        plan_supports(
            self._depths, self._keys, self._table, self._entries, self._pool, self._expansions, self._usage,
            self._scratch, self._frames, np.ascontiguousarray(states, dtype=np.int32),
            np.ascontiguousarray(offsets, dtype=np.int32), limits, self._results, Layout(**self._layout),
        )
        return self._results.reshape(self.slots, RESULT_FIELDS).copy()
