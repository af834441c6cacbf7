"""Episode renders: the recorder's beliefs obey Bayes' rule, the drawn sheet shows them, outputs and the CLI."""
import json

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from anl_ti.conventions import FREE, NUM_ORIENTATIONS
from anl_ti.errors import AnlError
from anl_ti.evaluate import EvalConfig, evaluate
from anl_ti.envs.registry import env_spec
from anl_ti.methods.markov import MarkovLocalization
from anl_ti.render.episode import EpisodeRequest, record_episode, write_frames
from anl_ti.render.frames import WALL_RGB, FrameLayout, contact_sheet, draw_frame, shade, sheet_origin
from cli import main

SIZE, LENGTH = 7, 4
REQUEST = EpisodeRequest("maze2d", SIZE, LENGTH, method="markov", seed=3, episode=5)


@pytest.fixture(scope="module")
def episode():
    return record_episode(REQUEST)


def test_records_follow_the_filter_and_agree_with_evaluate(episode):
    records = episode.records
    assert len(records) == LENGTH + 1 and records[0].action is None
    assert [record.step for record in records] == list(range(LENGTH + 1))
    for record in records:
        posterior = record.belief_before * record.likelihood
        np.testing.assert_allclose(record.belief_after, posterior / posterior.sum(), atol=1e-6)
        assert record.belief_after[:, record.design != FREE].sum() == 0
        assert record.likelihood[tuple(np.roll(record.true_state, 1))] > 0  # (o, row, col): the truth is possible
    for record in records[1:]:  # the prediction keeps the mass (walls hold none)
        assert record.action is not None
        np.testing.assert_allclose(record.belief_before.sum(), 1.0, atol=1e-6)
    # Episode 5 alone through the evaluator, with the same seed, ends the same way.
    spec = env_spec("maze2d")
    result = evaluate(spec, MarkovLocalization(), spec.test_worlds(SIZE)[5:6], EvalConfig(LENGTH, 1, REQUEST.seed))
    assert result.acc == float(episode.metrics["acc"])


def test_sheet_pixels_show_the_recorded_beliefs(episode):
    frames = [draw_frame(record) for record in episode.records]
    sheet = contact_sheet(frames)
    layout = FrameLayout.for_grid(SIZE, SIZE, episode.records[0].observation.shape)
    assert frames[0].shape == (layout.frame_height, layout.frame_width, 3)
    for index, record in enumerate(episode.records):
        top, left = sheet_origin(index, layout.frame_height, layout.frame_width)
        for panel, values in (("before", record.belief_before), ("after", record.belief_after),
                              ("likelihood", record.likelihood)):
            peak = values.max()
            for orientation in range(NUM_ORIENTATIONS):
                for row in range(SIZE):
                    for col in range(SIZE):
                        y, x = layout.orientation_cell(panel, orientation, row, col)
                        pixel = sheet[top + y, left + x]
                        if record.design[row, col] != FREE:
                            expected = np.array(WALL_RGB, dtype=np.uint8)
                        else:
                            expected = shade(values[orientation, row, col] / peak, orientation)
                        np.testing.assert_array_equal(pixel, expected)
        # The argmax of the belief is drawn in its orientation's full colour, the darkest of the panel.
        row, col, orientation = record.argmax
        y, x = layout.orientation_cell("after", orientation, row, col)
        np.testing.assert_array_equal(sheet[top + y, left + x], shade(1.0, orientation))


def test_same_seed_same_frames_and_the_files(episode, tmp_path):
    again = record_episode(REQUEST)
    frames = [draw_frame(record) for record in episode.records]
    for frame, record in zip(frames, again.records):
        np.testing.assert_array_equal(frame, draw_frame(record))
    write_frames(frames, tmp_path / "sheet.png")
    written = cv2.cvtColor(cv2.imread(str(tmp_path / "sheet.png")), cv2.COLOR_BGR2RGB)
    np.testing.assert_array_equal(written, contact_sheet(frames))
    write_frames(frames, tmp_path / "episode.mp4")
    video = cv2.VideoCapture(str(tmp_path / "episode.mp4"))
    assert int(video.get(cv2.CAP_PROP_FRAME_COUNT)) == LENGTH + 1
    video.release()
    image = pytest.importorskip("PIL.Image")
    write_frames(frames, tmp_path / "episode.gif")
    with image.open(tmp_path / "episode.gif") as gif:
        assert gif.n_frames == LENGTH + 1
    with pytest.raises(AnlError):
        write_frames(frames, tmp_path / "episode.avi")
    assert sorted(path.name for path in tmp_path.iterdir()) == ["episode.gif", "episode.mp4", "sheet.png"]


def test_cli_render_episode(tmp_path):
    output = tmp_path / "e.png"
    arguments = ["render", "episode", "maze2d", "-l", "3", "--method", "markov", "--episode", "2", "-o", str(output)]
    result = CliRunner().invoke(main, [*arguments, "--json"])
    assert result.exit_code == 0, result.output
    figures = json.loads(result.output)
    assert figures["frames"] == 4 and output.exists() and figures["episode"] == 2
    for bad in (["-o", str(tmp_path / "e.txt")], ["-o", str(tmp_path / "missing" / "e.png")], ["-m", "9"],
                ["--method", "bogus"], ["--episode", "5000"]):
        result = CliRunner().invoke(main, ["render", "episode", "maze2d", "-l", "3", "--method", "markov",
                                           "-o", str(output), *bad])
        assert result.exit_code == 2, (bad, result.output)
        assert result.output.startswith("anl: error:") or "Error" in result.output
