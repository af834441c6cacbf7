import numpy as np
import pytest

from anl_ti.world.textures import (
    BASE_TEXTURES,
    MIN_BLOCK_DIFFERENCE,
    TEXTURE_SIZE,
    block_differences,
    make_texture_bank,
)


def test_bank_shape_and_size():
    bank = make_texture_bank(0)
    assert bank.images.dtype == np.uint8
    assert bank.images.shape[1:] == (TEXTURE_SIZE, TEXTURE_SIZE, 3)
    assert len(bank.seen) + len(bank.unseen) >= 200


def test_seen_and_unseen_are_disjoint_halves_of_the_landmark_textures():
    bank = make_texture_bank(0)
    seen, unseen = set(bank.seen.tolist()), set(bank.unseen.tolist())
    assert not seen & unseen
    assert len(seen) == len(unseen)
    assert seen | unseen == set(range(BASE_TEXTURES, len(bank.images)))
    assert not {bank.wall, bank.floor, bank.ceiling} & (seen | unseen)


def test_every_texture_is_distinct_from_every_other():
    images = make_texture_bank(0).images
    flat = images.reshape(len(images), -1)
    assert len(np.unique(flat, axis=0)) == len(images)
    blocks = images.reshape(len(images), 8, 8, 8, 8, 3).astype(np.float32).mean(axis=(2, 4))  # (N, 8, 8, 3)
    pairwise = np.abs(blocks[:, None] - blocks[None]).mean(axis=(2, 3, 4))  # (N, N)
    np.fill_diagonal(pairwise, np.inf)
    assert pairwise.min() >= MIN_BLOCK_DIFFERENCE
    assert block_differences(images[1:], images[0]).min() == pytest.approx(pairwise[0].min())


def test_seen_textures_differ_from_unseen_ones_in_content():
    bank = make_texture_bank(0)
    seen = bank.images[bank.seen]
    for index in bank.unseen[:20]:
        assert block_differences(seen, bank.images[index]).min() >= MIN_BLOCK_DIFFERENCE


def test_bank_is_seeded():
    assert np.array_equal(make_texture_bank(0).images, make_texture_bank(0).images)
    other = make_texture_bank(1, landmark_textures=20).images
    assert np.array_equal(other[:BASE_TEXTURES], make_texture_bank(0).images[:BASE_TEXTURES])
    assert not np.array_equal(other[BASE_TEXTURES:], make_texture_bank(0).images[BASE_TEXTURES:BASE_TEXTURES + 20])
