"""Backbones, feature cache, the OCE, its loss, and the shared trainer."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
import torch.nn as nn

from worlddp.modules.backbones import (
    DinoV2,
    PixelPatches,
    make_backbone,
    read_dinov2_weights,
)
from worlddp.modules.oce import ObjectCentricEncoder, OCEConfig, mask_iou, tversky_loss
from worlddp.train.trainer import TrainConfig, Trainer

from .conftest import run_script

ROOT = Path(__file__).resolve().parents[1]


def test_tversky_loss_equals_hand_computed_values_with_size_weights():
    # one frame, two entities over 4 patches
    masks = torch.tensor([[[0.9, 0.8, 0.1, 0.0], [0.1, 0.2, 0.9, 1.0]]])
    targets = torch.tensor([[[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 1.0, 1.0]]])
    # entity 0: TP 0.9, FN 0.1, FP 0.9;  entity 1: TP 2.1, FN 0.9, FP 0.1
    tv0 = 1 - (0.9 + 1e-6) / (0.9 + 0.99 * 0.1 + 0.01 * 0.9 + 1e-6)
    tv1 = 1 - (2.1 + 1e-6) / (2.1 + 0.99 * 0.9 + 0.01 * 0.1 + 1e-6)
    w0, w1 = 1.0, (1 / 3) ** 0.2  # sizes 1 and 3 patches
    expected = (w0 * tv0 + w1 * tv1) / (w0 + w1)
    assert tversky_loss(masks, targets).item() == pytest.approx(expected, rel=1e-5)


def test_tversky_loss_ignores_absent_entities_and_is_zero_for_perfect_masks():
    targets = torch.tensor([[[1.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]]])
    assert tversky_loss(targets.clone(), targets).item() == pytest.approx(0.0, abs=1e-6)
    wrong = torch.tensor([[[0.0, 0.0, 1.0], [1.0, 1.0, 0.0], [0.3, 0.3, 0.3]]])
    assert tversky_loss(wrong, targets).item() == pytest.approx(1.0, abs=1e-6), "absent entity 2 has no weight"


@pytest.mark.parametrize("name, slots, dim", [("cube-single", 3, 64), ("cube-triple", 5, 128), ("scene", 7, 1024)])
def test_oce_output_shapes_for_the_paper_configs(name, slots, dim):
    cfg = OCEConfig(num_slots=slots, slot_dim=dim, feature_dim=80, num_patches=64)
    model = ObjectCentricEncoder(cfg)
    slots_out, logits, recon = model(torch.randn(2, 4, 64, 80))
    assert slots_out.shape == (2, 4, slots, dim)
    assert logits.shape == (2, 4, slots, 64)
    assert recon.shape == (2, 4, 64, 80)
    with pytest.raises(ValueError, match="built for 64 patches of 80 features"):
        model(torch.randn(2, 16, 80))


def test_mask_iou_per_entity():
    logits = torch.tensor([[[5.0, 5.0, 0.0, 0.0], [0.0, 0.0, 5.0, 5.0]]])
    labels = torch.tensor([[0, 1, 1, 1]])
    assert mask_iou(logits, labels, 2).tolist() == pytest.approx([0.5, 2 / 3])


def test_pixel_backbone_shapes_and_patch_size_errors():
    features = PixelPatches(patch_size=4)(torch.randint(0, 255, (2, 3, 64, 64), dtype=torch.uint8))
    assert features.shape == (2, 256, 3 * 16 + 32)
    with pytest.raises(ValueError, match="multiples of its patch size 14, got 64x64"):
        DinoV2(depth=1)(torch.zeros(1, 3, 64, 64, dtype=torch.uint8))


def test_dinov2_builds_with_random_weights_and_loads_its_own_checkpoint(tmp_path):
    torch.manual_seed(0)
    model = DinoV2()
    assert sum(p.numel() for p in model.parameters()) == pytest.approx(22.06e6, rel=0.01)
    path = tmp_path / "dinov2_vits14_pretrain.pth"
    torch.save(model.state_dict(), path)
    backbone = make_backbone("dinov2", weights=str(path))
    images = torch.randint(0, 255, (2, 3, 112, 112), dtype=torch.uint8)
    with torch.no_grad():
        assert torch.equal(backbone.module(images), model.eval()(images))
        assert backbone.module(images).shape == (2, 64, 384)


def to_transformers_names(state: dict) -> dict:
    """The official names renamed as transformers' Dinov2Model stores them (the test's own mapping)."""
    out = {
        "embeddings.cls_token": state["cls_token"],
        "embeddings.mask_token": state["mask_token"],
        "embeddings.position_embeddings": state["pos_embed"],
        "embeddings.patch_embeddings.projection.weight": state["patch_embed.proj.weight"],
        "embeddings.patch_embeddings.projection.bias": state["patch_embed.proj.bias"],
        "layernorm.weight": state["norm.weight"],
        "layernorm.bias": state["norm.bias"],
    }
    for i in range(12):
        b, e = f"blocks.{i}.", f"encoder.layer.{i}."
        for part in ("weight", "bias"):
            q, k, v = state[b + f"attn.qkv.{part}"].chunk(3)
            out |= {e + f"attention.attention.query.{part}": q, e + f"attention.attention.key.{part}": k}
            out |= {
                e + f"attention.attention.value.{part}": v,
                e + f"attention.output.dense.{part}": state[b + f"attn.proj.{part}"],
            }
            for n in ("norm1", "norm2"):
                out[e + f"{n}.{part}"] = state[b + f"{n}.{part}"]
            for n in ("fc1", "fc2"):
                out[e + f"mlp.{n}.{part}"] = state[b + f"mlp.{n}.{part}"]
        out[e + "layer_scale1.lambda1"], out[e + "layer_scale2.lambda1"] = (
            state[b + "ls1.gamma"],
            state[b + "ls2.gamma"],
        )
    return out


def test_dinov2_reads_a_saved_transformers_folder(tmp_path):
    model = DinoV2()
    torch.save(to_transformers_names(model.state_dict()), tmp_path / "pytorch_model.bin")
    loaded = read_dinov2_weights(tmp_path)
    for name, tensor in model.state_dict().items():
        assert torch.equal(loaded[name], tensor), name


def test_missing_dinov2_weights_say_where_to_get_them(tmp_path):
    with pytest.raises(FileNotFoundError, match="never downloads them: fetch the official ViT-S/14"):
        make_backbone("dinov2", weights=str(tmp_path / "nope.pth"))
    with pytest.raises(ValueError, match="needs backbone.weights=PATH"):
        make_backbone("dinov2")


class _Toy(nn.Module):
    def __init__(self):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(4, 16), nn.Dropout(0.2), nn.Linear(16, 1))


def _toy_trainer(out_dir: Path, crash_at: int | None = None, steps: int = 12) -> Trainer:
    torch.manual_seed(123)
    model = _Toy()
    generator = torch.Generator().manual_seed(0)
    calls = {"n": 0}

    def sample():
        calls["n"] += 1
        if crash_at is not None and calls["n"] == crash_at:
            raise KeyboardInterrupt("killed")
        x = torch.randn(8, 4, generator=generator)
        return {"x": x, "y": x.sum(-1, keepdim=True)}

    def loss_fn(model, batch):
        return {"loss": ((model.net(batch["x"]) - batch["y"]) ** 2).mean()}

    cfg = TrainConfig(steps=steps, lr=1e-2, ckpt_every=4, log_every=1, seed=0)
    return Trainer(model, loss_fn, sample, generator, cfg, out_dir)


def test_resume_continues_bit_for_bit(tmp_path):
    straight = _toy_trainer(tmp_path / "straight")
    straight.fit(progress=False)
    interrupted = _toy_trainer(tmp_path / "resumed", crash_at=7)  # dies during step 7: last checkpoint at 4
    with pytest.raises(KeyboardInterrupt):
        interrupted.fit(progress=False)
    resumed = _toy_trainer(tmp_path / "resumed")
    with pytest.raises(FileExistsError, match="resume=true"):
        resumed.fit(progress=False)
    resumed.fit(resume=True, progress=False)
    assert resumed.step == 12
    for a, b in zip(straight.model.parameters(), resumed.model.parameters()):
        assert torch.equal(a, b)


def test_a_run_whose_warmup_is_one_step_trains(tmp_path):
    trainer = _toy_trainer(tmp_path, steps=10)  # 10 % warm-up of 10 steps: one step, a division by zero in OneCycleLR
    trainer.fit(progress=False)
    assert trainer.step == 10


def test_backbone_and_cache_mismatch_raise(tmp_path):
    from worlddp.data.collect import CollectionConfig, collect
    from worlddp.data.features import (
        FeatureCacheMismatch,
        cache_features,
        open_features,
    )
    from worlddp.data.render import render

    root = tmp_path / "ds"
    collect(root, CollectionConfig("cube-single", episodes=1, episode_len=12), progress=False)
    render(root, image_size=32, look="fast", progress=False)
    cache_features(root, "32px-fast", make_backbone("pixels", 4), progress=False)
    assert open_features(root, "32px-fast", make_backbone("pixels", 4))["features"].shape == (12, 64, 80)
    with pytest.raises(
        FeatureCacheMismatch, match="no feature cache for rendition 32px-fast and backbone pixels .patch 8"
    ):
        open_features(root, "32px-fast", make_backbone("pixels", 8))
    render(root, image_size=16, look="fast", progress=False)
    with pytest.raises(FeatureCacheMismatch, match="rendition 16px-fast"):
        open_features(root, "16px-fast", make_backbone("pixels", 4))


def test_the_training_recipes_write_metrics_checkpoints_logs_and_pictures(tiny_runs):
    runs = tiny_runs
    metrics = json.loads((runs.oce / "metrics.json").read_text())
    assert metrics["steps"] == 6 and set(metrics) >= {"miou", "iou_robot", "iou_background", "iou_cube"}
    assert (runs.oce / "oce_masks.png").stat().st_size > 1000
    assert (runs.oce / "last.pt").exists()
    scalars = runs.oce / "oce" / "scalars"
    assert (scalars / "train" / "loss.csv").read_text().count("\n") >= 6, "the CSV logger got every step"
    assert (scalars / "val" / "miou.csv").exists()
    from worlddp.data.slots import open_slots

    assert open_slots(runs.data, runs.slots)["slots"].shape == (24, 3, 64)
    metrics = json.loads((runs.dynamics / "metrics.json").read_text())
    assert metrics["steps"] == 4 and {"error_ratio_1", "error_ratio_3"} <= set(metrics)
    assert "auroc_cube" in json.loads((runs.contact / "metrics.json").read_text())
    small = ["batch_size=4", "train.steps=4", "train.eval_every=2", "train.log_every=1", "threads=1"]
    tmp = runs.oce.parent
    from_reconstruction = run_script(
        "recipes/train.py",
        "stage=contact",
        f"data={runs.data}",
        f"slots={runs.slots}",
        "contact.input=reconstruction",
        *small,
        f"hydra.run.dir={tmp / 'contact-recon'}",
    )
    assert from_reconstruction.returncode == 0, from_reconstruction.stderr[-2000:]
    evaluated = run_script(
        "recipes/evaluate_wm.py",
        f"dynamics_run={runs.dynamics}",
        f"contact_run={runs.contact}",
        "batch_size=4",
        "planner_gap=2",
        "planner_horizon=3",
        f"hydra.run.dir={tmp / 'wm'}",
    )
    assert evaluated.returncode == 0, evaluated.stderr[-2000:]
    metrics = json.loads((tmp / "wm" / "metrics.json").read_text())
    assert {"error_ratio_1", "error_ratio_4", "auroc_cube"} <= set(metrics)
    assert {"planner_ratio_3", "planner_object_ratio_1", "planner_object_ratio_3"} <= set(metrics), (
        "the planner's own moves"
    )
    assert (tmp / "wm" / "rollout.png").stat().st_size > 1000


def test_the_pixel_decoder_stage_trains_on_the_slot_cache_and_draws_its_images_under_the_rollout(tiny_runs):
    from PIL import Image

    runs, tmp = tiny_runs, tiny_runs.oce.parent
    small = ["batch_size=4", "train.steps=4", "train.eval_every=2", "train.log_every=1", "threads=1"]
    trained = run_script(
        "recipes/train.py",
        "stage=pixel_decoder",
        f"data={runs.data}",
        f"slots={runs.slots}",
        *small,
        f"hydra.run.dir={tmp / 'decoder'}",
    )
    assert trained.returncode == 0, trained.stderr[-2000:]
    metrics = json.loads((tmp / "decoder" / "metrics.json").read_text())
    assert metrics["steps"] == 4 and metrics["psnr"] > 0 and metrics["psnr_mean_image"] > 0, (
        "PSNR beside the mean image's"
    )
    from worlddp.runs.loaders import load_pixel_decoder

    decoder = load_pixel_decoder(tmp / "decoder")
    images = decoder.images(torch.zeros(2, 5, decoder.cfg.num_slots, decoder.cfg.slot_dim))
    assert images.shape == (2, 5, 3, 32, 32) and images.dtype == torch.uint8
    evaluated = run_script(
        "recipes/evaluate_wm.py",
        f"dynamics_run={runs.dynamics}",
        f"decoder_run={tmp / 'decoder'}",
        "batch_size=4",
        "planner_gap=null",
        f"hydra.run.dir={tmp / 'wm-decoded'}",
    )
    assert evaluated.returncode == 0, evaluated.stderr[-2000:]
    with Image.open(
        tmp / "wm-decoded" / "rollout.png"
    ) as sheet:  # 4 windows, 32 px drawn 4x, 4 px apart, 14 px of text
        assert sheet.height == 14 + 4 * 3 * (4 * 32 + 4), "three panels per window: frames, masks, decoded predictions"


def test_patch_labels_follow_the_fifteen_percent_rule():
    from worlddp.modules.oce import patch_targets

    labels = torch.ones(1, 4, 8, dtype=torch.long)  # background, two 4x4 patches
    labels[0, :2, :2] = 2  # the cube covers 4 / 16 = 25 % of patch 0
    labels[0, :, 4:] = 0  # the robot covers all of patch 1 ...
    labels[0, 0, 4] = 2  # ... but for a cube pixel (6 %)
    masks, patch_labels = patch_targets(labels, 3, 4)
    assert patch_labels.tolist() == [[2, 0]], "an object over 15 % wins the patch; under 15 % it does not"
    assert masks[0, :, 0].tolist() == [False, True, True] and masks[0, :, 1].tolist() == [True, False, False]


def test_episode_gifs_add_the_pixel_decoders_image_of_the_current_subgoal(tmp_path):
    from PIL import Image
    from tensordict import TensorDict

    from worlddp.figures import save_episode_video

    steps, size = 6, 16
    episode = TensorDict(
        {
            "pixels": torch.zeros(steps, 3, size, size, dtype=torch.uint8),
            "goal_pixels": torch.zeros(steps, 3, size, size, dtype=torch.uint8),
            ("hl", "subgoal"): torch.zeros(steps, 3, 8),
        },
        batch_size=[steps],
    )
    decoded = []

    def images(slots):
        decoded.append(slots.shape)
        return torch.full((len(slots), 3, size, size), 200, dtype=torch.uint8)

    save_episode_video(episode, tmp_path / "episode.gif", subgoal_images=images)
    with Image.open(tmp_path / "episode.gif") as gif:
        assert gif.size == (3 * size * 2, size * 2) and gif.n_frames == 3, "camera | goal | the subgoal as an image"
    assert decoded == [torch.Size([3, 3, 8])], "every second step's subgoal, decoded in one call"
