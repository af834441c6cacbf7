"""The `anl` command line: argument parsing and printing only.

Every command calls one function of `anl_ti` that does the work. Results go to
stdout as one line (or one JSON object with --json); errors go to stderr as one
line with exit code 2.
"""
import functools
import json
import sys

import click

from anl_ti.errors import AnlError

USAGE_ERROR = 2


def _fails_cleanly(command):
    """Turn an AnlError into one line on stderr and exit code 2."""

    @functools.wraps(command)
    def wrapper(*args, **kwargs):
        try:
            return command(*args, **kwargs)
        except AnlError as exc:
            click.echo(f"anl: error: {exc}", err=True)
            sys.exit(USAGE_ERROR)

    return wrapper


def _print_result(result: dict, as_json: bool, line: str) -> None:
    click.echo(json.dumps(result) if as_json else line)


def _show_progress(as_json: bool) -> bool:
    return not as_json and sys.stderr.isatty()


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
def main():
    """Active Neural Localization: simulators, baselines, training, evaluation."""


@main.command()
@click.argument("env", type=click.Choice(["maze2d"]))
@click.option("-m", "size", type=int, default=7, show_default=True, help="map size (odd)")
@click.option("-n", "count", type=int, default=1000, show_default=True, help="number of mazes")
@click.option("--generator", type=click.Choice(["eller", "kruskal"]), default="eller", show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("-o", "output", type=click.Path(dir_okay=False), required=True, help="output .npy file")
@_fails_cleanly
def mazes(env, size, count, generator, seed, output):
    """Write a set of seeded mazes in the original release's format."""
    from anl_ti.maze import generate_maze_set, save_maze_set

    maze_set = generate_maze_set(size, count, generator, seed)
    save_maze_set(maze_set, output)
    click.echo(f"{env} m={size} n={count} generator={generator} seed={seed} -> {output}")


if __name__ == "__main__":
    main()
