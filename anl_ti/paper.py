"""The paper's figures (Chaplot, Parisotto, Salakhutdinov, ICLR 2018), in one place.

Maze2D, Table 1: 1000 episodes on the test mazes per setting (map size m,
episode length L); each figure is (accuracy, seconds per 1000 episodes).
"""

MAZE2D_SETTINGS = ((7, 15), (7, 30), (15, 20), (15, 40), (21, 30), (21, 60))

MAZE2D_LABELS = {
    "markov": "Markov Localization",
    "aml-fast": "Active Markov Localization (Fast)",
    "aml-slow": "Active Markov Localization (Slow)",
    "anl": "Active Neural Localization",
}


def _row(*cells: tuple[float, float]) -> dict[tuple[int, int], tuple[float, float]]:
    return dict(zip(MAZE2D_SETTINGS, cells))


MAZE2D_TABLE = {
    "markov": _row((0.334, 12), (0.529, 15), (0.351, 29), (0.606, 31), (0.414, 49), (0.661, 51)),
    "aml-fast": _row((0.436, 29), (0.619, 53), (0.468, 72), (0.657, 165), (0.512, 159), (0.735, 303)),
    "aml-slow": _row((0.854, 1698), (0.938, 3066), (0.846, 3791), (0.984, 8649), (0.845, 8409), (0.958, 13554)),
    "anl": _row((0.936, 22), (0.939, 34), (0.905, 44), (0.939, 66), (0.899, 82), (0.984, 124)),
}
