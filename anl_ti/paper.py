"""The paper's figures (Chaplot, Parisotto, Salakhutdinov, ICLR 2018), in one place.

Maze2D, Table 1: 1000 episodes on the test mazes per setting (map size m,
episode length L); each figure is (accuracy, seconds per 1000 episodes).
Maze3D and the office, Table 2: below.
"""

MAZE2D_SETTINGS = ((7, 15), (7, 30), (15, 20), (15, 40), (21, 30), (21, 60))

MAZE2D_LABELS = {
    "markov": "Markov Localization",
    "aml-fast": "Active Markov Localization (Fast)",
    "aml-slow": "Active Markov Localization (Slow)",
    "anl": "Active Neural Localization",
    "explore": "Explore then turn (scripted, the 3D teacher)",  # ours, not the paper's
}


def _row(*cells: tuple[float, float]) -> dict[tuple[int, int], tuple[float, float]]:
    return dict(zip(MAZE2D_SETTINGS, cells))


MAZE2D_TABLE = {
    "markov": _row((0.334, 12), (0.529, 15), (0.351, 29), (0.606, 31), (0.414, 49), (0.661, 51)),
    "aml-fast": _row((0.436, 29), (0.619, 53), (0.468, 72), (0.657, 165), (0.512, 159), (0.735, 303)),
    "aml-slow": _row((0.854, 1698), (0.938, 3066), (0.846, 3791), (0.984, 8649), (0.845, 8409), (0.958, 13554)),
    "anl": _row((0.936, 22), (0.939, 34), (0.905, 44), (0.939, 66), (0.899, 82), (0.984, 124)),
}


# Maze3D, Table 2: 1000 episodes on unseen mazes per setting (texture split, landmarks K);
# each figure is (accuracy, seconds per 1000 episodes). The paper's Markov row perceives
# through ImageNet ResNet-18 features.
MAZE3D_SETTINGS = (("seen", 10), ("seen", 5), ("seen", 0), ("unseen", 10), ("unseen", 5), ("unseen", 0))

MAZE3D_LABELS = {
    "markov": "Markov Localization (ResNet-18)",
    "aml-fast": "Active Markov Localization (Fast)",
    "aml-slow": "Active Markov Localization (Slow)",
    "anl": "Active Neural Localization",
}


def _row3d(*cells: tuple[float, float]) -> dict[tuple[str, int], tuple[float, float]]:
    return dict(zip(MAZE3D_SETTINGS, cells))


MAZE3D_TABLE = {
    "markov": _row3d((0.716, 2415), (0.657, 2470), (0.641, 2358), (0.702, 2580), (0.669, 2509), (0.652, 2489)),
    "aml-fast": _row3d((0.741, 14231), (0.701, 12409), (0.669, 11662), (0.745, 15738), (0.687, 12098), (0.689, 11761)),
    "aml-slow": _row3d((0.759, 48291), (0.749, 47424), (0.694, 43096), (0.787, 48910), (0.730, 44500), (0.720, 44234)),
    "anl": _row3d((0.889, 297), (0.859, 300), (0.852, 300), (0.858, 300), (0.839, 300), (0.871, 301)),
}

# The office (Unreal3D), Table 2: with lights and without lights; (accuracy, seconds per 1000 episodes).
OFFICE_SETTINGS = ("lights", "no lights")
OFFICE_TABLE = {
    "markov": dict(zip(OFFICE_SETTINGS, ((0.517, 2513), (0.249, 2541)))),
    "aml-fast": dict(zip(OFFICE_SETTINGS, ((0.546, 11878), (0.279, 5511)))),
    "aml-slow": dict(zip(OFFICE_SETTINGS, ((0.577, 47962), (0.302, 11205)))),
    "anl": dict(zip(OFFICE_SETTINGS, ((0.934, 2750), (0.505, 2699)))),
}
# Domain adaptation: the ANL model trained on Maze3D, tested on the office without fine-tuning.
OFFICE_FROM_MAZE3D = (0.921, 2756)
