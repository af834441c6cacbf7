"""The scan perception (paper setting): the map design's scans at every state, the calibration on the memory
images, the likelihood on a support, and what it refuses."""
import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from anl_ti.envs.maze3d import Maze3D, Maze3DConfig
from anl_ti.errors import AnlError
from anl_ti.models.depth_scan import SCAN_RAYS, DepthScanCNN
from anl_ti.perception.known_map import PaperMap, Setting
from anl_ti.perception.scan import CALIBRATION_IMAGES, CELL_POINTS, ScanPerception, _spread as spread, map_log_scans
from anl_ti.pipeline import flat_state_index
from anl_ti.runtime import init_taichi
from anl_ti.train.depth_scan import true_scans
from kernels.scan import scan_planes


@pytest.fixture(scope="module", autouse=True)
def taichi():
    init_taichi()


class ExactHead(torch.nn.Module):
    """Strip layers that pass the features (N, 1, K), exact log depths, through with a log std of -4."""

    def forward(self, features):
        return torch.cat([features, torch.full_like(features, -4.0)], dim=1)  # (N, 2, K)


class ExactScans(DepthScanCNN):
    """A network that reads the true scan of each frame's pose (from `env`), optionally off by a line
    (log depth = (truth - a) / b), so that the calibration has something to undo."""

    def __init__(self, env: Maze3D, a: float = 0.0, b: float = 1.0):
        super().__init__()
        self.env, self.a, self.b = env, a, b
        self.strips = ExactHead()
        self.poses = None  # (N, 2) positions and (N,) orientations of the frames about to be read

    def strip_features(self, frames):
        positions, orientations, world = self.poses
        truth = np.log(true_scans(self.env, positions[: len(frames)], orientations[: len(frames)],
                                  world[: len(frames)], self.rays))
        self.poses = tuple(part[len(frames):] for part in self.poses)
        return torch.from_numpy((truth - self.a) / self.b)[:, None]  # (N, 1, K)


def reset_env(count=4, seed=0):
    env = Maze3D(Maze3DConfig(landmarks=5), count)
    frames = env.reset(seed=seed)
    return env, frames


def read(model: ExactScans, env: Maze3D, memory) -> None:
    """The poses the network reads next: the memory images' (calibration), then the env's frames."""
    memory_world = memory.env.numpy()
    positions = np.concatenate([memory.poses[:, :2].numpy().astype(np.float64), env.positions])
    orientations = np.concatenate([memory.poses[:, 2].numpy().astype(np.int64), env.orientations])
    model.poses = (positions, orientations, np.concatenate([memory_world, np.arange(env.batch_size)]))


def test_scan_is_of_the_paper_setting_and_reads_a_paper_map():
    env, frames = reset_env()
    known = env.known_map(Setting.PAPER)
    assert ScanPerception.setting == Setting.PAPER
    assert isinstance(known, PaperMap) and not hasattr(known, "scenes")


def test_map_scans_are_the_scans_cast_from_each_point():
    env, _ = reset_env(count=1)
    occupancy = env.scenes.occupancy[:1]
    planes = scan_planes(SCAN_RAYS, env.config.camera.tan_half_fov)
    scans = map_log_scans(occupancy, planes)
    rows, cols = occupancy.shape[1:]
    free = np.argwhere(occupancy[0] == 0)
    row, col = free[len(free) // 2]
    orientation = 3
    state = orientation * rows * cols + row * cols + col
    point = 4  # the cell's centre
    assert CELL_POINTS[point] == (0.5, 0.5)
    expected = np.log(true_scans(env, np.array([[row + 0.5, col + 0.5]]), np.array([orientation]), np.array([0]),
                                 SCAN_RAYS))
    assert np.allclose(scans[0, state, point], expected[0], atol=1e-5)


@pytest.mark.parametrize("a, b", [(0.0, 1.0), (0.4, 1.5)])
def test_exact_scans_put_the_likelihood_on_the_true_cell_after_calibration(a, b):
    env, frames = reset_env()
    known = env.known_map(Setting.PAPER)
    model = ExactScans(env, a, b)
    perception = ScanPerception(model, appearance_weight=0.0, adaptation=None)  # the line alone
    # Calibration reads the memory images it chooses, in order, then the frames come: feed the poses of both.
    memory = known.memory_images(envs=range(env.batch_size))
    chosen = torch.cat([spread((memory.env == w).nonzero().squeeze(1), CALIBRATION_IMAGES) for w in range(4)])
    read(model, env, replace(memory, images=memory.images[chosen], poses=memory.poses[chosen],
                             cells=memory.cells[chosen], env=memory.env[chosen]))
    perception.begin(known)
    assert torch.allclose(perception.calibration, torch.tensor([[a, b]] * 4), atol=1e-3)
    likelihood = perception.likelihood(frames, known)  # (B, 4, H, W)
    assert likelihood.shape == (4, 4, 70, 70)
    assert torch.all(likelihood[env.maps[:, None].expand_as(likelihood) != 0] == 0)
    assert torch.allclose(likelihood.flatten(1).amax(dim=1), torch.ones(4))
    # One frame may fit several places; the true state is among the best of them.
    flat = likelihood.flatten(1)
    truth = flat_state_index(env.true_states(), 70, 70)
    at_truth = flat.gather(1, truth[:, None])
    free_states = (flat > 0).sum(dim=1)
    rank = (flat > at_truth).sum(dim=1)
    assert torch.all(rank < 0.05 * free_states)  # a network that knew nothing would rank it about half way


def test_likelihood_on_a_support_is_the_whole_one_there_and_zero_elsewhere():
    env, frames = reset_env(count=2, seed=1)
    known = env.known_map(Setting.PAPER)
    perception = ScanPerception(DepthScanCNN(), appearance_weight=0.0, adaptation=None)
    perception.begin(known)
    whole = perception.likelihood(frames, known)
    support = torch.zeros_like(whole, dtype=torch.bool)
    top = whole.flatten(1).topk(50, dim=1).indices
    support.view(2, -1).scatter_(1, top, True)
    part = perception.likelihood_on(frames, known, support)
    assert torch.all(part[~support] == 0)
    # Each is scaled to its own peak, which the support holds: the same values there.
    assert torch.allclose(part[support], whole[support], rtol=1e-5)


def test_bad_frames_and_an_unbegun_perception_get_one_line_errors():
    env, frames = reset_env(count=2)
    known = env.known_map(Setting.PAPER)
    perception = ScanPerception(DepthScanCNN(), appearance_weight=0.0, adaptation=None)
    with pytest.raises(AnlError, match="begin"):
        perception.likelihood(frames, known)
    perception.begin(known)
    with pytest.raises(AnlError, match="uint8"):
        perception.likelihood(frames.float(), known)
    with pytest.raises(AnlError, match="uint8"):
        perception.likelihood(frames[:, :30], known)
    # A map of another size or batch than the one begun on.
    other_env, other_frames = reset_env(count=3)
    with pytest.raises(AnlError, match="began on 2 maps of 70 x 70, asked about 3"):
        perception.likelihood(other_frames, other_env.known_map(Setting.PAPER))


def test_a_checkpoint_of_the_other_setting_gets_a_one_line_error(tmp_path):
    from click.testing import CliRunner

    from anl_ti.models.anl3d import architecture_for
    from anl_ti.models.checkpoint import load_perception_model, save_checkpoint
    from cli import main

    # The scan policy asked to see through render-lcn (known world), and a render-lcn policy through scan.
    result = CliRunner().invoke(main, ["eval", "maze3d", "--checkpoint", "checkpoints/maze3d-k10-scan.pt",
                                       "--perception", "render-lcn", "-n", "1"])
    assert result.exit_code == 2 and "(scan)" in result.output and "Traceback" not in result.output
    policy = tmp_path / "render-lcn.pt"
    save_checkpoint(policy, {"env": "maze3d", "architecture": architecture_for("render-lcn"), "model": {}})
    with pytest.raises(AnlError, match="holds no scan perception"):
        load_perception_model(policy, "scan")


def test_state_features_are_the_map_scans_and_a_planner_on_them_keeps_the_paper_setting():
    from click.testing import CliRunner

    from cli import main

    env, _ = reset_env(count=2)
    known = env.known_map(Setting.PAPER)
    perception = ScanPerception(DepthScanCNN(), appearance_weight=0.0, adaptation=None)
    features = perception.state_features(known)
    free = np.argwhere(env.maps[1].numpy() == 0)
    row, col = free[len(free) // 3]
    state = torch.tensor([[2 * 70 * 70 + row * 70 + col, 2 * 70 * 70 + row * 70 + col + 1]])
    seen = features.of_states(torch.tensor([1]), state)  # (1, 2, K)
    expected = np.log(true_scans(env, np.array([[row + 0.5, col + 0.5]]), np.array([2]), np.array([1]), SCAN_RAYS))
    assert np.allclose(seen[0, 0].numpy(), expected[0], atol=1e-5)
    pairs = features.pairs(seen)  # (1, 2, 2)
    assert torch.allclose(pairs.diagonal(dim1=1, dim2=2), torch.zeros(1, 2), atol=1e-6)
    assert torch.allclose(pairs, pairs.transpose(1, 2)) and torch.all(pairs <= 0)

    result = CliRunner().invoke(main, ["eval", "maze3d", "--method", "aml-fast", "--perception", "scan", "-n", "2",
                                       "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.output.splitlines()[-1])["setting"] == "paper"
