"""`anl table maze3d` on a tiny budget: rows and columns asked, the paper's figures, skipped cells, outputs."""
import csv
import os
from dataclasses import replace

import pytest
from click.testing import CliRunner

from anl_ti import results_table, table3d
from anl_ti.envs.registry import env_spec
from anl_ti.errors import AnlError
from anl_ti.paper import MAZE3D_SETTINGS, MAZE3D_TABLE
from cli import main
from helpers import recording_run_eval


@pytest.fixture
def no_shipped_checkpoints(tmp_path, monkeypatch):
    """No ANL checkpoint for any K (the ANL row's cells are skipped, the learned rows take the warm start)."""
    monkeypatch.setattr(table3d, "shipped_policy",
                        lambda landmarks, perception: tmp_path / f"maze3d-k{landmarks}-{perception}.pt")


@pytest.fixture
def requests_run(monkeypatch):
    """run_eval stood in for: each request the table makes is kept (tests/helpers.py)."""
    return recording_run_eval(table3d, monkeypatch)


def markdown_rows(markdown: str) -> dict[str, list[str]]:
    """A table's rows by their name in backquotes: the cells of each, split at the column bars."""
    return {line.split("`")[1]: line.split(" | ") for line in markdown.splitlines()
            if line.startswith("| ") and "`" in line.split(" | ")[0]}


def fake_result(row: str, column: tuple[str, int]) -> dict:
    """A cell's result as run_eval gives it, with figures that tell the cells apart."""
    method, perception = table3d.parse_row(row)
    index = MAZE3D_SETTINGS.index(column)
    setting = "known-world" if perception in table3d.RENDERED else "paper"
    return {"env": "maze3d", "method": method, "perception": perception, "setting": setting, "episodes": 7,
            "acc": 0.1 + 0.01 * index, "acc_within1": 0.5, "mean_entropy_final": 1.0, "seconds": 10.0 + index,
            "steps_per_second": 1.0, "perception_weights": ""}


def test_the_paper_figures_stand_beside_the_paper_settings_rows_only(monkeypatch):
    """Each cell shows its own run's figures; the paper's figure of the same method and column (from the one
    table in anl_ti/paper.py) only beside a row of the paper's setting; a known-world row is tagged a reference."""
    monkeypatch.setattr(table3d.Maze3DLayout, "evaluate", lambda self, row, column: fake_result(row, column))
    config = table3d.table_config(("markov:hog", "markov:render"), episodes=7)
    cells = table3d.run_table(config)
    markdown = results_table.format_markdown(table3d.Maze3DLayout(config), cells)
    lines = {line.split(" | ")[0]: line.split(" | ") for line in markdown.splitlines() if line.startswith("| Markov")}
    paper_row, known_row = lines["| Markov Localization, hog (`markov:hog`)"], lines[
        "| Markov Localization, render (`markov:render`)"]
    assert paper_row[1] == "paper" and known_row[1] == "known world"
    for index, column in enumerate(MAZE3D_SETTINGS):
        accuracy, seconds = MAZE3D_TABLE["markov"][column]
        assert paper_row[2 + index].startswith(f"**{0.1 + 0.01 * index:.3f} (0.500 within 1); {10.0 + index:.3g} s**")
        assert paper_row[2 + index].endswith(f"(paper {accuracy:.3f}; {results_table.seconds_text(seconds)} s)")
        assert "paper" not in known_row[2 + index]
    mean = sum(MAZE3D_TABLE["markov"][column][0] for column in MAZE3D_SETTINGS) / len(MAZE3D_SETTINGS)
    assert f"(paper {mean:.3f};" in paper_row[-1] and "paper" not in known_row[-1]
    assert table3d.SETTINGS_NOTE in markdown and table3d.KNOWN_WORLD_NOTE in markdown


def test_rows_and_columns_are_chosen_and_checked():
    config = table3d.table_config(("markov", "anl"), episodes=3, textures=("unseen",), landmarks=(0, 10))
    assert config.rows == ("markov:scan", "markov:hog", "markov:render", "markov:learned", "anl:scan")
    assert config.settings == (("unseen", 10), ("unseen", 0))
    assert table3d.table_config().rows == table3d.DEFAULT_ROWS and table3d.table_config().settings == MAZE3D_SETTINGS
    assert table3d.table_config(("anl:render-lcn", "aml-slow:scan")).rows == ("anl:render-lcn", "aml-slow:scan")
    for names, message in ((("markov:resnet",), "unknown row"), (("anl:nosuch",), "unknown row"),
                           (("transfer:scan",), "unknown row"), (("markov:hog", "markov"), "given twice"),
                           (("anl", "anl:scan"), "given twice"), ((), "no rows")):
        with pytest.raises(AnlError, match=message) as refused:
            table3d.table_config(names)
        assert "\n" not in str(refused.value)


def test_a_bare_anl_is_anl_through_the_clis_default_perception():
    default = env_spec("maze3d").default_perception
    assert table3d.parse_row("anl") == table3d.parse_row(f"anl:{default}") == ("anl", default)
    assert table3d.table_config(("anl",)).rows == table3d.table_config((f"anl:{default}",)).rows == (f"anl:{default}",)


def test_anl_rows_run_the_policy_anl_eval_picks_for_their_perception(requests_run):
    """anl:scan runs the one scan policy at every K, anl:render-lcn the known-world policy of each K, as
    `anl eval maze3d --landmarks K --perception P` picks them; each row's note names its files and setting, and
    the paper's ANL figure stands beside the paper-setting row only."""
    config = table3d.table_config(("anl:scan", "anl:render-lcn"), episodes=4, textures=("seen",), landmarks=(10, 5))
    cells = table3d.run_table(config)
    ran = {(request.checkpoint, dict(request.env_options)["perception"], dict(request.env_options)["landmarks"])
           for request in requests_run}
    expected = set()
    for perception in ("scan", "render-lcn"):
        for landmarks in (10, 5):
            spec = env_spec("maze3d", landmarks=landmarks, perception=perception)
            expected.add((str(spec.shipped_policy(spec.default_size, spec.default_episode_length)), perception,
                          landmarks))
    assert ran == expected
    assert {checkpoint.rsplit("/", 1)[-1] for checkpoint, perception, _ in ran if perception == "scan"} == {
        "maze3d-k10-scan.pt"}
    assert {checkpoint.rsplit("/", 1)[-1] for checkpoint, perception, _ in ran if perception == "render-lcn"} == {
        "maze3d-k10-render-lcn.pt", "maze3d-k5-render-lcn.pt"}
    assert {cell.row: cell.setting.value for cell in cells} == {"anl:scan": "paper", "anl:render-lcn": "known-world"}
    markdown = results_table.format_markdown(table3d.Maze3DLayout(config), cells)
    rows = markdown_rows(markdown)
    assert rows["anl:scan"][0] == "| Active Neural Localization, depth scan (`anl:scan`)"
    assert rows["anl:scan"][1] == "paper" and rows["anl:render-lcn"][1] == "known world"
    accuracy, seconds = MAZE3D_TABLE["anl"][("seen", 10)]
    assert rows["anl:scan"][2].endswith(f"(paper {accuracy:.3f}; {results_table.seconds_text(seconds)} s)")
    assert not any("paper" in text for text in rows["anl:render-lcn"][2:])
    assert ("- `anl:scan` (paper setting): the shipped ANL policy checkpoints/maze3d-k10-scan.pt for K = 10, 5, "
            "seeing through `scan`") in markdown
    assert ("- `anl:render-lcn` (known world setting): the shipped ANL policy checkpoints/maze3d-k10-render-lcn.pt "
            "for K = 10; checkpoints/maze3d-k5-render-lcn.pt for K = 5, seeing through `render-lcn`") in markdown


def test_aml_cells_run_the_first_aml_episodes_and_every_other_row_all(requests_run):
    config = table3d.table_config(("markov:hog", "aml-fast:hog", "aml-slow:scan"), episodes=150, textures=("seen",),
                                  landmarks=(10,))
    assert config.aml_episodes == 100
    cells = table3d.run_table(config)
    assert [(request.method, request.episodes) for request in requests_run] == [
        ("markov", 150), ("aml-fast", 100), ("aml-slow", 100)]
    markdown = results_table.format_markdown(table3d.Maze3DLayout(config), cells)
    rows = markdown_rows(markdown)
    assert "(100 episodes)" not in rows["markov:hog"][2]
    assert rows["aml-fast:hog"][2].count("(100 episodes)") == rows["aml-slow:scan"][2].count("(100 episodes)") == 1
    assert "seconds for 150 episodes (the AML rows on the first 100 of them" in markdown
    requests_run.clear()
    table3d.run_table(replace(config, episodes=40))  # below the cap: the smaller wins
    assert [request.episodes for request in requests_run] == [40, 40, 40]
    requests_run.clear()
    table3d.run_table(replace(config, aml_episodes=7))
    assert [request.episodes for request in requests_run] == [150, 7, 7]


def test_learned_weights_come_from_an_anl3d_checkpoint_else_the_warm_start(tmp_path, monkeypatch):
    shipped = tmp_path / "maze3d-k5.pt"
    asked = []
    monkeypatch.setattr(table3d, "shipped_policy", lambda landmarks, perception: asked.append(perception) or shipped)
    assert table3d.learned_weights(5) == table3d.WARM_START  # no shipped file
    shipped.write_bytes(b"stand-in")
    monkeypatch.setattr(table3d, "checkpoint_perception", lambda path: "render")
    assert table3d.learned_weights(5) == table3d.WARM_START  # a policy without a CNN
    monkeypatch.setattr(table3d, "checkpoint_perception", lambda path: "learned")
    assert table3d.learned_weights(5) == shipped
    monkeypatch.setattr(table3d, "checkpoint_perception", lambda path: "render")
    monkeypatch.setattr(table3d, "WARM_START", tmp_path / "missing.pt")
    layout = table3d.Maze3DLayout(table3d.TableConfig())
    assert table3d.learned_weights(5) is None
    assert "no perceptual weights for K = 5" in layout.skip_reason("markov:learned", ("seen", 5))
    assert layout.skip_reason("markov:hog", ("seen", 5)) is None
    assert set(asked) == {"learned"}  # the shipped policy of that perception, not another one's


@pytest.mark.slow
def test_cli_table_maze3d_writes_the_cells_asked_beside_the_paper(tmp_path, monkeypatch, no_shipped_checkpoints):
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    result = CliRunner().invoke(main, ["table", "maze3d", "-n", "2", "--method", "markov:hog", "--methods",
                                       "markov:learned,anl", "--landmarks", "10", "--textures", "seen"])
    assert result.exit_code == 0, result.output
    assert sorted(os.listdir(work)) == ["maze3d-table.csv", "maze3d-table.md"]  # the default --out
    markdown = (work / "maze3d-table.md").read_text()
    rows = list(csv.DictReader((work / "maze3d-table.csv").open()))
    assert result.stdout == markdown
    assert result.stderr.count("\n") == 4  # a line per cell, then where the files went
    header = next(line for line in markdown.splitlines() if line.startswith("| method"))
    assert header == "| method | setting | seen, K = 10 | mean |"
    lines = {line.split(" | ")[0]: line for line in markdown.splitlines() if line.startswith("| ")}
    assert set(lines) == {"| method", "| ---", "| Markov Localization, hog (`markov:hog`)",
                          "| Markov Localization, learned CNN (`markov:learned`)",
                          "| Active Neural Localization, depth scan (`anl:scan`)"}
    assert "within 1); " in lines["| Markov Localization, hog (`markov:hog`)"]
    assert lines["| Markov Localization, hog (`markov:hog`)"].startswith("| Markov Localization, hog (`markov:hog`) | paper |")
    assert lines["| Markov Localization, hog (`markov:hog`)"].count("(paper 0.716; 2415 s)") == 2  # cell and mean
    assert "skipped (paper 0.889; 297 s)" in lines["| Active Neural Localization, depth scan (`anl:scan`)"]
    assert "`anl:scan` skipped: no checkpoint" in markdown and "maze3d-k10-scan.pt" in markdown
    assert "ResNet-18" in markdown and "checkpoints/training/maze3d-warmup-perception.pt" in markdown
    assert [(r["method"], r["perception"], r["landmarks"], r["textures"]) for r in rows] == [
        ("markov", "learned", "10", "seen"), ("anl", "scan", "10", "seen"), ("markov", "hog", "10", "seen")]  # --methods first
    assert rows[2]["episodes"] == "2" and 0 <= float(rows[2]["acc"]) <= float(rows[2]["acc_within1"]) <= 1
    assert rows[2]["setting"] == rows[0]["setting"] == "paper" and rows[1]["setting"] == ""  # skipped: not run
    assert rows[2]["paper_acc"] == "0.716" and rows[0]["perception_weights"].endswith("maze3d-warmup-perception.pt")
    assert rows[1]["acc"] == "" and rows[1]["note"].startswith("no checkpoint")


def test_cli_table_maze3d_bad_input_fails_before_any_work(tmp_path):
    runner = CliRunner()
    out = str(tmp_path / "t.md")
    for args in (
        ["table", "maze3d", "--method", "markov:nonsense", "--out", out],
        ["table", "maze3d", "--method", "anl:nosuch", "--out", out],
        ["table", "maze3d", "--method", "transfer:scan", "--out", out],
        ["table", "maze3d", "--method", "markov:hog", "--method", "markov:hog", "--out", out],
        ["table", "maze3d", "--method", "markov:hog", "--landmarks", "3", "--out", out],
        ["table", "maze3d", "--method", "markov:hog", "--out", str(tmp_path / "t.txt")],
        ["table", "maze3d", "--method", "markov:hog", "-n", "1001", "--out", out],
        ["table", "maze2d", "--methods", "markov", "--landmarks", "5", "--out", out],
    ):
        result = runner.invoke(main, args)
        assert result.exit_code == 2, (args, result.output)
        assert result.stdout == "" and result.stderr.count("\n") == 1, (args, result.stderr)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_real_anl_cells_are_tagged_with_the_setting_they_ran_in(tmp_path):
    """One real episode each: the scan policy's cell is of the paper's setting and has the paper's figure beside
    it, the render-lcn policy's is known-world and has none."""
    out = tmp_path / "t.md"
    result = CliRunner().invoke(main, ["table", "maze3d", "-n", "1", "--method", "anl:scan", "--method",
                                       "anl:render-lcn", "--landmarks", "10", "--textures", "seen", "--out", str(out)])
    assert result.exit_code == 0, result.output
    rows = {row["perception"]: row for row in csv.DictReader(out.with_suffix(".csv").open())}
    assert (rows["scan"]["setting"], rows["scan"]["policy"]) == ("paper", "checkpoints/maze3d-k10-scan.pt")
    assert (rows["render-lcn"]["setting"], rows["render-lcn"]["policy"]) == (
        "known-world", "checkpoints/maze3d-k10-render-lcn.pt")
    assert rows["scan"]["paper_acc"] == str(MAZE3D_TABLE["anl"][("seen", 10)][0])
    assert rows["render-lcn"]["paper_acc"] == ""
