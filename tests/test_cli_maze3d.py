"""`anl eval maze3d` through the CLI on tiny budgets: figures, seeds, the default env, bad input."""
import json

import pytest
import torch
from click.testing import CliRunner

from anl_ti.models.checkpoint import CHECKPOINT_DIR, checkpoint_perception
from anl_ti.perception.registry import build_perception
from cli import main

KEYS = {"env", "landmarks", "textures", "method", "perception", "setting", "episodes", "acc", "acc_within1",
        "mean_entropy_final", "seconds", "steps_per_second"}


def run(*args):
    return CliRunner().invoke(main, list(args))


@pytest.fixture(scope="module")
def markov_hog():
    result = run("eval", "maze3d", "--method", "markov", "--perception", "hog", "-n", "2", "--json")
    assert result.exit_code == 0, result.output
    return json.loads(result.output)


@pytest.mark.slow  # the module's hog evaluation: over 10 s
def test_markov_with_hog_reports_the_3d_figures(markov_hog):
    assert KEYS <= set(markov_hog)
    assert markov_hog["env"] == "maze3d" and markov_hog["episodes"] == 2 and markov_hog["landmarks"] == 5
    assert markov_hog["textures"] == "seen" and markov_hog["perception"] == "hog"
    assert markov_hog["setting"] == "paper"  # hog reads the memory images alone
    assert 0 <= markov_hog["acc"] <= markov_hog["acc_within1"] <= 1
    assert markov_hog["mean_entropy_final"] > 0


@pytest.mark.slow  # the module's hog evaluation: over 10 s
def test_same_seed_same_figures(markov_hog):
    again = json.loads(run("eval", "maze3d", "--method", "markov", "--perception", "hog", "-n", "2", "--json").output)
    for key in ("acc", "acc_within1", "mean_entropy_final"):
        assert again[key] == markov_hog[key]


@pytest.mark.slow
def test_aml_with_rendered_views_on_unseen_textures_and_a_maze_file(tmp_path):
    designs = tmp_path / "designs.npy"
    assert run("mazes", "maze2d", "-m", "19", "-n", "2", "--generator", "kruskal", "-o", str(designs)).exit_code == 0
    result = run("eval", "maze3d", "--method", "aml-fast", "--perception", "render", "--unseen-textures",
                 "--landmarks", "0", "--mazes", str(designs), "-n", "2", "-l", "3")
    assert result.exit_code == 0, result.output
    # Rendered views, and AML's world model renders them too: the known world's setting, named.
    assert result.output.startswith("maze3d landmarks=0 textures=unseen method=aml-fast perception=render "
                                    "setting=known-world episodes=2 ")


def test_the_used_by_form_names_what_works_without_a_checkpoint(monkeypatch, tmp_path):
    import anl_ti.models.checkpoint as checkpoint

    monkeypatch.setattr(checkpoint, "CHECKPOINT_DIR", tmp_path)  # no shipped policy there
    result = run("eval", "--unseen-textures")
    assert result.exit_code == 2
    assert result.output.startswith("anl: error:") and result.output.count("\n") == 1
    assert "--perception hog|render" in result.output and "--checkpoint" in result.output


@pytest.mark.parametrize("args, message", [
    (["eval", "maze2d", "--landmarks", "5"], "for maze3d only"),
    (["eval", "maze3d", "-m", "7", "--method", "markov"], "drop -m"),
    (["eval", "maze3d", "--method", "markov", "--checkpoint", "x.pt"], "x.pt: no such checkpoint"),  # scan's weights
    (["eval", "maze3d", "--method", "markov", "--perception", "hog", "--checkpoint", "x.pt"], "--perception hog has none"),
    (["eval", "maze3d", "--method", "markov", "--perception", "learned"], "needs a checkpoint"),
    (["eval", "maze3d", "--method", "markov", "--perception", "learned", "--checkpoint", "missing.pt"], "missing.pt"),
    (["eval", "maze3d", "--landmarks", "3"], "--landmarks"),
    (["eval", "maze3d", "--perception", "resnet"], "--perception"),
])
def test_bad_input_is_one_line_and_exit_2(args, message):
    result = run(*args)
    assert result.exit_code == 2, result.output
    assert result.output.startswith("anl: error:") and result.output.count("\n") == 1
    assert message in result.output


@pytest.mark.slow
def test_an_episode_renders_in_3d_with_the_first_person_frame(tmp_path):
    output = tmp_path / "episode.png"
    result = run("render", "episode", "maze3d", "--method", "markov", "--perception", "hog", "-l", "2", "-o", str(output))
    assert result.exit_code == 0, result.output
    assert "frames=3" in result.output
    import cv2

    sheet = cv2.imread(str(output))
    assert sheet is not None and sheet.shape[1] > 108  # the frame's panel is at least the frame's width


@pytest.mark.slow
def test_the_used_by_form_runs_the_shipped_checkpoint_through_its_perception():
    """`anl eval --unseen-textures` (here on 2 episodes): maze3d, K = 5, the shipped paper-setting model
    (maze3d-k10-scan.pt) through the perception it was trained with, `scan`."""
    result = run("eval", "--unseen-textures", "-n", "2", "--json")
    assert result.exit_code == 0, result.output
    figures = json.loads(result.stdout)
    assert (figures["env"], figures["method"], figures["landmarks"]) == ("maze3d", "anl", 5)
    trained_through = checkpoint_perception(CHECKPOINT_DIR / "maze3d-k10-scan.pt")
    assert (figures["textures"], figures["perception"], figures["episodes"]) == ("unseen", trained_through, 2)
    assert figures["setting"] == build_perception(trained_through).setting == "paper"


def test_the_defaults_follow_the_papers_setting_and_render_lcn_picks_the_known_world_files():
    """No --perception: the baselines see through scan (the office through its own depth network), --method anl
    runs the shipped scan policy (Maze3D: trained at K = 10, for every K; the office: office-scan.pt, trained on
    the office through the office's network), the transfer that Maze3D policy as it is; with --perception
    render-lcn the known-world files of each K (and the office's own) run."""
    from anl_ti.envs.registry import env_spec
    from anl_ti.evaluate import eval_request, transfer_request
    from anl_ti.models.checkpoint import load_perception_model
    from anl_ti.train.a3c import train_config

    for env, flags, policy in (("maze3d", {}, "maze3d-k10-scan.pt"),
                               ("maze3d", {"landmarks": 0, "unseen_textures": True}, "maze3d-k10-scan.pt"),
                               ("office", {}, "office-scan.pt")):
        assert dict(eval_request(env, None, None, "markov", **flags).env_options)["perception"] == "scan"
        request = eval_request(env, None, None, "anl", **flags)
        assert request.checkpoint == str(CHECKPOINT_DIR / policy)
        assert dict(request.env_options)["perception"] == "scan"
    office_network = load_perception_model(CHECKPOINT_DIR / "office-depth-scan.pt", "scan").state_dict()
    baseline = env_spec("office", perception="scan").make_perception().model.state_dict()
    assert all(torch.equal(weight, baseline[name]) for name, weight in office_network.items())
    # The office's policy file holds the office's network; the transferred one its own Maze3D network.
    held = load_perception_model(CHECKPOINT_DIR / "office-scan.pt", "scan").state_dict()
    maze = load_perception_model(CHECKPOINT_DIR / "maze3d-k10-scan.pt", "scan").state_dict()
    assert all(torch.equal(weight, held[name]) for name, weight in office_network.items())
    assert not all(torch.equal(weight, maze[name]) for name, weight in office_network.items())
    for landmarks in (0, 5, 10):
        request = eval_request("maze3d", None, None, "anl", landmarks=landmarks, perception="render-lcn")
        assert request.checkpoint == str(CHECKPOINT_DIR / f"maze3d-k{landmarks}-render-lcn.pt")
    office = eval_request("office", None, None, "anl", perception="render-lcn", lights="off")
    assert office.checkpoint == str(CHECKPOINT_DIR / "office-render-lcn.pt")
    assert transfer_request("maze3d-to-office", None).checkpoint == str(CHECKPOINT_DIR / "maze3d-k10-scan.pt")
    trained = train_config("maze3d", landmarks=5, steps=10)
    assert dict(trained.env_options)["perception"] == "scan" and trained.output == "maze3d-k5-scan.pt"
    assert trained.init_perception == str(CHECKPOINT_DIR / "maze3d-depth-scan.pt")
    assert train_config("office", steps=10).init_perception == str(CHECKPOINT_DIR / "office-depth-scan.pt")


def test_scan_reads_the_depth_network_of_the_checkpoint_it_is_given():
    from anl_ti.evaluate import eval_request

    depth = "checkpoints/maze3d-depth-scan.pt"
    baseline = eval_request("maze3d", None, None, "markov", checkpoint=depth)
    assert dict(baseline.env_options) == {**dict(baseline.env_options), "perception": "scan",
                                          "perception_checkpoint": depth}
    # A policy sees through the network it holds, not through the shipped one beside it.
    policy = eval_request("maze3d", None, None, "anl")
    assert dict(policy.env_options)["perception_checkpoint"] == policy.checkpoint
