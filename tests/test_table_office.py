"""`anl table office` on a tiny budget: rows asked, both lightings, the paper's office figures, skipped cells."""
import csv
import os

import pytest
from click.testing import CliRunner

from anl_ti import table_office
from anl_ti.errors import AnlError
from anl_ti.paper import OFFICE_FROM_MAZE3D, OFFICE_TABLE
from cli import main


def test_rows_are_chosen_and_checked():
    assert table_office.office_table_config().rows == table_office.DEFAULT_ROWS
    config = table_office.office_table_config(("markov:render-lcn", "transfer"), episodes=3)
    assert config.rows == ("markov:render-lcn", "transfer") and config.settings == (("on",), ("off",))
    for names, message in ((("markov:learned",), "no CNN"), (("anl:hog",), "give 'anl'"), (("optimal:hog",), "unknown row"),
                           (("transfer", "transfer"), "given twice"), ((), "no rows")):
        with pytest.raises(AnlError, match=message):
            table_office.office_table_config(names)
    with pytest.raises(AnlError, match="between 1 and 1000"):
        table_office.office_table_config(episodes=1001)


def test_the_paper_figure_of_each_row_and_lighting():
    """Our lights on / off are the paper's "lights" / "no lights"; the transfer was reported lit only."""
    layout = table_office.OfficeLayout(table_office.office_table_config())
    for lights, paper_column in (("on", "lights"), ("off", "no lights")):
        for row, method in (("anl", "anl"), ("markov:hog", "markov"), ("markov:render-lcn", "markov")):
            assert layout.paper(row, (lights,)) == OFFICE_TABLE[method][paper_column]
    assert layout.paper("transfer", ("on",)) == OFFICE_FROM_MAZE3D and layout.paper("transfer", ("off",)) is None
    assert layout.paper("explore:render", ("on",)) is None  # ours alone


@pytest.mark.slow
def test_cli_table_office_writes_both_lightings_and_skips_a_missing_checkpoint(tmp_path, monkeypatch):
    monkeypatch.setattr(table_office, "office_policy", lambda: tmp_path / "office.pt")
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
    assert "`anl` skipped: no checkpoint" in markdown
    rows = list(csv.DictReader((work / "office-table.csv").open()))
    assert [(r["row"], r["lights"]) for r in rows] == [("markov:hog", "on"), ("markov:hog", "off"), ("anl", "on"),
                                                      ("anl", "off")]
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
