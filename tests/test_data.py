"""Play data: collection, render pass, storage, crash safety, config checks and samplers (tiny data)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from worlddp.data import keys as dk
from worlddp.data.collect import CollectionConfig, collect, scene_episode_is_healthy
from worlddp.data.dataset import PlayData
from worlddp.data.render import render
from worlddp.data.storage import CARD, DatasetMismatch, is_val_episode, load_card
from worlddp.envs import get_task, keys

ROOT = Path(__file__).resolve().parents[1]
TINY = CollectionConfig("cube-single", episodes=3, episode_len=20, seed=0)


def by_episode(root: Path, key) -> dict[int, torch.Tensor]:
    """Stored rows of ``key`` per episode id (slot order is commit order; compare by id)."""
    card = load_card(root)
    column = TensorDict.load_memmap(root / "states").get(key)
    length = card["collection"]["episode_len"]
    return {e: column[s * length : (s + 1) * length].clone() for s, e in enumerate(card["episode_ids"])}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    """A rendered 3 x 20 cube-single dataset."""
    root = tmp_path_factory.mktemp("play") / "cube-single"
    collect(root, TINY, progress=False)
    render(root, image_size=64, look="fast", progress=False)
    return root


def test_collection_and_render_have_the_documented_keys_and_shapes(tiny):
    data = PlayData(tiny, rendition=(64, "fast"))
    assert len(data) == 60 and data.card["counts"]["complete"]
    batch = data.frames(16, split="all").sample()
    expected = {
        dk.ROW: ((1,), torch.int64),
        dk.EPISODE: ((1,), torch.int64),
        dk.STEP: ((1,), torch.int64),
        dk.SUBTASK: ((1,), torch.int64),
        dk.TARGET_TASK: ((1,), torch.int64),
        dk.ACTION: ((5,), torch.float32),
        dk.RETARGET: ((1,), torch.bool),
        keys.EE_POS: ((3,), torch.float32),
        keys.EE_VEL: ((3,), torch.float32),
        keys.GRIPPER_STATE: ((1,), torch.float32),
        keys.CONTACT: ((1,), torch.bool),
        keys.QPOS: ((21,), torch.float32),
        keys.QVEL: ((20,), torch.float32),
        keys.CUBE_POS: ((1, 3), torch.float32),
        keys.PIXELS: ((3, 64, 64), torch.uint8),
        dk.ENTITY_LABELS: ((64, 64), torch.uint8),
    }
    for key, (shape, dtype) in expected.items():
        assert batch.get(key).shape == (16, *shape), key
        assert batch.get(key).dtype == dtype, key
    assert dk.ORACLE_INFO not in batch.keys(), "the policy's view is not stored"
    assert batch[dk.ENTITY_LABELS].max() < len(get_task("cube-single").entities)
    assert batch[dk.ACTION].abs().max() <= 1


def test_render_replays_stored_states_exactly(tiny):
    data = PlayData(tiny, rendition="64px-fast")
    sim = get_task("cube-single").make_simulator(64, "fast")
    columns = TensorDict.load_memmap(tiny / "states")
    rendition = TensorDict.load_memmap(tiny / "renditions" / "64px-fast")
    for row in (0, 27, 59):
        from worlddp.envs.state import SimState

        sim.set_state(
            SimState(columns.get(keys.QPOS)[row].double().numpy(), columns.get(keys.QVEL)[row].double().numpy())
        )
        assert np.array_equal(sim.render().transpose(2, 0, 1), rendition[keys.PIXELS][row].numpy())
        assert np.array_equal(sim.render_labels(), rendition[dk.ENTITY_LABELS][row].numpy())
    sim.close()
    assert data.card["renditions"]["64px-fast"]["episodes"] == 3


def test_another_rendition_goes_beside_the_first(tiny):
    before = (tiny / "renditions" / "64px-fast" / "pixels.memmap").read_bytes()
    render(tiny, image_size=32, look="fast", progress=False)
    assert sorted(p.name for p in (tiny / "renditions").iterdir()) == ["32px-fast", "64px-fast"]
    assert (tiny / "renditions" / "64px-fast" / "pixels.memmap").read_bytes() == before
    assert PlayData(tiny, rendition=(32, "fast")).frames(2).sample()[keys.PIXELS].shape == (2, 3, 32, 32)


def test_a_directory_of_another_config_is_refused_and_left_alone(tiny):
    card_before = (tiny / CARD).read_text()
    for other, field in [
        (CollectionConfig("cube-triple", episodes=3, episode_len=20), "task"),
        (CollectionConfig("cube-single", episodes=3, episode_len=30), "episode_len"),
        (CollectionConfig("cube-single", episodes=3, episode_len=20, oracle="markov"), "oracle"),
    ]:
        with pytest.raises(DatasetMismatch, match=f"{field}: .* there, .* asked.*nothing was written"):
            collect(tiny, other, progress=False)
    assert (tiny / CARD).read_text() == card_before


def test_a_card_written_before_a_collection_field_existed_resumes_with_its_default(tmp_path):
    root = tmp_path / "ds"
    collect(root, CollectionConfig("cube-single", episodes=2, episode_len=20), progress=False)
    card = json.loads((root / CARD).read_text())
    for field in ("starts_from", "goal_offset", "planner_from"):  # fields newer than the card
        del card["collection"][field]
    card["episode_ids"].pop()  # and one episode still to collect
    (root / CARD).write_text(json.dumps(card))
    with pytest.raises(DatasetMismatch, match="goal_offset: 100 there, 50 asked"):
        collect(root, CollectionConfig("cube-single", episodes=2, episode_len=20, goal_offset=50), progress=False)
    collect(root, CollectionConfig("cube-single", episodes=2, episode_len=20), progress=False)
    assert len(load_card(root)["episode_ids"]) == 2


def test_a_half_written_episode_is_dropped_and_written_again(tmp_path):
    root = tmp_path / "ds"
    collect(root, TINY, progress=False)
    complete = by_episode(root, keys.QPOS)
    # a kill after the rows of the last slot were written but before the card listed it:
    card = json.loads((root / CARD).read_text())
    card["episode_ids"].pop()
    (root / CARD).write_text(json.dumps(card))
    columns = TensorDict.load_memmap(root / "states")
    columns.get(keys.QPOS)[40:50] = 123.0  # half of it garbage
    collect(root, TINY, progress=False)
    again = by_episode(root, keys.QPOS)
    assert again.keys() == complete.keys()
    for episode in complete:
        assert torch.equal(again[episode], complete[episode])


def listed(card: Path) -> int:
    """Episodes a dataset card (or rendition card) lists; 0 while it is being replaced."""
    try:
        data = json.loads(card.read_text())
    except (json.JSONDecodeError, FileNotFoundError):
        return 0
    return len(data.get("episode_ids", data.get("done_slots", [])))


def run_until_killed(command: list[str], card: Path, min_episodes: int, timeout: float = 120) -> None:
    """Start ``command`` and SIGKILL it once ``card`` lists ``min_episodes`` episodes (before it ends)."""
    process = subprocess.Popen(
        command, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    start = time.time()
    try:
        while time.time() - start < timeout:
            if card.exists() and listed(card) >= min_episodes:
                break
            assert process.poll() is None, "the run ended before it could be killed; make it longer"
            time.sleep(0.01)
    finally:
        os.killpg(process.pid, signal.SIGKILL)  # the collector's workers too
        process.wait()


def test_sigkill_then_rerun_gives_exactly_the_uninterrupted_episodes(tmp_path):
    """Killed with two local workers, finished by two torch.distributed workers: the episodes of one."""
    config = ["task=cube-single", "episodes=8", "episode_len=30", "seed=3"]
    reference, killed = tmp_path / "reference", tmp_path / "killed"
    collect(reference, CollectionConfig("cube-single", episodes=8, episode_len=30, seed=3), progress=False)
    command = [sys.executable, "recipes/collect.py", *config, f"out={killed}", f"hydra.run.dir={tmp_path / 'run'}"]
    run_until_killed(command + ["workers=2"], killed / CARD, min_episodes=2)
    assert 2 <= load_card(killed)["counts"]["episodes"] < 8
    subprocess.run(
        command + ["workers=2", "collector.backend=distributed"], cwd=ROOT, check=True, capture_output=True, timeout=300
    )
    for key in (keys.QPOS, keys.QVEL, dk.ACTION, keys.CONTACT, dk.STEP):
        ref, got = by_episode(reference, key), by_episode(killed, key)
        assert sorted(got) == sorted(ref) == list(range(8)), "every episode exactly once"
        for episode in ref:
            assert torch.equal(got[episode], ref[episode]), (key, episode)


def test_sigkill_of_the_render_pass_then_rerun_completes_it_identically(tmp_path, tiny):
    import shutil

    root = tmp_path / "ds"
    shutil.copytree(tiny, root, ignore=shutil.ignore_patterns("renditions"))
    card = load_card(root)
    card["renditions"] = {}
    (root / CARD).write_text(json.dumps(card))
    rendition_card = root / "renditions" / "64px-fast" / "rendition.json"
    command = [
        sys.executable,
        "recipes/render.py",
        f"data={root}",
        "image_size=64",
        "look=fast",
        f"hydra.run.dir={tmp_path / 'run'}",
    ]
    run_until_killed(command, rendition_card, min_episodes=1)
    subprocess.run(command, cwd=ROOT, check=True, capture_output=True, timeout=300)
    ours = TensorDict.load_memmap(root / "renditions" / "64px-fast")
    theirs = TensorDict.load_memmap(tiny / "renditions" / "64px-fast")
    assert torch.equal(ours[keys.PIXELS][:60], theirs[keys.PIXELS][:60])
    assert sorted(json.loads(rendition_card.read_text())["done_slots"]) == [0, 1, 2]


def test_dynamics_windows_stay_in_one_episode_with_increasing_times_and_exact_chunks(tiny):
    data = PlayData(tiny)
    actions = TensorDict.load_memmap(tiny / "states").get(dk.ACTION)
    batch = data.dynamics_windows(64, split="all", n_frames=5, window=10).sample()
    assert batch.shape == (64, 5)
    episode, step, row = (batch.get(k).squeeze(-1) for k in (dk.EPISODE, dk.STEP, dk.ROW))
    assert (episode == episode[:, :1]).all(), "never across an episode"
    assert (step[:, 1:] > step[:, :-1]).all(), "strictly increasing"
    assert (step[:, -1] - step[:, 0] < 10).all(), "inside the window"
    lengths = batch[dk.CHUNK_LEN]
    assert torch.equal(lengths[:, :-1], step[:, 1:] - step[:, :-1]) and (lengths[:, -1] == 0).all()
    chunk = batch[dk.ACTION_CHUNK]
    assert chunk.shape == (64, 5, 9, 5)
    for b in range(4):
        for i in range(4):
            n = lengths[b, i]
            assert torch.equal(chunk[b, i, :n], actions[row[b, i] : row[b, i] + n])
            assert (chunk[b, i, n:] == 0).all(), "padding is zero"


def test_policy_pairs_have_goals_within_the_horizon_and_zero_padding(tiny):
    data = PlayData(tiny)
    actions = TensorDict.load_memmap(tiny / "states").get(dk.ACTION)
    batch = data.policy_pairs(64, split="all", horizon=8).sample()
    assert batch.shape == (64,)
    k = batch[dk.GOAL_OFFSET]
    assert ((k >= 1) & (k <= 8)).all()
    assert torch.equal(batch["goal", dk.EPISODE], batch[dk.EPISODE])
    assert torch.equal(batch["goal", dk.STEP].squeeze(-1) - batch[dk.STEP].squeeze(-1), k)
    pad = batch[dk.ACTION_IS_PAD]
    assert torch.equal(pad.sum(-1), 8 - k)
    for b in range(8):
        start = batch[dk.ROW][b, 0]
        assert torch.equal(batch[dk.ACTION_CHUNK][b, : k[b]], actions[start : start + k[b]])
        assert (batch[dk.ACTION_CHUNK][b, k[b] :] == 0).all()


def test_focus_pairs_straddle_a_focus_frame_and_uniform_pairs_keep_their_share(tiny):
    data = PlayData(tiny)
    focus = torch.tensor([5, 20 + 13, 40 + 1, 40])  # 40 is an episode's first step: never a focus frame
    batch = data.policy_pairs(50, split="all", horizon=8, focus_rows=focus, focus_fraction=0.4).sample()
    rows, goal_rows = batch[dk.ROW].squeeze(-1), batch["goal", dk.ROW].squeeze(-1)
    assert torch.equal(batch["goal", dk.EPISODE], batch[dk.EPISODE])
    k = batch[dk.GOAL_OFFSET]
    assert ((k >= 1) & (k <= 8)).all()
    focused = slice(30, 50)  # the last 40 % of the pairs
    straddled = (rows[focused, None] < focus[:3]) & (focus[:3] <= goal_rows[focused, None])
    assert straddled.any(-1).all(), "every focus pair has a focus frame in (current, goal]"
    assert set(batch[dk.EPISODE][focused].flatten().tolist()) <= {0, 1, 2}
    with pytest.raises(ValueError, match="no focus frame lies in these episodes"):
        data.policy_pairs(8, split="all", horizon=8, focus_rows=torch.tensor([0, 20]), focus_fraction=0.5)
    contact = TensorDict.load_memmap(tiny / "states").get(keys.CONTACT)[:, 0]
    assert torch.equal(data.contact_rows([0]), contact.nonzero().squeeze(-1))


def test_splits_hold_every_tenth_episode_for_validation(tiny):
    assert [is_val_episode(i) for i in range(20)].count(True) == 2
    data = PlayData(tiny)
    assert data.slots("train").tolist() == [0, 1, 2] and data.slots("val").numel() == 0
    with pytest.raises(ValueError, match="no episodes to sample from"):
        data.frames(4, split="val")


def test_scene_health_check_rejects_a_cube_out_of_view():
    in_view = torch.tensor([[[0.4, 0.0, 0.02]]]).repeat(5, 1, 1)
    assert scene_episode_is_healthy(in_view)
    right = in_view.clone()
    right[3, 0, 1] = 0.29
    left_in_drawer = in_view.clone()
    left_in_drawer[2, 0] = torch.tensor([0.3, -0.32, 0.07])
    left_on_floor = in_view.clone()
    left_on_floor[2, 0] = torch.tensor([0.3, -0.32, 0.02])
    assert not scene_episode_is_healthy(right)
    assert scene_episode_is_healthy(left_in_drawer)
    assert not scene_episode_is_healthy(left_on_floor)


def test_scene_play_data_touches_the_scene(tmp_path):
    card = collect(tmp_path / "scene", CollectionConfig("scene-direct", episodes=2, episode_len=30), progress=False)
    assert card["counts"]["episodes"] == 2
    data = PlayData(tmp_path / "scene")
    batch = data.frames(8, split="all").sample()
    assert batch[keys.BUTTON_STATES].shape == (8, 2) and batch[keys.CONTACT].shape == (8, 5)


def test_inspect_data_prints_counts_and_writes_its_pictures(tiny, tmp_path):
    result = subprocess.run(
        [
            sys.executable,
            "recipes/inspect_data.py",
            f"data={tiny}",
            "rendition=64px-fast",
            "move_gap=5",
            f"hydra.run.dir={tmp_path}",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert "train: 3 episodes, 60 frames" in result.stdout and "gripper touches cube" in result.stdout
    assert "a cube moves > 5 cm in " in result.stdout and " % of 5-step moves" in result.stdout
    data = PlayData(tiny)
    assert data.cube_move_frequency(5, threshold=10.0) == 0.0 and data.cube_move_frequency(5, threshold=-1.0) == 1.0
    with pytest.raises(ValueError, match="gap=20 must be in 1..19"):
        data.cube_move_frequency(20, threshold=0.05)
    assert (tmp_path / "frames.png").stat().st_size > 1000 and (tmp_path / "contact.png").exists()
