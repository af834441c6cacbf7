"""Active Markov Localization with continuous observations against brute force and plain loops."""
import itertools
import math
from types import SimpleNamespace

import numpy as np
import torch

from anl_ti.conventions import NUM_ACTIONS, NUM_ORIENTATIONS, ORIENTATION_STEP, WALL, Action, Orientation
from anl_ti.methods.aml import AMLConfig
from anl_ti.methods.aml3d import ActiveMarkovLocalization3D, expected_entropies, grid_successors, hypotheses, plan
from anl_ti.perception.state_features import StateFeatures
from anl_ti.rng import episode_uniforms
from anl_ti.train.teachers import AMLTeacher

SHARPNESS = 6.0
TIE_STREAM = 1  # aml3d's tie-break stream


def log_likelihood(cosine):
    return SHARPNESS * (cosine - 1)


def random_maps(count, size, rng):
    maps = (rng.random((count, size, size)) < 0.3).astype(np.uint8)
    maps[:, 0, :] = maps[:, -1, :] = WALL
    return maps


def successor_by_loop(occupancy, state, action):
    height, width = occupancy.shape
    orientation, cell = divmod(state, height * width)
    row, col = divmod(cell, width)
    if action == Action.TURN_LEFT:
        return ((orientation + 1) % NUM_ORIENTATIONS) * height * width + cell
    if action == Action.TURN_RIGHT:
        return ((orientation - 1) % NUM_ORIENTATIONS) * height * width + cell
    d_row, d_col = ORIENTATION_STEP[orientation]
    next_row, next_col = row + d_row, col + d_col
    if 0 <= next_row < height and 0 <= next_col < width and occupancy[next_row, next_col] != WALL:
        return (orientation * height + next_row) * width + next_col
    return state


def unit_features(worlds, states, size, rng):
    features = torch.from_numpy(rng.normal(size=(worlds, states, size))).float()
    return features / features.norm(dim=2, keepdim=True)


def identity_rows(worlds, states):
    return torch.arange(states).repeat(worlds, 1)


def brute_expected_entropy(occupancy, features, states, weights, sequence):
    """Each true hypothesis, each hypothesis' path, the posterior by plain products; same final states merged."""
    paths = []
    for state in states:
        path = []
        for action in sequence:
            state = successor_by_loop(occupancy, state, action)
            path.append(state)
        paths.append(path)
    expected = 0.0
    for i, weight_i in enumerate(weights):
        scores = []
        for j, weight_j in enumerate(weights):
            log_score = sum(log_likelihood(float(features[paths[i][t]] @ features[paths[j][t]])) for t in range(len(sequence)))
            scores.append(weight_j * math.exp(log_score))
        total = sum(scores)
        mass_of_final = {}
        for j, score in enumerate(scores):
            mass_of_final[paths[j][-1]] = mass_of_final.get(paths[j][-1], 0.0) + score / total
        expected += weight_i * -sum(m * math.log(m) for m in mass_of_final.values() if m > 0)
    return expected


def test_grid_successors_match_a_plain_loop():
    rng = np.random.default_rng(0)
    maps = random_maps(3, 6, rng)
    table = grid_successors(torch.from_numpy(maps))
    for b in range(3):
        for state in range(table.shape[1]):
            for action in Action:
                assert table[b, state, action] == successor_by_loop(maps[b], state, action)


def test_expected_entropies_match_brute_force():
    rng = np.random.default_rng(1)
    maps = random_maps(2, 5, rng)
    states_count = NUM_ORIENTATIONS * 25
    features = StateFeatures(unit_features(2, states_count, 4, rng), identity_rows(2, states_count), torch.tensor([1, 0]),
                             log_likelihood)
    successors = grid_successors(torch.from_numpy(maps))
    states = torch.from_numpy(rng.choice(states_count, size=(2, 4), replace=False)).long()
    states[0, 3] = states[0, 2]  # two hypotheses on one state
    weights = torch.from_numpy(rng.random((2, 4)))
    weights /= weights.sum(dim=1, keepdim=True)
    horizon = 2
    got = expected_entropies(successors, features, torch.tensor([0, 1]), states, weights, horizon)
    for row in range(2):
        world_features = features.features[features.world[row]]
        for index, sequence in enumerate(itertools.product(range(NUM_ACTIONS), repeat=horizon)):
            want = brute_expected_entropy(maps[row], world_features, states[row].tolist(), weights[row].tolist(), sequence)
            assert math.isclose(got[row, index].item(), want, rel_tol=1e-4, abs_tol=1e-6), (row, sequence)


def test_plan_turns_towards_the_only_view_that_tells_two_hypotheses_apart():
    # Two hypotheses facing east in an open grid look alike now, after a right turn and after a
    # step forward; only what each sees after TURN_LEFT (facing north) differs.
    size = 5
    maps = np.zeros((1, size, size), dtype=np.uint8)
    cells = size * size
    same = torch.tensor([1.0, 0.0])
    features = same.repeat(NUM_ORIENTATIONS * cells, 1)
    pose_a, pose_b = (2, 1), (2, 3)
    north_of_b = Orientation.NORTH * cells + pose_b[0] * size + pose_b[1]
    features[north_of_b] = torch.tensor([0.0, 1.0])
    state_features = StateFeatures(features.unsqueeze(0), identity_rows(1, len(features)), torch.tensor([0]), log_likelihood)
    belief = torch.zeros(1, NUM_ORIENTATIONS * cells)
    for row, col in (pose_a, pose_b):
        belief[0, Orientation.EAST * cells + row * size + col] = 0.5
    actions = plan(grid_successors(torch.from_numpy(maps)), state_features, torch.tensor([0]), belief,
                   torch.tensor([0.3], dtype=torch.float64), count=2, horizon=1)
    assert actions.tolist() == [[Action.TURN_LEFT]]


def test_hypotheses_are_the_most_probable_states_renormalised():
    belief = torch.tensor([[0.1, 0.5, 0.0, 0.3, 0.1]])
    states, weights = hypotheses(belief, 2)
    assert states.tolist() == [[1, 3]]
    assert torch.allclose(weights, torch.tensor([[0.625, 0.375]], dtype=torch.float64))


def test_the_method_plans_valid_actions_and_same_seed_same_actions():
    rng = np.random.default_rng(2)
    maps = torch.from_numpy(random_maps(3, 6, rng))
    features = unit_features(3, NUM_ORIENTATIONS * 36, 3, rng)
    length = 6
    env = SimpleNamespace(batch_size=3, maps=maps, step_count=0, config=SimpleNamespace(episode_length=length),
                          known_map=lambda setting: None)  # the features below stand for the known world's

    def run(seed):
        method = ActiveMarkovLocalization3D(AMLConfig(lookahead=2, greedy=2, max_states=4),
                                            lambda known: StateFeatures(features, identity_rows(3, features.shape[1]), torch.arange(3),
                                                                          log_likelihood))
        method.begin(env, np.arange(3), seed)
        taken = []
        for step in range(length):
            env.step_count = step
            belief = torch.from_numpy(np.random.default_rng(step).random((3, NUM_ORIENTATIONS, 6, 6))).float()
            taken.append(method.act(env, None, belief, {}))
        return torch.stack(taken)

    first = run(5)
    assert first.dtype == torch.int32 and ((first >= 0) & (first < NUM_ACTIONS)).all()
    assert torch.equal(first, run(5))


def test_the_aml_teacher_plans_afresh_at_every_step_on_the_belief_it_is_given():
    # The student's moves leave any plan behind, so each label is the first action of the sequence
    # planned on that step's belief; a new batch (step 0 again) draws the next episodes' tie-breaks.
    rng = np.random.default_rng(4)
    worlds, size, length, seed = 3, 6, 5, 7
    maps = torch.from_numpy(random_maps(worlds, size, rng))
    features = unit_features(worlds, NUM_ORIENTATIONS * size * size, 3, rng)
    state_features = StateFeatures(features, identity_rows(worlds, features.shape[1]), torch.arange(worlds), log_likelihood)
    spec = SimpleNamespace(make_state_features=lambda: SimpleNamespace(build=lambda known: state_features, setting=None))
    env = SimpleNamespace(batch_size=worlds, maps=maps, step_count=0, config=SimpleNamespace(episode_length=length),
                          known_map=lambda setting: None)
    config = AMLConfig(lookahead=2, greedy=2, max_states=4)
    teacher = AMLTeacher(spec, config, seed)
    for batch in range(2):
        uniforms = torch.from_numpy(episode_uniforms(seed, np.arange(batch * worlds, (batch + 1) * worlds), length, TIE_STREAM))
        for step in range(length):
            env.step_count = step
            belief = torch.from_numpy(np.random.default_rng(10 * batch + step).random((worlds, NUM_ORIENTATIONS, size, size)))
            belief = (belief / belief.sum(dim=(1, 2, 3), keepdim=True)).float()
            labels = teacher.labels(env, belief)
            horizon = min(config.lookahead, length - step)
            want = plan(grid_successors(maps), state_features, torch.arange(worlds), belief.reshape(worlds, -1),
                        uniforms[:, step], config.max_states, horizon)[:, 0]
            assert labels.planned.tolist() == want.tolist(), (batch, step)
            assert np.array_equal(labels.optimal, np.eye(NUM_ACTIONS, dtype=bool)[labels.planned])
            assert np.array_equal(labels.safe, labels.optimal)
    assert teacher.episodes == 2 * worlds
