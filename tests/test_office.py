"""The office: the plan validates, lights off darkens only the test frames, `anl eval office` and
`anl transfer maze3d-to-office` through the CLI on tiny budgets, bad input one line."""
import json
from collections import deque

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from anl_ti.conventions import FREE, WALL
from anl_ti.envs.maze3d import Maze3D, Maze3DConfig
from anl_ti.envs.office_spec import office_episodes
from anl_ti.models import checkpoint
from anl_ti.models.anl3d import ANL3D, architecture_for
from anl_ti.world.office import (
    DOORWAYS, FURNITURE, GRID_SIZE, PLAN_COLS, PLAN_ROWS, PLAN_TOP, ROOMS, office_world, plan_occupancy,
)
from anl_ti.world.textures import SPLITS, make_texture_bank
from cli import main

EPISODE_LENGTH = 30


def _reachable(free: np.ndarray, start) -> np.ndarray:
    """Free cells 4-connected to `start`, by breadth-first search."""
    seen = np.zeros_like(free, dtype=bool)
    seen[start] = True
    queue = deque([start])
    while queue:
        row, col = queue.popleft()
        for d_row, d_col in ((0, 1), (-1, 0), (0, -1), (1, 0)):
            near = row + d_row, col + d_col
            if 0 <= near[0] < free.shape[0] and 0 <= near[1] < free.shape[1] and free[near] and not seen[near]:
                seen[near] = True
                queue.append(near)
    return seen


def test_the_plan_is_70_by_50_inside_walls_and_every_free_cell_reaches_every_other():
    world = office_world()
    plan = plan_occupancy()
    assert plan.shape == (PLAN_ROWS, PLAN_COLS) == (50, 70)
    assert world.occupancy.shape == (GRID_SIZE, GRID_SIZE) == (70, 70)
    outside = np.ones((GRID_SIZE, GRID_SIZE), dtype=bool)
    outside[PLAN_TOP : PLAN_TOP + PLAN_ROWS] = False
    assert np.all(world.occupancy[outside] == WALL)
    assert np.array_equal(world.occupancy[PLAN_TOP : PLAN_TOP + PLAN_ROWS], plan)
    # the plan's own border is wall, so nothing leaks into the cells outside it
    assert np.all(plan[[0, -1]] == WALL) and np.all(plan[:, [0, -1]] == WALL)
    free = world.occupancy == FREE
    start = tuple(np.argwhere(free)[0])
    assert np.array_equal(_reachable(free, start), free)
    assert free.sum() > 2000  # rooms, not a sliver


def test_every_room_and_doorway_is_open_and_furniture_stands_inside_rooms():
    plan = plan_occupancy()
    for room in ROOMS:
        assert (plan[room.area.slices()] == FREE).sum() > 0.5 * plan[room.area.slices()].size, room.name
    for doorway in DOORWAYS:
        assert np.all(plan[doorway.slices()] == FREE)
    for piece in FURNITURE:
        assert np.all(plan[piece.area.slices()] == WALL)
        assert any(room.area.top <= piece.area.top and piece.area.bottom <= room.area.bottom
                   and room.area.left <= piece.area.left and piece.area.right <= room.area.right for room in ROOMS)
    assert {room.kind for room in ROOMS} >= {"office", "meeting", "kitchen", "open-plan", "corridor"}


def test_rooms_have_their_own_floors_and_textures_come_from_the_seen_split():
    world = office_world()
    bank = make_texture_bank(0)
    used = np.unique(np.concatenate([world.face_texture.ravel(), world.floor_texture.ravel(),
                                     world.ceiling_texture.ravel()]))
    assert np.all(bank.splits[used] == SPLITS.index("seen"))
    def floor_of(room):  # the texture of most of the room's free cells (furniture tops are others)
        area = room.area.slices(PLAN_TOP)
        return int(np.bincount(world.floor_texture[area][world.occupancy[area] == FREE]).argmax())

    floors = {room.kind: floor_of(room) for room in ROOMS}
    assert len(set(floors.values())) == len(floors)  # each kind of room its own floor
    assert bank.families[floors["kitchen"]] == "floor/tiles" and bank.families[floors["office"]] == "floor/carpet"


def _office_env(lights, batch=4):
    env = Maze3D(Maze3DConfig(lights=lights), batch)
    episodes = office_episodes(batch)
    return env, env.reset(worlds=episodes)


def test_lights_off_darkens_the_observations_only():
    on_env, lit = _office_env("on")
    off_env, dark = _office_env("off")
    assert np.array_equal(on_env.positions, off_env.positions)  # the same poses, the same geometry
    assert np.array_equal(on_env.scenes.occupancy, off_env.observed_scenes.occupancy)
    lit, dark = lit.float(), dark.float()
    assert dark.mean() < 0.6 * lit.mean()
    assert bool((dark.mean(dim=(1, 2, 3)) < lit.mean(dim=(1, 2, 3))).all())  # every frame, not on average
    # The map stays known lit: memory images (and every view a perception renders from env.scenes) agree.
    assert torch.equal(on_env.memory_images().images, off_env.memory_images().images)
    assert off_env.scenes.light_count[0] == len(office_world().lighting.lights)
    assert on_env.observed_scenes is on_env.scenes


def test_test_episodes_are_seeded_and_spread_over_the_office():
    first, again = office_episodes(1000), office_episodes(1000)
    assert len(first) == 1000 and np.array_equal(first.starts, again.starts)
    cells = np.floor(first.starts[:, :2]).astype(int)
    assert np.all(office_world().occupancy[cells[:, 0], cells[:, 1]] == FREE)
    assert len({tuple(c) for c in cells}) > 500
    assert set(first.starts[:, 2].astype(int)) == {0, 1, 2, 3}


def _invoke(*args):
    return CliRunner().invoke(main, list(args))


@pytest.mark.slow
def test_eval_office_runs_a_baseline_with_the_lights_on_and_off():
    lit = _invoke("eval", "office", "--method", "markov", "--perception", "hog", "-n", "1")
    assert lit.exit_code == 0 and lit.stdout.startswith("office lights=on method=markov perception=hog setting=paper episodes=1 ")
    dark = _invoke("eval", "office", "--method", "markov", "--perception", "hog", "--lights", "off", "-n", "2", "--json")
    assert dark.exit_code == 0, dark.output
    dark = json.loads(dark.stdout)
    assert (dark["env"], dark["lights"], dark["perception"], dark["episodes"]) == ("office", "off", "hog", 2)
    assert 0 <= dark["acc"] <= dark["acc_within1"] <= 1


@pytest.mark.parametrize("args, message", [
    (["eval", "office", "--lights", "dim"], "'dim' is not one of 'on', 'off'"),
    (["eval", "maze3d", "--method", "markov", "--lights", "off"], "--lights: for office only"),
    (["eval", "maze2d", "--lights", "off"], "--lights: for office only"),
    (["eval", "office", "--method", "markov", "--landmarks", "5"], "--landmarks: for maze3d only"),
    (["eval", "office", "--method", "markov", "--mazes", "x.npy"], "one shipped floor plan"),
    (["transfer", "maze3d-to-office", "--lights", "dim"], "'dim' is not one of 'on', 'off'"),
    (["transfer", "maze3d-to-office", "--checkpoint", "missing.pt"], "missing.pt"),
    (["transfer", "office-to-maze3d"], "'office-to-maze3d' is not 'maze3d-to-office'"),
])
def test_bad_input_is_one_line_and_exit_2(args, message):
    result = _invoke(*args)
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("anl: error:") and message in lines[0], result.stderr


def test_transfer_without_the_shipped_checkpoint_names_the_option(monkeypatch, tmp_path):
    monkeypatch.setattr(checkpoint, "CHECKPOINT_DIR", tmp_path)  # no maze3d-k10-scan.pt there
    result = _invoke("transfer", "maze3d-to-office")
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "--checkpoint" in lines[0] and "maze3d-k10-scan.pt" in lines[0]
    office = _invoke("eval", "office", "--method", "anl")
    assert office.exit_code == 2 and "--checkpoint" in office.stderr and len(office.stderr.strip().splitlines()) == 1


def _tiny_checkpoint(path, env, perception):
    """An untrained ANL3D in the checkpoint format (what `anl train maze3d` writes, without the training)."""
    torch.manual_seed(0)
    model = ANL3D(GRID_SIZE, EPISODE_LENGTH, perception=perception)
    checkpoint.save_checkpoint(path, {"env": env, "architecture": architecture_for(perception), "size": GRID_SIZE,
                                      "episode_length": EPISODE_LENGTH, "model": model.state_dict()})
    return path


# "anl3d" holds its CNN; "anl3d-hog" sees through a fixed perception, the path "anl3d-render" takes too
# (render's views of the office take seconds to draw, hog's memory images a fraction).
@pytest.mark.slow
@pytest.mark.parametrize("perception", ["learned", "hog"])
def test_transfer_runs_a_maze3d_checkpoint_through_its_own_perception(tmp_path, perception):
    path = _tiny_checkpoint(tmp_path / "maze3d.pt", "maze3d", perception)
    result = _invoke("transfer", "maze3d-to-office", "--checkpoint", str(path), "--lights", "off", "-n", "2", "--json")
    assert result.exit_code == 0, result.output
    figures = json.loads(result.stdout)
    assert (figures["transfer"], figures["env"], figures["method"]) == ("maze3d-to-office", "office", "anl")
    assert (figures["perception"], figures["lights"], figures["episodes"]) == (perception, "off", 2)
    assert figures["checkpoint"] == str(path)
    assert figures["setting"] == "paper"  # learned and hog read the memory images alone


@pytest.mark.slow
def test_transfer_prints_one_result_line(tmp_path):
    path = _tiny_checkpoint(tmp_path / "maze3d.pt", "maze3d", "hog")
    line = _invoke("transfer", "maze3d-to-office", "--checkpoint", str(path), "-n", "1")
    assert line.exit_code == 0 and len(line.stdout.strip().splitlines()) == 1
    assert line.stdout.startswith(f"maze3d-to-office lights=on checkpoint={path} method=anl perception=hog "
                                  "setting=paper episodes=1 ")


def test_transfer_refuses_a_checkpoint_of_another_env(tmp_path):
    path = _tiny_checkpoint(tmp_path / "office.pt", "office", "learned")
    result = _invoke("transfer", "maze3d-to-office", "--checkpoint", str(path))
    assert result.exit_code == 2 and "a office checkpoint; maze3d-to-office transfers a maze3d one" in result.stderr
    maze2d = _invoke("transfer", "maze3d-to-office", "--checkpoint", "checkpoints/maze2d-m7-l15.pt")
    assert maze2d.exit_code == 2 and len(maze2d.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_render_office_writes_the_plan_and_both_lightings_side_by_side(tmp_path):
    import cv2

    both, lit = tmp_path / "both.png", tmp_path / "lit.png"
    result = _invoke("render", "office", "-o", str(both))
    assert result.exit_code == 0 and result.stdout.strip() == f"office lights=on,off poses=6 -> {both}", result.output
    assert _invoke("render", "office", "--lights", "on", "-o", str(lit)).exit_code == 0
    wide, narrow = cv2.imread(str(both)), cv2.imread(str(lit))
    frame_width = 2 * 108  # frames are drawn at twice their size
    assert wide.shape[1] - narrow.shape[1] == frame_width  # one more column of frames
    # The extra column is lights off: darker than the lights-on column beside it.
    lit_column = wide[:, -2 * frame_width : -frame_width].astype(float)
    dark_column = wide[:, -frame_width:].astype(float)
    assert dark_column.mean() < 0.8 * lit_column.mean()
    bad = _invoke("render", "office", "--lights", "off", "-o", str(tmp_path / "sheet.jpg"))
    assert bad.exit_code == 2 and "PNG" in bad.stderr


@pytest.mark.slow
def test_furniture_is_lower_than_the_walls_but_blocks_the_agent_like_a_wall():
    world = office_world()
    desk = next(piece for piece in FURNITURE if piece.kind == "desk")
    rows, cols = desk.area.slices(PLAN_TOP)
    assert np.allclose(world.block_height[rows, cols], 0.75 / 0.4)  # 0.75 m in 40 cm cells
    assert np.all(world.occupancy[rows, cols] == WALL)  # an obstacle for the agent and the belief
    assert np.all(world.block_height[world.occupancy == FREE] == 0)
    # An agent below the desk walking north towards it stops at its edge, as at a wall.
    env = Maze3D(Maze3DConfig(), 1)
    below = (rows.stop + 1.5, (cols.start + cols.stop) / 2, 1)  # one and a half cells south, facing north
    env.reset(worlds=[world], starts=[below], seed=0)
    for _ in range(4):
        env.step([2])
    assert env.positions[0, 0] == pytest.approx(rows.stop + Maze3DConfig.agent_radius, abs=1e-3)
