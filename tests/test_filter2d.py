"""The Maze2D kernels against the plain NumPy references in reference2d.py."""
import numpy as np
import pytest
import torch

import reference2d as ref
from anl_ti.conventions import NUM_ACTIONS, NUM_ORIENTATIONS, Action
from helpers import flat, random_beliefs, random_designs, random_free_poses
from kernels import filter2d

SIZES = [5, 7, 9]
CASES = [(size, share) for size in SIZES for share in (None, 0.7)]


def kernel_depth_maps(designs):
    count, height, width = designs.shape
    depths = torch.zeros(count * NUM_ORIENTATIONS * height * width, dtype=torch.uint8)
    filter2d.depth_maps(flat(designs, torch.uint8), depths, count, height, width)
    return depths.reshape(count, NUM_ORIENTATIONS, height, width).numpy()


@pytest.mark.parametrize("size,open_share", CASES)
def test_depth_maps_and_observations_match_reference(size, open_share):
    rng = np.random.default_rng(size)
    designs = random_designs(6, size, rng, open_share)
    depths = kernel_depth_maps(designs)
    for design, depth in zip(designs, depths):
        np.testing.assert_array_equal(depth, ref.depth_map(design))
    poses = random_free_poses(designs, rng)
    observed = torch.zeros(len(designs), dtype=torch.int32)
    filter2d.depth_observations(flat(designs, torch.uint8), flat(poses, torch.int32), observed, size, size)
    expected = [ref.depth(d, *p) for d, p in zip(designs, poses)]
    np.testing.assert_array_equal(observed.numpy(), expected)
    assert observed.min() >= 1  # a free cell always sees at least itself


@pytest.mark.parametrize("size,open_share", CASES)
def test_likelihood_matches_reference(size, open_share):
    rng = np.random.default_rng(10 + size)
    designs = random_designs(5, size, rng, open_share)
    depths = kernel_depth_maps(designs)
    observed = rng.integers(1, size, size=len(designs)).astype(np.int32)
    likelihood = torch.zeros(depths.size)
    filter2d.depth_likelihood(flat(depths, torch.uint8), flat(observed, torch.int32), likelihood, depths[0].size)
    for b in range(len(designs)):
        np.testing.assert_array_equal(likelihood.reshape(depths.shape)[b].numpy(), ref.likelihood(depths[b], observed[b]))


@pytest.mark.parametrize("size,open_share", CASES)
@pytest.mark.parametrize("action", list(Action))
def test_transition_matches_reference_and_conserves_mass(size, open_share, action):
    rng = np.random.default_rng(20 + size + int(action))
    designs = random_designs(6, size, rng, open_share)
    belief = random_beliefs(designs, rng)
    actions = np.full(len(designs), int(action), dtype=np.int32)
    belief_bar = torch.zeros(belief.size)
    filter2d.transition(
        flat(designs, torch.uint8), flat(belief, torch.float32), flat(actions, torch.int32), belief_bar, len(designs), size, size
    )
    belief_bar = belief_bar.reshape(belief.shape).numpy()
    for b in range(len(designs)):
        np.testing.assert_allclose(belief_bar[b], ref.transition(designs[b], belief[b], action), atol=1e-7)
    np.testing.assert_allclose(belief_bar.sum(axis=(1, 2, 3)), 1.0, atol=1e-5)
    assert np.all(belief_bar[np.broadcast_to((designs == 1)[:, None], belief_bar.shape)] == 0)


def test_transition_mixed_actions_per_environment():
    rng = np.random.default_rng(3)
    designs = random_designs(9, 7, rng)
    belief = random_beliefs(designs, rng)
    actions = (np.arange(len(designs)) % NUM_ACTIONS).astype(np.int32)
    belief_bar = torch.zeros(belief.size)
    filter2d.transition(flat(designs, torch.uint8), flat(belief, torch.float32), flat(actions, torch.int32), belief_bar, 9, 7, 7)
    for b in range(len(designs)):
        expected = ref.transition(designs[b], belief[b], Action(actions[b]))
        np.testing.assert_allclose(belief_bar.reshape(belief.shape)[b].numpy(), expected, atol=1e-7)


def test_correction_matches_reference_including_fallbacks():
    rng = np.random.default_rng(4)
    designs = random_designs(6, 7, rng)
    belief_bar = random_beliefs(designs, rng)
    likelihood = (rng.random(belief_bar.shape) < 0.3).astype(np.float32)
    likelihood[1] = 0.0  # Z == 0 and no likelihood: the uniform prior
    likelihood[2] = (belief_bar[2] == 0)  # Z == 0: the normalised likelihood
    likelihood[2][0, 1, 1] = 0.0
    likelihood[2] *= (designs[2] == 0)[None]
    out = torch.zeros(belief_bar.size)
    belief_max = torch.zeros(len(designs))
    filter2d.correction(
        flat(belief_bar, torch.float32), flat(likelihood, torch.float32), flat(designs, torch.uint8), out, belief_max, 49
    )
    out = out.reshape(belief_bar.shape).numpy()
    for b in range(len(designs)):
        expected = ref.correction(belief_bar[b], likelihood[b], designs[b])
        np.testing.assert_allclose(out[b], expected, rtol=1e-5, atol=1e-7)
        assert belief_max[b] == pytest.approx(expected.max(), rel=1e-5)
    assert not np.isnan(out).any()


def test_depth_index_sorts_states_by_depth_and_orientation():
    rng = np.random.default_rng(8)
    designs = random_designs(4, 9, rng, 0.6)
    depths = kernel_depth_maps(designs)
    states = depths[0].size
    slots = filter2d.depth_index_slots(9, 9)
    order = torch.zeros(depths.size, dtype=torch.int32)
    offsets = torch.zeros(4 * slots, dtype=torch.int32)
    filter2d.depth_index(flat(depths, torch.uint8), order, offsets, states, slots)
    plane = states // NUM_ORIENTATIONS
    for b in range(4):
        flat_depths = depths[b].reshape(-1)
        keys = flat_depths.astype(np.int64) * NUM_ORIENTATIONS + np.arange(states) // plane
        expected = np.argsort(keys, kind="stable")
        np.testing.assert_array_equal(order.reshape(4, -1)[b].numpy(), expected)
        counts = np.bincount(keys, minlength=slots - 1)
        np.testing.assert_array_equal(offsets.reshape(4, -1)[b].numpy(), np.concatenate([[0], np.cumsum(counts)]))


@pytest.mark.parametrize("size,open_share", CASES)
def test_fused_step_equals_reference_composition(size, open_share):
    rng = np.random.default_rng(30 + size)
    count = 12
    designs = random_designs(count, size, rng, open_share)
    depths = kernel_depth_maps(designs)
    poses = random_free_poses(designs, rng)
    belief = random_beliefs(designs, rng, sparsity=0.2)
    actions = rng.integers(NUM_ACTIONS, size=count).astype(np.int32)
    new_belief = torch.rand(belief.size)  # garbage: an unknown support is cleared
    stale = torch.full((count,), filter2d.UNKNOWN_SUPPORT, dtype=torch.int32)
    observed = torch.zeros(count, dtype=torch.int32)
    belief_max = torch.zeros(count)
    belief_argmax = torch.zeros(count, dtype=torch.int32)
    order = torch.zeros(depths.size, dtype=torch.int32)
    slots = filter2d.depth_index_slots(size, size)
    offsets = torch.zeros(count * slots, dtype=torch.int32)
    filter2d.depth_index(flat(depths, torch.uint8), order, offsets, depths[0].size, slots)
    moved = [ref.move(designs[b], poses[b], actions[b]) for b in range(count)]
    observed.copy_(torch.tensor([ref.depth(designs[b], *moved[b]) for b in range(count)], dtype=torch.int32))
    filter2d.filter_step(
        order, offsets, flat(belief, torch.float32), flat(actions, torch.int32),
        observed, new_belief, belief_max, belief_argmax, stale, size, size, True,
    )
    new_belief = new_belief.reshape(belief.shape).numpy()
    for b in range(count):
        seen = ref.depth(designs[b], *moved[b])
        lik = ref.likelihood(ref.depth_map(designs[b]), seen)
        expected = ref.correction(ref.transition(designs[b], belief[b], actions[b]), lik, designs[b])
        np.testing.assert_allclose(new_belief[b], expected, rtol=1e-5, atol=1e-7)
        assert belief_max[b] == pytest.approx(expected.max(), rel=1e-5)
        assert expected.reshape(-1)[belief_argmax[b]] == pytest.approx(expected.max(), rel=1e-5)
        assert stale[b] == seen


def test_the_filter_bench_times_the_update_alone_beside_the_env_step_and_a_copy():
    from anl_ti.bench.filter import FilterBenchConfig, _belief_update_timing

    timing = _belief_update_timing(FilterBenchConfig(belief_batch=2, belief_grid=9, repeats=3))
    assert (timing["batch"], timing["grid"]) == (2, 9)
    for name in ("ns_per_cell", "copy_ns_per_cell", "env_step_ns_per_cell", "ratio_to_copy"):
        assert timing[name] > 0, name
