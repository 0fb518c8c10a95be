"""Write one PNG per task: start, goal and their entity masks, as the env gives them.

python recipes/show_task.py                      # all four tasks, 224 px, faithful look
python recipes/show_task.py task=scene-direct image_size=64 look=fast hydra.run.dir=/tmp/show
"""

from __future__ import annotations

from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

import worlddp  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from worlddp.envs import TASKS, OGBenchTask, generate_suite, get_task
from worlddp.figures import task_sheet


@hydra.main(config_path="../conf", config_name="show_task", version_base="1.3")
def main(cfg: DictConfig) -> list[Path]:
    names = list(TASKS) if cfg.task == "all" else [get_task(cfg.task, source="task=").name]
    out_dir = Path(HydraConfig.get().runtime.output_dir)
    written = []
    for name in names:
        suite = generate_suite(name, num_episodes=cfg.episode + 1)
        env = OGBenchTask(name, image_size=cfg.image_size, look=cfg.look, episodes=suite)
        obs, _ = env.reset(options={"episode": cfg.episode})
        sheet = task_sheet(
            title=f"{name}: episode {cfg.episode} of the test suite, {cfg.image_size} px, {cfg.look} look",
            start=obs["pixels"].transpose(1, 2, 0),
            goal=obs["goal_pixels"].transpose(1, 2, 0),
            start_labels=env.sim.render_labels(),
            goal_labels=env.goal_entity_labels,
            entities=env.task_spec.entities,
            scale=max(1, 224 // cfg.image_size),
        )
        env.close()
        path = out_dir / f"{name}.png"
        sheet.save(path)
        written.append(path)
        print(f"wrote {path}")
    return written


if __name__ == "__main__":
    main()
