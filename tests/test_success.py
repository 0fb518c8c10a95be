"""The paper's criterion and OGBench's, on constructed states on both sides of each threshold."""

from __future__ import annotations

import numpy as np
import pytest

from worlddp.envs import ObjectState, cube_success, scene_success

EPS = 1e-3


def cubes(*offsets_m: float) -> tuple[ObjectState, ObjectState]:
    goal = np.array([[0.4, -0.2 + 0.15 * i, 0.02] for i in range(len(offsets_m))])
    state = goal.copy()
    state[:, 0] += np.asarray(offsets_m)
    return ObjectState(cube_pos=state), ObjectState(cube_pos=goal)


@pytest.mark.parametrize(
    "offset, paper, ogbench",
    [
        (0.0, True, True),
        (0.04 - EPS, True, True),
        (0.04 + EPS, True, False),
        (0.12 - EPS, True, False),
        (0.12 + EPS, False, False),
    ],
)
def test_cube_single_thresholds(offset, paper, ogbench):
    result = cube_success(*cubes(offset))
    assert (result.success, result.success_ogbench, result.cubes_placed) == (paper, ogbench, int(paper))


def test_cube_distance_is_three_dimensional():
    state, goal = cubes(0.0)
    state.cube_pos[0, 2] += 0.12 + EPS  # lifted straight up
    assert not cube_success(state, goal).success


def test_cube_triple_needs_every_cube_and_counts_the_placed_ones():
    assert cube_success(*cubes(0.0, 0.05, 0.11)).success
    result = cube_success(*cubes(0.0, 0.13, 0.11))
    assert (result.success, result.cubes_placed) == (False, 2)
    result = cube_success(*cubes(0.3, 0.13, 0.2))
    assert (result.success, result.cubes_placed) == (False, 0)


def scene(buttons=(1, 0), drawer=-0.16, window=0.2, cube_dx=0.0) -> ObjectState:
    return ObjectState(
        cube_pos=np.array([[0.4 + cube_dx, 0.0, 0.02]]),
        button_states=np.array(buttons),
        drawer_pos=drawer,
        window_pos=window,
    )


GOAL = scene()


@pytest.mark.parametrize(
    "state, paper, ogbench",
    [
        (scene(), True, True),
        (scene(buttons=(0, 0)), False, False),
        (scene(drawer=-0.16 + 0.04 - EPS), True, True),
        (scene(drawer=-0.16 + 0.04 + EPS), False, False),
        (scene(window=0.2 - 0.03 + EPS), True, True),
        (scene(window=0.2 - 0.03 - EPS), False, True),  # paper 3 cm, OGBench 4 cm
        (scene(window=0.2 - 0.04 - EPS), False, False),
        (scene(cube_dx=0.04 + EPS), True, False),  # the paper does not score the scene's cube
    ],
)
def test_scene_thresholds(state, paper, ogbench):
    result = scene_success(state, GOAL)
    assert (result.success, result.success_ogbench) == (paper, ogbench)


def test_buttons_match_is_reported_on_its_own():
    assert scene_success(scene(drawer=0.0), GOAL).buttons_match
    assert not scene_success(scene(buttons=(1, 1)), GOAL).buttons_match


def test_scene_success_refuses_cube_states():
    with pytest.raises(ValueError, match="scene object states"):
        scene_success(*cubes(0.0))
