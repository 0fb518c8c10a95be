"""Evaluation suites: determinism, what each task's goals change, manifests and resetting into them."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.conftest import TEST_IMAGE_SIZE
from worlddp.envs import (
    TASKS,
    ManifestError,
    OGBenchTask,
    generate_suite,
    get_task,
    keys,
    load_suite,
    make_env,
)

N = 12


@pytest.fixture(scope="module", params=list(TASKS))
def task_sim(request):
    spec = get_task(request.param)
    sim = spec.make_simulator(image_size=TEST_IMAGE_SIZE, look="fast")
    yield spec, sim
    sim.close()


def states(suite):
    return np.stack([np.concatenate([e.start.qpos, e.goal.qpos]) for e in suite.episodes])


def object_states(sim, episode):
    sim.set_state(episode.start)
    start = sim.object_state()
    sim.set_state(episode.goal)
    return start, sim.object_state()


def test_same_seed_same_suite_other_seed_other_suite(task_sim):
    spec, sim = task_sim
    a = generate_suite(spec.name, N, seed=3, sim=sim)
    b = generate_suite(spec.name, N, seed=3, sim=sim)
    c = generate_suite(spec.name, N, seed=4, sim=sim)
    assert np.array_equal(states(a), states(b))
    assert [e.category for e in a.episodes] == [e.category for e in b.episodes]
    assert not np.allclose(states(a), states(c))


def test_no_start_is_already_solved(task_sim):
    spec, sim = task_sim
    for episode in generate_suite(spec.name, N, seed=5, sim=sim).episodes:
        start, goal = object_states(sim, episode)
        assert not spec.success(start, goal).success


def test_goals_change_what_the_task_says(task_sim):
    spec, sim = task_sim
    for episode in generate_suite(spec.name, N, seed=6, sim=sim).episodes:
        start, goal = object_states(sim, episode)
        if not spec.is_scene:
            assert episode.category is None
            continue
        changed = {
            "button": not np.array_equal(start.button_states, goal.button_states),
            "drawer": abs(start.drawer_pos - goal.drawer_pos) > 0.04,
            "window": abs(start.window_pos - goal.window_pos) > 0.03,
        }
        assert np.allclose(start.cube_pos, goal.cube_pos, atol=0.01), "the scene's cube stays"
        if spec.name == "scene-direct":
            assert [k for k, v in changed.items() if v] == [episode.category]
            if episode.category in ("drawer", "window"):
                assert start.button_states[("drawer", "window").index(episode.category)] == 1, "unlocked"
        else:
            button = ("drawer", "window").index(episode.category)
            assert changed[episode.category] and changed["button"]
            assert start.button_states[button] == 0 and goal.button_states[button] == 1, "locked, then unlocked"
            assert start.button_states[1 - button] == goal.button_states[1 - button]


def test_manifest_round_trip_and_env_resets_in_order(tmp_path):
    suite = generate_suite("cube-single", 3, seed=7)
    path = suite.save(tmp_path / "suite.json")
    loaded = load_suite(path, task="cube-single")
    assert np.array_equal(states(loaded), states(suite))
    env = make_env("cube-single", image_size=TEST_IMAGE_SIZE, look="fast", episodes=path, render_masks=False)
    seen = []
    for _ in range(4):
        td = env.reset()
        seen.append(td[keys.EPISODE_INDEX].item())
        episode = suite.episodes[seen[-1]]
        assert np.allclose(td[keys.QPOS].numpy(), episode.start.qpos, atol=1e-5)
    assert seen == [0, 1, 2, 0]
    env.close()
    env = make_env(
        "cube-single",
        image_size=TEST_IMAGE_SIZE,
        look="fast",
        episodes=path,
        render_masks=False,
        seed=3,
        suite_start=1,
        suite_stride=2,
    )
    assert [env.reset()[keys.EPISODE_INDEX].item() for _ in range(3)] == [1, 0, 2], (
        "a seeded env starts at its first episode"
    )
    env.close()


def test_reset_into_a_named_episode_and_its_goal_image():
    suite = generate_suite("scene-direct", 2, seed=8)
    env = OGBenchTask("scene-direct", image_size=TEST_IMAGE_SIZE, look="fast", episodes=suite, render_masks=False)
    obs, _ = env.reset(options={"episode": 1})
    assert obs[keys.EPISODE_INDEX][0] == 1
    env.sim.set_state(suite.episodes[1].goal)
    assert np.array_equal(env.sim.render().transpose(2, 0, 1), obs[keys.GOAL_PIXELS])
    assert np.array_equal(obs[keys.PRIVILEGED]["goal_button_states"], suite.episodes[1].goal.button_states)
    with pytest.raises(ValueError, match="out of range: the suite has 2 episodes"):
        env.reset(options={"episode": 2})
    env.close()


def test_manifest_of_another_task_is_refused(tmp_path):
    path = generate_suite("cube-single", 1, seed=0).save(tmp_path / "single.json")
    with pytest.raises(ManifestError, match=r"holds cube-single episodes, but it was given to a cube-triple env"):
        OGBenchTask("cube-triple", image_size=TEST_IMAGE_SIZE, episodes=path)


@pytest.mark.parametrize(
    "content, message",
    [
        ("{not json", "is not valid JSON"),
        ('{"episodes": []}', "is not a worlddp episode manifest"),
        (
            '{"format": "worlddp-episodes", "version": 1, "task": "cube-quad", "episodes": []}',
            "unknown task in manifest",
        ),
        ('{"format": "worlddp-episodes", "version": 1, "task": "cube-single", "episodes": []}', "has no episodes"),
        (
            '{"format": "worlddp-episodes", "version": 1, "task": "cube-single", "episodes": [{"start": {}}]}',
            "episode 0 of manifest .* is malformed",
        ),
    ],
)
def test_malformed_manifests_name_the_file_and_the_problem(tmp_path, content, message):
    path = tmp_path / "bad.json"
    path.write_text(content)
    with pytest.raises(ValueError, match=message) as error:
        load_suite(path)
    assert str(path) in str(error.value)


def test_manifest_with_wrong_state_sizes_is_refused(tmp_path):
    data = generate_suite("cube-single", 2, seed=0).to_json()
    data["episodes"][1]["goal"]["qpos"] = data["episodes"][1]["goal"]["qpos"][:-1]
    path = tmp_path / "edited.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ManifestError, match="episode 1 of manifest .*goal has qpos of length 20 .* needs 21"):
        OGBenchTask("cube-single", image_size=TEST_IMAGE_SIZE, episodes=path)


def test_missing_manifest_says_how_to_make_one(tmp_path):
    with pytest.raises(ManifestError, match="make_suite.py"):
        load_suite(tmp_path / "nowhere.json")


def test_saving_over_something_else_is_refused(tmp_path):
    path = tmp_path / "notes.json"
    path.write_text('{"mine": 1}')
    with pytest.raises(ManifestError):
        generate_suite("cube-single", 1, seed=0).save(path)
    assert path.read_text() == '{"mine": 1}', "the existing file is untouched"
