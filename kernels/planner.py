"""The exact planner's set stage, batched: one launch plans every episode slot (Taichi, CPU).

For each slot the kernel answers what `anl_ti.methods.optimal.ExactPlanner.shallowest`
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
Launch costs grow with every array argument, so each slot's data is one block
of `slots` (flat, int32, indexed with explicit offsets as in filter2d), in
regions at the offsets `Layout` holds:
  depths      (N,)                  the depth each state observes (N = 4*H*W)
  table       (T,)                  hash buckets: entry + 1, or EMPTY_BUCKET (T a power of two)
  entries     (E, ENTRY_FIELDS)
  pool        (P,)                  the entries' sets, back to back
  expansions  (C,)                  per expanded entry: EXPANSION_HEADER (action, count) pairs best
                                    first, then each option's children (entries)
  scratch     (S,)                  work space of one expansion (see scratch_size)
  support     (N,)                  the support to plan, ascending (CONTROL_SIZE of them)
  control     (CONTROL_FIELDS,)     support size, steps left, reload flag, pool usage, the result
and beside it
  constants   (LAYOUT_FIELDS + N,)  the Layout, then a random key per state
  frames      (B, F, FRAME_FIELDS)  the search stack
  designs     (B, H, W)             uint8, with a wall border (loading only)
"""
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from anl_ti.conventions import BLOCKED_AHEAD_DEPTH, NUM_ACTIONS, NUM_ORIENTATIONS, Action
from anl_ti.errors import AnlError
from anl_ti.runtime import ti
from kernels.filter2d import depth_ahead, step_of

FLAT_U8 = ti.types.ndarray(dtype=ti.u8, ndim=1)
FLAT_I32 = ti.types.ndarray(dtype=ti.i32, ndim=1)

TURN_LEFT, TURN_RIGHT, FORWARD = int(Action.TURN_LEFT), int(Action.TURN_RIGHT), int(Action.FORWARD)
NO_ACTION = -1

# A search's outcome for one set and number of steps.
UNDECIDED, CANNOT, CAN, OVERFLOWED = range(4)

ENTRY_START, ENTRY_SIZE, ENTRY_HASH, ENTRY_FAILED, ENTRY_SOLVED, ENTRY_ACTION, ENTRY_EXPANSION, ENTRY_FRAMES = range(8)
ENTRY_FIELDS = 8
NEVER = 1 << 30  # "no number of steps known to be enough"
NO_EXPANSION = -1
EMPTY_BUCKET = 0
FULL = -1  # what adding an entry returns when a pool is full

OPTION_FIELDS = 2  # (action, number of children)
EXPANSION_HEADER = NUM_ACTIONS * OPTION_FIELDS
UNAVAILABLE = -1  # the children count of FORWARD into a wall: the set stays as it is, never worth a step
UNAVAILABLE_SCORE = 1 << 30  # sorts such an option last

# The control region: the request, what the pools use, the answer.
(CONTROL_SIZE, CONTROL_LIMIT, CONTROL_RELOAD, USAGE_ENTRIES, USAGE_POOL, USAGE_EXPANSIONS,
 RESULT_OUTCOME, RESULT_STEPS, RESULT_ACTION) = range(9)
CONTROL_FIELDS = 9
USAGE_FIELDS = range(USAGE_ENTRIES, USAGE_EXPANSIONS + 1)
RESULT_FIELDS = range(RESULT_OUTCOME, RESULT_ACTION + 1)

FRAME_ENTRY, FRAME_STEPS, FRAME_OPTION, FRAME_CHILD = range(4)
FRAME_FIELDS = 4
NO_REQUEST = -1  # no set waits to be decided
UNSCREENED = -1  # a frame's child cursor before its option's children were screened against the memo

ATTEMPTS = 2  # the second on a cleared memo, after a pool overflowed
MAX_DEPTH_BITS = 64  # one-step checks mark the depths seen in a u64
ZOBRIST_SEED = 20240521
LOAD_FACTOR = 2  # hash buckets per entry, at least


@dataclass(frozen=True)
class PlannerCapacity:
    """Per slot pool sizes in multiples of the number of states N = 4*H*W.

    Over 1000 episodes of each of the six Maze2D settings a slot held at most
    2 N entries, 14.5 N pool and 14 N expansion entries (21 x 21, L=60); the
    margins keep overflows (a cleared memo) rare.
    """

    entries: int = 4
    pool: int = 32
    expansions: int = 32


Layout = ti.types.struct(
    slots=ti.i32, states=ti.i32, plane=ti.i32, width=ti.i32, depth_values=ti.i32,
    buckets=ti.i32, entries=ti.i32, pool=ti.i32, expansions=ti.i32, frames=ti.i32,
    stride=ti.i32, depths_at=ti.i32, table_at=ti.i32, entries_at=ti.i32, pool_at=ti.i32, expansions_at=ti.i32,
    scratch_at=ti.i32, support_at=ti.i32, control_at=ti.i32,
)
LAYOUT_NAMES = tuple(Layout.members)
LAYOUT_FIELDS = len(LAYOUT_NAMES)
KEYS_AT = LAYOUT_FIELDS


@ti.func
def read_layout(constants: ti.template()):
    return Layout(*[constants[k] for k in ti.static(range(LAYOUT_FIELDS))])


class Memory(NamedTuple):
    """The kernel's arrays, handed to the helpers as one compile-time bundle."""

    slots: object
    constants: object
    frames: object


@ti.func
def region(layout, b, region_at):
    """Where slot b's region that starts at offset `region_at` of a block (a Layout field) begins in `slots`."""
    return b * layout.stride + region_at


# -- scratch of one expansion: moved poses, the same grouped by depth, a counting sort, per option children, scores ---

@ti.func
def moved_at(layout, b):
    return region(layout, b, layout.scratch_at)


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
    """The scratch region's size (the layout above)."""
    return 2 * states + 2 * depth_values + 2 * NUM_ACTIONS * depth_values + 2 * NUM_ACTIONS


# -- entries ----------------------------------------------------------------------------------------------------------

@ti.func
def field_of(layout, b, entry, field):
    return region(layout, b, layout.entries_at) + entry * ENTRY_FIELDS + field


@ti.func
def record_failure(mem: ti.template(), layout, b, entry, steps):
    index = field_of(layout, b, entry, ENTRY_FAILED)
    mem.slots[index] = ti.max(mem.slots[index], steps)


@ti.func
def record_success(mem: ti.template(), layout, b, entry, steps, action):
    index = field_of(layout, b, entry, ENTRY_SOLVED)
    if steps < mem.slots[index]:
        mem.slots[index] = steps
        mem.slots[field_of(layout, b, entry, ENTRY_ACTION)] = action


@ti.func
def same_set(mem: ti.template(), layout, b, entry, begin, size, key):
    same = mem.slots[field_of(layout, b, entry, ENTRY_HASH)] == key and mem.slots[field_of(layout, b, entry, ENTRY_SIZE)] == size
    if same:
        start = region(layout, b, layout.pool_at) + mem.slots[field_of(layout, b, entry, ENTRY_START)]
        for i in range(size):
            if mem.slots[start + i] != mem.slots[begin + i]:
                same = False
                break
    return same


@ti.func
def add_entry(mem: ti.template(), layout, b, begin, size, key, bucket):
    control = region(layout, b, layout.control_at)
    used = mem.slots[control + USAGE_ENTRIES]
    filled = mem.slots[control + USAGE_POOL]
    entry = FULL
    if used < layout.entries and filled + size <= layout.pool:
        entry = used
        for i in range(size):
            mem.slots[region(layout, b, layout.pool_at) + filled + i] = mem.slots[begin + i]
        mem.slots[field_of(layout, b, entry, ENTRY_START)] = filled
        mem.slots[field_of(layout, b, entry, ENTRY_SIZE)] = size
        mem.slots[field_of(layout, b, entry, ENTRY_HASH)] = key
        mem.slots[field_of(layout, b, entry, ENTRY_FAILED)] = 0
        mem.slots[field_of(layout, b, entry, ENTRY_SOLVED)] = NEVER
        mem.slots[field_of(layout, b, entry, ENTRY_ACTION)] = TURN_LEFT
        mem.slots[field_of(layout, b, entry, ENTRY_EXPANSION)] = NO_EXPANSION
        mem.slots[field_of(layout, b, entry, ENTRY_FRAMES)] = 0
        mem.slots[region(layout, b, layout.table_at) + bucket] = entry + 1
        mem.slots[control + USAGE_ENTRIES] = used + 1
        mem.slots[control + USAGE_POOL] = filled + size
    return entry


@ti.func
def intern(mem: ti.template(), layout, b, begin, size):
    """The entry of the set slots[begin : begin + size] (ascending), added if new; FULL if it cannot be."""
    key = 0
    for i in range(size):
        key ^= mem.constants[KEYS_AT + mem.slots[begin + i]]
    mask = layout.buckets - 1
    bucket = key & mask
    entry = FULL
    searching = True
    while searching:
        held = mem.slots[region(layout, b, layout.table_at) + bucket]
        if held == EMPTY_BUCKET:
            entry = add_entry(mem, layout, b, begin, size, key, bucket)
            searching = False
        elif same_set(mem, layout, b, held - 1, begin, size, key):
            entry = held - 1
            searching = False
        else:
            bucket = (bucket + 1) & mask
    return entry


@ti.func
def clear_memo(mem: ti.template(), layout, b):
    for k in range(layout.buckets):
        mem.slots[region(layout, b, layout.table_at) + k] = EMPTY_BUCKET
    for k in ti.static(USAGE_FIELDS):
        mem.slots[region(layout, b, layout.control_at) + k] = 0


# -- moves ------------------------------------------------------------------------------------------------------------

@ti.func
def depth_of(mem: ti.template(), layout, b, state):
    return mem.slots[region(layout, b, layout.depths_at) + state]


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
    """The set slots[start : start + size] after `action`, ascending, at moved_at. FORWARD keeps the order (each
    plane shifts by its own step); a turn takes the states of one plane past the end (or the start) and shifts
    the rest the other way, so the states it takes to a lower index come first, each run keeping its order."""
    out = moved_at(layout, b)
    count = 0
    for run in range(2):
        for i in range(size):
            state = mem.slots[start + i]
            if action == FORWARD:
                if run == 0:
                    mem.slots[out + count] = forward_state(mem, layout, b, state)
                    count += 1
            else:
                after = turned_state(layout, state, action)
                if (run == 0 and after < state) or (run == 1 and after > state):
                    mem.slots[out + count] = after
                    count += 1


@ti.func
def group_by_depth(mem: ti.template(), layout, b, size):
    """Stable counting sort of the `size` moved states by their depth: group v ends at cursors[v] in `grouped`."""
    moved, grouped = moved_at(layout, b), grouped_at(layout, b)
    counts, cursors = counts_at(layout, b), cursors_at(layout, b)
    for v in range(layout.depth_values):
        mem.slots[counts + v] = 0
    for i in range(size):
        mem.slots[counts + depth_of(mem, layout, b, mem.slots[moved + i])] += 1
    running = 0
    for v in range(layout.depth_values):
        mem.slots[cursors + v] = running
        running += mem.slots[counts + v]
    for i in range(size):
        state = mem.slots[moved + i]
        v = depth_of(mem, layout, b, state)
        mem.slots[grouped + mem.slots[cursors + v]] = state
        mem.slots[cursors + v] += 1


# -- expansions -------------------------------------------------------------------------------------------------------

@ti.func
def add_child(mem: ti.template(), layout, b, option, count, child, size):
    """Insert a child among the option's first `count`, largest first (stable: it fails soonest)."""
    children, sizes = option_children_at(layout, b, option), option_sizes_at(layout, b, option)
    k = count
    while k > 0 and mem.slots[sizes + k - 1] < size:
        mem.slots[children + k] = mem.slots[children + k - 1]
        mem.slots[sizes + k] = mem.slots[sizes + k - 1]
        k -= 1
    mem.slots[children + k] = child
    mem.slots[sizes + k] = size


@ti.func
def expand(mem: ti.template(), layout, b, entry):
    """Give `entry` its expansion unless it has one; False when a pool is full."""
    ok = True
    if mem.slots[field_of(layout, b, entry, ENTRY_EXPANSION)] == NO_EXPANSION:
        start = region(layout, b, layout.pool_at) + mem.slots[field_of(layout, b, entry, ENTRY_START)]
        size = mem.slots[field_of(layout, b, entry, ENTRY_SIZE)]
        counts, scores = option_counts_at(layout, b), option_scores_at(layout, b)
        blocked = depth_of(mem, layout, b, mem.slots[start]) == BLOCKED_AHEAD_DEPTH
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
                    group = mem.slots[counts_at(layout, b) + v]
                    if group >= 2 and ok:
                        end = mem.slots[cursors_at(layout, b) + v]
                        child = intern(mem, layout, b, grouped_at(layout, b) + end - group, group)
                        ok = child != FULL
                        add_child(mem, layout, b, action, count, child, group)
                        count += 1
                        score += group * group
                total += count
            mem.slots[counts + action] = count
            mem.slots[scores + action] = score
        filled = mem.slots[region(layout, b, layout.control_at) + USAGE_EXPANSIONS]
        if ok and filled + EXPANSION_HEADER + total > layout.expansions:
            ok = False
        if ok:
            base = region(layout, b, layout.expansions_at) + filled
            cursor = base + EXPANSION_HEADER
            for rank in range(NUM_ACTIONS):
                for action in range(NUM_ACTIONS):
                    # The option of this rank: lower scores first, equal ones in action order.
                    ahead = 0
                    for other in range(NUM_ACTIONS):
                        if mem.slots[scores + other] < mem.slots[scores + action] or (
                            mem.slots[scores + other] == mem.slots[scores + action] and other < action
                        ):
                            ahead += 1
                    if ahead == rank:
                        count = mem.slots[counts + action]
                        mem.slots[base + rank * OPTION_FIELDS] = action
                        mem.slots[base + rank * OPTION_FIELDS + 1] = count
                        children = option_children_at(layout, b, action)
                        for k in range(ti.max(count, 0)):
                            mem.slots[cursor + k] = mem.slots[children + k]
                        cursor += ti.max(count, 0)
            mem.slots[field_of(layout, b, entry, ENTRY_EXPANSION)] = filled
            mem.slots[region(layout, b, layout.control_at) + USAGE_EXPANSIONS] = filled + EXPANSION_HEADER + total
    return ok


@ti.func
def option_of(mem: ti.template(), layout, b, entry, rank):
    """(action, number of children or UNAVAILABLE, where its children begin) of an expanded entry's option."""
    base = region(layout, b, layout.expansions_at) + mem.slots[field_of(layout, b, entry, ENTRY_EXPANSION)]
    children = base + EXPANSION_HEADER
    for earlier in range(rank):
        children += ti.max(mem.slots[base + earlier * OPTION_FIELDS + 1], 0)
    return mem.slots[base + rank * OPTION_FIELDS], mem.slots[base + rank * OPTION_FIELDS + 1], children


# -- the search -------------------------------------------------------------------------------------------------------

@ti.func
def localising_turn(mem: ti.template(), layout, b, entry):
    """A turn after which every pose of the set observes a depth of its own, or NO_ACTION (FORWARD never splits)."""
    start = region(layout, b, layout.pool_at) + mem.slots[field_of(layout, b, entry, ENTRY_START)]
    size = mem.slots[field_of(layout, b, entry, ENTRY_SIZE)]
    result = NO_ACTION
    if size <= layout.depth_values:  # more poses than depths: two must share one
        for action in range(TURN_RIGHT + 1):  # the turns
            if result == NO_ACTION:
                seen = ti.u64(0)
                distinct = True
                for i in range(size):
                    bit = ti.u64(1) << ti.u64(depth_of(mem, layout, b, turned_state(layout, mem.slots[start + i], action)))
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
    if steps <= mem.slots[field_of(layout, b, entry, ENTRY_FAILED)]:
        outcome = CANNOT
    elif steps >= mem.slots[field_of(layout, b, entry, ENTRY_SOLVED)]:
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
def swap_children(mem: ti.template(), layout, b, entry, first, other):
    """Reorder an entry's children, unless a frame further up the stack is going through the same list."""
    if mem.slots[field_of(layout, b, entry, ENTRY_FRAMES)] == 1:
        held = mem.slots[first]
        mem.slots[first] = mem.slots[other]
        mem.slots[other] = held


@ti.func
def count_frame(mem: ti.template(), layout, b, entry, change):
    index = field_of(layout, b, entry, ENTRY_FRAMES)
    mem.slots[index] += change


@ti.func
def screen(mem: ti.template(), layout, b, entry, children, count, below):
    """Before an option's children are searched: False if one is known to need more than `below` steps;
    else the one known to need the most goes first (it fails soonest)."""
    hopeful = True
    hardest, hardest_failed = 0, 0
    for k in range(count):
        child = mem.slots[children + k]
        if mem.slots[field_of(layout, b, child, ENTRY_SOLVED)] > below:
            failed = mem.slots[field_of(layout, b, child, ENTRY_FAILED)]
            if failed >= below:
                hopeful = False
            elif failed > hardest_failed:
                hardest, hardest_failed = k, failed
    if hopeful and hardest > 0:
        swap_children(mem, layout, b, entry, children, children + hardest)
    return hopeful


@ti.func
def can_localise(mem: ti.template(), layout, b, root, steps):
    """Whether some policy makes every pose of `root` certain within `steps` (CAN, CANNOT, or OVERFLOWED).

    A frame is (entry, steps, the rank of the option being tried, its child being searched); a child is
    asked for by `request` and answers in `returned`. A child that fails goes first in its option next time.
    A set can meet itself further down (four turns that split nothing), so each entry counts its frames on
    the stack, and only its sole frame reorders its children (the others' cursors index the same list).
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
                    count_frame(mem, layout, b, request, 1)
                else:
                    returned = OVERFLOWED
            request = NO_REQUEST
        if returned == OVERFLOWED:
            outcome = returned
            for level in range(top + 1):  # abandon the stack
                count_frame(mem, layout, b, mem.frames[frame_of(layout, b, level, FRAME_ENTRY)], -1)
        elif top < 0 and returned != UNDECIDED:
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
                swap_children(mem, layout, b, entry, failed_children, failed_children + cursor)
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
                        if screen(mem, layout, b, entry, children, count, depth - 1):
                            cursor = 0
                        else:
                            rank += 1
                    elif cursor == count:
                        record_success(mem, layout, b, entry, depth, action)
                        returned = CAN
                    else:
                        mem.frames[frame_of(layout, b, top, FRAME_OPTION)] = rank
                        mem.frames[frame_of(layout, b, top, FRAME_CHILD)] = cursor
                        request, request_steps = mem.slots[children + cursor], depth - 1
            if returned != UNDECIDED:
                count_frame(mem, layout, b, entry, -1)
                top -= 1  # the frame is decided: its parent (if any) takes the answer
    return outcome


@ti.func
def plan_slot(mem: ti.template(), layout, b, limit):
    """(CAN, steps, action) with the fewest worst-case steps for the slot's support, (CANNOT, ...) beyond
    `limit`, or (OVERFLOWED, ...): iterative deepening from the largest number of steps known too few (a
    number known enough need not be the fewest: a set met as a child was only asked about its parent's steps)."""
    outcome = CANNOT
    steps, action = 0, TURN_LEFT
    root = intern(mem, layout, b, region(layout, b, layout.support_at), mem.slots[region(layout, b, layout.control_at) + CONTROL_SIZE])
    if root == FULL:
        outcome = OVERFLOWED
    else:
        depth = mem.slots[field_of(layout, b, root, ENTRY_FAILED)] + 1
        while outcome == CANNOT and depth <= limit:
            found = can_localise(mem, layout, b, root, depth)
            if found != CANNOT:
                outcome = found
            depth += 1
        if outcome == CAN:
            steps = mem.slots[field_of(layout, b, root, ENTRY_SOLVED)]
            action = mem.slots[field_of(layout, b, root, ENTRY_ACTION)]
    return outcome, steps, action


@ti.kernel
def plan_supports(slots: FLAT_I32, constants: FLAT_I32, frames: FLAT_I32):
    """Every slot's answer for its support and steps left, into its control region."""
    mem = ti.static(Memory(slots, constants, frames))
    layout = read_layout(constants)
    for b in range(layout.slots):
        control = region(layout, b, layout.control_at)
        outcome, steps, action = CAN, 0, TURN_LEFT  # one pose is certain already
        if slots[control + CONTROL_SIZE] >= 2:
            outcome = OVERFLOWED
            for attempt in range(ATTEMPTS):
                if outcome == OVERFLOWED:
                    if attempt > 0:
                        clear_memo(mem, layout, b)
                    outcome, steps, action = plan_slot(mem, layout, b, slots[control + CONTROL_LIMIT])
        slots[control + RESULT_OUTCOME] = outcome
        slots[control + RESULT_STEPS] = steps
        slots[control + RESULT_ACTION] = action


@ti.kernel
def load_designs(designs: FLAT_U8, slots: FLAT_I32, constants: FLAT_I32, frames: FLAT_I32, height: ti.i32):
    """For every slot whose reload flag is set: the depth map of its design, and an empty memo."""
    mem = ti.static(Memory(slots, constants, frames))
    layout = read_layout(constants)
    for b in range(layout.slots):
        if slots[region(layout, b, layout.control_at) + CONTROL_RELOAD]:
            for o, row, col in ti.ndrange(NUM_ORIENTATIONS, height, layout.width):
                state = (o * height + row) * layout.width + col
                slots[region(layout, b, layout.depths_at) + state] = depth_ahead(designs, b, row, col, o, height, layout.width)
            clear_memo(mem, layout, b)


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
        self.num_states = states = NUM_ORIENTATIONS * height * width
        depth_values = max(height, width) + 1  # depths 0 (walls) to the longest free run
        entries = capacity.entries * states
        sizes = {  # region -> its size, in the order of the block
            "depths": states, "table": _power_of_two_at_least(LOAD_FACTOR * entries), "entries": entries * ENTRY_FIELDS,
            "pool": capacity.pool * states, "expansions": capacity.expansions * states,
            "scratch": scratch_size(states, depth_values), "support": states, "control": CONTROL_FIELDS,
        }
        starts = np.cumsum([0, *sizes.values()])
        layout = dict(
            slots=slots, states=states, plane=height * width, width=width, depth_values=depth_values,
            buckets=sizes["table"], entries=entries, pool=sizes["pool"], expansions=sizes["expansions"], frames=0,
            stride=int(starts[-1]), **{f"{name}_at": int(start) for name, start in zip(sizes, starts)},
        )
        self._layout = np.array([layout[name] for name in LAYOUT_NAMES], dtype=np.int32)
        keys = np.random.default_rng(ZOBRIST_SEED).integers(
            np.iinfo(np.int32).min, np.iinfo(np.int32).max, states, dtype=np.int32, endpoint=True
        )
        self._constants = ti.ndarray(ti.i32, LAYOUT_FIELDS + states)
        self._constants.from_numpy(np.concatenate([self._layout, keys]))
        self._slots = np.zeros(slots * layout["stride"], dtype=np.int32)
        self._block = self._slots.reshape(slots, layout["stride"])  # (B, stride) one row per slot
        self._control = self._block[:, layout["control_at"]:]  # (B, CONTROL_FIELDS)
        self._support_at = layout["support_at"]
        self._frames = ti.ndarray(ti.i32, 1)

    @property
    def depths(self) -> np.ndarray:
        """(B, N) the depth each state of each slot's design observes (valid after `load`)."""
        start = self._layout[LAYOUT_NAMES.index("depths_at")]
        return self._block[:, start:start + self.num_states]

    def usage(self) -> np.ndarray:
        """(B, 3) entries, pool and expansions in use per slot."""
        return self._control[:, list(USAGE_FIELDS)]

    def load(self, designs: np.ndarray, reload: np.ndarray) -> None:
        """(B, H, W) uint8 designs: slots with (B,) `reload` set take theirs, with empty memos."""
        designs = np.ascontiguousarray(designs, dtype=np.uint8)
        if designs.shape != (self.slots, self.height, self.width):
            raise AnlError(f"expected designs of shape {(self.slots, self.height, self.width)}, got {designs.shape}")
        self._control[:, CONTROL_RELOAD] = reload
        load_designs(designs.reshape(-1), self._slots, self._constants, self._frames, self.height)

    def plan(self, rows: np.ndarray, states: np.ndarray, limits: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The supports: (K,) `states` of (K,) slot `rows`, ascending within each slot, at least one each, all
        of one depth; (B,) `limits` steps left -> (B,) outcomes (CAN, CANNOT, OVERFLOWED), steps and actions."""
        sizes = np.bincount(rows, minlength=self.slots)  # (B,)
        firsts = np.cumsum(sizes) - sizes  # (B,) where each slot's states begin in `states`
        self._block[rows, self._support_at + np.arange(len(rows)) - firsts[rows]] = states
        self._control[:, CONTROL_SIZE] = sizes
        self._control[:, CONTROL_LIMIT] = limits
        frames = max(int(np.max(limits)), 1)  # a frame per step below the root's
        frames_field = LAYOUT_NAMES.index("frames")
        if frames > self._layout[frames_field]:
            self._layout[frames_field] = frames
            self._constants[frames_field] = frames
            self._frames = ti.ndarray(ti.i32, self.slots * frames * FRAME_FIELDS)
        plan_supports(self._slots, self._constants, self._frames)
        return tuple(self._control[:, field].copy() for field in RESULT_FIELDS)
