"""Action encoder, CDiT dynamics and contact head: shapes, batching, identity at init, padding."""

from __future__ import annotations

import pytest
import torch

from worlddp.modules.dynamics import (
    ActionEncoder,
    ActionEncoderConfig,
    CDiT,
    CDiTBlock,
    CDiTConfig,
    ContactHead,
    ContactHeadConfig,
)

# The paper's slot sizes per task; depth 2 instead of 12 keeps the d=1024 scene model quick to build.
TASK_SIZES = {"cube-single": (3, 64), "cube-triple": (5, 128), "scene": (7, 1024)}


@pytest.mark.parametrize("task", list(TASK_SIZES))
def test_shapes_for_the_three_task_configs(task):
    n, d = TASK_SIZES[task]
    model = CDiT(CDiTConfig(num_slots=n, slot_dim=d, depth=2))
    frames, latents, gaps = torch.randn(2, 4, n, d), torch.randn(2, 4, 32), torch.randint(1, 30, (2, 4))
    assert model(frames, latents, gaps).shape == (2, 4, n, d)
    assert model.rollout(frames[:, :1], torch.randn(2, 3, 32), torch.full((2, 3), 10)).shape == (2, 3, n, d)
    head = ContactHead(ContactHeadConfig(num_objects=n - 2), in_dim=n * d)
    assert head(frames[:, 0].flatten(1)).shape == (2, n - 2)
    with pytest.raises(ValueError, match="CDiT built for up to 4 frames"):
        model(torch.randn(1, 5, n, d), torch.randn(1, 5, 32), torch.ones(1, 5))


def test_adaln_zero_blocks_start_as_identity_and_the_model_as_a_copy():
    block = CDiTBlock(64, 4, 2.0)
    x, context, cond = torch.randn(2, 3, 3, 64), torch.randn(2, 9, 64), torch.randn(2, 3, 64)
    assert torch.equal(block(x, context, cond, torch.zeros(9, 9, dtype=torch.bool)), x)
    model = CDiT(CDiTConfig(depth=3))
    frames = torch.randn(2, 4, 3, 64)
    assert torch.equal(model(frames, torch.randn(2, 4, 32), torch.ones(2, 4)), frames)


def perturbed_model() -> CDiT:
    """A CDiT whose zero-initialised layers are randomised, so that tests see a non-trivial function."""
    torch.manual_seed(0)
    model = CDiT(CDiTConfig(depth=2))
    with torch.no_grad():
        for p in model.parameters():
            p.add_(torch.randn_like(p) * 0.05)
    return model.eval()


def test_rollout_of_b_candidates_equals_b_single_rollouts():
    model = perturbed_model()
    history, latents, gaps = torch.randn(5, 2, 3, 64), torch.randn(5, 3, 32), torch.randint(1, 20, (5, 3))
    with torch.no_grad():
        batched = model.rollout(history, latents, gaps)
        singles = torch.cat([model.rollout(history[i : i + 1], latents[i : i + 1], gaps[i : i + 1]) for i in range(5)])
    assert torch.allclose(batched, singles, atol=1e-5)


def test_predictions_are_causal_and_depend_on_their_own_action_only():
    model = perturbed_model()
    frames, latents, gaps = torch.randn(1, 4, 3, 64), torch.randn(1, 4, 32), torch.ones(1, 4)
    with torch.no_grad():
        base = model(frames, latents, gaps)
        later = frames.clone()
        later[:, 3] += 1.0  # a later frame does not change earlier predictions
        assert torch.allclose(model(later, latents, gaps)[:, :3], base[:, :3], atol=1e-6)
        other = latents.clone()
        other[:, 1] += 1.0  # another step's action changes only that step's prediction
        changed = model(frames, other, gaps)
        assert torch.allclose(changed[:, [0, 2, 3]], base[:, [0, 2, 3]], atol=1e-6)
        assert not torch.allclose(changed[:, 1], base[:, 1])


def test_padded_action_chunk_gives_the_same_latent():
    torch.manual_seed(0)
    encoder = ActionEncoder(ActionEncoderConfig(hidden=64, depth=2, heads=4)).eval()
    chunk = torch.randn(1, 7, 5)
    padded = torch.cat([chunk, torch.randn(1, 13, 5) * 100], dim=1)  # garbage after the end
    with torch.no_grad():
        plain = encoder(chunk, torch.tensor([7]))
        masked = encoder(padded, torch.tensor([7]))
        assert plain.shape == (1, 32)
        assert torch.allclose(plain, masked, atol=1e-5)
        assert not torch.allclose(plain, encoder(padded, torch.tensor([20])), atol=1e-3)


def test_auroc_matches_hand_counted_pairs():
    from worlddp.eval.world_model import auroc

    scores = torch.tensor([0.9, 0.1, 0.8, 0.3, 0.5])
    labels = torch.tensor([1, 0, 0, 1, 0])
    # positives 0.9, 0.3 against negatives 0.1, 0.8, 0.5: 0.9 beats 3, 0.3 beats 1 -> 4 of 6
    assert auroc(scores, labels) == pytest.approx(4 / 6)
    assert auroc(scores, torch.zeros(5)) != auroc(scores, torch.zeros(5))  # nan without positives


def test_latent_env_passes_specs_and_runs_torchrls_cem_at_any_batch_size():
    from torchrl.envs.utils import check_env_specs
    from torchrl.modules import CEMPlanner

    from worlddp.planning.latent_env import HISTORY, LatentEnv, planning_start

    model = perturbed_model()
    env = LatentEnv(model, num_objects=1)
    check_env_specs(env)
    planner = CEMPlanner(env, planning_horizon=2, optim_steps=2, num_candidates=8, top_k=2)
    mask = torch.tensor([0.0, 0.0, 1.0])
    for batch in ((), (4,)):
        start = planning_start(
            torch.randn(*batch, 1, 3, 64), torch.randn(*batch, 3, 64), mask.expand(*batch, 3), torch.ones(*batch, 1)
        )
        with torch.no_grad():
            assert planner(start.clone())["action"].shape == (*batch, 32)
    # each env step is one batched CDiT step on the 1-frame history; the reward telescopes the goal distance
    start = planning_start(torch.randn(4, 1, 3, 64), torch.randn(4, 3, 64), mask.expand(4, 3), torch.ones(4, 1))
    actions = torch.randn(4, 3, 32)
    with torch.no_grad():
        td = start.clone()
        rewards = []
        for t in range(3):
            td.set("action", actions[:, t])
            td = env.step(td)
            rewards.append(td["next", "reward"])
            td = td["next"]
        expected = start[HISTORY]
        for t in range(3):
            expected = model.rollout(expected, actions[:, t : t + 1], torch.full((4, 1), 25.0))
        assert torch.allclose(td[HISTORY], expected, atol=1e-5)
        first = ((start[HISTORY][:, -1] - start["goal_slots"]).pow(2).mean(-1) * mask).sum(-1)
        last = ((expected[:, -1] - start["goal_slots"]).pow(2).mean(-1) * mask).sum(-1)
        assert torch.allclose(torch.stack(rewards).sum(0).squeeze(-1), first - last, atol=1e-5)


def test_modules_as_tensordict_modules():
    from tensordict import TensorDict

    from worlddp.modules.dynamics import (
        make_action_encoder,
        make_contact_head,
        make_dynamics,
    )

    td = TensorDict(
        {
            "action_chunk": torch.randn(2, 10, 5),
            "chunk_len": torch.tensor([10, 4]),
            "context_slots": torch.randn(2, 4, 3, 64),
            "context_latents": torch.randn(2, 4, 32),
            "context_gaps": torch.ones(2, 4),
            "contact_input": torch.randn(2, 192),
        },
        batch_size=[2],
    )
    make_action_encoder(ActionEncoderConfig(hidden=32, depth=1, heads=2))(td)
    make_dynamics(CDiTConfig(depth=1))(td)
    make_contact_head(ContactHeadConfig(num_objects=1), in_dim=192)(td)
    assert td["latent_action"].shape == (2, 32)
    assert td["predicted_slots"].shape == (2, 4, 3, 64)
    assert td["contact_logits"].shape == (2, 1)
