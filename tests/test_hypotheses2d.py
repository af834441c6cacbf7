"""The hypotheses2d Maze2D policy: egocentric patches against a plain reference, invariance to the order of
the hypotheses and to rotating the whole map, and --arch through train, eval and resume."""
import json

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from anl_ti.conventions import NUM_ORIENTATIONS, ORIENTATION_STEP, WALL
from anl_ti.models.checkpoint import read_checkpoint
from anl_ti.models.hypotheses2d import ARCHITECTURE, PATCH_RADIUS, HypothesisPolicy2D, hypothesis_patches
from anl_ti.pipeline import start_history
from cli import main

SIZE, LENGTH = 7, 15


def _reference_patch(design: np.ndarray, orientation: int, row: int, col: int, radius: int) -> np.ndarray:
    side = 2 * radius + 1
    forward = np.array(ORIENTATION_STEP[orientation])
    right = np.array(ORIENTATION_STEP[(orientation - 1) % NUM_ORIENTATIONS])
    patch = np.full((side, side), float(WALL))
    for i in range(side):
        for j in range(side):
            r, c = np.array([row, col]) + (radius - i) * forward + (j - radius) * right
            if 0 <= r < design.shape[0] and 0 <= c < design.shape[1]:
                patch[i, j] = design[r, c]
    return patch


def test_patches_are_the_map_seen_from_each_pose():
    rng = np.random.default_rng(0)
    designs = torch.from_numpy((rng.random((3, SIZE, SIZE)) < 0.4).astype(np.uint8))
    states = torch.from_numpy(rng.integers(0, NUM_ORIENTATIONS * SIZE * SIZE, (3, 5)))
    patches = hypothesis_patches(designs, states, PATCH_RADIUS)
    for b in range(3):
        for k in range(5):
            flat = int(states[b, k])
            o, row, col = flat // (SIZE * SIZE), (flat % (SIZE * SIZE)) // SIZE, flat % SIZE
            expected = _reference_patch(designs[b].numpy(), o, row, col, PATCH_RADIUS)
            assert np.array_equal(patches[b, k].numpy(), expected.ravel()), (b, k)


def _inputs(batch: int, seed: int):
    generator = torch.Generator().manual_seed(seed)
    design = (torch.rand(batch, SIZE, SIZE, generator=generator) < 0.3).to(torch.uint8)
    belief = torch.rand(batch, NUM_ORIENTATIONS, SIZE, SIZE, generator=generator) ** 8  # a few large masses
    belief = belief * (1 - design.unsqueeze(1))
    belief = belief / belief.sum(dim=(1, 2, 3), keepdim=True)
    history = torch.randint(0, 4, (batch, 5), generator=generator)
    depth = torch.randint(0, SIZE, (batch,), generator=generator)
    time_step = torch.randint(1, LENGTH + 1, (batch,), generator=generator)
    return belief, design, history, depth, time_step


def test_the_order_of_the_hypotheses_does_not_matter():
    torch.manual_seed(0)
    policy = HypothesisPolicy2D(SIZE, LENGTH)
    _, design, history, depth, time_step = _inputs(4, 1)
    patches = (torch.rand(4, 6, (2 * PATCH_RADIUS + 1) ** 2) < 0.5).float()
    mass = torch.rand(4, 6)
    mass[:, -2:] = 0  # hypotheses without mass count for nothing
    order = torch.randperm(6)
    with torch.no_grad():
        logits, value = policy.act_on(patches, mass, history, depth, time_step)
        permuted_logits, permuted_value = policy.act_on(patches[:, order], mass[:, order], history, depth, time_step)
        other = patches.clone()
        other[:, -2:] = 1 - other[:, -2:]
        massless_changed, _ = policy.act_on(other, mass, history, depth, time_step)
    assert torch.allclose(logits, permuted_logits, atol=1e-6) and torch.allclose(value, permuted_value, atol=1e-6)
    assert torch.allclose(logits, massless_changed, atol=1e-6)
    changed, _ = policy.act_on(1 - patches, mass, history, depth, time_step)
    assert not torch.allclose(logits, changed, atol=1e-4)  # and it does read the patches


def test_rotating_the_map_and_the_belief_together_changes_nothing():
    """Egocentric: the same poses in a map turned a quarter anticlockwise see the same patches."""
    torch.manual_seed(0)
    policy = HypothesisPolicy2D(SIZE, LENGTH)
    belief, design, history, depth, time_step = _inputs(4, 2)
    # rot90 turns (row, col) -> (W-1-col, row): east becomes north, so orientation o becomes o + 1.
    turned_design = torch.rot90(design, 1, dims=(1, 2))
    turned_belief = torch.rot90(belief, 1, dims=(2, 3)).roll(1, dims=1)
    with torch.no_grad():
        logits, value = policy(belief, design, history, depth, time_step)
        turned_logits, turned_value = policy(turned_belief, turned_design, history, depth, time_step)
    assert logits.shape == (4, 3) and value.shape == (4, 1)
    assert torch.allclose(logits, turned_logits, atol=1e-5) and torch.allclose(value, turned_value, atol=1e-5)


@pytest.mark.slow
def test_arch_trains_evaluates_and_resumes(tmp_path):
    path = tmp_path / "hyp.pt"
    runner = CliRunner()
    common = ["train", "maze2d", "-m", str(SIZE), "-l", str(LENGTH), "-j", "1", "--envs", "8", "--validation", "20",
              "--eval-every", "600", "-o", str(path), "--json"]
    trained = runner.invoke(main, [*common, "--arch", ARCHITECTURE, "--steps", "200"])
    assert trained.exit_code == 0, trained.output
    assert read_checkpoint(path)["architecture"] == ARCHITECTURE
    evaluated = runner.invoke(main, ["eval", "maze2d", "-m", str(SIZE), "-l", str(LENGTH), "--checkpoint", str(path),
                                     "-n", "20", "--json"])
    assert evaluated.exit_code == 0, evaluated.output
    more = json.loads(trained.stdout)["steps"] + 200
    resumed = runner.invoke(main, [*common, "--steps", str(more), "--resume"])  # keeps the architecture unasked
    assert resumed.exit_code == 0, resumed.output
    assert json.loads(resumed.stdout)["steps"] >= more and read_checkpoint(path)["architecture"] == ARCHITECTURE
    refused = runner.invoke(main, ["train", "maze2d", "--arch", "nonesuch", "--steps", "10", "-o", str(tmp_path / "x.pt")])
    assert refused.exit_code == 2 and refused.output.startswith("anl: error:") and refused.output.count("\n") == 1
    refused = runner.invoke(main, ["train", "maze3d", "--arch", ARCHITECTURE, "--steps", "10"])
    assert refused.exit_code == 2 and refused.output.count("\n") == 1
