"""`anl table maze3d`: the baselines and ANL on the Maze3D test worlds, beside the paper's Table 2.

A row is a method seen through a perceptual model, named `METHOD:PERCEPTION` (e.g.
`markov:hog`). For `anl:PERCEPTION` the method is the shipped ANL policy of that perception,
as `anl eval maze3d --landmarks K --perception P` picks it (scan: checkpoints/maze3d-k10-scan.pt
at every K, the paper's setting; render-lcn: checkpoints/maze3d-kK-render-lcn.pt, the known
world's); a bare `anl` is `anl:scan`, the CLI's default perception, and a bare baseline
(`markov`) stands for its default rows. A column is (texture split, landmarks K). Every cell
runs as `anl eval maze3d --landmarks K [--unseen-textures] --method M --perception P` does
(`anl_ti.evaluate.eval_request`, `run_eval`), on the table's episodes, an AML row's on the
first `aml_episodes` of them (100 by default: AML costs seconds an episode). A `learned` row
takes its CNN from the shipped ANL policy through `learned` of its K where there is one, else
from the committed warm start checkpoints/training/maze3d-warmup-perception.pt. The cells,
the Markdown and the CSV come from anl_ti/results_table.py. Every row is tagged with its
information setting (anl_ti/perception/known_map.py), and the paper's figures stand only beside
rows of the paper's setting.
"""
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from anl_ti import results_table
from anl_ti.errors import AnlError
from anl_ti.envs.registry import env_spec
from anl_ti.evaluate import eval_request, run_eval
from anl_ti.methods.registry import AML_PRESETS_3D
from anl_ti.models.anl3d import LEARNED, PERCEPTION_MODULES
from anl_ti.models.checkpoint import CHECKPOINT_DIR, checkpoint_perception
from anl_ti.paper import MAZE2D_LABELS, MAZE3D_LABELS, MAZE3D_SETTINGS, MAZE3D_TABLE
from anl_ti.perception.registry import PERCEPTIONS
from anl_ti.world.maze_world import LANDMARK_COUNTS
from anl_ti.world.test_worlds import TEST_EPISODES
from anl_ti.world.textures import SPLITS

ENV = "maze3d"
CHECKPOINT_METHOD = "anl"  # a shipped ANL policy: anl:PERCEPTION runs the one trained through PERCEPTION
BASELINES = ("markov", "aml-fast", "aml-slow", "explore")
AML_METHODS = tuple(AML_PRESETS_3D)  # their cells run at most `aml_episodes` episodes: seconds an episode each
AML_EPISODES = 100  # the "Markov, AML Fast / Slow at -n 100"
ROW_SEPARATOR = ":"  # METHOD:PERCEPTION
DEFAULT_OUTPUT = "maze3d-table.md"
COLUMN_FLAGS = ("landmarks", "textures")  # `anl table maze3d --landmarks K --textures SPLIT`: only those columns
DEFAULT_ROWS = (
    # The paper's setting first: the comparison with the paper.
    "markov:scan", "aml-fast:scan", "aml-slow:scan", "anl:scan", "explore:scan",
    "markov:hog", "markov:render", "markov:learned",
    "aml-fast:hog", "aml-fast:render", "aml-slow:hog", "aml-slow:render",
    "explore:render",
    "anl:render-lcn",  # the known-world reference
)
# The supervised warm start of the perceptual CNN (checkpoints/README.md): the learned rows' weights
# where no shipped checkpoint holds a CNN.
WARM_START = CHECKPOINT_DIR / "training" / "maze3d-warmup-perception.pt"
WARM_START_NOTE = "the supervised warm start: no shipped checkpoint of these K holds a CNN"
SHIPPED_NOTE = "the shipped ANL model, policy and CNN"
PERCEPTION_LABELS = {"scan": "depth scan", "hog": "hog", "render": "render", "render-lcn": "render, contrast-normalised", LEARNED: "learned CNN"}
WITHIN_ONE = ("acc_within1", "within 1")
SETTINGS_NOTE = (
    "Settings. `paper`: the method knew what the paper's agent knows, the map design and the memory images "
    "(frames at about 6 % of the states, with their poses); only these rows are compared with the paper's figures. "
    "`known world`: it also rendered the test world's own textured views (`render`, `render-lcn`, and AML's world "
    "model, the view at each hypothesis' predicted state): a reference of what the whole textured world gives, "
    "which a real agent seldom has, with no paper figure beside it."
)
KNOWN_WORLD_NOTE = (
    "`render-lcn` renders the test world's own views, textures included (9 views of every free state, about "
    "122,000 a world), so the unseen-textures columns test no generalisation of perception through it; random "
    "actions through it (`markov:render-lcn`) already beat the paper's ANL, and the shipped known-world ANL "
    "policies imitate the scripted explore-then-turn teacher (A3C did not improve on it)."
)
RENDERED = ("render", "render-lcn")  # the perceptions that render the world's views


@dataclass(frozen=True)
class TableConfig:
    rows: tuple[str, ...] = DEFAULT_ROWS
    episodes: int = TEST_EPISODES
    seed: int = 0
    settings: tuple[tuple[str, int], ...] = MAZE3D_SETTINGS
    aml_episodes: int = AML_EPISODES  # the AML rows' cap on `episodes`


def cell_episodes(config, method: str) -> int:
    """The episodes a cell of `method` runs under a table config (`episodes`, `aml_episodes`): the first
    `aml_episodes` of the table's for AML, all of them for any other method."""
    return min(config.episodes, config.aml_episodes) if method in AML_METHODS else config.episodes


def aml_episodes_text(config, methods) -> str:
    """The intro's clause on the AML rows' episodes, where the table has some (`methods`: its rows') and the cap is
    below its episodes ("" where not)."""
    if not set(methods) & set(AML_METHODS) or config.aml_episodes >= config.episodes:
        return ""
    return f" (the AML rows on the first {config.aml_episodes} of them: AML costs seconds an episode)"


@dataclass(frozen=True)
class Cell(results_table.Cell):
    """A Maze3D cell: the row is METHOD:PERCEPTION, the column (texture split, landmarks)."""

    @property
    def method(self) -> str:
        return parse_row(self.row)[0]

    @property
    def textures(self) -> str:
        return self.column[0]

    @property
    def landmarks(self) -> int:
        return self.column[1]


def split_row(row: str, methods: tuple[str, ...], perceptions, bare: dict[str, str], others: str) -> tuple[str, str]:
    """(method, perception) of `METHOD:PERCEPTION` with METHOD one of `methods`, or of a bare name of `bare`
    (method -> its default perception); anything else refused, the refusal naming the rows and `others`."""
    if row in bare:
        return row, bare[row]
    method, separator, perception = row.partition(ROW_SEPARATOR)
    if not separator or method not in methods or perception not in perceptions:
        raise AnlError(f"unknown row '{row}' (choose METHOD{ROW_SEPARATOR}PERCEPTION with METHOD one of "
                       f"{', '.join(methods)} and PERCEPTION one of {', '.join(perceptions)}; {others})")
    return method, perception


def parse_row(row: str) -> tuple[str, str]:
    """(method, perception) of a row name; a bare `anl` sees through the CLI's default perception (scan)."""
    default = env_spec(ENV).default_perception
    return split_row(row, (*BASELINES, CHECKPOINT_METHOD), PERCEPTIONS, {CHECKPOINT_METHOD: default},
                     f"a bare METHOD for its rows; a bare {CHECKPOINT_METHOD} is "
                     f"{row_name(CHECKPOINT_METHOD, default)}")


def row_name(method: str, perception: str) -> str:
    return f"{method}{ROW_SEPARATOR}{perception}"


def expand_rows(names: tuple[str, ...]) -> tuple[str, ...]:
    """The rows asked, each by its full name: a bare baseline name stands for its default rows (e.g. markov:
    scan, hog, render, learned), a bare `anl` for anl through the default perception."""
    rows = []
    for name in names:
        if name in BASELINES:
            rows += [row for row in DEFAULT_ROWS if parse_row(row)[0] == name]
        else:
            rows.append(row_name(*parse_row(name)))
    return tuple(rows)


def check_rows(rows: tuple[str, ...], parse: Callable[[str], tuple] = parse_row) -> None:
    """Each row known to `parse` (which raises on one it does not know), none twice, at least one."""
    if not rows:
        raise AnlError("no rows given")
    for row in rows:
        parse(row)
    repeated = [row for k, row in enumerate(rows) if row in rows[:k]]
    if repeated:
        raise AnlError(f"row '{repeated[0]}' is given twice; each row once")


def check_episodes(episodes: int) -> None:
    if not 1 <= episodes <= TEST_EPISODES:
        raise AnlError(f"episodes must be between 1 and {TEST_EPISODES} (the test set's size), got {episodes}")


def select_settings(textures: tuple[str, ...] = (), landmarks: tuple[int, ...] = ()) -> tuple[tuple[str, int], ...]:
    """The paper's columns, only those of the texture splits and landmark counts given (all where none)."""
    unknown_split = [split for split in textures if split not in SPLITS]
    if unknown_split:
        raise AnlError(f"unknown texture split '{unknown_split[0]}' (choose from {', '.join(SPLITS)})")
    unknown_count = [count for count in landmarks if count not in LANDMARK_COUNTS]
    if unknown_count:
        raise AnlError(f"landmarks must be one of {', '.join(map(str, LANDMARK_COUNTS))}, got {unknown_count[0]}")
    return tuple((split, count) for split, count in MAZE3D_SETTINGS
                 if (not textures or split in textures) and (not landmarks or count in landmarks))


def table_config(names: tuple[str, ...] | None = None, episodes: int = TEST_EPISODES, seed: int = 0,
                 textures: tuple[str, ...] = (), landmarks: tuple[int, ...] = ()) -> TableConfig:
    """The table `anl table maze3d` asks for (names None: the default rows), checked before any work."""
    rows = DEFAULT_ROWS if names is None else expand_rows(names)
    check_rows(rows)
    check_episodes(episodes)
    landmarks = tuple(int(count) for count in landmarks)  # the command line gives them as text
    return TableConfig(rows=rows, episodes=episodes, seed=seed, settings=select_settings(textures, landmarks))


def cell_line(cell: Cell) -> str:
    """One cell's progress line on stderr."""
    return (f"{cell.row} textures={cell.textures} landmarks={cell.landmarks} "
            f"{results_table.done_text(cell, (WITHIN_ONE[0],))}")


def shipped_policy(landmarks: int, perception: str) -> Path:
    """The shipped ANL policy `anl:PERCEPTION` runs in a column of K landmarks, as `anl eval maze3d --landmarks K
    --perception P` picks it (scan: the one of K = 10 at every K; render-lcn: the one of K)."""
    spec = env_spec(ENV, landmarks=landmarks, perception=perception)
    return spec.shipped_policy(spec.default_size, spec.default_episode_length)


def learned_weights(landmarks: int) -> Path | None:
    """Where a learned row's CNN comes from: the shipped ANL policy through `learned` of K where there is one
    holding a CNN (anl3d), else the committed warm start; None when neither is there."""
    shipped = shipped_policy(landmarks, LEARNED)
    if shipped.is_file() and checkpoint_perception(shipped) == LEARNED:
        return shipped
    return WARM_START if WARM_START.is_file() else None


def shown_path(path: Path) -> str:
    """A checkpoint's path as the notes name it: from the repository root where it is inside."""
    try:
        return str(Path(path).resolve().relative_to(CHECKPOINT_DIR.parent))
    except ValueError:
        return str(path)


def _counts(columns: list[int]) -> str:
    return "K = " + ", ".join(str(count) for count in dict.fromkeys(columns))


class Maze3DLayout(results_table.TableLayout):
    cell_type = Cell
    title = "Maze3D: this project beside the paper"
    extras = (WITHIN_ONE,)
    key_fields = ("method", "perception", "landmarks", "textures")
    result_fields = ("setting", "episodes", "acc", "acc_within1", "mean_entropy_final", "seconds",
                     "steps_per_second", "policy", "perception_weights")
    names_setting = True

    @property
    def rows(self) -> tuple[str, ...]:
        return self.config.rows

    def intro(self) -> str:
        methods = [parse_row(row)[0] for row in self.rows]
        return (
            "Each cell, in bold: accuracy (the final belief's most likely state is the agent's cell and orientation), "
            "in brackets `acc_within1` (orientation right, cell within one of the true cell), and seconds for "
            f"{self.config.episodes} episodes{aml_episodes_text(self.config, methods)} on the 20 fixed test worlds "
            f"of the column (seed {self.config.seed}); "
            "after it, in brackets, the paper's Table 2 (accuracy; seconds per 1000 episodes), beside the rows of "
            "the paper's setting only. Columns: the test "
            "worlds' textures (seen: the training split; unseen: held out), landmarks K. "
            + results_table.machine_note()
        )

    def column_header(self, column: tuple[str, int]) -> str:
        return f"{column[0]}, K = {column[1]}"

    def row_label(self, row: str) -> str:
        method, perception = parse_row(row)
        return f"{MAZE2D_LABELS[method]}, {PERCEPTION_LABELS[perception]}"

    def paper(self, row: str, column: tuple[str, int]) -> tuple[float, float] | None:
        return MAZE3D_TABLE.get(parse_row(row)[0], {}).get(column)

    def skip_reason(self, row: str, column: tuple[str, int]) -> str | None:
        method, perception = parse_row(row)
        landmarks = column[1]
        if method == CHECKPOINT_METHOD:
            path = shipped_policy(landmarks, perception)
            return None if path.is_file() else f"no checkpoint {path.parent.name}/{path.name}"
        if perception == LEARNED and learned_weights(landmarks) is None:
            return (f"no perceptual weights for K = {landmarks} (neither an {LEARNED} "
                    f"{shown_path(shipped_policy(landmarks, LEARNED))} nor {shown_path(WARM_START)})")
        return None

    def evaluate(self, row: str, column: tuple[str, int]) -> dict:
        method, perception = parse_row(row)
        textures, landmarks = column
        policy, weights = None, None
        if method == CHECKPOINT_METHOD:
            policy = shipped_policy(landmarks, perception)
            weights = policy if perception in PERCEPTION_MODULES else None  # the policy file holds its network
        elif perception == LEARNED:
            weights = learned_weights(landmarks)
        checkpoint = policy or weights
        request = eval_request(
            ENV, None, None, method, landmarks=landmarks, unseen_textures=textures == "unseen", perception=perception,
            checkpoint=None if checkpoint is None else str(checkpoint),
            episodes=cell_episodes(self.config, method), seed=self.config.seed,
        )
        return {**run_eval(request), "policy": "" if policy is None else shown_path(policy),
                "perception_weights": "" if weights is None else shown_path(weights)}

    def key_values(self, cell: Cell) -> tuple:
        return (cell.method, parse_row(cell.row)[1], cell.landmarks, cell.textures)

    def notes(self, cells: list[Cell]) -> list[str]:
        rows = list(dict.fromkeys(cell.row for cell in cells))
        methods = {parse_row(row)[0] for row in rows}
        perceptions = {cell.result["perception"] for cell in cells if cell.result is not None}
        notes = [
            SETTINGS_NOTE,
            "Perceptual models. `scan`: a horizontal depth scan read from the frame by a CNN trained on the "
            "simulator's depths, matched against the scans the map design gives every state, adapted to each world "
            "and calibrated on its memory images, times `hog`'s likelihood for the landmarks "
            "(anl_ti/perception/scan.py): the paper's setting by geometry. "
            "`hog`: a fixed descriptor, histograms of oriented gradients of the frame, "
            "against the memory images' (anl_ti/perception/hog.py). `render`: the views rendered at every free "
            "state of the known map from 4 points of its cell, compared with the frame pixel by pixel "
            "(anl_ti/perception/render.py): what a "
            "perfect map of the textures gives, a bound on what one view tells. `render-lcn`: the same views, each grey "
            "thumbnail locally contrast-normalised first (robust to the lighting), from 9 points of each cell (a 3 x 3 "
            "grid), rendered with a quarter of the frame's rays (30 x 54). `learned`: the perceptual CNN of "
            "anl_ti/models/perception3d.py against the memory images.",
            f"The paper's {MAZE3D_LABELS['markov']} and AML rows perceive through ImageNet ResNet-18 features; no "
            "ImageNet weights can be downloaded here, so `hog` stands in for them (and `render` bounds what any "
            "features could give); in brackets beside our baselines are the paper's ResNet-18 figures.",
        ]
        if perceptions & set(RENDERED):
            notes.append(KNOWN_WORLD_NOTE)
        notes += [_weights_note(row, [cell for cell in cells if cell.row == row])
                  for row in rows if parse_row(row)[1] == LEARNED]
        if methods & set(AML_METHODS):
            notes.append(aml_note())
        if "explore" in methods:
            notes.append("`explore`: the scripted explore-then-turn strategy on the belief (anl_ti/methods/explore.py), "
                         "the teacher the shipped ANL policy imitated before A3C.")
        notes += [policy_note(row, [cell for cell in cells if cell.row == row], "the shipped ANL policy",
                              lambda group: " for " + _counts([cell.landmarks for cell in group]))
                  for row in rows if parse_row(row)[0] == CHECKPOINT_METHOD]
        return notes


def _by_landmarks(cells: list[Cell], key: str) -> dict[str, list[int]]:
    """The landmark counts of the cells that ran, grouped by a field of their result."""
    groups: dict[str, list[int]] = {}
    for cell in cells:
        if cell.result is not None:
            groups.setdefault(cell.result[key], []).append(cell.landmarks)
    return groups


def _weights_note(row: str, cells: list[Cell]) -> str:
    sources = _by_landmarks(cells, "perception_weights")
    if not sources:
        return f"`{row}`: no cell ran."
    warm_start = shown_path(WARM_START)
    parts = [f"{path} ({WARM_START_NOTE if path == warm_start else SHIPPED_NOTE}) for {_counts(counts)}"
             for path, counts in sources.items()]
    return f"`{row}`: the CNN's weights from " + "; ".join(parts) + "."


def aml_note() -> str:
    fast, slow = AML_PRESETS_3D["aml-fast"], AML_PRESETS_3D["aml-slow"]
    return (f"AML (Fast): n_l = {fast.lookahead}, n_g = {fast.greedy}, n_m = {fast.max_states}; "
            f"AML (Slow): n_l = {slow.lookahead}, n_g = {slow.greedy}, n_m = {slow.max_states}, "
            "the paper's 3D settings.")


def policy_note(row: str, cells: list[results_table.Cell], what: str,
                where: Callable[[list[results_table.Cell]], str] = lambda group: "") -> str:
    """Which policy file a row of a shipped policy ran in its cells (`where`: the columns of a group of them),
    and in which information setting."""
    ran = [cell for cell in cells if cell.result is not None]
    if not ran:
        return f"`{row}`: no cell ran."
    files: dict[str, list[results_table.Cell]] = {}
    for cell in ran:
        files.setdefault(cell.result["policy"], []).append(cell)
    parts = [f"{path}{where(group)}" for path, group in files.items()]
    return (f"`{row}` ({results_table.setting_text(cells)} setting): {what} " + "; ".join(parts)
            + f", seeing through `{ran[0].result['perception']}`, the perception it was trained with.")


def run_table(config: TableConfig, report: Callable[[Cell], None] | None = None) -> list[Cell]:
    """Evaluate every row on every column, in row order; `report` sees each cell when done."""
    check_rows(config.rows)
    return results_table.run_table(Maze3DLayout(config), report)


def write_table(cells: list[Cell], config: TableConfig, markdown_path: str | Path) -> Path:
    """Write the Markdown table and its CSV beside it, both whole or neither; returns the CSV's path."""
    return results_table.write_table(Maze3DLayout(config), cells, markdown_path)
