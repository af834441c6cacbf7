import json

import cv2
import numpy as np
import pytest
import torch
from click.testing import CliRunner

from anl_ti.conventions import FREE, NUM_ORIENTATIONS, ORIENTATION_STEP, Action
from anl_ti.datasets import load_maze3d_designs
from anl_ti.envs.maze3d import Maze3D, Maze3DConfig, disc_hits_wall, sweep
from anl_ti.errors import AnlError
from anl_ti.world.maze_world import landmark_grid_cells
from anl_ti.world.test_worlds import test_episodes, test_worlds
from anl_ti.world.views import QUARTER_TURN
from cli import main

CONFIG = Maze3DConfig()
RADIUS = CONFIG.agent_radius
CAMERA_ROWS, CAMERA_COLUMNS = CONFIG.camera.height, CONFIG.camera.width


@pytest.fixture(scope="module")
def env():
    return Maze3D(CONFIG, batch_size=4)


def test_reset_gives_frames_and_the_true_pose(env):
    frames = env.reset(seed=0)
    assert frames.dtype == torch.uint8 and frames.shape == (4, 60, 108, 3)
    _, _, info = env.step(np.full(4, Action.TURN_LEFT))
    pose, cell = info["pose"], info["cell"]
    assert torch.equal(cell[:, :2], pose[:, :2].floor().long()) and torch.equal(cell[:, 2], pose[:, 2].long())
    for b, world in enumerate(env.worlds):
        assert world.occupancy[cell[b, 0], cell[b, 1]] == FREE


def test_turning_four_times_returns_the_same_frame(env):
    start = env.reset(seed=1)
    for turn in (Action.TURN_LEFT, Action.TURN_RIGHT):
        frames = [env.step(np.full(4, turn))[0] for _ in range(NUM_ORIENTATIONS)]
        assert torch.equal(frames[-1], start)
        assert not torch.equal(frames[0], start)


@pytest.mark.slow
def test_collisions_never_put_the_agent_inside_a_wall():
    env = Maze3D(Maze3DConfig(episode_length=400), batch_size=8)
    env.reset(seed=2)
    rng = np.random.default_rng(2)
    moved = 0.0
    for _ in range(400):
        before = env.positions.copy()
        # Mostly forward, so that the agents keep running into walls and corners.
        actions = rng.choice(len(Action), size=8, p=[0.15, 0.15, 0.7])
        _, _, info = env.step(actions)
        after = env.positions
        moved += np.abs(after - before).sum()
        envs = np.arange(8)
        # Slightly smaller disc: contact is allowed, overlap is not; and the whole path is free.
        for share in np.linspace(0, 1, 21):
            assert not disc_hits_wall(env.scenes.occupancy, envs, before + share * (after - before), RADIUS - 1e-3).any()
        cell = info["cell"].numpy()
        assert np.all(env.scenes.occupancy[envs, cell[:, 0], cell[:, 1]] == FREE)
    assert moved > 8 * 400 * 0.2  # they did move


def test_forward_moves_one_cell_with_five_percent_noise():
    env = Maze3D(CONFIG, batch_size=64)
    env.reset(seed=3)
    env.positions[:] = 0  # place every agent where it has room ahead (east) and beside
    for b, world in enumerate(env.worlds):
        free = np.argwhere(world.occupancy == FREE)
        for row, col in free[np.random.default_rng(b).permutation(len(free))]:
            if np.all(world.occupancy[row - 1 : row + 2, col : col + 4] == FREE):  # room ahead and beside
                env.positions[b] = (row + 0.5, col + 0.5)
                break
    assert np.all(env.positions > 0)
    env.orientations[:] = 0
    before = env.positions.copy()
    env.step(np.full(64, Action.FORWARD))
    step = env.positions - before  # (B, 2) d_row, d_col; east is +col
    assert abs(step[:, 1].mean() - 1.0) < 0.03 and abs(step[:, 0].mean()) < 0.03
    assert 0.03 < step[:, 1].std() < 0.07 and 0.03 < step[:, 0].std() < 0.07


def test_sweep_stops_at_contact_and_never_cuts_a_corner():
    occupancy = np.zeros((1, 10, 10), dtype=np.uint8)
    occupancy[0, :, 6] = 1
    stopped = sweep(occupancy, np.array([[5.5, 3.5]]), np.array([[0.0, 4.0]]), RADIUS)
    assert stopped[0, 1] == pytest.approx(6 - RADIUS, abs=1e-3)
    # Two cells touching at a corner: a diagonal move between them is blocked.
    corner = np.zeros((1, 10, 10), dtype=np.uint8)
    corner[0, 4, 5] = corner[0, 5, 4] = 1
    stopped = sweep(corner, np.array([[5.6, 5.6]]), np.array([[-1.2, -1.2]]), RADIUS)
    assert stopped[0, 0] > 5 and stopped[0, 1] > 5


def test_same_seed_same_episode():
    episodes = []
    for _ in range(2):
        env = Maze3D(CONFIG, batch_size=3)
        frames = [env.reset(seed=7)]
        actions = np.random.default_rng(0).integers(len(Action), size=(10, 3))
        frames += [env.step(a)[0] for a in actions]
        episodes.append((torch.stack(frames), env.positions.copy()))
    assert torch.equal(episodes[0][0], episodes[1][0]) and np.array_equal(episodes[0][1], episodes[1][1])
    other = Maze3D(CONFIG, batch_size=3)
    assert not torch.equal(other.reset(seed=8), episodes[0][0][0])


def test_textures_are_drawn_again_every_episode_from_the_split():
    env = Maze3D(Maze3DConfig(landmarks=10, textures="unseen"), batch_size=2)
    env.reset(seed=0)
    designs = np.stack([world.design for world in env.worlds])
    first = env.worlds
    env.reset(designs=designs)
    second = env.worlds
    for before, after in zip(first, second):
        assert np.array_equal(before.occupancy, after.occupancy)
        assert [lm.texture for lm in before.landmarks] != [lm.texture for lm in after.landmarks]
    for world in first + second:
        assert {lm.texture for lm in world.landmarks} <= set(env.bank.pool("landmark", "unseen").tolist())
        assert world.wall_texture in env.bank.pool("wall", "unseen")
        assert set(np.unique(world.floor_texture)) <= set(env.bank.pool("floor", "unseen").tolist())
        assert set(np.unique(world.ceiling_texture)) <= set(env.bank.pool("ceiling", "unseen").tolist())
    surfaces = {(w.wall_texture, int(w.floor_texture[0, 0]), int(w.ceiling_texture[0, 0])) for w in first + second}
    assert len(surfaces) > 1


def test_training_mode_draws_the_shipped_training_designs():
    env = Maze3D(CONFIG, batch_size=8)
    env.reset(seed=9)
    training = {design.tobytes() for design in load_maze3d_designs("train").designs}
    assert all(world.design.tobytes() in training for world in env.worlds)
    assert len({world.design.tobytes() for world in env.worlds}) > 1
    random_pool = Maze3D(Maze3DConfig(design_pool="random"), batch_size=2)
    random_pool.reset(seed=9)
    assert not any(world.design.tobytes() in training for world in random_pool.worlds)
    with pytest.raises(AnlError, match="design pool"):
        Maze3DConfig(design_pool="test")


def test_true_states_and_maps(env):
    env.reset(seed=10)
    _, _, info = env.step(np.full(4, Action.FORWARD))
    states = env.true_states()
    assert states.dtype == torch.int64 and states.shape == (4, 3)
    assert torch.equal(states, info["cell"])
    maps = env.maps
    assert maps.dtype == torch.uint8 and maps.shape == (4, 70, 70)
    for b, world in enumerate(env.worlds):
        assert np.array_equal(maps[b].numpy(), world.occupancy)
        assert maps[b, states[b, 0], states[b, 1]] == FREE
    env.step(np.full(4, Action.FORWARD))
    assert torch.equal(env.true_states()[:, :2], torch.from_numpy(np.floor(env.positions).astype(np.int64)))


def test_explicit_worlds_and_starts(env):
    worlds = test_worlds("unseen", 5)[:4]
    starts = test_episodes(worlds, count=4).starts
    env.reset(seed=0, worlds=worlds, starts=starts)
    assert env.worlds == worlds
    assert np.array_equal(env.positions, starts[:, :2]) and np.array_equal(env.orientations, starts[:, 2])
    env.reset(seed=0, worlds=worlds)  # without starts: drawn where the disc fits
    assert not disc_hits_wall(env.scenes.occupancy, np.arange(4), env.positions, RADIUS).any()
    inside_wall = starts.copy()
    inside_wall[0, :2] = np.argwhere(worlds[0].occupancy == 1)[0] + 0.5
    for bad, message in [(inside_wall, "wall"), (starts[:3], "start poses"), (starts + [0, 0, 0.5], "orientation")]:
        with pytest.raises(AnlError, match=message):
            env.reset(worlds=worlds, starts=bad)
    with pytest.raises(AnlError, match="worlds"):
        env.reset(worlds=worlds[:3])
    with pytest.raises(AnlError, match="seed"):
        env.reset(worlds=worlds, episode_ids=[0, 1, 2, 3])


def test_an_episode_does_not_depend_on_its_batch():
    """Episode 3 of a batch of 4 and episode 3 alone: same world, start, noise, frames."""
    worlds = test_worlds("seen", 10)[:4]
    actions = np.random.default_rng(1).integers(len(Action), size=(8, 4))
    batch = Maze3D(CONFIG, batch_size=4)
    alone = Maze3D(CONFIG, batch_size=1)
    frames_batch = [batch.reset(seed=11, worlds=worlds)[3]]
    frames_alone = [alone.reset(seed=11, worlds=worlds[3:], episode_ids=[3])[0]]
    for step in actions:
        frames_batch.append(batch.step(step)[0][3])
        frames_alone.append(alone.step(step[3:])[0][0])
    assert np.array_equal(batch.positions[3], alone.positions[0])
    assert torch.equal(torch.stack(frames_batch), torch.stack(frames_alone))
    training_batch, training_alone = Maze3D(CONFIG, batch_size=4), Maze3D(CONFIG, batch_size=1)
    training_batch.reset(seed=12)
    training_alone.reset(seed=12, episode_ids=[2])
    assert training_batch.worlds[2].design.tobytes() == training_alone.worlds[0].design.tobytes()
    assert np.array_equal(training_batch.worlds[2].face_texture, training_alone.worlds[0].face_texture)
    assert np.array_equal(training_batch.positions[2], training_alone.positions[0])


def test_memory_images_are_about_six_percent_of_the_states_and_match_their_poses(env):
    env.reset(seed=4)
    memory = env.memory_images()
    states = sum(int((w.occupancy == FREE).sum()) for w in env.worlds) * NUM_ORIENTATIONS
    assert 0.05 < len(memory.images) / states < 0.08
    cells = memory.cells.numpy()
    assert np.all(cells[:, :2] % CONFIG.memory_stride == 0)
    assert np.array_equal(memory.poses[:, :2].numpy(), cells[:, :2] + 0.5)
    assert np.all(np.bincount(cells[:, 2]) == len(cells) // NUM_ORIENTATIONS)
    pick = np.random.default_rng(0).choice(len(cells), size=6, replace=False)
    poses = memory.poses.numpy()[pick].astype(np.float64)
    poses[:, 2] *= QUARTER_TURN
    alone = env.renderer.render(poses, env.scenes, world_index=memory.env.numpy()[pick].astype(np.int32))
    assert np.array_equal(alone, memory.images.numpy()[pick])


def test_bad_actions_are_clear_errors(env):
    env.reset(seed=0)
    with pytest.raises(AnlError):
        env.step(np.full(4, 3))
    with pytest.raises(AnlError):
        env.step(np.zeros(3, dtype=int))
    with pytest.raises(AnlError, match="landmarks"):
        Maze3DConfig(landmarks=7)


def test_cli_render_writes_a_sheet(tmp_path):
    output = tmp_path / "sheet.png"
    result = CliRunner().invoke(main, ["render", "maze3d", "--seed", "1", "--landmarks", "5", "--unseen-textures",
                                       "-o", str(output)])
    assert result.exit_code == 0, result.output
    sheet = cv2.imread(str(output))
    assert sheet is not None and sheet.shape[0] > 300 and sheet.shape[1] > 600
    assert list(tmp_path.iterdir()) == [output]  # written atomically: no temporary left behind


def test_cli_unseen_textures_change_the_sheet_without_landmarks(tmp_path):
    sheets = []
    for flags in ([], ["--unseen-textures"]):
        output = tmp_path / f"sheet{len(sheets)}.png"
        result = CliRunner().invoke(main, ["render", "maze3d", "--seed", "2", "--landmarks", "0", *flags,
                                           "-o", str(output)])
        assert result.exit_code == 0, result.output
        sheets.append(cv2.imread(str(output)).astype(int))
    assert sheets[0].shape == sheets[1].shape
    assert (np.abs(sheets[0] - sheets[1]).max(axis=-1) > 8).mean() > 0.1  # the frames, not only the title


@pytest.mark.parametrize("arguments", [["--landmarks", "3"], ["-o", "/no/such/dir/x.png"], ["-o", "sheet.jpg"]])
def test_cli_render_bad_input_is_one_line_and_exit_2(arguments):
    arguments = arguments if "-o" in arguments else arguments + ["-o", "x.png"]
    result = CliRunner().invoke(main, ["render", "maze3d", *arguments])
    assert result.exit_code == 2
    assert result.output.count("\n") == 1 and "Traceback" not in result.output


@pytest.mark.slow
def test_cli_bench_render_reports_both_renderers():
    result = CliRunner().invoke(main, ["bench", "render", "--batch", "2", "--json"])
    assert result.exit_code == 0, result.output
    figures = json.loads(result.output)
    row = figures["render"][0]
    assert row["batch"] == 2 and row["taichi_frames_per_second"] > 0 and row["reference_frames_per_second"] > 0
    office = figures["office"]  # the office row, at the largest batch, beside Maze3D's
    assert office["batch"] == 2 and office["lights"] > 0
    assert office["ratio_to_maze3d"] == office["office_frames_per_second"] / office["maze3d_frames_per_second"] > 0


def test_memory_images_of_some_environments_are_those_of_all(env):
    env.reset(seed=5)
    everything = env.memory_images()
    some = env.memory_images(envs=[2])
    assert torch.equal(some.images, everything.images[everything.env == 2])
    assert torch.equal(some.cells, everything.cells[everything.env == 2])
    with pytest.raises(AnlError):
        env.memory_images(envs=[4])


def test_every_landmark_is_seen_from_the_corridor_in_front_of_it(env):
    env.reset(seed=6)
    world = env.worlds[0]
    poses = []
    for landmark in world.landmarks:
        rows, cols = landmark_grid_cells(landmark, CONFIG.world)
        d_row, d_col = ORIENTATION_STEP[landmark.face]
        # Two cells out from the middle of the face, looking back at it.
        middle_row = (rows.start + rows.stop) / 2 + d_row * 2.5
        middle_col = (cols.start + cols.stop) / 2 + d_col * 2.5
        poses.append((middle_row, middle_col, ((landmark.face + 2) % NUM_ORIENTATIONS) * QUARTER_TURN))
    world_index = np.zeros(len(poses), dtype=np.int32)
    with_landmarks = env.renderer.render(poses, env.scenes, world_index)
    plain = env.scenes._replace(face_texture=np.full_like(env.scenes.face_texture, world.wall_texture))
    without = env.renderer.render(poses, plain, world_index)
    centre = slice(CAMERA_ROWS // 3, 2 * CAMERA_ROWS // 3), slice(CAMERA_COLUMNS // 3, 2 * CAMERA_COLUMNS // 3)
    for seen, unseen in zip(with_landmarks, without):
        assert (np.abs(seen[centre].astype(int) - unseen[centre]).max(axis=-1) > 8).mean() > 0.5
