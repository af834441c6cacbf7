"""Perceptual models on a tiny Maze3D world: shapes, non-negativity, zero on walls, gradients, bad input."""
import copy

import numpy as np
import pytest
import torch

from anl_ti.conventions import NUM_ORIENTATIONS
from anl_ti.envs.maze3d import Maze3D, Maze3DConfig, random_start
from anl_ti.errors import AnlError
from anl_ti.models.perception3d import FEATURE_SIZE, PerceptionCNN, similarity_likelihood
from anl_ti.perception.base import Perception
from anl_ti.perception.hog import hog_descriptors
from anl_ti.perception.known_map import KnownWorld, Setting
from anl_ti.perception.learned import LearnedPerception
from anl_ti.perception.memory import memory_cosine_likelihood, memory_layout, padded, unit
from anl_ti.perception.registry import PERCEPTIONS, build_perception
from anl_ti.perception.render import (
    CELL_CENTRE, CELL_POINTS, CONTRAST_FLOOR, CONTRAST_WINDOW, DENSE_SHARE, THUMBNAIL_POOL, VIEW_POOL,
    contrast_thumbnails, thumbnails, view_camera,
)
from anl_ti.perception.state_features import state_features
from anl_ti.world.maze_world import WorldConfig
from anl_ti.world.views import render_poses, shared_ray_caster
from kernels.hog import GREY_WEIGHTS
from reference_hog import reference_hog

# 5 x 5 designs on a 12 x 12 grid: two 3-cell corridors one wall apart, memory points at (4|8, 4|8).
TINY = Maze3DConfig(world=WorldConfig(grid_size=12, design_size=5, corridor_cells=3), landmarks=0, design_pool="random")
BATCH = 2
RENDERED = ("render", "render-lcn")  # the models that render views instead of reading memory images


@pytest.fixture(scope="module")
def env():
    env = Maze3D(TINY, BATCH)
    env.reset(seed=3)
    return env


@pytest.fixture(scope="module")
def frames(env):
    return env.render()


def known(env, perception):
    """The known map a perception of this setting receives of env's current worlds."""
    return env.known_map(perception.setting)


def walls(env) -> torch.Tensor:
    return torch.from_numpy(env.scenes.occupancy == 1)  # (B, H, W)


def check_likelihood(likelihood, env):
    assert likelihood.shape == (BATCH, NUM_ORIENTATIONS, 12, 12) and likelihood.dtype == torch.float32
    by_cell = likelihood.detach().permute(0, 2, 3, 1)  # (B, H, W, 4)
    assert torch.all(by_cell[walls(env)] == 0)
    assert torch.all(by_cell[~walls(env)] > 0)
    assert torch.isfinite(likelihood).all()


@pytest.mark.parametrize("name", sorted(PERCEPTIONS))
def test_every_model_gives_a_likelihood_over_every_state(name, env, frames):
    perception = build_perception(name)
    perception.begin(known(env, perception))
    likelihood = perception.likelihood(frames, known(env, perception))
    check_likelihood(likelihood, env)
    # Same input, same output.
    torch.testing.assert_close(perception.likelihood(frames, known(env, perception)), likelihood)


def test_cnn_features_and_bf16(frames):
    model = PerceptionCNN()
    features = model(frames)
    assert features.shape == (BATCH, FEATURE_SIZE) and features.dtype == torch.float32
    fast = PerceptionCNN(bf16=True)
    fast.load_state_dict(model.state_dict())
    assert torch.nn.functional.cosine_similarity(fast(frames), features).min() > 0.99


@pytest.mark.parametrize("name", sorted(PERCEPTIONS))
def test_environments_sharing_a_world_get_what_separate_copies_of_it_get(name, env):
    """Per-world work is done once per distinct world object, and changes no figure."""
    first, second = env.worlds
    shared, separate = Maze3D(TINY, 3), Maze3D(TINY, 3)
    rng = np.random.default_rng(4)
    starts = np.array([[*position, orientation] for position, orientation in
                       (random_start(world, TINY.agent_radius, rng) for world in (first, second, first))])
    shared.reset(worlds=[first, second, first], starts=starts)
    separate.reset(worlds=[first, second, copy.deepcopy(first)], starts=starts)
    torch.manual_seed(0)
    model = build_perception(name)
    rendered = []
    original = KnownWorld.memory_images
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(KnownWorld, "memory_images", lambda self, envs=None: rendered.append(list(envs)) or original(self, envs))
        shared_map = known(shared, model)
        model.begin(shared_map)
        from_shared = model.likelihood(shared.render(), shared_map).detach()
    if name not in RENDERED:
        assert rendered == [[0, 1]]
    model.begin(known(separate, model))
    torch.testing.assert_close(from_shared, model.likelihood(separate.render(), known(separate, model)).detach())


def test_memory_cosine_likelihood_matches_a_loop(env):
    memory = env.memory_images()
    rows, cols = 3, 3
    layout = memory_layout(memory, BATCH, (rows, cols))
    torch.manual_seed(0)
    features = torch.randn(len(memory.env), 7)
    frame = torch.randn(BATCH, 7)
    got = memory_cosine_likelihood(unit(frame), padded(unit(features), layout), layout, torch.arange(BATCH), 5.0)
    expected = torch.zeros(BATCH, NUM_ORIENTATIONS, rows * cols)
    for m, (row, col, orientation) in enumerate(memory.cells.tolist()):
        b = int(memory.env[m])
        cosine = torch.nn.functional.cosine_similarity(frame[b], features[m], dim=0)
        expected[b, orientation, (row // 4) * cols + col // 4] = similarity_likelihood(cosine, 5.0)
    torch.testing.assert_close(got, expected)


def test_gradients_reach_the_cnn_through_frames_and_memory_images(env, frames):
    perception = LearnedPerception()
    perception.begin(known(env, perception))
    captured = []
    hook = perception.model.register_forward_hook(lambda module, args, output: captured.append(output))
    likelihood = perception.likelihood(frames, known(env, perception))
    hook.remove()
    loss = (likelihood * torch.rand_like(likelihood)).sum()
    frame_grad, memory_grad = torch.autograd.grad(loss, [captured[0], perception.memory.features], retain_graph=True)
    assert frame_grad.abs().sum() > 0 and memory_grad.abs().sum() > 0
    loss.backward()
    for name, parameter in perception.model.named_parameters():
        assert parameter.grad is not None and parameter.grad.abs().sum() > 0, name


@pytest.mark.parametrize("name", RENDERED)
@pytest.mark.parametrize("points", [CELL_CENTRE, CELL_POINTS])
def test_render_finds_a_state_from_its_own_view(env, points, name):
    perception = build_perception(name, points=points)
    perception.begin(known(env, perception))
    # A frame from the first point of a free cell of each world (no landmarks: other states may see the same view).
    states = [(*map(int, np.argwhere(env.scenes.occupancy[b] == 0)[5 + 7 * b]), b + 2) for b in range(BATCH)]
    offset = np.asarray(points[0])
    poses = render_poses(np.array([[r, c] + offset for r, c, _ in states]), np.array([o for *_, o in states]))
    frames = torch.from_numpy(env.renderer.render(poses, env.scenes))
    likelihood = perception.likelihood(frames, known(env, perception))
    for b, (row, col, orientation) in enumerate(states):
        assert likelihood[b, orientation, row, col] == likelihood[b].max()
    if perception.view_pool is not None:  # views rendered with fewer rays than the frame: close, not equal
        return
    for b, (row, col, orientation) in enumerate(states):
        # One of the state's V points is the frame's own view (exp(k (1 - 1)) = 1); the others see less.
        assert 1.0 / len(points) - 1e-4 <= likelihood[b, orientation, row, col] <= 1.0 + 1e-4
    if points == CELL_CENTRE:
        assert likelihood[torch.arange(BATCH), [s[2] for s in states], [s[0] for s in states],
                          [s[1] for s in states]] == pytest.approx(1.0, abs=1e-4)


def test_render_renders_a_world_once_for_consecutive_episodes_in_it(env, monkeypatch):
    import anl_ti.perception.render as render

    perception = build_perception("render", points=CELL_CENTRE)
    calls = []
    original = render.state_views
    monkeypatch.setattr(render, "state_views", lambda *args, **kwargs: calls.append(1) or original(*args, **kwargs))
    perception.begin(known(env, perception))
    perception.begin(known(env, perception))
    assert len(calls) == 1
    fresh = Maze3D(TINY, BATCH)
    fresh.reset(seed=4)
    perception.begin(known(fresh, perception))
    assert len(calls) == 2


def test_render_does_not_render_again_a_world_described_at_the_last_begin(env, frames, monkeypatch):
    """The evaluator's warm-up episode is in the first world of the batch that follows: only the other
    worlds are rendered for the batch, and the likelihood is the one a fresh perception gives."""
    from kernels.raycast import RayCaster

    first = Maze3D(TINY, 1)
    first.reset(seed=0, worlds=env.worlds[:1])
    perception = build_perception("render", points=CELL_CENTRE)
    perception.begin(known(first, perception))
    rendered = []
    original = RayCaster.render
    monkeypatch.setattr(RayCaster, "render", lambda self, poses, *args, **kwargs: rendered.append(len(poses))
                        or original(self, poses, *args, **kwargs))
    perception.begin(known(env, perception))
    free_states = [int((env.scenes.occupancy[b] == 0).sum()) * 4 for b in range(BATCH)]
    assert sum(rendered) == sum(free_states[1:])
    monkeypatch.setattr(RayCaster, "render", original)
    fresh = build_perception("render", points=CELL_CENTRE)
    fresh.begin(known(env, fresh))
    torch.testing.assert_close(perception.likelihood(frames, known(env, perception)),
                               fresh.likelihood(frames, known(env, fresh)))


@pytest.mark.parametrize("share", [0.1, 0.9])  # under DENSE_SHARE the views are gathered, over it not
def test_render_lcn_likelihood_on_a_support_is_the_likelihood_there(share, env, frames):
    """render-lcn alone is asked for the likelihood on a support (plain render stays dense)."""
    from anl_ti.pipeline import SupportLikelihood

    assert not isinstance(build_perception("render"), SupportLikelihood)
    perception = build_perception("render-lcn", points=CELL_CENTRE)
    assert isinstance(perception, SupportLikelihood)
    perception.begin(known(env, perception))
    generator = torch.Generator().manual_seed(0)
    support = torch.rand(BATCH, NUM_ORIENTATIONS, 12, 12, generator=generator) < share
    support &= ~walls(env)[:, None]
    full = perception.likelihood(frames, known(env, perception))
    on_support = perception.likelihood_on(frames, known(env, perception), support)
    assert torch.all(on_support[~support] == 0)
    torch.testing.assert_close(on_support[support], full[support])


def test_pruned_filter_steps_give_the_dense_belief(env, frames):
    """PerceptionFilter asks render-lcn for the likelihood on the predicted belief's support only: the
    beliefs over several steps are the ones the whole likelihood gives, and the support does narrow."""
    from anl_ti.bench.support import TimedLikelihood
    from anl_ti.filters.filter3d import Filter3D
    from anl_ti.pipeline import PerceptionFilter, belief_support

    walk = Maze3D(TINY, BATCH)
    observation = walk.reset(seed=5)
    pruned = PerceptionFilter(build_perception("render-lcn", points=CELL_CENTRE), Filter3D())
    # The same perception without likelihood_on: the whole likelihood at every step.
    dense = PerceptionFilter(TimedLikelihood(build_perception("render-lcn", points=CELL_CENTRE), {"seconds": 0.0}),
                             Filter3D())
    pruned_belief, dense_belief = pruned.reset(walk, observation), dense.reset(walk, observation)
    supports = []
    for step in range(6):
        actions = torch.tensor([step % 3, (step + 1) % 3], dtype=torch.int32)
        supports.append(int(belief_support(pruned.filter.predict(pruned_belief, actions)).sum()))
        observation, _, _ = walk.step(actions)
        pruned_belief = pruned.step(pruned_belief, actions, observation, walk)
        dense_belief = dense.step(dense_belief, actions, observation, walk)
        torch.testing.assert_close(pruned_belief, dense_belief, atol=1e-9, rtol=1e-4)
    # The first support is every free state; later ones are under DENSE_SHARE: the gathered path ran.
    assert supports[0] == NUM_ORIENTATIONS * int((~walls(walk)).sum()) and min(supports) < DENSE_SHARE * supports[0]


def test_hog_peaks_at_a_memory_image_of_the_same_view(env):
    perception = build_perception("hog")
    perception.begin(known(env, perception))
    memory = env.memory_images()
    first = [int(torch.nonzero(memory.env == b)[0]) for b in range(BATCH)]
    likelihood = perception.likelihood(memory.images[first], known(env, perception))
    for b, m in enumerate(first):
        row, col, orientation = memory.cells[m].tolist()
        assert likelihood[b, orientation, row, col] == pytest.approx(1.0, abs=1e-4)
        assert likelihood[b, orientation, row, col] == likelihood[b].max()


def test_hog_at_asked_states_is_the_dense_likelihood_there_and_its_peak(env, frames):
    """The scan perception asks the appearance term at its support only: the values there and each
    environment's peak over every state must be the dense grid's, bit for bit."""
    perception = build_perception("hog")
    perception.begin(known(env, perception))
    noise = torch.from_numpy(np.random.default_rng(2).integers(0, 256, size=frames.shape, dtype=np.uint8))
    for batch in (frames, noise):
        dense = perception.likelihood(batch, known(env, perception)).flatten(1)  # (B, S)
        free = dense > 0
        free[0, : free.shape[1] // 2] = False  # ask half of environment 0's states
        env_index, state = free.nonzero(as_tuple=True)
        values, peak = perception.likelihood_at(batch, known(env, perception), env_index, state)
        assert torch.equal(values, dense[env_index, state])
        assert torch.equal(peak, dense.amax(dim=1))


def test_hog_of_a_vertical_edge_votes_for_horizontal_gradients():
    frame = torch.zeros(1, 60, 108, 3, dtype=torch.uint8)
    frame[:, :, 54:] = 200
    assert torch.all(hog_descriptors(torch.zeros_like(frame)) == 0)
    # 4 x 8 blocks of (9 bins, 2 x 2 cells): a block's 36 entries are the cells' histograms.
    votes = hog_descriptors(frame).reshape(4, 8, 9, 2, 2).sum(dim=(0, 1, 3, 4))  # (9,) per orientation bin
    # A gradient along +col has angle 0: it splits between the bins centred at pi/18 and pi - pi/18.
    assert votes[0] == pytest.approx(votes[8]) and votes[0] > 0 and torch.all(votes[1:8] == 0)


@pytest.mark.parametrize("bad", [torch.zeros(BATCH, 60, 108, dtype=torch.uint8), torch.zeros(BATCH + 1, 60, 108, 3,
                                 dtype=torch.uint8), torch.zeros(BATCH, 60, 108, 3)])
def test_wrong_frames_are_one_line_errors(env, bad):
    perception = build_perception("hog")
    perception.begin(known(env, perception))
    with pytest.raises(AnlError, match="frames must be uint8") as error:
        perception.likelihood(bad, known(env, perception))
    assert "\n" not in str(error.value)


def test_unknown_perception_and_likelihood_before_begin_are_one_line_errors(env, frames):
    with pytest.raises(AnlError, match="unknown perception 'resnet'"):
        build_perception("resnet")
    with pytest.raises(AnlError, match="perception 'hog'"):
        build_perception("hog", colour=True)
    with pytest.raises(AnlError, match="call begin"):
        build_perception("render").likelihood(frames, env.known_map(Setting.KNOWN_WORLD))


DESCRIBING = sorted(name for name, kind in PERCEPTIONS.items() if kind.describe is not Perception.describe)


@pytest.mark.parametrize("name", DESCRIBING)
def test_state_features_describe_the_view_at_each_state(name, env):
    torch.manual_seed(0)
    perception = build_perception(name)
    features = state_features(perception, env.known_map(Setting.KNOWN_WORLD))
    height, width = env.maps.shape[1:]
    rng = np.random.default_rng(5)
    free = np.argwhere(env.maps[1].numpy() == 0)
    row, col = free[rng.integers(len(free))]
    orientation = 3
    state = torch.tensor([[(orientation * height + row) * width + col]])
    poses = render_poses(np.array([[row + 0.5, col + 0.5]]), np.array([orientation]))
    frame = torch.empty(1, 60, 108, 3, dtype=torch.uint8)
    env.renderer.render(poses, env.scenes, world_index=np.array([1]), out=frame)
    got = features.of_states(torch.tensor([1]), state)[0, 0]
    torch.testing.assert_close(got, perception.describe(frame)[0].detach(), atol=1e-5, rtol=1e-4)
    assert float(features.log_likelihood(torch.tensor(1.0))) == 0.0
    wall_state = torch.tensor([[0]])  # (0, 0) is on the border wall
    assert torch.all(features.of_states(torch.tensor([1]), wall_state) == 0)


def test_hog_kernel_equals_the_plain_torch_descriptor(frames):
    rng = np.random.default_rng(6)
    noise = torch.from_numpy(rng.integers(0, 256, size=(3, 60, 108, 3), dtype=np.uint8))
    flat = torch.zeros(1, 60, 108, 3, dtype=torch.uint8)
    flat[:, :, 54:] = 200  # a vertical edge: angles of 0 only
    batch = torch.cat([frames, noise, flat])
    torch.testing.assert_close(hog_descriptors(batch), reference_hog(batch), atol=1e-4, rtol=1e-4)


def test_render_thumbnails_match_a_plain_torch_reference(frames):
    """The Taichi block means against grey (BT.601) pooled by reshape, then mean-centred, unit length."""
    pooled = reference_pooled(frames).flatten(1)
    expected = unit(pooled - pooled.mean(dim=1, keepdim=True)).float()
    torch.testing.assert_close(thumbnails(frames), expected, atol=1e-5, rtol=0)
    assert thumbnails(frames[:0]).shape == (0, pooled.shape[1])
    assert contrast_thumbnails(frames[:0]).shape == (0, pooled.shape[1])


def reference_pooled(frames, pool=THUMBNAIL_POOL) -> torch.Tensor:
    """(N, H, W, 3) uint8 -> (N, H/pool, W/pool) float64 grey (BT.601) pooled by reshape."""
    count, height, width, _ = frames.shape
    rows, cols = height // pool, width // pool
    grey = frames[:, : rows * pool, : cols * pool].double() @ torch.tensor(GREY_WEIGHTS).double()
    return grey.reshape(count, rows, pool, cols, pool).mean(dim=(2, 4))


LOOK_ALIKE = 0.5  # cosine of two full frames' render-lcn thumbnails above which the poses look alike


def test_views_rendered_with_fewer_rays_describe_their_own_pose_best(env):
    """render-lcn renders its views at view_camera(camera, VIEW_POOL): the same field of view at fewer
    pixels. Each such view is closer to the full frame of its own pose than to that of any pose that
    looks different (the tiny worlds have no landmarks: two poses facing a bare wall look alike)."""
    camera = env.config.camera
    small = view_camera(camera, VIEW_POOL)
    assert small.width * THUMBNAIL_POOL == camera.width * VIEW_POOL and small.focal_length < camera.focal_length
    rng = np.random.default_rng(8)
    free = np.argwhere(env.scenes.occupancy[0] == 0)
    chosen = free[rng.choice(len(free), size=12, replace=False)] + rng.uniform(0.2, 0.8, size=(12, 2))
    poses = render_poses(chosen, rng.integers(0, 4, size=12))
    world = np.zeros(12, dtype=np.int64)
    full = torch.from_numpy(env.renderer.render(poses, env.scenes, world_index=world))
    fewer = torch.from_numpy(shared_ray_caster(env.config.texture_seed, small).render(poses, env.scenes,
                                                                                        world_index=world))
    assert fewer.shape[1:3] == (small.height, small.width)
    described = contrast_thumbnails(full)  # (12, D)
    cosine = contrast_thumbnails(fewer, VIEW_POOL) @ described.T  # (12, 12)
    alike = described @ described.T > LOOK_ALIKE
    assert torch.all(cosine.diag() > LOOK_ALIKE)
    assert torch.all((cosine < cosine.diag()[:, None]) | alike)


@pytest.mark.parametrize("pool", [THUMBNAIL_POOL, VIEW_POOL])
def test_contrast_thumbnails_match_a_numpy_loop(frames, pool):
    pooled = reference_pooled(frames, pool).numpy()  # (N, h, w)
    half = CONTRAST_WINDOW // 2

    def local_mean(images):
        padded = np.pad(images, ((0, 0), (half, half), (half, half)), mode="edge")
        total = np.zeros_like(images)
        for d_row in range(CONTRAST_WINDOW):
            for d_col in range(CONTRAST_WINDOW):
                total += padded[:, d_row: d_row + images.shape[1], d_col: d_col + images.shape[2]]
        return total / CONTRAST_WINDOW ** 2

    centred = pooled - local_mean(pooled)
    normalised = (centred / (np.sqrt(local_mean(centred ** 2)) + CONTRAST_FLOOR)).reshape(len(pooled), -1)
    normalised -= normalised.mean(axis=1, keepdims=True)
    expected = normalised / np.linalg.norm(normalised, axis=1, keepdims=True)
    torch.testing.assert_close(contrast_thumbnails(frames, pool), torch.from_numpy(expected).float(), atol=1e-4, rtol=0)


def test_contrast_thumbnails_of_a_grey_casters_frames_equal_those_of_the_rgb_frames(env):
    """render-lcn renders its views grey (one int32 a pixel): the same thumbnails as from RGB."""
    camera = view_camera(env.config.camera, VIEW_POOL)
    cells = np.argwhere(env.scenes.occupancy[0] == 0)[:24]
    poses = render_poses(cells + 0.3, np.arange(len(cells)) % NUM_ORIENTATIONS)
    index = np.zeros(len(cells), dtype=np.int32)
    rgb = torch.from_numpy(shared_ray_caster(env.config.texture_seed, camera).render(poses, env.scenes, index))
    grey = torch.from_numpy(shared_ray_caster(env.config.texture_seed, camera, grey=True).render(poses, env.scenes,
                                                                                              index))
    torch.testing.assert_close(contrast_thumbnails(grey, VIEW_POOL), contrast_thumbnails(rgb, VIEW_POOL),
                               atol=1e-5, rtol=0)


def test_contrast_thumbnails_see_through_uneven_light(frames):
    """A frame dimmed unevenly (to a third of its light at one side) still matches itself under render-lcn,
    better than under the plain thumbnails."""
    light = torch.linspace(1.0 / 3.0, 1.0, frames.shape[2]).view(1, 1, -1, 1)
    dimmed = (frames.double() * light).round().to(torch.uint8)
    plain = (thumbnails(frames) * thumbnails(dimmed)).sum(dim=1)  # (N,) cosines
    contrast = (contrast_thumbnails(frames) * contrast_thumbnails(dimmed)).sum(dim=1)
    assert torch.all(contrast > 0.9) and torch.all(contrast > plain)
