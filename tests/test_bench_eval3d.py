"""`anl bench eval3d` on a tiny budget: the fields of its output, the same episodes in both runs (not speed)."""
import json

import numpy as np
import pytest
from click.testing import CliRunner

from anl_ti.bench.eval3d import bench_episodes
from anl_ti.envs.maze3d_spec import EPISODE_LENGTH, GRID_SIZE
from anl_ti.envs.registry import env_spec
from anl_ti.evaluate import EvalConfig, evaluate
from anl_ti.methods.registry import MethodSpec, build_method
from cli import main


def test_bench_episodes_are_the_first_of_each_world():
    test_set = env_spec("maze3d", landmarks=0, textures="seen", perception="hog").test_worlds(GRID_SIZE)
    chosen = bench_episodes(test_set, worlds=2, per_world=3)
    assert chosen.world_index.tolist() == [0, 0, 0, 1, 1, 1]
    assert chosen.episode_ids.tolist() == [0, 20, 40, 1, 21, 41]
    np.testing.assert_array_equal(chosen.starts, test_set.starts[[0, 20, 40, 1, 21, 41]])


@pytest.mark.slow
def test_cli_bench_eval3d_reports_both_runs_side_by_side():
    result = CliRunner().invoke(main, ["bench", "eval3d", "--perception", "hog", "--worlds", "1",
                                       "--episodes-per-world", "2", "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert (report["method"], report["episodes"], report["worlds"], report["episode_length"]) == ("markov", 2, 1, 30)
    (row,) = report["eval3d"]
    assert row["perception"] == "hog" and (row["batched"]["batch"], row["loop"]["batch"]) == (2, 1)
    for run in (row["batched"], row["loop"]):
        assert run["seconds"] > 0 and run["episodes_per_second"] > 0 and 0 <= run["acc"] <= run["acc_within1"] <= 1
    assert row["same_acc"]  # the same episodes, the same actions
    # Both runs are the evaluator's on the bench's episodes: the figures `anl eval` gives for them.
    spec = env_spec("maze3d", landmarks=10, textures="seen", perception="hog")
    episodes = bench_episodes(spec.test_worlds(GRID_SIZE), worlds=1, per_world=2)
    method = build_method(MethodSpec("markov", GRID_SIZE, EPISODE_LENGTH, env="maze3d",
                                     env_options=(("landmarks", 10), ("textures", "seen"), ("perception", "hog"))))
    result = evaluate(spec, method, episodes, EvalConfig(EPISODE_LENGTH, len(episodes)))
    assert (row["batched"]["acc"], row["batched"]["acc_within1"]) == (result.acc, result.metrics["acc_within1"])


def test_cli_bench_eval3d_bad_input_is_one_line():
    for args in (["--worlds", "21"], ["--episodes-per-world", "51"], ["--perception", "resnet"], ["--worlds", "0"]):
        result = CliRunner().invoke(main, ["bench", "eval3d", *args])
        assert result.exit_code == 2, (args, result.output)
        assert result.stdout == "" and result.stderr.count("\n") == 1


@pytest.mark.slow
def test_cli_bench_support_reports_both_likelihoods_side_by_side():
    """`anl bench support`: the likelihood on the support and the whole one, on the same episodes of the
    shipped K = 10 policy: both timed, the same accuracy (the beliefs agree, so do the actions)."""
    result = CliRunner().invoke(main, ["bench", "support", "--worlds", "1", "--episodes-per-world", "2", "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert (report["method"], report["perception"], report["episodes"], report["worlds"]) == ("anl", "render-lcn", 2, 1)
    support, whole = report["support"], report["whole"]
    for run in (support, whole):
        assert 0 < run["likelihood_seconds"] < run["seconds"] and 0 <= run["acc"] <= run["acc_within1"] <= 1
    assert report["likelihood_ratio"] == whole["likelihood_seconds"] / support["likelihood_seconds"]
    assert (support["acc"], support["acc_within1"]) == (whole["acc"], whole["acc_within1"])


def test_cli_bench_support_bad_input_is_one_line():
    for args in (["--worlds", "21"], ["--episodes-per-world", "51"], ["--method", "aml-fast"], ["--worlds", "0"]):
        result = CliRunner().invoke(main, ["bench", "support", *args])
        assert result.exit_code == 2, (args, result.output)
        assert result.stdout == "" and result.stderr.count("\n") == 1
