import numpy as np
import pytest

from anl_ti.datasets import (
    MAZE3D_DESIGN_SETS,
    MAZE3D_DESIGN_SIZE,
    MAZE3D_GENERATOR,
    MAZE3D_SET_SEEDS,
    MAZE3D_SET_SIZES,
    load_maze3d_designs,
)
from anl_ti.errors import AnlError
from anl_ti.maze import generate_maze_set


def _symmetric_forms(design):
    """The design under the 8 rotations and mirror images of the square."""
    rotations = [np.rot90(design, k) for k in range(4)]
    return rotations + [np.fliplr(r) for r in rotations]


@pytest.mark.parametrize("name", MAZE3D_DESIGN_SETS)
def test_shipped_maze3d_designs_equal_their_seeded_generator(name):
    shipped = load_maze3d_designs(name)
    assert len(shipped) == MAZE3D_SET_SIZES[name] and shipped.size == MAZE3D_DESIGN_SIZE
    regenerated = generate_maze_set(MAZE3D_DESIGN_SIZE, MAZE3D_SET_SIZES[name], MAZE3D_GENERATOR,
                                    MAZE3D_SET_SEEDS[name])
    assert np.array_equal(shipped.designs, regenerated.designs)
    assert np.array_equal(shipped.starts, regenerated.starts)


def test_maze3d_design_sets_are_pairwise_disjoint_up_to_rotation_and_mirroring():
    owner = {}
    for name in MAZE3D_DESIGN_SETS:
        for k, design in enumerate(load_maze3d_designs(name).designs):
            forms = {form.tobytes() for form in _symmetric_forms(design)}
            clashes = forms & owner.keys()
            assert not clashes, f"{name}[{k}] equals {owner[clashes.pop()]} up to symmetry"
            owner.update({form: f"{name}[{k}]" for form in forms})
    assert len(owner) == 8 * sum(MAZE3D_SET_SIZES.values())  # no design is its own rotation or mirror


def test_unknown_design_set_is_a_clear_error():
    with pytest.raises(AnlError, match="design set"):
        load_maze3d_designs("training")
