"""The depth-scan network and its supervised training: strip profiles, true scans from the simulator, a
tiny run that lowers its loss, and a resumed run that continues where it stopped."""
import numpy as np
import pytest
import torch

from anl_ti.envs.maze3d import Maze3D, Maze3DConfig
from anl_ti.errors import AnlError
from anl_ti.models.depth_scan import SCAN_RAYS, STRIP_FEATURES, DepthScanCNN, scan_nll, strip_profiles
from anl_ti.runtime import init_taichi
from anl_ti.train.depth_scan import (ScanSampler, ScanTrainingConfig, scan_figures, scan_source, train_depth_scan,
                                     true_scans)

TINY = ScanTrainingConfig(steps=12, batch_size=16, worlds=2, frames_per_world=32, chunks_per_world=2,
                          validation_frames=64, validate_every=6)


@pytest.fixture(scope="module", autouse=True)
def taichi():
    init_taichi()


def reference_profiles(frames: torch.Tensor, rays: int) -> torch.Tensor:
    """The strip profiles in plain torch, whole-frame operations (the kernel's reference)."""
    count, rows, cols, _ = frames.shape
    width = cols // rays
    rgb = frames.double() / 127.5 - 1.0
    grey = rgb @ torch.tensor((0.299, 0.587, 0.114), dtype=torch.float64)  # (N, H, W)
    colour = rgb.view(count, rows, rays, width, 3).mean(dim=3)  # (N, H, K, 3)
    across = torch.nn.functional.pad((grey[:, :, 1:] - grey[:, :, :-1]).abs(), (0, 1), mode="replicate")
    across = across.view(count, rows, rays, width).mean(dim=3)
    down = (grey[:, 1:] - grey[:, :-1]).abs().view(count, rows - 1, rays, width).mean(dim=3)
    down = torch.cat([down, down[:, -1:]], dim=1)
    strips = torch.cat([colour, across.unsqueeze(-1), down.unsqueeze(-1)], dim=-1)  # (N, H, K, 5)
    return strips.permute(0, 2, 3, 1).reshape(count * rays, 5, rows).float()


@pytest.mark.parametrize("rays", [SCAN_RAYS, 6, 108])
def test_strip_profiles_kernel_matches_the_reference(rays):
    frames = torch.randint(0, 256, (3, 60, 108, 3), dtype=torch.uint8)
    frames[1] = 255  # a flat frame: no differences at all
    assert torch.allclose(strip_profiles(frames, rays), reference_profiles(frames, rays), atol=1e-5)
    assert strip_profiles(frames[:0], rays).shape == (0, STRIP_FEATURES, 60)


def test_strip_profiles_are_the_strips_means():
    frames = torch.randint(0, 256, (2, 60, 108, 3), dtype=torch.uint8)
    profiles = strip_profiles(frames, SCAN_RAYS).view(2, SCAN_RAYS, STRIP_FEATURES, 60)
    rgb = frames.float() / 127.5 - 1.0
    width = 108 // SCAN_RAYS
    k, row = 5, 17
    strip = rgb[1, row, k * width:(k + 1) * width]  # (6, 3)
    assert torch.allclose(profiles[1, k, :3, row], strip.mean(0), atol=1e-5)
    # Across: each column's difference to the next one (the strip's last to the next strip's first).
    grey = rgb[1, row, k * width:(k + 1) * width + 1] @ torch.tensor((0.299, 0.587, 0.114))  # (7,)
    assert torch.allclose(profiles[1, k, 3, row], (grey[1:] - grey[:-1]).abs().mean(), atol=1e-5)
    below = rgb[1, row + 1, k * width:(k + 1) * width] @ torch.tensor((0.299, 0.587, 0.114))
    assert torch.allclose(profiles[1, k, 4, row], (below - grey[:-1]).abs().mean(), atol=1e-5)


def test_network_shapes_and_bounded_uncertainty():
    model = DepthScanCNN()
    log_depth, log_std = model(torch.randint(0, 256, (3, 60, 108, 3), dtype=torch.uint8))
    assert log_depth.shape == log_std.shape == (3, SCAN_RAYS)
    assert torch.all(log_std >= np.log(0.02) - 1e-6) and torch.all(log_std <= np.log(2.0) + 1e-6)
    with pytest.raises(ValueError):
        DepthScanCNN(rays=17)


def test_true_scans_face_the_wall_ahead():
    env = Maze3D(Maze3DConfig(), 1)
    env.reset(seed=0)
    world = env.worlds[0]
    row, col = map(int, world.free_cells()[0])
    # The first wall straight ahead (east) along the agent's row.
    wall = next(c for c in range(col + 1, world.occupancy.shape[1]) if world.occupancy[row, c])
    depth = true_scans(env, np.array([[row + 0.5, col + 0.5]]), np.array([0]), np.array([0]), 2)
    # The two rays of a 2-ray scan are the strips' centres: +-tan(45)/2 off the axis, so their depth
    # along the view direction is at most the distance to that wall.
    assert np.all(depth <= wall - (col + 0.5) + 1e-5)
    assert np.all(depth > 0)


def test_sampler_gives_frames_and_their_scans():
    sampler = ScanSampler(scan_source(TINY, "train"), TINY, SCAN_RAYS, seed=1)
    chunk = sampler.chunk()
    assert chunk.frames.shape == (64, 60, 108, 3) and chunk.frames.dtype == torch.uint8
    assert chunk.log_depth.shape == (64, SCAN_RAYS)
    assert torch.all(torch.isfinite(chunk.log_depth))


def test_tiny_training_lowers_the_loss_and_resumes(tmp_path):
    torch.manual_seed(0)
    sampler = ScanSampler(scan_source(TINY, "train"), TINY, SCAN_RAYS, seed=2)
    batch = sampler.chunk()
    model = DepthScanCNN()
    before = float(scan_nll(*model(batch.frames), batch.log_depth).detach())
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    for _ in range(30):
        loss = scan_nll(*model(batch.frames), batch.log_depth)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert float(scan_nll(*model(batch.frames), batch.log_depth).detach()) < before - 0.1

    saved = []
    state = tmp_path / "state.pt"
    figures = train_depth_scan(TINY, state, lambda m, f: saved.append(f["steps"]))
    assert figures["steps"] == TINY.steps and saved and saved[0] == TINY.validate_every
    longer = ScanTrainingConfig(**{**TINY.__dict__, "steps": 18})
    assert train_depth_scan(longer, state, lambda m, f: None)["steps"] == 18
    other = ScanTrainingConfig(**{**TINY.__dict__, "batch_size": 8})
    with pytest.raises(AnlError, match="another configuration"):
        train_depth_scan(other, state, lambda m, f: None)


def test_scan_figures_of_a_perfect_prediction():
    class Perfect(DepthScanCNN):
        def forward(self, frames):
            return self.target[: len(frames)], torch.full_like(self.target[: len(frames)], -3.0)

    sampler = ScanSampler(scan_source(TINY, "validation"), TINY, SCAN_RAYS, seed=3)
    batch = sampler.chunk()
    model = Perfect()
    model.target = batch.log_depth
    assert scan_figures(model, batch, chunk=len(batch.frames))["log_depth_error"] == pytest.approx(0.0, abs=1e-6)


@pytest.mark.slow
def test_cli_trains_resumes_and_refuses_to_overwrite(tmp_path):
    from click.testing import CliRunner

    from cli import main

    output = tmp_path / "scan.pt"
    runner = CliRunner()
    first = runner.invoke(main, ["train-perception", "maze3d", "--steps", "2", "-o", str(output), "--json"])
    assert first.exit_code == 0, first.output
    again = runner.invoke(main, ["train-perception", "maze3d", "--steps", "2", "-o", str(output)])
    assert again.exit_code == 2 and "--resume" in again.output
    resumed = runner.invoke(main, ["train-perception", "maze3d", "--steps", "3", "-o", str(output), "--resume", "--json"])
    assert resumed.exit_code == 0, resumed.output
    assert len(output.with_suffix(".csv").read_text().splitlines()) == 3  # the header and both runs' last rows
    from anl_ti.models.checkpoint import load_perception_model

    assert isinstance(load_perception_model(output, "scan"), DepthScanCNN)
    both = runner.invoke(main, ["train-perception", "maze3d", "--steps", "3", "-o", str(output), "--resume",
                                "--init", str(output)])
    assert both.exit_code == 2 and "--init" in both.output
    started = tmp_path / "from-init.pt"
    warm = runner.invoke(main, ["train-perception", "maze3d", "--steps", "1", "--validate-every", "1", "--batch", "8",
                                "--lr", "1e-9", "--no-augment", "--init", str(output), "-o", str(started), "--json"])
    assert warm.exit_code == 0, warm.output
    # A step at a vanishing learning rate leaves the network where --init started it.
    before, after = load_perception_model(output, "scan"), load_perception_model(started, "scan")
    for (name, weight), other in zip(before.state_dict().items(), after.state_dict().values()):
        assert torch.allclose(weight, other, atol=1e-6), name


def test_learning_rate_falls_along_a_half_cosine_to_its_final_share():
    config = ScanTrainingConfig(steps=10, learning_rate=1e-3, final_lr_share=0.1)
    rates = [config.learning_rate_at(p) for p in np.linspace(0, 1, 11)]
    assert rates[0] == pytest.approx(1e-3) and rates[-1] == pytest.approx(1e-4)
    assert rates[5] == pytest.approx(0.5 * (1e-3 + 1e-4))
    assert all(a > b for a, b in zip(rates, rates[1:]))
    assert config.learning_rate_at(2.0) == pytest.approx(1e-4)  # past the budget (a resumed run) it stays low
    with pytest.raises(AnlError, match="share"):
        ScanTrainingConfig(steps=1, final_lr_share=0.0)


def test_office_frames_come_from_its_plan_lit_as_each_split_says():
    config = ScanTrainingConfig(env="office", steps=1, worlds=2, frames_per_world=8, chunks_per_world=1)
    lit = ScanSampler(scan_source(config, "validation"), config, SCAN_RAYS, seed=5).chunk()
    dark = ScanSampler(scan_source(config, "held-out"), config, SCAN_RAYS, seed=5).chunk()
    assert torch.equal(lit.log_depth, dark.log_depth)  # the same draws: the same poses on the one plan
    assert float(dark.frames.float().mean()) < 0.5 * float(lit.frames.float().mean())
    trained = ScanSampler(scan_source(config, "train"), config, SCAN_RAYS, seed=5).chunk()
    assert torch.equal(trained.log_depth, lit.log_depth) and not torch.equal(trained.frames, lit.frames)


def test_cli_trains_on_the_office_and_takes_the_chunk_shape(tmp_path, monkeypatch):
    from click.testing import CliRunner

    from anl_ti.models.checkpoint import read_checkpoint
    from cli import main

    monkeypatch.chdir(tmp_path)
    runner = CliRunner()
    result = runner.invoke(main, ["train-perception", "office", "--steps", "1", "--batch", "4", "--worlds", "1",
                                  "--frames-per-world", "8", "--json"])
    assert result.exit_code == 0, result.output
    saved = read_checkpoint(tmp_path / "office-depth-scan.pt")  # the default -o names the kind
    assert saved["env"] == "office" and saved["training"]["worlds"] == 1 and saved["training"]["frames_per_world"] == 8
    assert "held_out_log_depth_error" in (tmp_path / "office-depth-scan.csv").read_text()
    huge = runner.invoke(main, ["train-perception", "office", "--steps", "1", "--worlds", "256",
                                "--frames-per-world", "4096", "-o", "huge.pt"])
    assert huge.exit_code != 0 and "fewer worlds" in huge.output and not (tmp_path / "huge.pt").exists()
