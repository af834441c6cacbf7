import numpy as np
import pytest

from anl_ti.errors import AnlError
from anl_ti.world.textures import (
    MIN_BLOCK_DIFFERENCE,
    SPLITS,
    SURFACE_FAMILIES,
    SURFACES,
    TEXTURE_SIZE,
    block_differences,
    make_texture_bank,
)


def test_bank_shape_and_size():
    bank = make_texture_bank(0)
    assert bank.images.dtype == np.uint8
    assert bank.images.shape[1:] == (TEXTURE_SIZE, TEXTURE_SIZE, 3)
    assert len(bank.pool("landmark", "seen")) + len(bank.pool("landmark", "unseen")) >= 200
    for surface in ("wall", "floor", "ceiling"):
        assert 16 <= len(bank.pool(surface, "seen")) + len(bank.pool(surface, "unseen")) <= 40


def test_every_surface_is_split_into_disjoint_halves_that_cover_every_family():
    bank = make_texture_bank(0)
    covered = set()
    for surface in SURFACES:
        seen, unseen = set(bank.pool(surface, "seen").tolist()), set(bank.pool(surface, "unseen").tolist())
        assert not seen & unseen and len(seen) == len(unseen) > 0
        assert not (seen | unseen) & covered  # a texture belongs to one surface
        covered |= seen | unseen
        family_names = {f"{surface}/{name}" for name, _ in SURFACE_FAMILIES[surface]}
        for pool in (seen, unseen):
            assert {bank.families[k] for k in pool} == family_names
        # The k-th textures of the two splits are of the same family.
        pairs = zip(bank.pool(surface, "seen"), bank.pool(surface, "unseen"))
        assert all(bank.families[a] == bank.families[b] for a, b in pairs)
    assert covered == set(range(len(bank.images)))


def test_every_texture_is_distinct_from_every_other():
    images = make_texture_bank(0).images
    flat = images.reshape(len(images), -1)
    assert len(np.unique(flat, axis=0)) == len(images)
    blocks = images.reshape(len(images), 8, 8, 8, 8, 3).astype(np.float32).mean(axis=(2, 4))  # (N, 8, 8, 3)
    pairwise = np.abs(blocks[:, None] - blocks[None]).mean(axis=(2, 3, 4))  # (N, N)
    np.fill_diagonal(pairwise, np.inf)
    assert pairwise.min() >= MIN_BLOCK_DIFFERENCE
    assert block_differences(images[1:], images[0]).min() == pytest.approx(pairwise[0].min())


def test_bank_is_seeded():
    assert np.array_equal(make_texture_bank(0).images, make_texture_bank(0).images)
    other = make_texture_bank(1, landmark_textures=20)
    assert len(other.pool("landmark", "seen")) == len(other.pool("landmark", "unseen")) == 10
    for surface in ("wall", "floor", "ceiling"):
        for split in SPLITS:
            assert not np.array_equal(other.images[other.pool(surface, split)],
                                      make_texture_bank(0).images[make_texture_bank(0).pool(surface, split)])


def test_bad_names_and_counts_are_clear_errors():
    bank = make_texture_bank(0)
    with pytest.raises(AnlError, match="split"):
        bank.pool("wall", "train")
    with pytest.raises(AnlError, match="surface"):
        bank.pool("door", "seen")
    with pytest.raises(AnlError, match="multiple"):
        make_texture_bank(0, landmark_textures=15)
