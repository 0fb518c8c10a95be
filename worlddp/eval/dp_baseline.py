"""The DP40 / DP100 baselines: the diffusion policy alone, towards the final goal image of each episode.
(A direct loop over the suite; the evaluation harness of the hierarchical-policy issue replaces it.)"""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from worlddp.data.play_suite import play_suite
from worlddp.envs import make_env
from worlddp.envs.suites import DEFAULT_SUITE_SEED, generate_suite, load_suite
from worlddp.eval.suite_run import run_suite, summarise
from worlddp.policy import ChunkExecutor, load_trained_policy


def episode_suite(cfg: DictConfig, task: str, data_root: str):
    """``suite``: ``test`` (the task's seeded 50-episode suite), ``play`` (frame -> frame ``play_offset``
    later in held-out play episodes) or the path of a manifest."""
    if cfg.suite == "test":
        return generate_suite(task, max(cfg.episodes, 1), seed=DEFAULT_SUITE_SEED)
    if cfg.suite == "play":
        return play_suite(data_root, offset=cfg.play_offset, num_episodes=cfg.episodes, seed=cfg.seed)
    return load_suite(cfg.suite, task=task)


def evaluate_dp(cfg: DictConfig, out_dir: Path) -> dict:
    trained = load_trained_policy(cfg.policy_run)
    data_root = OmegaConf.load(Path(cfg.policy_run) / ".hydra" / "config.yaml").data
    suite = episode_suite(cfg, trained.task, data_root)
    episodes = min(cfg.episodes, len(suite))
    env = make_env(trained.task, image_size=trained.image_size, look=trained.look, seed=cfg.seed, episodes=suite, budget=cfg.budget, render_masks=False)
    executor = ChunkExecutor(trained.policy, trained.encoder, replan_every=cfg.replan_every, inference_steps=cfg.inference_steps)
    env.append_transform(executor.primer())
    try:
        records = run_suite(env, executor, range(episodes))
    finally:
        env.close()
    return {"method": "dp", "task": trained.task, "suite": str(cfg.suite), "horizon": trained.policy.cfg.horizon, **summarise(records), "per_episode": records}
