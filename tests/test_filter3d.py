import json
import math
from dataclasses import dataclass

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from anl_ti.conventions import NUM_ORIENTATIONS, ORIENTATION_STEP, WALL, Action
from anl_ti.envs.maze3d import disc_hits_wall, sweep
from anl_ti.errors import AnlError
from anl_ti.filters.filter3d import Filter3D, MotionTransition, correct
from anl_ti.filters.motion3d import (PATTERNS, STENCIL_TABLE, MotionModel, Quadrature, pattern_stencils,
                                     quadrature_stencils, tap_offsets)
from cli import main
from kernels.filter3d import ACROSS_TAPS, ALONG_TAPS

MODEL = MotionModel()
# Kernel-versus-reference tests only need some stencil table: a coarse one keeps random walls cheap.
COARSE = MotionModel(quadrature=Quadrature(start_points=8, noise_nodes=4))
# The quadrature's error per tap (against the closed form in the open, about 1.4e-3 at the centre).
QUADRATURE_TOLERANCE = 2e-3
SAMPLED_MOVES = 20_000
SAMPLING_SDS = 4.0


@dataclass
class StandInEnv:
    maps: torch.Tensor  # (B, H, W) uint8
    batch_size: int


def random_occupancy(rng, batch, height, width, wall_share=0.3):
    occupancy = (rng.random((batch, height, width)) < wall_share).astype(np.uint8)
    occupancy[:, 1, 1] = 0  # at least one free cell
    return occupancy


def random_belief(rng, occupancy, dtype=torch.float32):
    belief = rng.random((occupancy.shape[0], NUM_ORIENTATIONS, *occupancy.shape[1:])) * (occupancy == 0)[:, None]
    belief /= belief.sum(axis=(1, 2, 3), keepdims=True)
    return torch.from_numpy(belief).to(dtype)


def reference_transition(belief, actions, dense_stencils):
    """Plain NumPy: turns roll the planes, FORWARD pushes each state's mass along its 9 taps."""
    belief = np.asarray(belief, dtype=np.float64)
    out = np.zeros_like(belief)
    batch, _, height, width = belief.shape
    for b in range(batch):
        if actions[b] == Action.TURN_LEFT:
            out[b] = np.roll(belief[b], 1, axis=0)
        elif actions[b] == Action.TURN_RIGHT:
            out[b] = np.roll(belief[b], -1, axis=0)
        else:
            for o in range(NUM_ORIENTATIONS):
                for k, (d_row, d_col) in enumerate(tap_offsets(o)):
                    for row in range(height):
                        for col in range(width):
                            weight = dense_stencils[b][o, row, col, k]
                            if weight:
                                out[b, o, row + d_row, col + d_col] += weight * belief[b, o, row, col]
    return out


def reference_correction(belief_bar, likelihood, occupancy):
    free = (occupancy == 0)[:, None].astype(np.float64)
    likelihood = np.asarray(likelihood, dtype=np.float64) * free
    out = []
    for bar, lik, prior in zip(np.asarray(belief_bar, dtype=np.float64), likelihood, np.broadcast_to(free, likelihood.shape)):
        for candidate in (bar * lik, lik, prior):
            if candidate.sum() > 0:
                out.append(candidate / candidate.sum())
                break
    return np.stack(out)


def prepared(rng, batch=3, height=8, width=9, model=COARSE):
    occupancy = random_occupancy(rng, batch, height, width)
    filt = Filter3D(model)
    filt.prepare(torch.from_numpy(occupancy))
    return filt, occupancy


# ---------------------------------------------------------------- the motion stencil


def test_open_stencil_matches_the_closed_form():
    (stencil,) = pattern_stencils([0], MODEL)
    sigma = MODEL.step_length * MODEL.step_noise
    # P(x0 + sigma z < 0) for x0 uniform in [0, 1): leaving the cell backwards (and, by symmetry, forwards).
    x = (np.arange(100_000) + 0.5) / 100_000
    leave = np.mean(0.5 * np.vectorize(math.erfc)(x / (sigma * math.sqrt(2))))
    marginal = np.array([leave, 1 - 2 * leave, leave])
    assert np.abs(stencil.reshape(3, 3) - np.outer(marginal, marginal)).max() < QUADRATURE_TOLERANCE
    assert stencil.sum() == pytest.approx(1.0)


ROOM = np.ones((9, 9), dtype=np.uint8)
ROOM[1:8, 1:8] = 0
ROOM[2:5, 5] = WALL  # a wall segment in the room
# (row, col, orientation, what the agent meets)
SAMPLED_STATES = [
    (6, 2, 0, "open"),
    (1, 3, 0, "beside the north wall"),
    (2, 4, 3, "beside the segment, moving along it"),
    (3, 4, 0, "facing the segment"),
    (3, 3, 0, "the segment two cells ahead"),
    (5, 4, 0, "the segment's end diagonally ahead"),
    (5, 6, 2, "the segment's end diagonally ahead, moving west"),
    (1, 6, 1, "facing the north wall"),
]


def sampled_taps(occupancy, row, col, orientation, rng):
    """Empirical tap frequencies of Maze3D's own move: uniform start where the disc fits, noisy step, sweep."""
    starts = np.array([row, col]) + rng.random((3 * SAMPLED_MOVES, 2))
    owners = np.zeros(len(starts), dtype=np.int64)
    starts = starts[~disc_hits_wall(occupancy[None], owners, starts, MODEL.agent_radius)][:SAMPLED_MOVES]
    step = np.array(ORIENTATION_STEP[orientation], dtype=np.float64)
    displacement = MODEL.step_length * (step + rng.normal(0.0, MODEL.step_noise, starts.shape))
    ends = sweep(np.broadcast_to(occupancy, (len(starts), *occupancy.shape)), starts, displacement, MODEL.agent_radius)
    cells = np.floor(ends).astype(np.int64) - [row, col]
    offsets = tap_offsets(orientation)
    counts = np.zeros(len(offsets))
    for k, offset in enumerate(offsets):
        counts[k] = np.all(cells == offset, axis=1).sum()
    assert counts.sum() == len(starts)  # every move ends in one of the 9 taps
    return counts / len(starts), len(starts)


@pytest.mark.parametrize("row, col, orientation, case", SAMPLED_STATES, ids=[s[3] for s in SAMPLED_STATES])
def test_stencil_matches_sampled_maze3d_moves(row, col, orientation, case):
    filt = Filter3D(MODEL)
    filt.prepare(torch.from_numpy(ROOM[None].copy()))
    stencil = filt.stencil.dense(0)[orientation, row, col]  # (9,)
    rng = np.random.default_rng(row * 100 + col * 10 + orientation)
    empirical, count = sampled_taps(ROOM, row, col, orientation, rng)
    tolerance = SAMPLING_SDS * np.sqrt(np.maximum(stencil * (1 - stencil), 1e-4) / count) + QUADRATURE_TOLERANCE
    assert np.all(np.abs(empirical - stencil) <= tolerance), (case, empirical.round(4), stencil.round(4))


def test_walls_change_the_stencil():
    """The sampled-move test could not pass by accident: every wall case differs from the open stencil."""
    filt = Filter3D(MODEL)
    filt.prepare(torch.from_numpy(ROOM[None].copy()))
    dense = filt.stencil.dense(0)
    open_stencil = dense[SAMPLED_STATES[0][2], SAMPLED_STATES[0][0], SAMPLED_STATES[0][1]]
    for row, col, orientation, case in SAMPLED_STATES[1:]:
        assert np.abs(dense[orientation, row, col] - open_stencil).max() > 5 * QUADRATURE_TOLERANCE, case
    facing = dense[0, 3, 4].reshape(len(ACROSS_TAPS), len(ALONG_TAPS))
    assert facing[:, ALONG_TAPS.index(0)].sum() == pytest.approx(1.0)  # facing a wall: no mass gets ahead


def test_shipped_stencil_table_is_the_default_models_quadrature_bit_for_bit():
    """anl_ti/data/motion-stencils.npy seeds the cache: it must be what the quadrature gives the default model
    (a changed default or kernel needs `write_stencil_table` again), and what pattern_stencils returns."""
    table = np.load(STENCIL_TABLE)
    assert table.shape == (PATTERNS, 9)
    chosen = np.random.default_rng(0).choice(PATTERNS, size=6, replace=False).astype(np.int32)
    assert np.array_equal(quadrature_stencils(chosen, MotionModel()), table[chosen])
    assert np.array_equal(pattern_stencils(chosen, MotionModel()), table[chosen])
    other = MotionModel(step_noise=0.04)  # another model is computed, not read from the table
    assert not np.array_equal(pattern_stencils(chosen[:1], other), table[chosen[:1]])


def test_motion_model_rejects_steps_the_stencil_cannot_hold():
    with pytest.raises(AnlError):
        MotionModel(step_length=2.0)
    with pytest.raises(AnlError):
        MotionModel(agent_radius=0.6)


# ---------------------------------------------------------------- transition and correction


@pytest.mark.parametrize("action", list(Action))
def test_transition_matches_the_numpy_reference(action):
    rng = np.random.default_rng(int(action))
    filt, occupancy = prepared(rng)
    belief = random_belief(rng, occupancy)
    actions = np.full(len(occupancy), int(action))
    dense = [filt.stencil.dense(b) for b in range(len(occupancy))]
    expected = reference_transition(belief.numpy(), actions, dense)
    got = filt.transition(belief, actions)
    np.testing.assert_allclose(got.numpy(), expected, atol=1e-6)
    # Mass is conserved and never enters a wall.
    np.testing.assert_allclose(got.sum(dim=(1, 2, 3)).numpy(), 1.0, atol=1e-5)
    assert float(got[torch.from_numpy(occupancy == WALL)[:, None].expand_as(got)].abs().sum()) == 0.0


def test_mixed_actions_in_one_launch():
    rng = np.random.default_rng(7)
    filt, occupancy = prepared(rng, batch=3)
    belief = random_belief(rng, occupancy)
    actions = np.array([Action.FORWARD, Action.TURN_LEFT, Action.TURN_RIGHT])
    dense = [filt.stencil.dense(b) for b in range(3)]
    np.testing.assert_allclose(filt.transition(belief, actions).numpy(), reference_transition(belief.numpy(), actions, dense), atol=1e-6)


def test_correction_and_fallbacks_match_the_reference():
    rng = np.random.default_rng(3)
    filt, occupancy = prepared(rng, batch=4)
    belief_bar = random_belief(rng, occupancy)
    likelihood = torch.from_numpy(rng.random(belief_bar.shape).astype(np.float32))
    belief_bar[1, 2:] = 0
    likelihood[1, :2] = 0  # Z == 0: the normalised likelihood
    likelihood[2] = 0  # the likelihood is 0 too: the uniform prior
    likelihood[3, :, 0, 0] = 5.0  # mass offered on a wall is ignored
    occupancy[3, 0, 0] = WALL
    filt.prepare(torch.from_numpy(occupancy))
    expected = reference_correction(belief_bar.numpy(), likelihood.numpy(), occupancy)
    got = correct(belief_bar, likelihood, filt.free)
    assert not torch.isnan(got).any()
    np.testing.assert_allclose(got.numpy(), expected, atol=1e-6)


def test_predict_then_update_match_the_reference_with_fallbacks_max_and_argmax():
    """The step in its two halves (the pipeline's likelihood on the support): the transition, then the
    correction kernel, with the fallbacks, the max and the first argmax, as the fused step has them."""
    rng = np.random.default_rng(5)
    filt, occupancy = prepared(rng, batch=4)
    belief = random_belief(rng, occupancy)
    likelihood = torch.from_numpy(rng.random(belief.shape).astype(np.float32))
    actions = np.array([Action.FORWARD, Action.TURN_LEFT, Action.FORWARD, Action.TURN_RIGHT])
    belief_bar = filt.predict(belief, actions)
    likelihood[1][belief_bar[1] > 0] = 0  # Z == 0: the normalised likelihood
    likelihood[2] = 0  # the likelihood is 0 too: the uniform prior
    dense = [filt.stencil.dense(b) for b in range(4)]
    expected_bar = reference_transition(belief.numpy(), actions, dense)
    np.testing.assert_allclose(belief_bar.numpy(), expected_bar, atol=1e-6)
    expected = reference_correction(expected_bar, likelihood.numpy(), occupancy)
    got = filt.update(belief_bar, likelihood)
    np.testing.assert_allclose(got.numpy(), expected, atol=1e-6)
    flat = expected.reshape(4, -1)
    np.testing.assert_allclose(filt.belief_max.numpy(), flat.max(1), rtol=1e-5)
    assert np.all(flat[np.arange(4), filt.belief_argmax.numpy()] == flat.max(1))
    torch.testing.assert_close(got, filt.step(belief, actions, likelihood))


def test_fused_step_matches_the_reference_with_max_and_argmax():
    rng = np.random.default_rng(4)
    filt, occupancy = prepared(rng, batch=4)
    belief = random_belief(rng, occupancy)
    likelihood = torch.from_numpy(rng.random(belief.shape).astype(np.float32))
    likelihood[2] = 0
    actions = np.array([Action.FORWARD, Action.TURN_LEFT, Action.FORWARD, Action.TURN_RIGHT])
    dense = [filt.stencil.dense(b) for b in range(4)]
    expected = reference_correction(reference_transition(belief.numpy(), actions, dense), likelihood.numpy(), occupancy)
    got = filt.step(belief, actions, likelihood)
    np.testing.assert_allclose(got.numpy(), expected, atol=1e-6)
    flat = expected.reshape(4, -1)
    np.testing.assert_allclose(filt.belief_max.numpy(), flat.max(1), rtol=1e-5)
    assert np.all(flat[np.arange(4), filt.belief_argmax.numpy()] == flat.max(1))


def test_incoming_table_is_the_stencil_seen_from_the_destinations():
    rng = np.random.default_rng(9)
    filt, occupancy = prepared(rng, batch=3, height=9, width=10)
    stencil = filt.stencil
    incoming = stencil.incoming.numpy()[stencil.incoming_index.numpy().astype(np.int64)]  # (B, 4, H, W, 9)
    batch, height, width = occupancy.shape
    expected = np.zeros_like(incoming)
    for b in range(batch):
        dense = stencil.dense(b)  # (4, H, W, 9) by source
        for o in range(NUM_ORIENTATIONS):
            for k, (d_row, d_col) in enumerate(tap_offsets(o)):
                for row in range(height):
                    for col in range(width):
                        if 0 <= row - d_row < height and 0 <= col - d_col < width and occupancy[b, row, col] == 0:
                            expected[b, o, row, col, k] = dense[o, row - d_row, col - d_col, k]
    np.testing.assert_allclose(incoming, expected, rtol=1e-6)
    assert not stencil.incoming[0].any()  # row 0: walls


@pytest.mark.parametrize("action", list(Action))
def test_fused_step_ties_go_to_the_first_index(action):
    """A uniform belief and likelihood tie everywhere: the argmax is the first free state, as torch's."""
    rng = np.random.default_rng(8)
    filt, occupancy = prepared(rng, batch=2, height=12, width=11)
    belief = filt.prior()
    got = filt.step(belief, [action] * 2, torch.ones_like(belief))
    expected = got.flatten(1).argmax(1)
    assert torch.equal(filt.belief_argmax, expected)
    np.testing.assert_array_equal(filt.belief_max.numpy(), got.flatten(1).max(1).values.numpy())


def test_all_zero_likelihood_and_belief_fall_back_to_the_prior_never_nan():
    rng = np.random.default_rng(5)
    filt, occupancy = prepared(rng, batch=2)
    zeros = torch.zeros(2, NUM_ORIENTATIONS, *occupancy.shape[1:])
    for requires_grad in (False, True):
        likelihood = zeros.clone().requires_grad_(requires_grad)
        belief = filt.step(zeros, [Action.FORWARD, Action.TURN_LEFT], likelihood)
        assert not torch.isnan(belief).any()
        np.testing.assert_allclose(belief.detach().numpy(), filt.prior().numpy(), atol=1e-7)


def test_fused_and_differentiable_paths_give_the_same_belief():
    rng = np.random.default_rng(6)
    filt, occupancy = prepared(rng, batch=3)
    belief = random_belief(rng, occupancy)
    likelihood = torch.from_numpy(rng.random(belief.shape).astype(np.float32))
    actions = [Action.FORWARD, Action.TURN_RIGHT, Action.FORWARD]
    fused = filt.step(belief, actions, likelihood)
    fused_max, fused_argmax = filt.belief_max, filt.belief_argmax
    differentiable = filt.step(belief, actions, likelihood.clone().requires_grad_())
    assert differentiable.requires_grad and not fused.requires_grad
    np.testing.assert_allclose(fused.numpy(), differentiable.detach().numpy(), atol=1e-7)
    np.testing.assert_allclose(fused_max.numpy(), filt.belief_max.numpy(), rtol=1e-6)
    assert torch.equal(fused_argmax, filt.belief_argmax)


@pytest.mark.parametrize("action", list(Action))
def test_transition_gradcheck(action):
    rng = np.random.default_rng(10 + int(action))
    filt, occupancy = prepared(rng, batch=2, height=5, width=6)
    belief = random_belief(rng, occupancy, torch.float64).requires_grad_()
    actions = torch.full((2,), int(action), dtype=torch.int32)
    stencil = filt.stencil
    assert torch.autograd.gradcheck(
        lambda x: MotionTransition.apply(x, actions, stencil.pattern_index, stencil.stencils64), (belief,)
    )


def test_correction_gradcheck_in_belief_and_likelihood():
    rng = np.random.default_rng(11)
    filt, occupancy = prepared(rng, batch=2, height=4, width=5)
    belief_bar = random_belief(rng, occupancy, torch.float64).requires_grad_()
    likelihood = torch.from_numpy(rng.random(belief_bar.shape) + 0.1).requires_grad_()
    assert torch.autograd.gradcheck(lambda bar, lik: correct(bar, lik, filt.free), (belief_bar, likelihood))
    # The likelihood fallback (Z == 0; a perturbed belief would leave it, so only the likelihood varies).
    zero_bar = torch.zeros_like(belief_bar)
    assert torch.autograd.gradcheck(lambda lik: correct(zero_bar, lik, filt.free), (likelihood,))


def test_gradient_reaches_the_likelihood_through_several_steps():
    rng = np.random.default_rng(12)
    filt, occupancy = prepared(rng, batch=2)
    weights = torch.ones(1, requires_grad=True)
    likelihoods = [torch.from_numpy(rng.random((2, 4, 8, 9)).astype(np.float32)) for _ in range(3)]
    belief = filt.reset(StandInEnv(torch.from_numpy(occupancy), 2), likelihoods[0] * weights)
    for likelihood in likelihoods[1:]:
        belief = filt.step(belief, [Action.FORWARD, Action.TURN_LEFT], likelihood ** weights)
    belief[:, 0, 1, 1].sum().backward()
    assert weights.grad is not None and weights.grad.abs().item() > 0


def test_reset_is_the_prior_corrected_by_the_first_likelihood():
    rng = np.random.default_rng(13)
    occupancy = random_occupancy(rng, 2, 6, 7)
    likelihood = torch.from_numpy(rng.random((2, 4, 6, 7)).astype(np.float32))
    filt = Filter3D(COARSE)
    belief = filt.reset(StandInEnv(torch.from_numpy(occupancy), 2), likelihood)
    prior = np.broadcast_to((occupancy == 0)[:, None], likelihood.shape).astype(np.float64)
    np.testing.assert_allclose(belief.numpy(), reference_correction(prior, likelihood.numpy(), occupancy), atol=1e-6)


def test_bad_input_is_one_line():
    filt = Filter3D(COARSE)
    with pytest.raises(AnlError):
        filt.step(torch.zeros(1, 4, 3, 3), [0], torch.zeros(1, 4, 3, 3))
    with pytest.raises(AnlError):
        filt.prepare(torch.zeros(1, 3, 3, dtype=torch.float32))
    filt.prepare(torch.zeros(1, 3, 3, dtype=torch.uint8))
    with pytest.raises(AnlError):
        filt.step(torch.zeros(1, 4, 3, 3), [3], torch.zeros(1, 4, 3, 3))
    with pytest.raises(AnlError):
        filt.step(torch.zeros(2, 4, 3, 3), [0, 0], torch.zeros(2, 4, 3, 3))


def test_bench_cli_prints_one_json_object():
    result = CliRunner().invoke(main, ["bench", "filter3d", "--batch", "1", "--json"])
    assert result.exit_code == 0, result.output
    (row,) = json.loads(result.output)["filter3d"]
    assert row["batch"] == 1 and row["forward_ratio_to_copy"] > 0 and row["copy_ms"] > 0
    assert row["taichi_stream_ratio_to_copy"] > 0
