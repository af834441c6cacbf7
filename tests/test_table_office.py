"""`anl table office` on a tiny budget: rows asked, both lightings, the paper's office figures, skipped cells."""
import csv
import os
from pathlib import Path

import pytest
from click.testing import CliRunner

from anl_ti import results_table, table_office
from anl_ti.envs.registry import env_spec
from anl_ti.errors import AnlError
from anl_ti.evaluate import transfer_policy
from anl_ti.paper import OFFICE_FROM_MAZE3D, OFFICE_TABLE
from cli import main
from helpers import recording_run_eval


def test_rows_are_chosen_and_checked():
    assert table_office.office_table_config().rows == table_office.DEFAULT_ROWS
    config = table_office.office_table_config(("markov:render-lcn", "transfer", "anl"), episodes=3)
    assert config.rows == ("markov:render-lcn", "transfer:scan", "anl:scan") and config.settings == (("on",), ("off",))
    assert table_office.office_table_config(("transfer:render-lcn", "anl:render-lcn")).rows == (
        "transfer:render-lcn", "anl:render-lcn")
    for names, message in ((("markov:learned",), "no CNN"), (("transfer:learned",), "no CNN"),
                           (("anl:nosuch",), "unknown row"), (("optimal:hog",), "unknown row"),
                           (("transfer", "transfer:scan"), "given twice"), (("anl:scan", "anl"), "given twice"),
                           ((), "no rows")):
        with pytest.raises(AnlError, match=message) as refused:
            table_office.office_table_config(names)
        assert "\n" not in str(refused.value)
    with pytest.raises(AnlError, match="between 1 and 1000"):
        table_office.office_table_config(episodes=1001)


def test_the_paper_figure_of_each_row_and_lighting():
    """Our lights on / off are the paper's "lights" / "no lights"; the transfer was reported lit only."""
    layout = table_office.OfficeLayout(table_office.office_table_config())
    for lights, paper_column in (("on", "lights"), ("off", "no lights")):
        for row, method in (("anl:scan", "anl"), ("markov:hog", "markov"), ("markov:render-lcn", "markov")):
            assert layout.paper(row, (lights,)) == OFFICE_TABLE[method][paper_column]
    assert layout.paper("transfer:scan", ("on",)) == OFFICE_FROM_MAZE3D
    assert layout.paper("transfer:scan", ("off",)) is None
    assert layout.paper("explore:render", ("on",)) is None  # ours alone


def test_each_row_runs_its_policy_file_and_episodes_and_is_compared_only_in_the_papers_setting(monkeypatch):
    """anl:P runs what `anl eval office --perception P` picks, transfer:P the Maze3D policy `anl transfer` would
    (scan: its default); AML cells their first aml_episodes; the paper's figures beside paper-setting rows only."""
    requests = recording_run_eval(table_office, monkeypatch)
    rows = ("anl:scan", "transfer", "anl:render-lcn", "transfer:render-lcn", "markov:hog", "aml-fast:scan")
    config = table_office.office_table_config(rows, episodes=150)
    cells = table_office.run_table(config)
    office = {perception: env_spec("office", perception=perception) for perception in ("scan", "render-lcn")}
    picked = {perception: str(spec.shipped_policy(spec.default_size, spec.default_episode_length))
              for perception, spec in office.items()}  # what `anl eval office --perception P` runs
    expected = {
        "anl:scan": picked["scan"], "transfer:scan": str(transfer_policy("maze3d-to-office")),
        "anl:render-lcn": picked["render-lcn"],
        "transfer:render-lcn": str(transfer_policy("maze3d-to-office", "render-lcn")),
        "markov:hog": None, "aml-fast:scan": None,
    }
    assert [(request.checkpoint, request.episodes) for request in requests] == [
        (expected[row], 100 if row.startswith("aml") else 150) for row in config.rows for _ in ("on", "off")]
    assert expected["transfer:scan"].endswith("checkpoints/maze3d-k10-scan.pt")
    assert expected["anl:render-lcn"].endswith("checkpoints/office-render-lcn.pt")
    assert expected["transfer:render-lcn"].endswith("checkpoints/maze3d-k10-render-lcn.pt")
    markdown = results_table.format_markdown(table_office.OfficeLayout(config), cells)
    lines = {line.split("`")[1]: line.split(" | ") for line in markdown.splitlines()
             if line.startswith("| ") and "`" in line.split(" | ")[0]}
    assert lines["anl:scan"][1] == lines["transfer:scan"][1] == "paper"
    assert lines["anl:render-lcn"][1] == lines["transfer:render-lcn"][1] == "known world"
    assert lines["anl:scan"][2].endswith("(paper 0.934; 2750 s)") and lines["transfer:scan"][2].endswith(
        "(paper 0.921; 2756 s)")
    assert not any("paper" in text for row in ("anl:render-lcn", "transfer:render-lcn") for text in lines[row][2:])
    assert "(100 episodes)" in lines["aml-fast:scan"][2] and "episodes)" not in lines["markov:hog"][2]
    for row, path in expected.items():
        if path is not None:
            setting = "paper" if row.endswith(":scan") else "known world"
            note = next(line for line in markdown.splitlines() if line.startswith(f"- `{row}` ({setting} setting): "))
            assert f"checkpoints/{Path(path).name}, seeing through `{row.split(':')[1]}`" in note


@pytest.mark.slow
def test_cli_table_office_writes_both_lightings_and_skips_a_missing_checkpoint(tmp_path, monkeypatch):
    monkeypatch.setattr(table_office, "office_policy", lambda perception: tmp_path / f"office-{perception}.pt")
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    result = CliRunner().invoke(main, ["table", "office", "-n", "2", "--methods", "markov:hog,anl"])
    assert result.exit_code == 0, result.output
    assert sorted(os.listdir(work)) == ["office-table.csv", "office-table.md"]  # the default --out
    markdown = (work / "office-table.md").read_text()
    assert result.stdout == markdown and result.stderr.count("\n") == 5  # a line per cell, then the files
    assert "| method | setting | lights on | lights off | mean |" in markdown
    assert "| Markov Localization, hog (`markov:hog`) | paper |" in markdown
    assert "(paper 0.249; 2541 s)" in markdown and "skipped (paper 0.934; 2750 s)" in markdown
    assert "`anl:scan` skipped: no checkpoint" in markdown
    rows = list(csv.DictReader((work / "office-table.csv").open()))
    assert [(r["row"], r["lights"]) for r in rows] == [("markov:hog", "on"), ("markov:hog", "off"), ("anl:scan", "on"),
                                                      ("anl:scan", "off")]
    assert rows[0]["episodes"] == "2" and 0 <= float(rows[0]["acc"]) <= float(rows[0]["acc_within1"]) <= 1
    assert rows[2]["acc"] == "" and rows[2]["note"].startswith("no checkpoint")


def test_cli_table_office_bad_input_fails_before_any_work(tmp_path):
    out = str(tmp_path / "t.md")
    for args in (["table", "office", "--method", "markov:learned", "--out", out],
                 ["table", "office", "--method", "markov:hog", "--landmarks", "5", "--out", out]):
        result = CliRunner().invoke(main, args)
        assert result.exit_code == 2, (args, result.output)
        assert result.stdout == "" and result.stderr.count("\n") == 1, (args, result.stderr)
    assert list(tmp_path.iterdir()) == []
