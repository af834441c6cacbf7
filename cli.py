"""The `anl` command line: argument parsing and printing only.

Every command calls one function of `anl_ti` that does the work. Results go to
stdout as one line (or one JSON object with --json); errors go to stderr as one
line with exit code 2.
"""
import contextlib
import errno
import functools
import math
import os
import signal
import sys
from pathlib import Path

import click

from anl_ti import limits
from anl_ti.conventions import LIGHTS, PERCEPTIONS
from anl_ti.datasets import TEST_SET_SIZE
from anl_ti.envs.registry import DEFAULT_EVAL_ENV, ENV_NAMES, TRANSFERS, env_spec
from anl_ti.errors import AnlError

USAGE_ERROR = 2
CLOSED_PIPE = 1  # what click returns for a closed stdout; nothing is printed
SIGNAL_EXIT_BASE = 128  # a run stopped by a signal exits 128 + its number, as a shell reports it (SIGINT 130, SIGTERM 143)


class _FiniteFloat(click.FloatRange):
    """A FloatRange that also refuses nan (which passes every comparison with a bound)."""

    name = "finite float"

    def convert(self, value, param, ctx):
        number = super().convert(value, param, ctx)
        if not math.isfinite(number):
            self.fail(f"{value!r} is not a finite number", param, ctx)
        return number


class _OddSize(click.IntRange):
    """A map size: odd, in a range."""

    name = "odd integer"

    def convert(self, value, param, ctx):
        number = super().convert(value, param, ctx)
        if number % 2 == 0:
            self.fail(f"{number} is even; maze sizes are odd", param, ctx)
        return number


SEED = click.IntRange(0, limits.SEED_MAX)
MAZE_SIZE = _OddSize(limits.MAZE_SIZE_MIN, limits.MAZE_SIZE_MAX)
TRAIN_SIZE = _OddSize(limits.TRAIN_SIZE_MIN, limits.MAZE_SIZE_MAX)
EPISODE_LENGTH = click.IntRange(1, limits.EPISODE_LENGTH_MAX)
TEST_EPISODES = click.IntRange(1, TEST_SET_SIZE)  # episodes drawn from a shipped test set
POSITIVE = click.IntRange(min=1)
MINUTES = _FiniteFloat(0, limits.MINUTES_MAX, min_open=True)


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _release_stdout() -> None:
    """Point stdout at /dev/null, so that the interpreter's last flush of a dead stdout stays silent."""
    try:
        sys.stdout.flush()
    except (OSError, ValueError):
        pass
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):  # not a real file (CliRunner's stream)
        pass


def _output_failed(exc: OSError) -> int:
    """stdout could not be written: silent for a closed pipe (as Unix tools are), one line otherwise."""
    _release_stdout()
    if exc.errno == errno.EPIPE:
        return CLOSED_PIPE
    where = f"{exc.filename}: " if exc.filename else ""
    click.echo(f"anl: error: {where}cannot write the output ({exc.strerror or exc})", err=True)
    return USAGE_ERROR


class _Anl(click.Group):
    """The `anl` group: every error is one line on stderr with exit code 2, click's usage errors
    included; a full device is one line too, and a closed pipe ends silently."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        try:
            code = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
            code = code if isinstance(code, int) else 0  # click.Exit gives its code, a command None
        except click.UsageError as exc:
            hint = f" (see '{exc.ctx.command_path} --help')" if exc.ctx is not None else ""
            click.echo(f"anl: error: {_one_line(exc.format_message())}{hint}", err=True)
            code = USAGE_ERROR
        except click.ClickException as exc:
            click.echo(f"anl: error: {_one_line(exc.format_message())}", err=True)
            code = USAGE_ERROR
        except click.Abort:
            click.echo("Aborted!", err=True)
            code = 1
        except SystemExit as exc:
            code = exc.code
        except OSError as exc:
            code = _output_failed(exc)
        for stream in (sys.stdout, sys.__stdout__):  # click may have wrapped the real one after a closed pipe
            try:
                stream.flush()
            except OSError as exc:
                code = _output_failed(exc)
            except (ValueError, AttributeError):  # already closed, or none
                pass
        sys.exit(code)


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
    click.echo(limits.to_json(result) if as_json else line)


def _figure(value, spec: str) -> str:
    """A figure for the one-line output; `-` where it does not exist (None, NaN)."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return format(value, spec)


@contextlib.contextmanager
def _progress_bar(length: int, label: str, as_json: bool):
    """Yield a callback that advances a bar on stderr (only on a terminal, never with --json)."""
    if as_json or not sys.stderr.isatty():
        yield None
        return
    with click.progressbar(length=length, label=label, file=sys.stderr) as bar:
        yield bar.update


@click.group(cls=_Anl, context_settings={"help_option_names": ["-h", "--help"]})
def main():
    """Active Neural Localization: simulators, baselines, training, evaluation."""


@main.command()
@click.argument("env", type=click.Choice(["maze2d"]))
@click.option("-m", "size", type=MAZE_SIZE, default=7, show_default=True, help="map size (odd)")
@click.option("-n", "count", type=POSITIVE, default=1000, show_default=True,
              help="number of mazes (as many as fit in the available memory)")
@click.option("--generator", type=click.Choice(["eller", "kruskal"]), default="eller", show_default=True)
@click.option("--seed", type=SEED, default=0, show_default=True)
@click.option("-o", "output", type=click.Path(dir_okay=False), required=True, help="output .npy file")
@_fails_cleanly
def mazes(env, size, count, generator, seed, output):
    """Write a set of seeded mazes in the original release's format."""
    limits.check_memory(limits.maze_set_bytes(size, count), f"{count} mazes of {size}x{size}")
    limits.check_output_path(output, "maze file")
    from anl_ti.maze import generate_maze_set, save_maze_set

    maze_set = generate_maze_set(size, count, generator, seed)
    save_maze_set(maze_set, output)
    click.echo(f"{env} m={size} n={count} generator={generator} seed={seed} -> {output}")


def _first_person_figures(result: dict) -> str:
    return (f"method={result['method']} perception={result['perception']} setting={result['setting']} "
            f"episodes={result['episodes']} acc={result['acc']:.3f} acc_within1={result['acc_within1']:.3f} "
            f"entropy={result['mean_entropy_final']:.2f} time={result['seconds']:.2f}s")


def _maze2d_figures(result: dict) -> str:
    ceiling = f" ceiling={_figure(result['ceiling'], '.4f')}" if "ceiling" in result else ""
    return (f"method={result['method']} episodes={result['episodes']} acc={result['acc']:.3f} "
            f"acc_argmax={result['acc_argmax']:.3f} steps={_figure(result['mean_steps'], '.2f')} "
            f"time={result['seconds']:.2f}s{ceiling}")


def _format_eval_line(result: dict) -> str:
    """The env, the fields its spec names (`line_fields`), then the figures of its kind."""
    spec = env_spec(result["env"])
    heading = " ".join([result["env"], *(f"{name}={result[name]}" for name in spec.line_fields)])
    figures = _first_person_figures(result) if spec.first_person else _maze2d_figures(result)
    return f"{heading} {figures}"


@main.command(name="eval")
@click.argument("env", type=click.Choice(ENV_NAMES), required=False, default=DEFAULT_EVAL_ENV)
@click.option("-m", "size", type=MAZE_SIZE, default=None, help="map size (odd; maze2d, default 7)")
@click.option("-l", "episode_length", type=EPISODE_LENGTH, default=None,
              help="episode length (actions; default 15 in maze2d, 30 in maze3d)")
@click.option("--method", default="anl", show_default=True,
              help="anl (the shipped checkpoint), markov, aml-fast, aml-slow, aml, optimal (maze2d), "
                   "explore (3D: scripted explore then turn)")
@click.option("--landmarks", type=click.Choice(["0", "5", "10"]), default=None,
              help="maze3d: landmark faces per maze (default 5)")
@click.option("--unseen-textures", is_flag=True, help="maze3d: every texture of the test worlds from the unseen split")
@click.option("--lights", type=click.Choice(LIGHTS), default=None,
              help="office: the test frames lit with the lights on (default) or off; the map is always known lit")
@click.option("--perception", type=click.Choice(PERCEPTIONS), default=None,
              help="maze3d, office: the perceptual model (default scan, the paper's setting: the baselines see through "
                   "it, and --method anl runs the shipped policy through it; render-lcn runs the known-world ones)")
@click.option("--mazes", "mazes_file", type=str, default=None,
              help="maze file (default: the shipped test set; maze3d: 19x19 designs, textured as the shipped ones)")
@click.option("--checkpoint", type=str, default=None,
              help="policy checkpoint (--method anl; default the shipped one of the setting: maze3d "
                   "checkpoints/maze3d-k10-scan.pt for every K, the office that Maze3D policy transferred, no "
                   "office-trained scan policy being shipped); in maze3d also the weights of --perception learned")
@click.option("--lookahead", type=click.IntRange(1, limits.LOOKAHEAD_MAX), default=None, help="AML n_l: planned sequence length (--method aml)")
@click.option("--greedy", type=click.IntRange(1, limits.LOOKAHEAD_MAX), default=None, help="AML n_g: actions taken per plan (--method aml)")
@click.option("--max-states", type=click.IntRange(1, limits.MAX_STATES_MAX), default=None, help="AML n_m: plan once at most this many states (--method aml)")
@click.option("--ties", type=click.Choice(["lookahead", "random"]), default=None,
              help="AML tie-break: one action further, then random (default), or random only (--method aml)")
@click.option("-n", "episodes", type=POSITIVE, default=1000, show_default=True, help="episodes (at most the maze set's)")
@click.option("--seed", type=SEED, default=0, show_default=True)
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
@_fails_cleanly
def evaluate(env, size, episode_length, method, landmarks, unseen_textures, lights, perception, mazes_file, checkpoint,
             lookahead, greedy, max_states, ties, episodes, seed, as_json):
    """Evaluate a localization method on a maze set (default env: maze3d, as in `anl eval --unseen-textures`; in 3D
    the paper's setting, through scan, unless --perception says otherwise)."""
    from anl_ti.evaluate import eval_request

    request = eval_request(
        env, size, episode_length, method, landmarks=None if landmarks is None else int(landmarks),
        unseen_textures=unseen_textures, lights=lights, perception=perception, checkpoint=checkpoint,
        worlds_file=mazes_file, episodes=episodes, seed=seed, lookahead=lookahead, greedy=greedy,
        max_states=max_states, ties=ties,
    )
    memory = limits.eval_bytes(request.size, request.episode_length, episodes)
    if method == "aml":
        memory += limits.aml_plan_bytes(lookahead or 1, max_states or 1, request.size)
    _run_and_print(request, memory, as_json, _format_eval_line)


def _run_and_print(request, memory: int, as_json: bool, format_line, heading: dict | None = None) -> None:
    """Check the memory an evaluation needs, run it with a progress bar, print its result after `heading`."""
    from anl_ti.evaluate import run_eval

    limits.check_memory(memory, f"eval {request.env} m={request.size} l={request.episode_length}")
    with _progress_bar(request.episodes * request.episode_length, "eval", as_json) as advance:
        result = {**(heading or {}), **run_eval(request, advance)}
    _print_result(result, as_json, format_line(result))


def _format_transfer_line(result: dict) -> str:
    return (f"{result['transfer']} lights={result['lights']} checkpoint={result['checkpoint']} "
            f"{_first_person_figures(result)}")


@main.command()
@click.argument("transfer", type=click.Choice(tuple(TRANSFERS)))
@click.option("--checkpoint", type=str, default=None,
              help="a Maze3D ANL checkpoint (default: the shipped checkpoints/maze3d-k10-scan.pt, the paper's "
                   "setting; checkpoints/maze3d-k10-render-lcn.pt is the known world's)")
@click.option("--lights", type=click.Choice(LIGHTS), default="on", show_default=True,
              help="the office's test frames lit with the lights on or off (its map is always known lit)")
@click.option("-n", "episodes", type=POSITIVE, default=1000, show_default=True, help="episodes (at most 1000)")
@click.option("--fine-tune", "fine_tune_minutes", type=MINUTES, default=None,
              help="also train the model on the office (lights on) for these minutes and report both figures")
@click.option("-o", "output", type=click.Path(dir_okay=False), default=None,
              help="--fine-tune: the fine-tuned office checkpoint (default: office-from-maze3d.pt here; refused if it exists)")
@click.option("-j", "workers", type=click.IntRange(1, limits.WORKERS_MAX), default=None,
              help="--fine-tune: worker processes (default 2)")
@click.option("--envs", "envs_per_worker", type=POSITIVE, default=None, help="--fine-tune: environments per worker (default 32)")
@click.option("--validation", "validation_episodes", type=click.IntRange(1, limits.VALIDATION_MAX), default=None,
              help="--fine-tune: validation episodes (default 100)")
@click.option("--seed", type=SEED, default=0, show_default=True)
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
@_fails_cleanly
def transfer(transfer, checkpoint, lights, episodes, fine_tune_minutes, output, workers, envs_per_worker,
             validation_episodes, seed, as_json):
    """Evaluate a Maze3D ANL checkpoint on the office without fine-tuning (and, with --fine-tune, after it)."""
    from anl_ti.evaluate import transfer_request

    request = transfer_request(transfer, checkpoint, lights, episodes=episodes, seed=seed)
    memory = limits.eval_bytes(request.size, request.episode_length, episodes)
    heading = {"transfer": transfer, "checkpoint": request.checkpoint}
    if fine_tune_minutes is None:
        if any(value is not None for value in (output, workers, envs_per_worker, validation_episodes)):
            raise AnlError("-o, -j, --envs and --validation are for --fine-tune")
        _run_and_print(request, memory, as_json, _format_transfer_line, heading)
        return
    from anl_ti.train.fine_tune import fine_tune_transfer

    limits.check_memory(memory, f"eval office m={request.size} l={request.episode_length}")
    result = fine_tune_transfer(request, fine_tune_minutes, output, workers, envs_per_worker, validation_episodes,
                                None if as_json else _training_reporter())
    before = {**heading, **result["before"]}
    after, training = result["after"], result["training"]
    line = (f"{_format_transfer_line(before)} fine-tuned {fine_tune_minutes:g} min ({training['steps']} steps): "
            f"acc={after['acc']:.3f} acc_within1={after['acc_within1']:.3f} -> {training['output']}")
    _print_result({**before, "fine_tune_minutes": fine_tune_minutes, "fine_tuned": after, "training": training},
                  as_json, line)


@main.command()
@click.argument("env", type=click.Choice(ENV_NAMES))
@click.option("-n", "episodes", type=TEST_EPISODES, default=1000, show_default=True,
              help="episodes per cell (maze3d, office: AML rows on the first 100 at most, AML costing seconds an "
                   "episode on 2 cores; a few dozen, or fewer rows, for a quick look)")
@click.option("--methods", type=str, default=None,
              help="comma-separated rows, each once (default: all this checkout can run)")
@click.option("--method", "method_names", multiple=True,
              help="a row (repeatable; after the rows of --methods); maze3d and office rows are METHOD:PERCEPTION "
                   "(METHOD markov, aml-fast, aml-slow, explore, anl, office also transfer; PERCEPTION scan, hog, "
                   "render, render-lcn, learned; maze3d: a bare baseline gives its default rows; a bare anl or "
                   "transfer sees through scan)")
@click.option("--landmarks", type=click.Choice(["0", "5", "10"]), multiple=True,
              help="maze3d: only the columns of these landmark counts (repeatable; default all)")
@click.option("--textures", type=click.Choice(["seen", "unseen"]), multiple=True,
              help="maze3d: only the columns of these texture splits (repeatable; default both)")
@click.option("--seed", type=SEED, default=0, show_default=True)
@click.option("--out", "output", type=click.Path(dir_okay=False), default=None,
              show_default="maze2d-table.md, maze3d-table.md, office-table.md",
              help="Markdown file; the CSV goes beside it")
@_fails_cleanly
def table(env, episodes, methods, method_names, landmarks, textures, seed, output):
    """Every method on every setting, beside the paper's Table 1 (maze2d) or Table 2 (maze3d, office); printed,
    and written as Markdown and CSV."""
    from anl_ti.results_table import check_output, table_request

    names = None
    if methods is not None or method_names:
        names = tuple(name.strip() for name in (methods or "").split(",") if name.strip()) + tuple(method_names)
    kind, config = table_request(env, names, episodes, seed, {"landmarks": landmarks, "textures": textures})
    output = output or kind.DEFAULT_OUTPUT
    check_output(output)
    cells = kind.run_table(config, lambda cell: click.echo(kind.cell_line(cell), err=True))
    csv_path = kind.write_table(cells, config, output)
    # What was written, not a second formatting: the intro's load average changes between the two.
    click.echo(Path(output).read_text(), nl=False)
    click.echo(f"-> {output}, {csv_path}", err=True)


@main.group()
def render():
    """Pictures: a Maze3D or office sheet, or one episode of a method as a sheet, a video or a GIF."""


@render.command(name="maze3d")
@click.option("--seed", type=SEED, default=0, show_default=True)
@click.option("--landmarks", type=click.Choice(["0", "5", "10"]), default="10", show_default=True,
              help="landmark faces per maze")
@click.option("--unseen-textures", is_flag=True,
              help="every texture (wall, floor, ceiling, landmarks) from the unseen split")
@click.option("-o", "output", type=click.Path(dir_okay=False), required=True, help="output .png file")
@_fails_cleanly
def render_maze3d(seed, landmarks, unseen_textures, output):
    """Write a sheet: the top-down map and first-person frames at a few poses."""
    if Path(output).suffix.lower() != ".png":
        raise AnlError(f"{output}: the sheet is written as PNG; give a .png file name")
    limits.check_output_path(output, "sheet")
    from anl_ti.render.sheet import SheetConfig, write_sheet

    textures = "unseen" if unseen_textures else "seen"
    write_sheet(SheetConfig(seed=seed, landmarks=int(landmarks), textures=textures), output)
    click.echo(f"maze3d seed={seed} landmarks={landmarks} textures={textures} -> {output}")


@render.command(name="office")
@click.option("--lights", type=click.Choice(LIGHTS), default=None,
              help="frames with the lights on or off only (default: both, side by side)")
@click.option("-o", "output", type=click.Path(dir_okay=False), required=True, help="output .png file")
@_fails_cleanly
def render_office(lights, output):
    """Write a sheet: the office's plan and first-person frames at a few poses, lights on and off."""
    if Path(output).suffix.lower() != ".png":
        raise AnlError(f"{output}: the sheet is written as PNG; give a .png file name")
    limits.check_output_path(output, "sheet")
    from anl_ti.render.office_sheet import OfficeSheetConfig, write_office_sheet

    shown = LIGHTS if lights is None else (lights,)
    result = write_office_sheet(OfficeSheetConfig(lights=shown), output)
    click.echo(f"office lights={','.join(shown)} poses={result['poses']} -> {output}")


@render.command(name="episode")
@click.argument("env", type=click.Choice(ENV_NAMES))
@click.option("-m", "size", type=MAZE_SIZE, default=None, help="map size (odd; maze2d, default 7)")
@click.option("-l", "episode_length", type=EPISODE_LENGTH, default=None,
              help="episode length (actions; default 15 in maze2d, 30 in maze3d)")
@click.option("--method", default="anl", show_default=True,
              help="anl (the shipped checkpoint), markov, aml-fast, aml-slow, aml, optimal (maze2d), "
                   "explore (3D: scripted explore then turn)")
@click.option("--landmarks", type=click.Choice(["0", "5", "10"]), default=None,
              help="maze3d: landmark faces per maze (default 5)")
@click.option("--unseen-textures", is_flag=True, help="maze3d: every texture from the unseen split")
@click.option("--perception", type=click.Choice(PERCEPTIONS), default=None,
              help="maze3d: the perceptual model (as in eval)")
@click.option("--checkpoint", type=str, default=None, help="policy checkpoint (for --method anl)")
@click.option("--seed", type=SEED, default=0, show_default=True, help="the method's seed, as in eval")
@click.option("--episode", type=click.IntRange(0, TEST_SET_SIZE - 1), default=0, show_default=True,
              help="which episode of the shipped test set")
@click.option("-o", "output", type=click.Path(dir_okay=False), required=True,
              help="FILE.png (a contact sheet of every step), FILE.mp4 (a video) or FILE.gif (an animation)")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
@_fails_cleanly
def render_episode(env, size, episode_length, method, landmarks, unseen_textures, perception, checkpoint, seed,
                   episode, output, as_json):
    """One episode of a method, a frame per step: observation, likelihood, belief before and after, the map."""
    from anl_ti.evaluate import eval_request
    from anl_ti.render.episode import EpisodeRequest, check_output, render_episode as run_render

    check_output(output)
    limits.check_output_path(output, "episode render")
    setting = eval_request(env, size, episode_length, method, landmarks=None if landmarks is None else int(landmarks),
                           unseen_textures=unseen_textures, perception=perception, checkpoint=checkpoint)
    size, episode_length = setting.size, setting.episode_length
    result = run_render(EpisodeRequest(env, size, episode_length, method, setting.checkpoint, seed, episode,
                                       setting.env_options), output)
    line = (f"{env} m={size} l={episode_length} method={method} episode={episode} seed={seed} "
            f"frames={result['frames']} acc={result['acc']} max_belief={result['max_belief']:.3f} -> {output}")
    _print_result(result, as_json, line)


@main.command()
@click.argument("logs", nargs=-1, required=True, type=str)
@click.option("-o", "output", type=click.Path(dir_okay=False), required=True, help="output .png file")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
@_fails_cleanly
def plot(logs, output, as_json):
    """Training curves of one or more CSV logs of `anl train` on one figure (needs the plots extra)."""
    limits.check_output_path(output, "figure")
    from anl_ti.render.curves import write_curves

    result = write_curves(list(logs), output)
    best = " ".join(f"{run['log']}: best_val={run['best_validation_acc']:.3f}" for run in result["runs"])
    _print_result(result, as_json, f"{best} -> {output}")


def _format_progress(figures: dict) -> str:
    return (
        f"steps={figures['steps']} steps/s={_figure(figures['steps_per_second'], '.0f')} "
        f"train_acc={_figure(figures['train_acc'], '.3f')} best_val={_figure(figures['best_validation_acc'], '.3f')} "
        f"elapsed={figures['seconds'] / 60:.1f}min"
    )


def _training_reporter():
    """Progress on one rewritten stderr line (on a terminal); a line per validation."""
    on_terminal = sys.stderr.isatty()

    def report(kind: str, figures: dict) -> None:
        if kind == "progress" and on_terminal:
            click.echo("\r" + _format_progress(figures), err=True, nl=False)
        elif kind == "validation":
            click.echo(
                ("\n" if on_terminal else "")
                + f"validation acc={figures['validation_acc']:.3f} best={figures['best_validation_acc']:.3f} "
                f"steps={figures['steps']} steps/s={_figure(figures['steps_per_second'], '.0f')} "
                f"elapsed={figures['seconds'] / 60:.1f}min",
                err=True,
            )

    return report


@main.command()
@click.argument("env", type=click.Choice(ENV_NAMES))
@click.option("-m", "size", type=TRAIN_SIZE, default=None,
              help="map size (odd; maze2d, default 7; 5x5 has too few designs to hold out a validation set)")
@click.option("-l", "episode_length", type=EPISODE_LENGTH, default=None,
              help="episode length (actions; default 15 in maze2d, 30 in maze3d)")
@click.option("--landmarks", type=click.Choice(["0", "5", "10"]), default=None,
              help="maze3d: landmark faces per training maze (default 5)")
@click.option("--perception", type=click.Choice(PERCEPTIONS), default=None,
              help="maze3d, office: what the policy sees through: scan (the paper's setting: a depth scan read from "
                   "the frame by the shipped network, matched against the map design; default), render-lcn (the "
                   "views at every state of the known world, contrast-normalised), render (the same, plain), learned "
                   "(the CNN, trained end to end), hog")
@click.option("--lighting", type=click.Choice(["on", "random"]), default=None,
              help="maze3d: the training frames lit normally (on, default) or by a lighting drawn per episode "
                   "(random: ambient level, point lights on or off, intensity); memory images stay lit")
@click.option("--init", "init_policy", type=click.Path(dir_okay=False), default=None,
              help="start the model from this checkpoint's best (of this kind and architecture, e.g. a shipped one), "
                   "validated first as the best to beat; not with --resume")
@click.option("--init-perception", type=str, default=None,
              help="maze3d, office, --perception learned or scan: start the perception's network from this file (a "
                   "warm start, or another Maze3D checkpoint); not with --resume")
@click.option("--warmup-minutes", type=_FiniteFloat(0, limits.MINUTES_MAX), default=None,
              help="maze3d, --perception learned: minutes of the supervised warm start of the CNN before A3C, "
                   "counted in the budget (default 40 of the 180, 0 with --init-perception)")
@click.option("-j", "workers", type=click.IntRange(1, limits.WORKERS_MAX), default=2, show_default=True,
              help="worker processes")
@click.option("--envs", "envs_per_worker", type=POSITIVE, default=None,
              help="environments per worker in A3C (default 32; maze3d: sharing one world per episode; "
                   "imitation rolls out --teacher-envs)")
@click.option("--minutes", type=MINUTES, default=None, help="wall-clock budget (maze3d: default 180)")
@click.option("--steps", type=click.IntRange(1, limits.TRAIN_STEPS_MAX), default=None,
              help="environment-step budget (at least every worker's first update: a smaller one is rounded up to it)")
@click.option("--lr", "learning_rate", type=_FiniteFloat(0, limits.LEARNING_RATE_MAX, min_open=True), default=None,
              help="Adam learning rate (default 0.001; maze3d 0.0003)")
@click.option("--entropy", "entropy_weight", type=_FiniteFloat(0, limits.ENTROPY_WEIGHT_MAX), default=None,
              help="weight of the policy's entropy bonus (default 0.01; maze3d 0.1)")
@click.option("--final-reward", is_flag=True,
              help="A3C pays only the 1 of an accurate episode's end, not also the belief's max at every step (the "
                   "paper's reward, which a confidently wrong belief earns too)")
@click.option("--true-state-reward", is_flag=True,
              help="A3C pays the belief's mass at the true state at every step over the episode's length (the "
                   "simulator knows it while training), in place of its max, and the 1 of an accurate end")
@click.option("--teacher", type=str, metavar="NAME", default=None,
              help="imitate a teacher first (DAgger): optimal, the exact planner (maze2d); explore, the scripted "
                   "explore-then-turn strategy, or aml-slow, AML (Slow) planning afresh at every step, through the "
                   "perception trained through (maze3d, office)")
@click.option("--teacher-minutes", type=MINUTES, default=None, help="--teacher: minutes of imitation before A3C (default 10)")
@click.option("--teacher-envs", type=POSITIVE, default=None,
              help="--teacher: environments per imitation rollout (default 128; maze3d and the office 32, one world each)")
@click.option("--arch", type=str, metavar="NAME", default=None,
              help="maze2d: the policy's architecture, policy2d (the original layout, default) or hypotheses2d "
                   "(reads the hypotheses of most mass in their own frames)")
@click.option("--bf16", is_flag=True, help="bfloat16 autocast of the policy (faster on large maps)")
@click.option("--eval-every", "eval_every_seconds", type=_FiniteFloat(0, limits.EVAL_EVERY_MAX_SECONDS, min_open=True),
              default=None, help="seconds between validations (default 60 in maze2d, 600 in maze3d and the office)")
@click.option("--validation", "validation_episodes", type=click.IntRange(1, limits.VALIDATION_MAX), default=None,
              help="validation episodes (default 500 in maze2d, 100 in maze3d and the office)")
@click.option("-o", "output", type=click.Path(dir_okay=False), default=None,
              help="checkpoint (default in the current directory: maze2d-mM-lL.pt, maze3d-kK-PERCEPTION.pt, "
                   "office-PERCEPTION.pt; refused "
                   "if it exists without --resume); its log goes beside it as .csv")
@click.option("--resume", is_flag=True, help="continue the run saved in -o")
@click.option("--seed", type=SEED, default=0, show_default=True)
@click.option("--json", "as_json", is_flag=True, help="print one JSON object at the end")
@_fails_cleanly
def train(env, size, episode_length, landmarks, perception, lighting, init_policy, init_perception, warmup_minutes,
          workers, envs_per_worker, minutes, steps, learning_rate, entropy_weight, final_reward, true_state_reward, teacher,
          teacher_minutes, teacher_envs, arch, bf16, eval_every_seconds, validation_episodes, output, resume, seed,
          as_json):
    """Train the ANL model with A3C; the best checkpoint by validation accuracy is kept."""
    from anl_ti.train.a3c import check_training_memory, train as run_training, train_config

    config = train_config(
        env, size=size, episode_length=episode_length, landmarks=None if landmarks is None else int(landmarks),
        perception=perception, lighting=lighting, init_policy=init_policy, init_perception=init_perception,
        warmup_minutes=warmup_minutes, workers=workers, envs_per_worker=envs_per_worker, minutes=minutes, steps=steps,
        learning_rate=learning_rate, entropy_weight=entropy_weight, final_reward=final_reward,
        true_state_reward=true_state_reward,
        teacher=teacher, teacher_minutes=teacher_minutes, teacher_envs=teacher_envs, arch=arch, bf16=bf16,
        eval_every_seconds=eval_every_seconds, validation_episodes=validation_episodes, output=output, resume=resume,
        seed=seed,
    )
    size, episode_length = config.size, config.episode_length
    check_training_memory(config)
    result = run_training(config, None if as_json else _training_reporter())
    figures = {"env": env, "m": size, "l": episode_length, **result.__dict__}
    rounded = ""
    if steps is not None and config.steps != steps:
        figures["steps_budget"] = config.steps
        rounded = f" (--steps {steps} rounded up to {config.steps}, every worker's first update)"
    measured = "" if result.best_validation_episodes is None else f" (on {result.best_validation_episodes} validation episodes)"
    line = (
        f"{env} m={size} l={episode_length} steps={result.steps}{rounded} steps/s={_figure(result.steps_per_second, '.0f')} "
        f"steps/cpu-s/worker={_figure(result.steps_per_cpu_second, '.0f')} "
        f"best_val_acc={_figure(result.best_validation_acc, '.3f')}{measured} "
        f"time={result.seconds / 60:.1f}min -> {result.output}"
    )
    if result.stopped_by is None:
        _print_result(figures, as_json, line)
        return
    _print_result(figures, as_json, f"stopped by {result.stopped_by}, saved: {line}")
    sys.exit(SIGNAL_EXIT_BASE + signal.Signals[result.stopped_by])


@main.command(name="train-perception")
@click.argument("env", type=click.Choice(["maze3d", "office"]))
@click.option("--minutes", type=MINUTES, default=None, help="wall-clock budget (default 120 unless --steps)")
@click.option("--steps", type=click.IntRange(1, limits.SCAN_STEPS_MAX), default=None, help="gradient steps")
@click.option("-o", "output", type=click.Path(dir_okay=False), default=None,
              help="the best network (default ENV-depth-scan.pt); its training state and CSV log go beside it")
@click.option("--resume", is_flag=True, help="continue the run that wrote -o")
@click.option("--init", "init", type=click.Path(dir_okay=False), default=None,
              help="start from this depth-scan network (or a policy seeing through one)")
@click.option("--no-augment", is_flag=True, help="train on the seen textures as they are, frames unmirrored")
@click.option("--lr", "learning_rate", type=_FiniteFloat(0, limits.LEARNING_RATE_MAX, min_open=True), default=None,
              help="Adam learning rate (default 0.001)")
@click.option("--batch", "batch_size", type=click.IntRange(1, limits.SCAN_BATCH_MAX), default=None,
              help="frames per gradient step (default 128)")
@click.option("--validate-every", type=click.IntRange(1, limits.SCAN_STEPS_MAX), default=None,
              help="gradient steps between validations, each one saving the state (default 500)")
@click.option("--worlds", type=click.IntRange(1, limits.SCAN_WORLDS_MAX), default=None,
              help="worlds per chunk of data (default 8)")
@click.option("--frames-per-world", type=click.IntRange(1, limits.SCAN_BATCH_MAX), default=None,
              help="frames of each world in a chunk (default 128)")
@click.option("--furnished", type=_FiniteFloat(0, 1), default=None,
              help="maze3d: the share of training mazes with random furniture, blocks lower than the walls (default 0)")
@click.option("--seed", type=SEED, default=0, show_default=True)
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
@_fails_cleanly
def train_perception(env, minutes, steps, output, resume, init, no_augment, learning_rate, batch_size, validate_every,
                     worlds, frames_per_world, furnished, seed, as_json):
    """Train the scan perception's depth-scan network, supervised on the simulator's exact depths (maze3d: on the
    training designs; office: on the office plan, lit at random)."""
    from anl_ti.train.depth_scan import DEFAULT_MINUTES, ScanTrainingConfig, run_scan_training

    given = {name: value for name, value in (("learning_rate", learning_rate), ("batch_size", batch_size),
                                             ("validate_every", validate_every), ("worlds", worlds),
                                             ("frames_per_world", frames_per_world), ("furnished", furnished))
             if value is not None}
    config = ScanTrainingConfig(env=env, minutes=DEFAULT_MINUTES if minutes is None and steps is None else minutes,
                                steps=steps, augment=not no_augment, seed=seed, **given)
    output = output or f"{env}-depth-scan.pt"
    command = " ".join(["anl", *sys.argv[1:]])
    report = None if as_json else (lambda f: click.echo(
        f"validation nll={f['nll']:.3f} log_depth_error={f['log_depth_error']:.3f} "
        f"held_out_log_depth_error={f['held_out_log_depth_error']:.3f} steps={f['steps']} "
        f"elapsed={f['seconds'] / 60:.1f}min", err=True))
    result = run_scan_training(config, output, resume, command, report, init)
    line = (f"{env} perception=scan steps={result['steps']} nll={result['nll']:.3f} "
            f"log_depth_error={result['log_depth_error']:.3f} time={result['seconds'] / 60:.1f}min -> {output}")
    _print_result(result, as_json, line)


def _distributed_reporter():
    """Rank 0's progress, a line each (a launcher's log is no terminal to rewrite a line on), and a line per
    validation as `anl train` prints it."""
    validation = _training_reporter()

    def report(kind: str, figures: dict) -> None:
        if kind == "progress":
            click.echo(f"{figures['phase']}: {_format_progress(figures)}", err=True)
        else:
            validation(kind, figures)

    return report


@_fails_cleanly
def _train_distributed(env, landmarks, device, rank_timeout, as_json, **options):
    """Train the ANL model on every rank of a torchrun launch (anl_ti.train.distributed); run it as
    torchrun --standalone --nproc-per-node P -m anl_ti.train.distributed ENV [the options of anl train]."""
    from anl_ti.train.a3c import train_config
    from anl_ti.train.distributed import train_distributed
    from anl_ti.train.ranks import RankLost, rank_from_env

    rank = rank_from_env(device, rank_timeout)
    try:
        config = train_config(env, landmarks=None if landmarks is None else int(landmarks), workers=rank.world_size,
                              **options)
        limits.check_memory(limits.training_bytes(config.size, config.episode_length, 1, config.envs_per_worker),
                            f"training m={config.size} with {config.envs_per_worker} environments a rank")
        limits.check_memory(limits.eval_bytes(config.size, config.episode_length, config.validation_episodes),
                            f"{config.validation_episodes} validation episodes")
    except AnlError:
        if rank.rank == 0:
            raise
        sys.exit(USAGE_ERROR)  # every rank refuses alike; rank 0 says why
    try:
        result = train_distributed(config, rank, None if as_json or rank.rank else _distributed_reporter())
    except RankLost as exc:
        if exc.speaks:
            click.echo(f"anl: error: {exc}", err=True)
        sys.exit(USAGE_ERROR)
    if rank.rank != 0:
        return
    figures = {"env": env, "m": config.size, "l": config.episode_length, **result.__dict__}
    measured = "" if result.best_validation_episodes is None else f" (on {result.best_validation_episodes} validation episodes)"
    seconds = result.allreduce_seconds_per_update
    line = (
        f"{env} m={config.size} l={config.episode_length} ranks={result.ranks} ({result.backend}) steps={result.steps} "
        f"steps/s={_figure(result.steps_per_second, '.0f')} steps/cpu-s/rank={_figure(result.steps_per_cpu_second, '.0f')} "
        f"best_val_acc={_figure(result.best_validation_acc, '.3f')}"
        f"{measured} all-reduce={result.allreduce_bytes / 1024:.0f} KiB "
        f"{'-' if seconds is None else f'{seconds * 1000:.1f}'} ms/update time={result.seconds / 60:.1f}min "
        f"-> {result.output}"
    )
    _print_result(figures, as_json, line)


# `python -m anl_ti.train.distributed`: anl train's options (less -j: torchrun's --nproc-per-node sets the
# processes), the device and the ranks' time-out.
train_distributed_command = click.Command(
    "anl_ti.train.distributed", callback=_train_distributed, help=_train_distributed.__doc__,
    context_settings=main.context_settings,
    params=[param for param in train.params if param.name != "workers"] + [
        click.Option(["--device"], type=click.Choice(["cpu", "cuda"]), default="cpu", show_default=True,
                     help="cpu: gloo; cuda: NCCL, the gradients all-reduced through this rank's GPU"),
        click.Option(["--rank-timeout"], type=_FiniteFloat(0, limits.RANK_TIMEOUT_MAX_S, min_open=True),
                     default=limits.RANK_TIMEOUT_DEFAULT_S, show_default=True,
                     help="seconds a rank waits for the others in a collective (longer than a validation); "
                          "a dead rank is named at once"),
    ],
)


def train_distributed_main() -> None:
    """The entry point of `torchrun ... -m anl_ti.train.distributed`, with anl's one-line errors."""
    main.add_command(train_distributed_command)  # not one of `anl`'s commands: only this entry point adds it
    main([train_distributed_command.name, *sys.argv[1:]], prog_name="torchrun ... -m")


@main.group()
def bench():
    """Speed benchmarks, each against a reference run side by side."""


def _format_filter_bench(result: dict) -> str:
    lines = []
    for row in result["markov"]:
        original = f" x{row['ratio_to_original']:.0f} original" if row["ratio_to_original"] is not None else ""
        lines.append(
            f"markov m={row['m']} l={row['l']} steps/s={row['steps_per_second']:.0f} "
            f"reference={row['reference_steps_per_second']:.0f} x{row['ratio_to_reference']:.1f}{original}"
        )
    update = result["belief_update"]
    lines.append(
        f"belief update B={update['batch']} {update['grid']}x{update['grid']}: {update['ns_per_cell']:.2f} ns/cell, "
        f"torch copy {update['copy_ns_per_cell']:.2f} ns/cell, x{update['ratio_to_copy']:.1f} the floor; "
        f"the env's own step (motion, depth) {update['env_step_ns_per_cell']:.2f} ns/cell"
    )
    return "\n".join(lines)


@bench.command(name="filter")
@click.option("-n", "episodes", type=TEST_EPISODES, default=1000, show_default=True, help="episodes per setting")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
@_fails_cleanly
def bench_filter(episodes, as_json):
    """Markov-evaluation steps/s per setting, and the belief update against a memory copy."""
    from anl_ti.bench.filter import FilterBenchConfig, bench_filter as run_bench

    result = run_bench(FilterBenchConfig(episodes=episodes))
    _print_result(result, as_json, _format_filter_bench(result))


def _format_filter3d_bench(result: dict) -> str:
    return "\n".join(
        f"filter3d B={row['batch']}: FORWARD {row['forward_ms']:.2f} ms, mixed actions {row['mixed_ms']:.2f} ms, "
        f"torch copy {row['copy_ms']:.2f} ms: x{row['forward_ratio_to_copy']:.1f} / x{row['mixed_ratio_to_copy']:.1f} "
        f"the floor (a Taichi multiply alone: {row['taichi_stream_ms']:.2f} ms, x{row['taichi_stream_ratio_to_copy']:.1f}); "
        f"prepare {row['prepare_seconds_per_world'] * 1e3:.1f} ms/world"
        for row in result["filter3d"]
    )


@bench.command(name="filter3d")
@click.option("--batch", "batches", type=click.IntRange(1, limits.FILTER3D_BATCH_MAX), multiple=True,
              help="environments per step (repeatable; default 64, 256)")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
@_fails_cleanly
def bench_filter3d(batches, as_json):
    """The fused Maze3D filter step against a torch memory copy of the belief."""
    from anl_ti.bench.filter3d import DEFAULT_BATCHES, Filter3DBenchConfig, bench_filter3d as run_bench

    result = run_bench(Filter3DBenchConfig(batches=tuple(batches) or DEFAULT_BATCHES))
    _print_result(result, as_json, _format_filter3d_bench(result))


def _format_eval3d_bench(result: dict) -> str:
    return "\n".join(
        f"eval3d {result['method']} {row['perception']} K={result['landmarks']} {result['episodes']} episodes in "
        f"{result['worlds']} worlds: batched B={row['batched']['batch']} {row['batched']['episodes_per_second']:.2f} "
        f"episodes/s, loop B={row['loop']['batch']} {row['loop']['episodes_per_second']:.2f} episodes/s, "
        f"x{row['ratio']:.1f} (acc {row['batched']['acc']:.3f} / {row['loop']['acc']:.3f}; {result['threads']} threads)"
        for row in result["eval3d"]
    )


@bench.command(name="eval3d")
@click.option("--perception", "perceptions", type=click.Choice(PERCEPTIONS), multiple=True,
              help="perceptual model (repeatable; default hog, render; scan: the shipped depth network; learned: the "
                   "committed warm start's CNN)")
@click.option("--worlds", type=POSITIVE, default=2, show_default=True, help="test worlds the episodes run in (at most 20)")
@click.option("--episodes-per-world", type=POSITIVE, default=3, show_default=True,
              help="the first episodes of each world (at most 50)")
@click.option("--landmarks", type=click.Choice(["0", "5", "10"]), default="10", show_default=True)
@click.option("--method", type=click.Choice(["markov", "aml-fast", "aml-slow"]), default="markov", show_default=True)
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
@_fails_cleanly
def bench_eval3d(perceptions, worlds, episodes_per_world, landmarks, method, as_json):
    """Maze3D evaluation episodes/s: B environments at once against one at a time, on the same episodes."""
    from anl_ti.bench.eval3d import DEFAULT_PERCEPTIONS, Eval3DBenchConfig, bench_eval3d as run_bench, check_config

    config = Eval3DBenchConfig(perceptions=tuple(perceptions) or DEFAULT_PERCEPTIONS, worlds=worlds,
                               episodes_per_world=episodes_per_world, landmarks=int(landmarks), method=method)
    check_config(config)
    result = run_bench(config)
    _print_result(result, as_json, _format_eval3d_bench(result))


def _format_support_bench(result: dict) -> str:
    support, whole = result["support"], result["whole"]
    return (
        f"support {result['method']} {result['perception']} K={result['landmarks']} {result['episodes']} episodes in "
        f"{result['worlds']} worlds: likelihood on the support {support['likelihood_seconds']:.1f} s, whole "
        f"{whole['likelihood_seconds']:.1f} s, x{result['likelihood_ratio']:.1f}; evaluation {support['seconds']:.1f} s "
        f"/ {whole['seconds']:.1f} s, x{result['ratio']:.2f} (acc {support['acc']:.3f} / {whole['acc']:.3f}; "
        f"{result['threads']} threads)"
    )


@bench.command(name="support")
@click.option("--worlds", type=POSITIVE, default=2, show_default=True, help="test worlds the episodes run in (at most 20)")
@click.option("--episodes-per-world", type=POSITIVE, default=50, show_default=True,
              help="the first episodes of each world (at most 50)")
@click.option("--landmarks", type=click.Choice(["0", "5", "10"]), default="10", show_default=True)
@click.option("--method", type=click.Choice(["anl", "markov"]), default="anl", show_default=True,
              help="anl: the shipped render-lcn checkpoint of --landmarks (checkpoints/maze3d-kK-render-lcn.pt)")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
@_fails_cleanly
def bench_support(worlds, episodes_per_world, landmarks, method, as_json):
    """Maze3D render-lcn: the likelihood on the predicted belief's support against the whole likelihood."""
    from anl_ti.bench.support import SupportBenchConfig, bench_support as run_bench, check_config

    config = SupportBenchConfig(worlds=worlds, episodes_per_world=episodes_per_world, landmarks=int(landmarks),
                                method=method)
    check_config(config)
    result = run_bench(config)
    _print_result(result, as_json, _format_support_bench(result))


def _format_render_bench(result: dict) -> str:
    lines = [
        f"render B={row['batch']}: taichi {row['taichi_frames_per_second']:.0f} frames/s, "
        f"numpy reference {row['reference_frames_per_second']:.0f} frames/s, x{row['ratio']:.0f} "
        f"({result['threads']} threads)"
        for row in result["render"]
    ]
    if "office" in result:
        office = result["office"]
        lines.append(f"render office B={office['batch']} ({office['lights']} lights): "
                     f"{office['office_frames_per_second']:.0f} frames/s, maze3d {office['maze3d_frames_per_second']:.0f} "
                     f"frames/s, x{office['ratio_to_maze3d']:.2f} maze3d")
    return "\n".join(lines)


@bench.command(name="render")
@click.option("--batch", "batches", type=click.IntRange(1, limits.RENDER_BATCH_MAX), multiple=True,
              help="frames per launch (repeatable; default 1, 64, 1024)")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
@_fails_cleanly
def bench_render(batches, as_json):
    """Frames/s of the Taichi ray caster and of the NumPy reference, side by side."""
    for batch in batches:
        limits.check_memory(limits.frames_bytes(batch), f"a batch of {batch} frames")
    from anl_ti.bench.render import DEFAULT_BATCHES, RenderBenchConfig, bench_render as run_bench

    result = run_bench(RenderBenchConfig(batches=tuple(batches) or DEFAULT_BATCHES))
    _print_result(result, as_json, _format_render_bench(result))


def _format_gym_bench(result: dict) -> str:
    return (
        f"gym {result['env']} B={result['batch']} m={result['m']} l={result['l']}: "
        f"adapter {result['adapter_steps_per_second']:.0f} steps/s x{result['ratio']:.2f}, "
        f"without copies {result['adapter_views_steps_per_second']:.0f} steps/s x{result['ratio_views']:.2f}, "
        f"plain env + updater {result['plain_steps_per_second']:.0f} steps/s (target x{result['target_ratio']:.1f})"
    )


@bench.command(name="gym")
@click.option("--batch", type=click.IntRange(1, limits.FILTER3D_BATCH_MAX), default=256, show_default=True,
              help="environments")
@click.option("-m", "size", type=MAZE_SIZE, default=7, show_default=True, help="map size (odd)")
@click.option("-l", "episode_length", type=EPISODE_LENGTH, default=15, show_default=True, help="episode length (actions)")
@click.option("-n", "episodes", type=click.IntRange(1, limits.VALIDATION_MAX), default=20, show_default=True,
              help="batched episodes per repeat")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
@_fails_cleanly
def bench_gym(batch, size, episode_length, episodes, as_json):
    """Steps/s of the vectorised Gymnasium adapter against the plain batched env + updater loop (needs the gym extra)."""
    from anl_ti.bench.gym import GymBenchConfig, bench_gym as run_bench

    result = run_bench(GymBenchConfig(batch=batch, size=size, episode_length=episode_length, episodes=episodes))
    _print_result(result, as_json, _format_gym_bench(result))


def _format_optimal_bench(result: dict) -> str:
    lines = []
    for row in result["optimal"]:
        quoted = f" x{row['ratio_to_quoted']:.1f} quoted" if row["ratio_to_quoted"] is not None else ""
        lines.append(
            f"optimal m={row['m']} l={row['l']} episodes={row['episodes']} acc={row['acc']:.4f} "
            f"ceiling={row['ceiling']:.4f} time={row['seconds']:.2f}s reference={row['reference_seconds']:.2f}s "
            f"x{row['ratio_to_reference']:.1f}{quoted}{'' if row['agree'] else ' DISAGREE'}"
        )
    lines.append(f"planner kernels compiled (or loaded) in {result['compile_seconds']:.2f}s, outside the timings")
    return "\n".join(lines)


@bench.command(name="optimal")
@click.option("-n", "episodes", type=TEST_EPISODES, default=1000, show_default=True, help="episodes per setting")
@click.option("--setting", "settings", type=(int, EPISODE_LENGTH), multiple=True,
              help="M L: a shipped test set's size (7, 15, 21) and an episode length (repeatable; default all six)")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
@_fails_cleanly
def bench_optimal(episodes, settings, as_json):
    """The exact planner against a plain-Python memoised DFS on the same test episodes."""
    from anl_ti.bench.optimal import OptimalBenchConfig, bench_optimal as run_bench
    from anl_ti.paper import MAZE2D_SETTINGS

    result = run_bench(OptimalBenchConfig(episodes=episodes, settings=tuple(settings) or MAZE2D_SETTINGS))
    _print_result(result, as_json, _format_optimal_bench(result))


if __name__ == "__main__":
    main()
