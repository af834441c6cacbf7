"""Kernels of the Active Markov Localization planner: the action-sequence tree.

A tree level holds, for P environments, N nodes (action sequences of one
length) and K candidate states each: the state every candidate has reached
and its observation-history label (the index of the first candidate with the
same history, so two candidates share a label exactly when their histories
agree). Level d+1 is expanded from level d, so sequences that share a prefix
share its work. Logical shapes (flat arrays, as in filter2d):
  successors    (B, S, A)  int32  the state each action leads to
  observations  (B, S)     int32  the observation each state brings
  env_rows      (P,)       int32  the table row (environment) of each of the P planned
  states, labels (P, N, K) int32
  weights       (P, K)     float64 candidate masses (0: padding)
  entropies     (P, N)     float64
The outermost loop runs over (environment, node) pairs in parallel.
"""
from anl_ti.conventions import NUM_ACTIONS
from anl_ti.runtime import ti

FLAT_I32 = ti.types.ndarray(dtype=ti.i32, ndim=1)
FLAT_F64 = ti.types.ndarray(dtype=ti.f64, ndim=1)


@ti.kernel
def expand_level(
    successors: FLAT_I32, observations: FLAT_I32, env_rows: FLAT_I32,
    parent_states: FLAT_I32, parent_labels: FLAT_I32, child_states: FLAT_I32, child_labels: FLAT_I32,
    rows: ti.i32, nodes: ti.i32, count: ti.i32, num_states: ti.i32,
):
    """Children j*A + a of every node j: each candidate takes action a and observes."""
    for p, node, action in ti.ndrange(rows, nodes, NUM_ACTIONS):
        table = env_rows[p] * num_states
        parent = (p * nodes + node) * count
        child = ((p * nodes + node) * NUM_ACTIONS + action) * count
        for i in range(count):
            state = parent_states[parent + i]
            child_states[child + i] = successors[(table + state) * NUM_ACTIONS + action]
        for i in range(count):
            seen = observations[table + child_states[child + i]]
            history = parent_labels[parent + i]
            label = i
            j = 0
            while j < i:
                if parent_labels[parent + j] == history and observations[table + child_states[child + j]] == seen:
                    label = j
                    j = i  # the first match is the label
                j += 1
            child_labels[child + i] = label


@ti.kernel
def level_entropies(
    states: FLAT_I32, labels: FLAT_I32, weights: FLAT_F64, entropies: FLAT_F64,
    rows: ti.i32, nodes: ti.i32, count: ti.i32,
):
    """Expected entropy after each node's sequence: -sum_i w_i log(F_i / G_i), G_i the
    mass of i's history group, F_i the part of it on i's state."""
    for p, node in ti.ndrange(rows, nodes):
        base = (p * nodes + node) * count
        total = ti.f64(0.0)
        for i in range(count):
            weight = weights[p * count + i]
            if weight > 0.0:
                group = ti.f64(0.0)
                same_state = ti.f64(0.0)
                for j in range(count):
                    if labels[base + j] == labels[base + i]:
                        group += weights[p * count + j]
                        if states[base + j] == states[base + i]:
                            same_state += weights[p * count + j]
                total -= weight * ti.log(same_state / group)
        entropies[p * nodes + node] = total
