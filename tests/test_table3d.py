"""`anl table maze3d` on a tiny budget: rows and columns asked, the paper's figures, skipped cells, outputs."""
import csv
import os

import pytest
from click.testing import CliRunner

from anl_ti import table3d
from anl_ti.errors import AnlError
from anl_ti.paper import MAZE3D_SETTINGS, MAZE3D_TABLE, OFFICE_FROM_MAZE3D, OFFICE_SETTINGS, OFFICE_TABLE
from cli import main


@pytest.fixture
def no_shipped_checkpoints(tmp_path, monkeypatch):
    """No ANL checkpoint for any K (the ANL row's cells are skipped, the learned rows take the warm start)."""
    monkeypatch.setattr(table3d, "maze3d_checkpoint_path", lambda landmarks: tmp_path / f"maze3d-k{landmarks}.pt")


def test_paper_figures_cover_every_row_and_column():
    assert set(MAZE3D_TABLE) == {"markov", "aml-fast", "aml-slow", "anl"}
    assert all(tuple(row) == MAZE3D_SETTINGS for row in MAZE3D_TABLE.values())
    assert MAZE3D_TABLE["markov"][("unseen", 0)] == (0.652, 2489)
    assert MAZE3D_TABLE["anl"][("seen", 10)] == (0.889, 297)
    assert all(tuple(row) == OFFICE_SETTINGS for row in OFFICE_TABLE.values())
    assert OFFICE_TABLE["anl"]["no lights"] == (0.505, 2699) and OFFICE_FROM_MAZE3D == (0.921, 2756)


def test_rows_and_columns_are_chosen_and_checked():
    config = table3d.table_config(("markov", "anl"), episodes=3, textures=("unseen",), landmarks=(0, 10))
    assert config.rows == ("markov:hog", "markov:render", "markov:learned", "anl")
    assert config.settings == (("unseen", 10), ("unseen", 0))
    assert table3d.table_config().rows == table3d.DEFAULT_ROWS and table3d.table_config().settings == MAZE3D_SETTINGS
    for names, message in ((("markov:resnet",), "unknown row"), (("anl:hog",), "give 'anl'"),
                           (("markov:hog", "markov"), "given twice"), ((), "no rows")):
        with pytest.raises(AnlError, match=message):
            table3d.table_config(names)


def test_learned_weights_come_from_an_anl3d_checkpoint_else_the_warm_start(tmp_path, monkeypatch):
    shipped = tmp_path / "maze3d-k5.pt"
    monkeypatch.setattr(table3d, "maze3d_checkpoint_path", lambda landmarks: shipped)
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
    assert header == "| method | seen, K = 10 | mean |"
    lines = {line.split(" | ")[0]: line for line in markdown.splitlines() if line.startswith("| ")}
    assert set(lines) == {"| method", "| ---", "| Markov Localization, hog (`markov:hog`)",
                          "| Markov Localization, learned CNN (`markov:learned`)", "| Active Neural Localization (`anl`)"}
    assert "within 1); " in lines["| Markov Localization, hog (`markov:hog`)"]
    assert lines["| Markov Localization, hog (`markov:hog`)"].count("(paper 0.716; 2415 s)") == 2  # cell and mean
    assert "skipped (paper 0.889; 297 s)" in lines["| Active Neural Localization (`anl`)"]
    assert "`anl` skipped: no checkpoint" in markdown and "maze3d-k10.pt" in markdown
    assert "ResNet-18" in markdown and "checkpoints/training/maze3d-warmup-perception.pt" in markdown
    assert [(r["method"], r["perception"], r["landmarks"], r["textures"]) for r in rows] == [
        ("markov", "learned", "10", "seen"), ("anl", "", "10", "seen"), ("markov", "hog", "10", "seen")]  # --methods first
    assert rows[2]["episodes"] == "2" and 0 <= float(rows[2]["acc"]) <= float(rows[2]["acc_within1"]) <= 1
    assert rows[2]["paper_acc"] == "0.716" and rows[0]["perception_weights"].endswith("maze3d-warmup-perception.pt")
    assert rows[1]["acc"] == "" and rows[1]["note"].startswith("no checkpoint")


def test_cli_table_maze3d_bad_input_fails_before_any_work(tmp_path):
    runner = CliRunner()
    out = str(tmp_path / "t.md")
    for args in (
        ["table", "maze3d", "--method", "markov:nonsense", "--out", out],
        ["table", "maze3d", "--method", "anl:render", "--out", out],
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
