"""Where a WorldDP episode fails, by giving its diffusion policy better subgoals than a planner can: on a
trajectory suite of the entity-state track, the DP tracks, ``every`` env steps at a time, subgoals made
from the held-out play episode the suite's goal comes from (re-simulated from its provenance), then the
goal itself until the budget ends.

    python benchmarks/oracle_subgoals.py --policy RUN/policy --dynamics RUN/dynamics --suite SUITE.json \
        --out DIR [--task TASK] [--contact RUN/contact] [--ensemble MEMBER ...] [--episodes 50] [--every 33] \
        [--workers 2] [--no-grasp-correction] \
        [--planner planner=pf planner.optim_steps=10 planner.running_cost=true [planner.real_latents=true]]

Two kinds of subgoals, each one evaluation written as DIR/KIND/metrics.json (as recipes/evaluate.py writes
it, so ``benchmarks/compare_runs.py`` sets it beside a planner's run episode by episode):

* ``real``: the play episode's own frames ``every``, 2 ``every``, ... steps after the start: what this DP
  does with subgoals that real motion reaches (its failures are the DP's, or the grasp correction's).
* ``imagined``: the world model's imagination of the same frames, one move per ``every`` steps over the
  oracle's own actions from the start tokens (what the planner would hand over had it found those actions).
  Its drop from ``real`` is the world model's; WorldDP's drop from it comes from the plans the search
  picks instead.

The grasp correction is on, as in WorldDP's evaluation (``--no-grasp-correction``: off, as DP40's).
``--trace INDEX`` instead re-runs that suite episode alone with the real subgoals and prints, every 6 steps
of its first ``--trace-steps``, the end effector and the scored objects beside the subgoal's.

Then, for each episode's start, the planner (``--planner``: recipes/evaluate.py overrides) makes its first
plan, and the oracle's latent actions and that plan are ranked under the planner's own cost, with how far
each plan's latents lie from real play chunks' (DIR/plan_returns.json). With ``planner.real_latents=true``
the plan is made of real chunks, so it is also played open loop in the simulator: how far the cube moves
in its first move and how far from its goal it ends, imagined against real.
"""

from __future__ import annotations

import argparse
import json
import statistics
from dataclasses import dataclass
from pathlib import Path

import torch
from omegaconf import OmegaConf
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from timing import print_table

import worlddp  # noqa: F401  (before torchrl.envs, which imports mujoco: sets MUJOCO_GL for the renders)

# isort: split
from torchrl.data import Unbounded
from torchrl.envs import Compose, TensorDictPrimer

from worlddp.data.dataset import PlayData
from worlddp.data.trajectory_suite import replay_play_frames
from worlddp.envs import get_task, keys
from worlddp.envs.entities import EntityLayout, simulator_features
from worlddp.envs.suites import load_suite
from worlddp.eval.harness import Method, evaluate_method, rerun_episode
from worlddp.eval.methods import with_grasp_correction
from worlddp.eval.phantoms import CARRIED, STILL, farthest_cube_move, phantom
from worlddp.eval.planning import plan_latent_distance
from worlddp.pipeline.dry_run import composed
from worlddp.planning import INIT_MEANS, PLAN, SUBGOALS, PlannerConfig, make_planner, planning_start, select_targets
from worlddp.planning.models import PRIOR_SEED
from worlddp.policy import ChunkExecutor
from worlddp.policy.grasp import GraspCorrection, GraspCorrectionConfig, graspable_entities
from worlddp.policy.keys import STEP, SUBGOAL
from worlddp.runs.loaders import load_trained_policy, load_world_model

STEP_COUNT = "step_count"  # the env's StepCounter: steps taken in the episode


class TableSubgoals(TensorDictModuleBase):
    """Writes at ``SUBGOAL`` the subgoal of the current episode and step from ``table`` (E, K, N, d): entry
    step // ``every``, the last one once they run out. A new subgoal starts a new DP chunk, as the
    hierarchical policy's do (``STEP`` set to ``replan_every``, which makes the executor sample)."""

    def __init__(self, table: torch.Tensor, every: int, replan_every: int):
        super().__init__()
        self.table, self.every, self.replan_every = table, int(every), int(replan_every)
        self.in_keys, self.out_keys = [keys.EPISODE_INDEX, STEP_COUNT, STEP], [SUBGOAL, STEP]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        episode = tensordict.get(keys.EPISODE_INDEX).squeeze(-1)  # (*B,)
        steps = tensordict.get(STEP_COUNT).squeeze(-1)  # (*B,)
        entry = (steps // self.every).clamp(max=self.table.shape[1] - 1)
        tensordict.set(SUBGOAL, self.table[episode, entry])
        switch = (steps > 0) & (steps % self.every == 0) & (steps // self.every < self.table.shape[1])
        step = tensordict.get(STEP)
        tensordict.set(STEP, torch.where(switch[..., None], torch.full_like(step, self.replan_every), step))
        return tensordict


@dataclass
class OracleFrames:
    """Per suite episode: ``real`` and ``imagined`` subgoal tables (E, K, N, d), K - 1 subgoals ``every``
    steps apart then the goal; the ``start`` tokens (E, N, d), end effector ``ee_pos`` (E, 3), the oracle's
    ``latents`` (E, K - 1, A), one latent action per subgoal, and the ``start_states``; ``replay`` plays
    chunks from a state on the task's simulator."""

    real: torch.Tensor
    imagined: torch.Tensor
    start: torch.Tensor
    ee_pos: torch.Tensor
    latents: torch.Tensor
    start_states: list
    sim: object
    layout: EntityLayout

    def replay(self, state, chunks: torch.Tensor) -> torch.Tensor:
        """The entity features (T, E, 9) after each of ``chunks`` (T, gap, 5) played open loop from ``state``."""
        self.sim.set_state(state)
        after = []
        for chunk in chunks:
            for action in chunk.numpy():
                self.sim.step(action)
            after.append(simulator_features(self.layout, self.sim))
        return torch.stack(after)


def oracle_frames(suite, trained, wm, every: int) -> OracleFrames:
    """The suite's play episodes re-simulated, their frames as tokens and the world model's imagination."""
    offset = int(suite.provenance["offset"])
    marks = list(range(every, offset, every))  # env steps after the start: 33, 66, 99 for 100 and 33
    frames = replay_play_frames(suite, [0, *marks, offset])
    spec = get_task(suite.task)
    sim = spec.make_simulator(image_size=64, look="fast")
    layout = EntityLayout.of(spec, sim)

    def tokens(state) -> torch.Tensor:
        sim.set_state(state)
        return trained.encoder(simulator_features(layout, sim)[None])[0]  # (N, d)

    out = {"real": [], "imagined": [], "start": [], "ee_pos": [], "latents": []}
    for states, actions in frames:
        row = torch.stack([tokens(s) for s in states])  # (1 + K, N, d): start, subgoals, goal
        sim.set_state(states[0])
        chunks = actions[: len(marks) * every].reshape(len(marks), every, -1)  # (K - 1, every, 5)
        with torch.no_grad():
            latents = wm.model.encoder(chunks, torch.full((len(marks),), every))  # (K - 1, A)
            gaps = torch.full((1, len(marks)), float(every))
            moves = wm.model.dynamics.rollout(row[None, :1], latents[None], gaps)[0]  # (K - 1, N, d)
        out["real"].append(row[1:])
        out["imagined"].append(torch.cat([trained.encoder.project(moves), row[-1:]]))
        out["start"].append(row[0])
        out["ee_pos"].append(torch.as_tensor(sim.proprio()["ee_pos"], dtype=torch.float32))
        out["latents"].append(latents)
    # sim is left open: closing OGBench's env here ends this process's EGL context, which the evaluation's
    # grasp-correction picture renders with afterwards
    stacked = {name: torch.stack(rows) for name, rows in out.items()}
    return OracleFrames(**stacked, start_states=[states[0] for states, _ in frames], sim=sim, layout=layout)


def plan_returns(frames: OracleFrames, suite, wm, encoder, planner_cfg: PlannerConfig) -> list[dict]:
    """Per episode, from its start towards its goal under the planner's own cost: the return (minus the cost)
    of the oracle's latent actions and of the plan the planner finds (its first plan of an episode), and how
    far each lies from the latents of real play chunks (``plan_latent_distance_ratio``: about 1 inside them).
    With ``real_latents`` the plan is made of real chunks: they are played open loop in the simulator, and
    ``cube_outcomes`` compares what happens with what the world model imagined."""
    planner, seeds = make_planner(planner_cfg, wm.latent_env(planner_cfg)), wm.seeds(planner_cfg)
    prior = wm.latent_prior(planner_cfg.gap)
    library = wm.play_chunks(planner_cfg.gap)  # (K, gap, 5): the chunks whose latents the prior holds
    play = PlayData(wm.data)
    library_rows = play.chunk_rows(len(library), planner_cfg.gap, seed=PRIOR_SEED)  # (K, gap): where play made them
    cubes = graspable_entities(suite.task)

    num_objects = len(get_task(suite.task).objects)
    rows = []
    for index in range(len(suite)):
        slots, goal = frames.start[index][None], frames.real[index, -1][None]  # (1, N, d) each
        mask, reference = select_targets(slots, goal, "all", num_objects)
        start = planning_start(slots[:, None], goal, mask, reference)
        torch.manual_seed(index)
        if seeds is not None:
            start.set(INIT_MEANS, seeds(frames.ee_pos[index][None], slots))
        out = planner(start.clone())
        plan = out[PLAN]  # (1, T, A)
        oracle = planner.action_spec.project(frames.latents[index][None])  # (1, T, A)
        with torch.no_grad():
            returns, _ = planner.evaluate(start, torch.stack([oracle, plan], dim=-3))  # (1, 2)
        row = {
            "episode": index,
            "oracle_return": float(returns[0, 0]),
            "plan_return": float(returns[0, 1]),
            "oracle_latent_distance": plan_latent_distance(oracle, prior)["plan_latent_distance_ratio"],
            "plan_latent_distance": plan_latent_distance(plan, prior)["plan_latent_distance_ratio"],
        }
        if planner_cfg.real_latents:  # the plan is real chunks: play them and compare with what was imagined
            chosen = prior.nearest(plan[0])[1]  # (T,) library indices
            real = frames.replay(frames.start_states[index], library[chosen])  # (T, E, 9)
            imagined = encoder.features(out[SUBGOALS][0])  # (T, N, d) in world units
            row |= cube_outcomes(encoder.features(slots[0]), imagined, real, encoder.features(goal[0]), cubes)
            made = play.gather(library_rows[chosen[0]][[0, -1]])  # the first chunk's first and last frames in play
            row["first_chunk_touching_in_play"] = bool(made[keys.CONTACT][0].any())
            moved = made[keys.CUBE_POS][1] - made[keys.CUBE_POS][0]  # (cubes, 3)
            row["first_chunk_cube_move_in_play"] = float(moved.norm(dim=-1).max())
        rows.append(row)
    return rows


def cube_outcomes(start, imagined, real, goal, cubes: list[int]) -> dict:
    """How far the cubes move in a plan's first move and end from their goal (m, the farthest cube), imagined
    (T, N, 9) and played (T, N, 9), from start and goal features (N, 9)."""

    def farthest(a, b):  # (N, 9) twice -> the largest cube distance
        return float(farthest_cube_move(b[None], a[None], cubes)[0])

    return {
        "first_move_imagined": farthest(imagined[0], start),
        "first_move_real": farthest(real[0], start),
        "goal_distance_imagined": farthest(imagined[-1], goal),
        "goal_distance_real": farthest(real[-1], goal),
    }


def oracle_method(task: str, trained, table: torch.Tensor, every: int, kind: str) -> Method:
    executor = ChunkExecutor(trained.policy, trained.encoder, replan_every=10, goal_key=SUBGOAL)
    policy = TensorDictSequential(TableSubgoals(table, every, executor.replan_every), executor)
    primer = Compose(
        executor.primer(), TensorDictPrimer({SUBGOAL: Unbounded(trained.encoder.slot_shape)}, default_value=0.0)
    )
    info = {"label": f"DP on {kind} play subgoals", "subgoals": kind, "steps_per_subgoal": every}
    return Method("oracle-subgoals", task, policy, primer, None, None, info=info)


def print_trace(method: Method, suite, budget: int, index: int, encoder, steps: int) -> None:
    """Suite episode ``index`` re-run alone: every 6th step, the end effector and the objects' first feature
    (a button's state, a slide's position), observed and in the subgoal being tracked."""
    episode = rerun_episode(method, suite, budget, index, steps=steps)
    raw, subgoals = episode[keys.ENTITY_STATE], encoder.features(episode[SUBGOAL])  # (T, N, 9) each

    def rounded(values: torch.Tensor) -> list[float]:
        return [round(v, 3) for v in values.tolist()]

    for t in range(0, len(raw), 6):
        print(t, "ee", rounded(raw[t, 0, :3]), "subgoal ee", rounded(subgoals[t, 0, :3]),
              "objects", rounded(raw[t, 3:, 0]), "subgoal objects", rounded(subgoals[t, 3:, 0]))  # fmt: skip


def solved_of(metrics: dict, start: str) -> str:
    """'k of n' episodes solved among those whose gripper starts touching an object (``contact``) or not."""
    n = metrics[f"episodes_start_{start}"]
    return f"{round((metrics[f'success_start_{start}'] or 0) * n)} of {n}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", required=True)
    parser.add_argument("--dynamics", required=True)
    parser.add_argument("--contact", default=None, help="the contact run of the planner's cost (none: no contact term)")
    parser.add_argument(
        "--ensemble", nargs="*", default=[], help="ensemble_runs of the planner (pessimistic cost; running cost only)"
    )
    parser.add_argument("--suite", required=True)
    parser.add_argument("--task", default=None, help="the suite's task (default: the policy's; scene-composite too)")
    parser.add_argument("--out", required=True)
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--every", type=int, default=33)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--no-grasp-correction", action="store_true")
    parser.add_argument("--trace", type=int, default=None, help="re-run this suite episode with real subgoals, printed")
    parser.add_argument("--trace-steps", type=int, default=120)
    parser.add_argument(
        "--planner",
        nargs="*",
        default=["planner=pf", "planner.optim_steps=10", "planner.running_cost=true"],
        help="recipes/evaluate.py overrides of the planner whose cost ranks the oracle's actions",
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    trained, wm = load_trained_policy(args.policy), load_world_model(args.dynamics, args.contact, args.ensemble)
    if trained.image_size is not None:
        raise SystemExit(f"{args.policy} is a pixel run: this benchmark reads subgoals from simulator states")
    task = args.task or trained.task
    if get_task(task).objects != get_task(trained.task).objects:
        raise SystemExit(f"--task {task} has other objects than the policy's task {trained.task}")
    suite = load_suite(args.suite, task).head(args.episodes)
    out = Path(args.out)
    budget = 2 * int(suite.provenance["offset"])
    if args.trace is not None:
        suite = suite.head(args.trace + 1)
    frames = oracle_frames(suite, trained, wm, args.every)

    def method_of(kind: str) -> Method:
        method = oracle_method(suite.task, trained, getattr(frames, kind), args.every, kind)
        if args.no_grasp_correction:
            return method
        return with_grasp_correction(method, GraspCorrection(graspable_entities(suite.task), GraspCorrectionConfig()))

    if args.trace is not None:
        print_trace(method_of("real"), suite, budget, args.trace, trained.encoder, args.trace_steps)
        return
    rows, starts = [], {}
    for kind in ("real", "imagined"):
        method = method_of(kind)
        (out / kind).mkdir(parents=True, exist_ok=True)
        metrics = evaluate_method(method, suite, budget, out / kind, workers=args.workers, videos=0)
        (out / kind / "metrics.json").write_text(json.dumps(metrics, indent=1))
        starts = {r["episode"]: "contact" if r["start_contact"] else "free" for r in metrics["per_episode"]}
        rows.append(
            [
                kind,
                f"{metrics['success']:.0%}",
                solved_of(metrics, "contact"),
                solved_of(metrics, "free"),
                f"{metrics['wall_seconds']:.0f}",
            ]
        )
    print(f"{suite.task}: DP {args.policy}, world model {args.dynamics}, {len(suite)} episodes of {args.suite}")
    print_table(["subgoals", "success", "start in contact", "start free", "seconds"], rows)

    cfg = composed("evaluate", [f"task={suite.task}", *args.planner])
    planner_cfg = PlannerConfig.from_config(OmegaConf.to_container(cfg.planner, resolve=True))
    if (planner_cfg.gap, planner_cfg.planning_horizon) != (args.every, frames.latents.shape[1]):
        print(f"planner gap {planner_cfg.gap} x T {planner_cfg.planning_horizon}: not the oracle's moves, no returns")
        return
    returns = plan_returns(frames, suite, wm, trained.encoder, planner_cfg)
    (out / "plan_returns.json").write_text(json.dumps(returns, indent=1))
    table = []
    for start in ("contact", "free"):
        mine = [r for r in returns if starts[r["episode"]] == start]
        better = sum(r["oracle_return"] > r["plan_return"] for r in mine)
        median = {key: statistics.median(r[key] for r in mine) for key in mine[0] if key != "episode"}
        table.append(
            [
                start,
                f"{better} of {len(mine)}",
                f"{len(mine) - better} of {len(mine)}",
                f"{-median['oracle_return']:.3f} / {-median['plan_return']:.3f}",
                f"{median['oracle_latent_distance']:.2f} / {median['plan_latent_distance']:.2f}",
            ]
        )
    if planner_cfg.real_latents:
        outcome = []
        for start in ("contact", "free"):
            mine = [r for r in returns if starts[r["episode"]] == start]
            median = {key: statistics.median(r[key] for r in mine) for key in mine[0] if key != "episode"}
            carries = [
                r for r in mine if phantom(torch.tensor(r["first_move_imagined"]), torch.tensor(r["first_move_real"]))
            ]
            touching = sum(r["first_chunk_touching_in_play"] for r in carries)
            outcome.append(
                [
                    start,
                    f"{100 * median['first_move_imagined']:.1f} / {100 * median['first_move_real']:.1f}",
                    f"{len(carries)} of {len(mine)}",
                    f"{touching} of {len(carries)}",
                    f"{100 * median['goal_distance_imagined']:.1f} / {100 * median['goal_distance_real']:.1f}",
                ]
            )
        print("the planner's first plan played open loop (its latents are real chunks'): imagined / real")
        print_table(
            [
                "start",
                "cube move in the first move (cm, median)",
                f"imagined > {100 * CARRIED:.0f} cm, real < {100 * STILL:.0f} cm",
                "of those, chunks play made touching a cube",
                "cube distance to goal after the plan (cm, median)",
            ],
            outcome,
        )
    print(f"first plan of each episode, {' '.join(args.planner)}: which of two plans the planner's cost ranks higher")
    print_table(
        [
            "start",
            "the oracle's actions (the search missed them)",
            "the planner's plan",
            "median cost, oracle / plan",
            "median latent distance to real chunks (x typical), oracle / plan",
        ],
        table,
    )


if __name__ == "__main__":
    main()
