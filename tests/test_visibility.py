"""Every entity of the default test suite's start frames is visible in ``entity_masks``."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import TEST_IMAGE_SIZE
from worlddp.envs import DEFAULT_SUITE_SIZE, TASKS, OGBenchTask, generate_suite


@pytest.mark.parametrize("task", list(TASKS))
def test_every_entity_has_pixels_in_every_start_frame(task):
    suite = generate_suite(task)  # the default test suite
    assert len(suite) == DEFAULT_SUITE_SIZE
    env = OGBenchTask(task, image_size=TEST_IMAGE_SIZE, look="fast", episodes=suite)
    entities, sim = env.task_spec.entities, env.sim
    hidden = []
    for index, episode in enumerate(suite.episodes):  # what reset does, without its RGB renders
        sim.set_state(episode.goal)
        goal = sim.object_state()
        sim.set_state(episode.start)
        sim.set_goal(goal)
        pixels = np.bincount(sim.render_labels().ravel(), minlength=len(entities))
        hidden += [(index, entities[e]) for e in range(len(entities)) if pixels[e] == 0]
    env.close()
    assert not hidden, f"entities without a pixel at {TEST_IMAGE_SIZE} px (episode, entity): {hidden}"
