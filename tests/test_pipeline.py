"""The one-command pipeline: a micro run writes every artifact and a second run skips every stage; the
paper experiments pass their dry run, and an inconsistent override fails naming both values."""

from __future__ import annotations

import json
import os

import pytest

from .conftest import run_script


def test_micro_pipeline_writes_every_artifact_and_a_rerun_skips_every_stage(micro_pipeline, tmp_path):
    root, first = micro_pipeline
    assert first.returncode == 0, first.stderr[-3000:]
    assert "[12/12] eval-cube-single-trajectory-dp: done" in first.stdout
    expected = [
        "data/dataset.json",
        "data/renditions/32px-fast/rendition.json",
        "oce/last.pt",
        "oce/oce_masks.png",
        "dynamics/last.pt",
        "contact/last.pt",
        "policy/last.pt",
        "evaluate_wm/rollout.png",
        "eval-cube-single-trajectory-worlddp-pf/metrics.json",
        "eval-cube-single-trajectory-dp/results.md",
        "eval-cube-single-trajectory-dp/distance.png",
        "suites/cube-single-trajectory.json",
        "report.md",
        "success.png",
        "curve_oce.png",
        "curve_dynamics.png",
        "curve_contact.png",
        "curve_policy.png",
    ]
    missing = [path for path in expected if not (root / path).exists()]
    assert not missing, missing
    assert list((root / "data" / "slots").glob("oce-*")) and list((root / "data" / "features").iterdir())
    report = (root / "report.md").read_text()
    assert "| WorldDP |" in report and "DP8" in report and "## Time per stage" in report
    from PIL import Image

    for name, panels in (("worlddp-pf", 3), ("dp", 2)):  # camera | goal (| current subgoal as masks)
        with Image.open(root / f"eval-cube-single-trajectory-{name}" / "episode_000.gif") as gif:
            assert gif.n_frames == 5 and gif.size == (panels * 32 * 2, 32 * 2)
    metrics = json.loads((root / "eval-cube-single-trajectory-worlddp-pf" / "metrics.json").read_text())
    assert metrics["planner"] == "pf" and metrics["plans"] >= 1 and metrics["plan_seconds_median"] > 0
    assert metrics["suite_kind"] == "trajectory" and {"initial_distance", "final_distance", "tracking"} <= set(
        metrics["per_episode"][0]
    )
    assert "## Where the episodes fail" in report
    table = run_script("recipes/report.py", f"runs=[{root}]", f"hydra.run.dir={tmp_path / 'report'}")
    assert table.returncode == 0, table.stderr[-3000:]
    assert (
        "| WorldDP |" in (tmp_path / "report" / "report.md").read_text()
        and (tmp_path / "report" / "report.png").exists()
    )
    again = run_script("recipes/pipeline.py", "experiment=micro", f"hydra.run.dir={root}", timeout=300)
    assert again.returncode == 0, again.stderr[-3000:]
    assert again.stdout.count("skipped") == 12 and "running" not in again.stdout
    changed = run_script(
        "recipes/pipeline.py",
        "experiment=micro",
        'experiment.contact=["batch_size=8","train.steps=4"]',
        f"hydra.run.dir={root}",
    )
    assert changed.returncode != 0 and "stage contact" in changed.stderr and "other settings" in changed.stderr
    assert (root / "contact" / "last.pt").exists(), "nothing already written is lost"


@pytest.mark.parametrize("experiment", ["paper-cube-single", "paper-cube-triple", "paper-scene"])
def test_paper_experiments_pass_their_dry_run(experiment):
    from worlddp.pipeline.dry_run import composed, dry_run

    rows = dry_run(composed("pipeline", [f"experiment={experiment}"], resolve=False).experiment, log=lambda line: None)
    by_stage = {r["stage"]: r for r in rows if r["steps"]}
    assert by_stage["dynamics"]["steps"] == 156250 and by_stage["policy"]["batch"] == 48
    assert any("Q=600" in r["model"] for r in rows)


def test_an_inconsistent_override_fails_naming_bothoverride_values(tmp_path):
    result = run_script(
        "recipes/pipeline.py",
        "experiment=paper-cube-single",
        "dry_run=true",
        'experiment.oce=["oce=cube-single","oce.num_slots=4"]',
        f"hydra.run.dir={tmp_path}",
    )
    assert result.returncode != 0
    assert "oce.num_slots=4 but the task has 3 entities" in result.stderr


def test_the_device_goes_to_the_model_stages_and_not_into_their_settings(tmp_path):
    from worlddp.pipeline.dry_run import composed
    from worlddp.pipeline.stages import run_pipeline

    calls = tmp_path / "calls.txt"
    recorder = tmp_path / "python"  # stands in for the interpreter: records each stage's command, runs nothing
    recorder.write_text(f'#!/bin/sh\necho "$@" >> {calls}\n')
    recorder.chmod(0o755)
    experiment = composed("pipeline", ["experiment=micro"]).experiment
    run_pipeline(experiment, tmp_path / "run", python=str(recorder), log=lambda line: None, device="cuda")
    # each line: -m worlddp.recipes.<recipe> <first argument> ...
    commands = {
        line.split()[1].rsplit(".", 1)[-1] + ".py " + line.split()[2]: line for line in calls.read_text().splitlines()
    }
    assert (
        "train.device=cuda" in commands["train.py stage=oce"]
        and "train.device=cuda" in commands["train.py stage=policy"]
    )
    assert "device=cuda" in commands["cache_features.py data=" + str(tmp_path / "run" / "data")]
    lines = calls.read_text().splitlines()
    evaluations = [c for c in lines if c.split()[1] == "worlddp.recipes.evaluate"]
    assert evaluations and all(" device=cuda" in c for c in evaluations)
    state_passes = [c for c in lines if c.split()[1] in ("worlddp.recipes.collect", "worlddp.recipes.render")]
    assert len(state_passes) == 2 and not any("device=" in c for c in state_passes)
    records = run_pipeline(experiment, tmp_path / "run", python=str(recorder), log=lambda line: None)  # now on the CPU
    assert {r["status"] for r in records} == {"skipped"}, "a pipeline begun on a GPU continues on the CPU"
    assert len(calls.read_text().splitlines()) == len(records), "and runs nothing again"


def test_the_entity_state_pipeline_renders_nothing_and_reports_worlddp_and_dp(tmp_path):
    root = tmp_path / "run"
    result = run_script(
        "recipes/pipeline.py", "experiment=state-micro", "launch=forkserver", f"hydra.run.dir={root}", timeout=600
    )
    assert result.returncode == 0, result.stderr[-3000:]
    stages = [line.split(": running")[0].split("] ")[1] for line in result.stdout.splitlines() if ": running" in line]
    assert stages == [
        "collect",
        "encode",
        "dynamics",
        "contact",
        "policy",
        "evaluate_wm",
        "suite-cube-single-trajectory",
        "eval-cube-single-trajectory-worlddp-pf",
        "eval-cube-single-trajectory-dp",
        "eval-cube-single-trajectory-wo_gc",
    ]
    assert not (root / "data" / "renditions").exists() and [
        p.name[:9] for p in (root / "data" / "slots").iterdir()
    ] == ["entities-"]
    metrics = json.loads((root / "eval-cube-single-trajectory-worlddp-pf" / "metrics.json").read_text())
    assert (
        metrics["object_states"]
        and metrics["plans"] >= 1
        and metrics["skip_placed"] is False  # null: only cube-triple skips its placed stages
        and not list((root / "eval-cube-single-trajectory-worlddp-pf").glob("*.gif"))
    )
    assert (root / "evaluate_wm" / "rollout.png").exists() and "| WorldDP |" in (root / "report.md").read_text()
    ablation = json.loads((root / "eval-cube-single-trajectory-wo_gc" / "metrics.json").read_text())
    assert metrics["grasp_correction"] and not ablation["grasp_correction"], "on for WorldDP, off in its ablation"
    assert ablation["label"] == "WorldDP w/o GC" and ablation["episodes"] == metrics["episodes"]
    assert {"grasp_attempts", "grasps_held", "grasp_corrections"} <= set(metrics["per_episode"][0])
    assert "## Grasps" in (root / "report.md").read_text()


@pytest.mark.parametrize(
    "experiment", ["state-cube-single", "state-cube-triple", "state-scene-direct", "state-scene-composite"]
)
def test_the_state_experiments_pass_their_dry_run_with_ten_times_the_tiny_frames(experiment):
    from worlddp.pipeline.dry_run import composed, dry_run
    from worlddp.pipeline.stages import override_value

    exp = composed("pipeline", [f"experiment={experiment}"], resolve=False).experiment
    tiny = composed("pipeline", ["experiment=tiny"], resolve=False).experiment

    def frames(e):
        return int(override_value(list(e.collect), "episodes", "0")) * int(
            override_value(list(e.collect), "episode_len", "200")
        )

    assert frames(exp) >= 10 * frames(tiny)
    rows = dry_run(exp, log=lambda line: None)
    assert not any(r["stage"] == "oce" for r in rows) and any(r["stage"] == "dynamics" for r in rows)


def test_a_misspelt_ablation_row_is_refused_by_the_dry_run():
    from worlddp.pipeline.dry_run import composed, dry_run

    exp = composed("pipeline", ["experiment=state-micro", "experiment.ablations=[wo_gcc]"]).experiment
    with pytest.raises(Exception, match="row/wo_gcc"):
        dry_run(exp, log=lambda *_: None)


def _timing_recorder(tmp_path, fail: str | None = None):
    """A stand-in interpreter that logs each stage's start and end times (and fails for stage ``fail``)."""
    calls = tmp_path / "calls.txt"
    recorder = tmp_path / "python"
    failing = f'[ "$stage" = "{fail}" ] && exit 3\n' if fail else ""
    recorder.write_text(
        "#!/bin/sh\n"
        'stage=$(basename "$(echo "$@" | sed "s/.*hydra.run.dir=//")")\n'
        f'echo "start $stage $(date +%s.%N)" >> {calls}\n'
        '[ "$stage" = dynamics ] && sleep 1.5\n'
        "sleep 0.5\n"
        f"{failing}"
        f'echo "end $stage $(date +%s.%N)" >> {calls}\n'
    )
    recorder.chmod(0o755)
    return recorder, calls


def _intervals(calls) -> dict:
    times: dict = {}
    for line in calls.read_text().splitlines():
        event, stage, moment = line.split()
        times.setdefault(stage, {})[event] = float(moment)
    return times


def test_concurrent_stages_run_at_once_and_the_others_one_after_another(tmp_path):
    from worlddp.pipeline.dry_run import composed
    from worlddp.pipeline.stages import run_pipeline

    recorder, calls = _timing_recorder(tmp_path)
    experiment = composed("pipeline", ["experiment=state-micro"]).experiment
    records = run_pipeline(experiment, tmp_path / "run", python=str(recorder), log=lambda line: None)
    times = _intervals(calls)
    together = ["dynamics", "contact", "policy"]
    assert max(times[s]["start"] for s in together) < min(times[s]["end"] for s in together), "all three at once"
    assert times["encode"]["end"] <= min(times[s]["start"] for s in together)
    assert max(times[s]["end"] for s in together) <= times["evaluate_wm"]["start"]
    assert [r["stage"] for r in records][:5] == ["collect", "encode", *together]
    seconds = {r["stage"]: r["seconds"] for r in records}
    assert seconds["contact"] < 1.5 < seconds["dynamics"], "each stage's own time, not the group's"
    again = run_pipeline(experiment, tmp_path / "run", python=str(recorder), log=lambda line: None)
    assert {r["status"] for r in again} == {"skipped"}


def test_the_pipeline_time_counts_concurrent_stages_once_and_pauses_not_at_all(tmp_path):
    from worlddp.pipeline.report import stage_time_table
    from worlddp.pipeline.stages import STAGE_CARD

    # (stage, end, seconds): b and c ran beside a; d ran after a pause of 100 s (a resumed run)
    for name, end, seconds in [("a", 1000, 60), ("b", 990, 30), ("c", 1020, 50), ("d", 1200, 80)]:
        card = tmp_path / name / STAGE_CARD
        card.parent.mkdir()
        card.write_text(json.dumps({"seconds": seconds}))
        os.utime(card, (end, end))
    table = stage_time_table(tmp_path)
    assert table[4:8] == ["| b | 30 |", "| a | 60 |", "| c | 50 |", "| d | 80 |"], "in the order they ended"
    assert table[8] == "| all, concurrent stages counted once | 160 (2.7 min) |", "not the sum, 220"


def test_a_failed_concurrent_stage_is_named_and_the_others_keep_their_cards(tmp_path):
    from worlddp.pipeline.dry_run import composed
    from worlddp.pipeline.stages import run_pipeline

    recorder, calls = _timing_recorder(tmp_path, fail="contact")
    experiment = composed("pipeline", ["experiment=state-micro"]).experiment
    with pytest.raises(RuntimeError, match="stage contact failed"):
        run_pipeline(experiment, tmp_path / "run", python=str(recorder), log=lambda line: None)
    cards = {p.parent.name for p in (tmp_path / "run").glob("*/stage.json")}
    assert cards == {"collect", "encode", "dynamics", "policy"}, "the finished stages resume as done"
    assert "evaluate_wm" not in _intervals(calls), "nothing after the group runs"


def test_an_experiment_concurrent_that_may_not_run_at_once_is_refused():
    from worlddp.pipeline.dry_run import composed, dry_run

    exp = composed("pipeline", ["experiment=state-micro", "experiment.concurrent=[policy,evaluate_wm]"]).experiment
    with pytest.raises(ValueError, match=r"\['evaluate_wm'\] may not run concurrently"):
        dry_run(exp, log=lambda *_: None)
    exp = composed("pipeline", ["experiment=state-micro"]).experiment
    exp.policy.append("policy.imagined_goals=RUN")  # the policy now reads the finished dynamics run
    with pytest.raises(ValueError, match="leave policy out of experiment.concurrent"):
        dry_run(exp, log=lambda *_: None)


def test_action_replay_adds_its_collection_and_cache_before_the_world_model_that_reads_them(tmp_path):
    from worlddp.pipeline.dry_run import composed
    from worlddp.pipeline.stages import SLOTS_PLACEHOLDER, plan_stages

    plain = composed("pipeline", ["experiment=state-micro"]).experiment
    exp = composed("pipeline", ["experiment=state-micro", "+experiment.action_replay=['episodes=2']"]).experiment
    root = tmp_path / "run"
    stages = {stage.name: stage for stage in plan_stages(exp, root)}
    names = list(stages)
    assert names[:4] == ["collect", "encode", "collect-replay", "encode-replay"]
    assert names[4:] == [s.name for s in plan_stages(plain, root)][2:], "the rest of the plan unchanged"
    assert {"oracle=replay", f"replay_from={root / 'data'}", f"out={root / 'replay'}", "episodes=2"} <= set(
        stages["collect-replay"].overrides
    )
    assert f"like={root / 'data' / 'slots' / SLOTS_PLACEHOLDER}" in stages["encode-replay"].overrides
    assert f"dynamics.action_replay={root / 'replay'}" in stages["dynamics"].overrides
    assert not any(o.startswith("dynamics.action_replay=") for s in plan_stages(plain, root) for o in s.overrides)
    pixels = composed("pipeline", ["experiment=micro", "+experiment.action_replay=['episodes=2']"]).experiment
    with pytest.raises(ValueError, match="needs states: entities"):
        plan_stages(pixels, root)


def test_an_ensemble_adds_member_trainings_on_the_world_models_encoder_and_worlddp_plans_with_them(tmp_path):
    from worlddp.pipeline.dry_run import composed
    from worlddp.pipeline.stages import plan_stages

    members = "+experiment.ensemble=[['train.seed=1'],['train.seed=2']]"
    plain = composed("pipeline", ["experiment=state-micro"]).experiment
    exp = composed("pipeline", ["experiment=state-micro", members]).experiment
    terminal = exp.copy()
    for e in (plain, exp):
        e.evaluate.append("planner.running_cost=true")
    root = tmp_path / "run"
    stages = {stage.name: stage for stage in plan_stages(exp, root)}
    names, before = list(stages), [s.name for s in plan_stages(plain, root)]
    at = names.index("policy") + 1
    assert names[at : at + 2] == ["dynamics-member1", "dynamics-member2"]
    assert names[:at] + names[at + 2 :] == before, "the rest of the plan unchanged"
    member = stages["dynamics-member2"].overrides
    assert member[-2:] == [f"dynamics.action_encoder_from={root / 'dynamics'}", "train.seed=2"]
    assert member[:-2] == stages["dynamics"].overrides, "trained like the world model"
    runs = f"ensemble_runs=[{root / 'dynamics-member1'},{root / 'dynamics-member2'}]"
    worlddp = [s for s in stages.values() if "method=worlddp" in s.overrides]
    assert worlddp and all(runs in s.overrides for s in worlddp)
    assert not any(runs in s.overrides for s in stages.values() if "method=dp" in s.overrides)
    with pytest.raises(ValueError, match="add planner.running_cost=true to experiment.evaluate"):
        plan_stages(terminal, root)


def test_a_forked_recipe_run_has_its_own_arguments_directory_streams_and_exit_status(tmp_path):
    from worlddp.pipeline.launch import RecipeForkServer

    from .conftest import RECIPE_SERVER

    assert isinstance(RECIPE_SERVER, RecipeForkServer)
    (tmp_path / "good.json").write_text('{"a": [1, 2]}')
    (tmp_path / "bad.json").write_text('{"a": ')
    streams = [tmp_path / name for name in ("out1", "err1", "out2", "err2")]
    good = RECIPE_SERVER.start("json.tool", ["--compact", "good.json"], streams[0], streams[1], tmp_path)
    bad = RECIPE_SERVER.start("json.tool", ["bad.json"], streams[2], streams[3], tmp_path)
    assert good.wait(60) == 0 and streams[0].read_text() == '{"a":[1,2]}\n'
    assert bad.wait(60) != 0 and "Expecting value" in streams[3].read_text() and streams[2].read_text() == ""


def test_a_launch_the_pipeline_cannot_honour_is_refused(tmp_path):
    from worlddp.pipeline.dry_run import composed
    from worlddp.pipeline.stages import run_pipeline

    experiment = composed("pipeline", ["experiment=state-micro"]).experiment
    with pytest.raises(ValueError, match=r"launch='spawn': choose from \('exec', 'forkserver'\)"):
        run_pipeline(experiment, tmp_path / "run", launch="spawn")
    with pytest.raises(ValueError, match="leave python=null"):
        run_pipeline(experiment, tmp_path / "run", python="/usr/bin/python3", launch="forkserver")
    assert not (tmp_path / "run").exists(), "refused before anything is written"


def test_a_refined_policy_trains_from_the_policy_stage_and_every_evaluation_uses_it(tmp_path):
    from worlddp.pipeline.dry_run import composed
    from worlddp.pipeline.stages import plan_stages

    refine = "+experiment.policy_refine=['policy.contact_focus=[cube]','train.lr=1e-3']"
    plain = composed("pipeline", ["experiment=state-micro", "experiment.ablations=[]"]).experiment
    exp = composed("pipeline", ["experiment=state-micro", "experiment.ablations=[]", refine]).experiment
    root = tmp_path / "run"
    stages = {stage.name: stage for stage in plan_stages(exp, root)}
    names, before = list(stages), [s.name for s in plan_stages(plain, root)]
    at = names.index("policy") + 1
    assert names[at] == "policy-refine" and names[:at] + names[at + 1 :] == before
    policy, refined = stages["policy"].overrides, stages["policy-refine"].overrides
    assert refined == [*policy, f"policy.init_from={root / 'policy'}", "policy.contact_focus=[cube]", "train.lr=1e-3"]
    evaluations = [s for s in stages.values() if s.recipe == "evaluate.py"]
    assert evaluations and all(f"policy_run={root / 'policy-refine'}" in s.overrides for s in evaluations)
    with_rows = composed("pipeline", ["experiment=state-micro", refine]).experiment  # ablations: [wo_gc]
    with pytest.raises(ValueError, match="leave policy_refine out of an experiment with ablations"):
        plan_stages(with_rows, root)


def test_a_task_s_own_evaluation_overrides_follow_the_shared_ones_for_that_task_only(tmp_path):
    from worlddp.pipeline.dry_run import composed
    from worlddp.pipeline.stages import plan_stages

    scene = ["experiment=state-micro", "experiment.ablations=[]", "experiment.task=scene-direct"]
    base = [*scene, "experiment.also_evaluate=[scene-composite]"]
    exp = composed("pipeline", [*base, "+experiment.evaluate_task={scene-direct: ['leave_placed=true']}"]).experiment
    evaluations = [s for s in plan_stages(exp, tmp_path) if s.recipe == "evaluate.py"]
    direct = [s.overrides for s in evaluations if "task=scene-direct" in s.overrides]
    composite = [s.overrides for s in evaluations if "task=scene-composite" in s.overrides]
    assert direct and composite, "both tasks are evaluated"
    shared = list(exp.evaluate)
    after_shared = [o[o.index(shared[0]) : o.index(shared[0]) + len(shared) + 1] for o in direct]
    assert all(seq == [*shared, "leave_placed=true"] for seq in after_shared), "right after the shared ones"
    assert not any("leave_placed=true" in o for o in composite), "the other task keeps the shared overrides"
    wrong = composed("pipeline", [*scene, "+experiment.evaluate_task={scene-composite: ['leave_placed=true']}"])
    with pytest.raises(ValueError, match=r"evaluate_task names \['scene-composite'\], which state-micro does not"):
        plan_stages(wrong.experiment, tmp_path)
