"""`anl table maze2d` on a tiny budget: layout, the paper's figures, skipped rows, outputs."""
import csv
from dataclasses import replace

from click.testing import CliRunner

from anl_ti import table
from anl_ti.results_table import seconds_text
from anl_ti.paper import MAZE2D_SETTINGS, MAZE2D_TABLE
from cli import main

SETTINGS = ((7, 15), (15, 20))


def test_each_cell_shows_its_run_beside_the_papers_figure_of_the_same_row_and_column():
    """The cells' figures come from their own results; the bracket beside each from the one table of the
    paper's figures (anl_ti/paper.py), the paper's Table 1, for that method and column."""
    config = table.TableConfig(methods=("markov", "anl"), episodes=9, settings=MAZE2D_SETTINGS)
    cells = [table.Cell(method, column, {"acc": 0.01 * index, "acc_argmax": 0.5, "seconds": 1.0 + index,
                                         "episodes": 9}, paper=table.Maze2DLayout(config).paper(method, column))
             for method in config.methods for index, column in enumerate(MAZE2D_SETTINGS)]
    rows = {line.split(" | ")[0]: line.split(" | ") for line in table.format_markdown(cells, config).splitlines()
            if line.startswith("| Markov") or line.startswith("| Active")}
    for method, label in (("markov", "| Markov Localization (`markov`)"), ("anl", "| Active Neural Localization (`anl`)")):
        for index, column in enumerate(MAZE2D_SETTINGS):
            accuracy, seconds = MAZE2D_TABLE[method][column]
            assert rows[label][1 + index].startswith(f"**{0.01 * index:.3f}")
            assert rows[label][1 + index].endswith(f"(paper {accuracy:.3f}; {seconds_text(seconds)} s)")


def test_table_runs_rows_skips_missing_checkpoints_and_writes_both_files(tmp_path, monkeypatch):
    monkeypatch.setattr(table, "shipped_policy", lambda m, length: tmp_path / f"maze2d-m{m}-l{length}.pt")
    config = table.TableConfig(methods=("markov", "aml-fast", "anl"), episodes=5, settings=SETTINGS)
    seen = []
    cells = table.run_table(config, seen.append)
    assert [(c.method, c.size, c.episode_length) for c in cells] == [
        (method, m, length) for method in config.methods for m, length in SETTINGS
    ]
    assert seen == cells
    ran = [c for c in cells if c.method != "anl"]
    assert all(c.result is not None and c.result["episodes"] == 5 for c in ran)
    assert all(c.result is None and "no checkpoint" in c.note for c in cells if c.method == "anl")

    markdown_path = tmp_path / "t.md"
    csv_path = table.write_table(cells, config, markdown_path)
    markdown = markdown_path.read_text()
    header = next(line for line in markdown.splitlines() if line.startswith("| method"))
    assert header == "| method | 7, 15 | 15, 20 | mean |"
    assert "(paper 0.436; 29 s)" in markdown and "(paper 0.905; 44 s)" in markdown
    assert "`anl` skipped: no checkpoint " in markdown and "maze2d-m7-l15.pt" in markdown
    rows = list(csv.DictReader(csv_path.open()))
    assert len(rows) == len(cells) and rows[0]["method"] == "markov" and rows[0]["paper_acc"] == "0.334"
    assert rows[-1]["acc"] == "" and rows[-1]["note"]
    assert "(5 episodes)" not in markdown  # every cell ran on the table's episodes

    # A cell from a run on fewer episodes (merged into a bigger table) names its count.
    bigger = table.format_markdown(cells, replace(config, episodes=50))
    assert bigger.count("(5 episodes)") == len(ran)


def test_cli_table_prints_the_markdown_it_writes(tmp_path):
    out = tmp_path / "table.md"
    result = CliRunner().invoke(main, ["table", "maze2d", "-n", "3", "--methods", "markov", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert result.stdout == out.read_text()
    assert (tmp_path / "table.csv").read_text().count("\n") == 1 + len(MAZE2D_SETTINGS)


def test_cli_table_bad_input_fails_before_any_work(tmp_path):
    runner = CliRunner()
    for args in (
        ["table", "maze2d", "--methods", "markov,nonsense", "--out", str(tmp_path / "t.md")],
        ["table", "maze2d", "--methods", "markov", "--out", str(tmp_path / "t.txt")],
        ["table", "maze2d", "--methods", "markov", "--out", str(tmp_path / "missing" / "t.md")],
    ):
        result = runner.invoke(main, args)
        assert result.exit_code == 2, (args, result.output)
        assert result.stdout == "" and result.stderr.count("\n") == 1
    assert list(tmp_path.iterdir()) == []
