"""The whole WorldDP pipeline as a list of recipe runs in one directory, resumable stage by stage.

collect -> render -> features -> oce -> encode -> dynamics -> contact -> policy -> evaluate_wm ->
evaluate (WorldDP with each planner, and DP) -> report; on the entity-state track (``states: entities``)
encode writes entity tokens straight from the play data, with no render, features or oce stage (and, with
``action_replay``, collect-replay and encode-replay add play's actions replayed from new starts to the world
model's data; with ``ensemble``, dynamics-member1... train more CDiTs on the world model's latent actions,
and WorldDP's evaluations plan with all of them; with ``policy_refine``, policy-refine trains the DP further
from the policy stage's weights and every evaluation uses it; ``evaluate_task`` adds one task's own evaluation
overrides after the shared ``evaluate``). An
experiment with a ``table`` section then trains the baselines and ablations (patch states, their world
model, contact head and DP, DP100, HECRL*'s subgoal generator, LeWM) and evaluates the paper's rows
(``conf/row/``). Each stage runs its recipe as a user would (``python -m worlddp.recipes.NAME``, in a fresh
interpreter or forked from a server that imported the recipes once: ``worlddp.pipeline.launch``), with
``hydra.run.dir`` under the pipeline's directory, and leaves ``stage.json`` with a hash of its settings
(its own overrides and those of every stage before it) and its wall time. A stage whose ``stage.json``
has the same hash is skipped; an interrupted one is run again with the same arguments (the recipes
resume: collection and renders by episode, training from ``last.pt``); one made with other settings is
refused, so nothing already written is lost. ``device`` (where the models run) and ``launch`` are not
settings: a pipeline begun on one device, or launched one way, can be finished on another.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

from omegaconf import DictConfig

from worlddp.data.slots import SLOT_CARD, SLOT_DIR
from worlddp.pipeline.launch import LAUNCHES, ForkedRecipe, RecipeForkServer
from worlddp.runs.reading import CHECKPOINT

STAGE_CARD = "stage.json"
SLOTS_PLACEHOLDER = "{slots}"  # the state cache the models train on (OCE slots or entity tokens), known once encode ran
PATCHES_PLACEHOLDER = "{patches}"  # the patch-state cache, likewise
RUNS_PLACEHOLDER = "{runs}"  # the pipeline's directory, where every stage's run is (e.g. {runs}/dynamics)
DEVICE_KEYS = {
    "train.py": "train.device",
    "cache_features.py": "device",
    "encode.py": "device",
    "evaluate.py": "device",
}
STATE_CACHES = {"slots": "oce-", "entities": "entities-"}  # experiment.states -> the name prefix of its cache
TRAINING = (
    "oce",
    "dynamics",
    "contact",
    "policy",
    "policy-refine",
    "dynamics-patches",
    "contact-patches",
    "policy-patches",
    "policy100",
    "subgoals",
    "lewm",
)


@dataclass
class Stage:
    name: str
    recipe: str
    overrides: list[str]

    def command(self, python: str, run_dir: Path, caches: dict[str, str | None]) -> list[str]:
        args = list(self.overrides)
        for placeholder, name in caches.items():
            args = [o.replace(placeholder, name or placeholder) for o in args]
        module = f"worlddp.recipes.{self.recipe.removesuffix('.py')}"  # the installed recipes (the checkout's recipes/)
        return [python, "-m", module, *args, f"hydra.run.dir={run_dir}"]


def override_value(overrides: list[str], key: str, default: str) -> str:
    for item in overrides:
        if item.startswith(f"{key}="):
            return item.split("=", 1)[1]
    return default


def rendition_of(exp: DictConfig) -> str:
    render = list(exp.render)
    return f"{override_value(render, 'image_size', '224')}px-{override_value(render, 'look', 'faithful')}"


def states_of(exp: DictConfig) -> str:
    """``slots`` (pixels -> OCE, the paper) or ``entities`` (the entity-state track)."""
    states = exp.get("states", "slots")
    if states not in STATE_CACHES:
        raise ValueError(f"experiment.states={states!r} is not one of {', '.join(STATE_CACHES)}")
    return states


def _state_stages(exp: DictConfig, root: Path) -> list[Stage]:
    """From play data to the state cache the models train on: render, features, OCE and its slots; or the
    entity tokens of the play data alone."""
    data = root / "data"
    if states_of(exp) == "entities":
        return [Stage("encode", "encode.py", [f"data={data}", "states=entities"]), *_action_replay_stages(exp, root)]
    if exp.get("action_replay"):
        raise ValueError("experiment.action_replay is encoded like the play's entity tokens: it needs states: entities")
    rendition, backbone = rendition_of(exp), list(exp.backbone)
    return [
        Stage("render", "render.py", [f"data={data}", *exp.render]),
        Stage("features", "cache_features.py", [f"data={data}", f"rendition={rendition}", *backbone]),
        Stage("oce", "train.py", ["stage=oce", f"data={data}", f"rendition={rendition}", *backbone, *exp.oce]),
        Stage("encode", "encode.py", [f"data={data}", f"run={root / 'oce'}"]),
    ]


def _action_replay_stages(exp: DictConfig, root: Path) -> list[Stage]:
    """With ``experiment.action_replay`` (the overrides of its collection): play's recorded actions replayed
    from new starts (``oracle=replay``) into ``replay/``, and its entity tokens normalised like the play's,
    for the world model's batches (``dynamics.action_replay``)."""
    if not exp.get("action_replay"):
        return []
    replay, data = root / "replay", root / "data"
    collect = [f"task={exp.task}", f"out={replay}", "oracle=replay", f"replay_from={data}", *exp.action_replay]
    like = f"like={data / SLOT_DIR / SLOTS_PLACEHOLDER}"
    return [
        Stage("collect-replay", "collect.py", collect),
        Stage("encode-replay", "encode.py", [f"data={replay}", "states=entities", like]),
    ]


def plan_stages(exp: DictConfig, root: Path) -> list[Stage]:
    """The stages of experiment ``exp`` with every path under ``root``."""
    data = root / "data"
    trained = lambda name: f"{name}_run={root / name}"  # noqa: E731
    on_slots = _on_slots(root)
    stages = [
        Stage("collect", "collect.py", [f"task={exp.task}", f"out={data}", *exp.collect]),
        *_state_stages(exp, root),
        Stage("dynamics", "train.py", _dynamics_arguments(exp, root)),
        Stage("contact", "train.py", ["stage=contact", *on_slots, *exp.contact]),
        Stage("policy", "train.py", ["stage=policy", *on_slots, *exp.policy]),
        *_refine_stages(exp, root),
        *_member_stages(exp, root),
        Stage("evaluate_wm", "evaluate_wm.py", [trained("dynamics"), trained("contact"), *exp.evaluate_wm]),
    ]
    for task in [exp.task, *exp.also_evaluate]:
        for suite, suite_overrides in exp.suites.items():
            manifest = suite_manifest(root, task, suite)
            stages.append(
                Stage(
                    f"suite-{task}-{suite}",
                    "make_suite.py",
                    [f"task={task}", f"suite={suite}", *suite_overrides, f"out={manifest}"],
                )
            )
            common = [f"task={task}", f"suite={manifest}", f"policy_run={_policy_run(exp, root)}"]
            common += evaluate_overrides(exp, task)
            for planner in exp.planners:
                stages.append(
                    Stage(
                        f"eval-{task}-{suite}-worlddp-{planner}",
                        "evaluate.py",
                        [
                            *common,
                            "method=worlddp",
                            f"planner={planner}",
                            trained("dynamics"),
                            trained("contact"),
                            *_ensemble_runs(exp, root),
                        ],
                    )
                )
            stages.append(Stage(f"eval-{task}-{suite}-dp", "evaluate.py", [*common, "method=dp"]))
            for row in exp.get("ablations") or []:  # conf/row/ rows on this pipeline's runs, same episodes
                stages.append(_row_stage(exp, root, task, suite, row))
    if exp.get("table") is not None:
        if states_of(exp) == "entities":
            raise ValueError("experiment.table trains the pixel baselines (patch states, LeWM): it needs states: slots")
        stages += _table_stages(exp, root)
    return stages


def _table_stages(exp: DictConfig, root: Path) -> list[Stage]:
    """The baselines' and ablations' training stages, then one evaluation per row of ``table.rows``."""
    data, rendition, t = root / "data", rendition_of(exp), exp.table
    on_slots, on_patches = _on_slots(root), [f"data={data}", f"slots={PATCHES_PLACEHOLDER}"]
    stages = [
        Stage(
            "patches",
            "encode.py",
            [f"data={data}", "states=patches", f"rendition={rendition}", *exp.backbone, *t.patches],
        ),
        Stage("dynamics-patches", "train.py", ["stage=dynamics", *on_patches, *t.dynamics_patches]),
        Stage("contact-patches", "train.py", ["stage=contact", *on_patches, *t.contact_patches]),
        Stage("policy-patches", "train.py", ["stage=policy", *on_patches, *t.policy_patches]),
        Stage("policy100", "train.py", ["stage=policy", *on_slots, *t.policy100]),
        Stage("subgoals", "train.py", ["stage=subgoals", *on_slots, *t.subgoals]),
        Stage("lewm", "train.py", ["stage=lewm", f"data={data}", f"rendition={rendition}", *t.lewm]),
    ]
    for suite in exp.suites:
        for row in t.rows:
            stages.append(_row_stage(exp, root, exp.task, suite, row))
    return stages


def _row_stage(exp: DictConfig, root: Path, task: str, suite: str, row: str) -> Stage:
    """The evaluation of the paper row ``row`` (conf/row/) of ``task`` on ``suite``, from the runs under ``root``."""
    manifest = suite_manifest(root, task, suite)
    arguments = [f"task={task}", f"suite={manifest}", f"row={row}", f"runs={root}", *evaluate_overrides(exp, task)]
    return Stage(f"eval-{task}-{suite}-{row}", "evaluate.py", arguments)


def evaluate_overrides(exp: DictConfig, task: str) -> list[str]:
    """The evaluation overrides of ``task``: ``experiment.evaluate``'s, then ``experiment.evaluate_task``'s
    for that task (``{TASK: [OVERRIDES]}``: a setting validated on one task only)."""
    per_task = exp.get("evaluate_task") or {}
    evaluated = [exp.task, *exp.also_evaluate]
    unknown = [name for name in per_task if name not in evaluated]
    if unknown:
        raise ValueError(
            f"experiment.evaluate_task names {unknown}, which {exp.name} does not evaluate ({evaluated}): "
            "name the experiment's task or one of its also_evaluate tasks"
        )
    return [*exp.evaluate, *per_task.get(task, [])]


def _refine_stages(exp: DictConfig, root: Path) -> list[Stage]:
    """With ``experiment.policy_refine`` (overrides after the policy stage's, e.g. ``policy.contact_focus=[...]``):
    the DP trained further from the policy stage's weights (``policy.init_from``) under its own schedule."""
    if not exp.get("policy_refine"):
        return []
    if exp.get("ablations") or exp.get("table") is not None:
        raise ValueError(
            "experiment.policy_refine: the paper's rows (ablations, table) read RUNS/policy, not the refined DP; "
            "leave policy_refine out of an experiment with ablations or a table"
        )
    init = f"policy.init_from={root / 'policy'}"
    arguments = ["stage=policy", *_on_slots(root), *exp.policy, init, *exp.policy_refine]
    return [Stage("policy-refine", "train.py", arguments)]


def _policy_run(exp: DictConfig, root: Path) -> Path:
    """The DP every evaluation uses: the refined one where the experiment refines it."""
    return root / ("policy-refine" if exp.get("policy_refine") else "policy")


def _member_names(exp: DictConfig) -> list[str]:
    return [f"dynamics-member{k}" for k in range(1, len(exp.get("ensemble") or []) + 1)]


def _member_stages(exp: DictConfig, root: Path) -> list[Stage]:
    """With ``experiment.ensemble`` (one list of overrides per member, e.g. ``[[train.seed=1]]``): a CDiT per
    member, trained like the world model on its frozen action encoder (``dynamics.action_encoder_from``)."""
    if exp.get("ensemble") and override_value(list(exp.evaluate), "planner.running_cost", "false") != "true":
        raise ValueError(
            "experiment.ensemble: the planner charges the members' pessimistic cost on every imagined frame; add "
            "planner.running_cost=true to experiment.evaluate"
        )
    shared = [*_dynamics_arguments(exp, root), f"dynamics.action_encoder_from={root / 'dynamics'}"]
    return [
        Stage(name, "train.py", [*shared, *member])
        for name, member in zip(_member_names(exp), exp.get("ensemble") or [])
    ]


def _dynamics_arguments(exp: DictConfig, root: Path) -> list[str]:
    """The world model's training arguments (its ensemble members' too)."""
    return ["stage=dynamics", *_on_slots(root), *_replay_windows(exp, root), *exp.dynamics]


def _on_slots(root: Path) -> list[str]:
    """The training stages' data arguments: the play data and its state cache."""
    return [f"data={root / 'data'}", f"slots={SLOTS_PLACEHOLDER}"]


def _ensemble_runs(exp: DictConfig, root: Path) -> list[str]:
    names = _member_names(exp)
    return [f"ensemble_runs=[{','.join(str(root / name) for name in names)}]"] if names else []


def _replay_windows(exp: DictConfig, root: Path) -> list[str]:
    return [f"dynamics.action_replay={root / 'replay'}"] if exp.get("action_replay") else []


def suite_manifest(root: Path, task: str, suite: str) -> Path:
    """Where the pipeline keeps the evaluation suite ``suite`` of ``task`` (the ``make_suite`` stage writes it)."""
    return root / "suites" / f"{task}-{suite}.json"


def _cache(root: Path, prefix: str) -> str | None:
    """The state cache ``data/slots/<prefix>*`` a stage of the pipeline wrote, once it exists."""
    directory = root / "data" / SLOT_DIR
    names = (
        sorted(p.name for p in directory.glob(f"{prefix}*") if (p / SLOT_CARD).exists()) if directory.exists() else []
    )
    return names[-1] if names else None


def _digest(previous: str, stage: Stage, command: list[str]) -> str:
    text = json.dumps([previous, stage.recipe, command[3:-1]])  # the stage's own arguments
    return hashlib.sha256(text.encode()).hexdigest()[:16]


CONCURRENT = ("dynamics", "contact", "policy")  # the stages that may run at once: each reads only the state cache


def stage_groups(exp: DictConfig, stages: list[Stage]) -> list[list[Stage]]:
    """``stages`` in order, one per group, except that the stages ``exp.concurrent`` names (some of
    ``CONCURRENT``, consecutive in the plan) form one group, run at the same time."""
    names = list(exp.get("concurrent") or [])
    if not names:
        return [[stage] for stage in stages]
    unknown = sorted(set(names) - set(CONCURRENT))
    if unknown:
        raise ValueError(f"experiment.concurrent={names}: {unknown} may not run concurrently; choose from {CONCURRENT}")
    if "dynamics" in names and "policy" in names and "policy.imagined_goals" in " ".join(exp.policy):
        raise ValueError(
            "experiment.concurrent runs dynamics and policy at once, but the policy's policy.imagined_goals reads "
            "the finished dynamics run: leave policy out of experiment.concurrent"
        )
    positions = [k for k, stage in enumerate(stages) if stage.name in names]
    first, last = positions[0], positions[-1]
    return [[s] for s in stages[:first]] + [stages[first : last + 1]] + [[s] for s in stages[last + 1 :]]


def run_pipeline(
    exp: DictConfig, root: Path, python: str | None = None, log=print, device: str = "cpu", launch: str = "exec"
) -> list[dict]:
    """Run (or skip) every stage, the models on ``device``, each started as ``launch`` says
    (``worlddp.pipeline.launch``); returns one record per stage with its status and seconds."""
    if launch not in LAUNCHES:
        raise ValueError(f"launch={launch!r}: choose from {LAUNCHES}")
    if launch == "forkserver" and python not in (None, sys.executable):
        raise ValueError(f"launch=forkserver forks this interpreter, not python={python}: leave python=null")
    python = python or sys.executable
    start = _exec if launch == "exec" else _forker(RecipeForkServer())
    root.mkdir(parents=True, exist_ok=True)
    stages = plan_stages(exp, root)
    digest, records, began, k = "", [], time.perf_counter(), 0
    for group in stage_groups(exp, stages):
        due = []  # (position, stage, command, digest) of the group's stages to run
        for stage in group:
            k += 1
            run_dir = root / stage.name
            caches = {
                SLOTS_PLACEHOLDER: _cache(root, STATE_CACHES[states_of(exp)]),
                PATCHES_PLACEHOLDER: _cache(root, "patches"),
                RUNS_PLACEHOLDER: str(root),
            }
            command = stage.command(python, run_dir, caches)
            digest = _digest(digest, stage, command)
            card_path = run_dir / STAGE_CARD
            card = json.loads(card_path.read_text()) if card_path.exists() else None
            if card is not None and card["hash"] != digest:
                raise RuntimeError(
                    f"stage {stage.name} in {root} was run with other settings (hash {card['hash']}, now {digest}); "
                    f"run the pipeline into another directory (hydra.run.dir=...) or delete {run_dir} and what "
                    "follows it"
                )
            if card is not None:
                log(f"[{k}/{len(stages)}] {stage.name}: done before in {card['seconds']:.0f} s, skipped")
                records.append({"stage": stage.name, "status": "skipped", "seconds": card["seconds"]})
                continue
            if (stage.name in TRAINING or stage.name.startswith("dynamics-member")) and (run_dir / CHECKPOINT).exists():
                command.insert(-1, "resume=true")  # an interrupted run continues from its checkpoint
            if device != "cpu" and stage.recipe in DEVICE_KEYS:
                command.insert(-1, f"{DEVICE_KEYS[stage.recipe]}={device}")
            due.append((k, stage, command, digest))
        records += _run_at_once(due, root, len(stages), began, log, start)
    return records


class _Running(NamedTuple):
    position: int
    stage: Stage
    command: list[str]
    digest: str
    process: subprocess.Popen | ForkedRecipe
    stderr: Path
    start: float


def _exec(command: list[str], stderr: Path) -> subprocess.Popen:
    """A stage's ``command`` (``python -m module args``) in a fresh interpreter, its stdout discarded."""
    with stderr.open("w") as stream:
        return subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=stream)


def _forker(server: RecipeForkServer):
    """A stage's ``command`` forked from ``server`` (the same ``-m module args``), its stdout discarded."""
    return lambda command, stderr: server.start(command[2], command[3:], None, stderr, Path.cwd())


def _run_at_once(due: list[tuple], root: Path, total: int, began: float, log, start) -> list[dict]:
    """Launch the ``due`` stages together (each with ``start``: ``_exec`` or ``_forker``'s), write the
    card of each as it succeeds, and once all have ended raise for those that failed (what the others wrote
    is kept, so a rerun resumes from it). Returns their records in the plan's order."""
    with tempfile.TemporaryDirectory(prefix="worlddp-stages-") as streams:  # their stderr, gone even on Ctrl-C
        running = []
        for k, stage, command, digest in due:
            log(f"[{k}/{total}] {stage.name}: running ({time.perf_counter() - began:.0f} s into the pipeline)")
            stderr = Path(streams) / f"{stage.name}.stderr"
            process = start(command, stderr)
            running.append(_Running(k, stage, command, digest, process, stderr, time.perf_counter()))
        records, failures = {}, []
        for run in _as_they_finish(running):
            seconds = time.perf_counter() - run.start  # its own time: it has just ended
            if run.process.returncode != 0:
                tail = run.stderr.read_text()[-3000:]
                failures.append(f"stage {run.stage.name} failed after {seconds:.0f} s: {' '.join(run.command)}\n{tail}")
                continue
            run_dir = root / run.stage.name
            run_dir.mkdir(parents=True, exist_ok=True)
            card = {"hash": run.digest, "seconds": seconds, "command": run.command}
            (run_dir / STAGE_CARD).write_text(json.dumps(card, indent=1))
            log(f"[{run.position}/{total}] {run.stage.name}: done in {seconds:.0f} s")
            records[run.position] = {"stage": run.stage.name, "status": "ran", "seconds": seconds}
    if failures:
        raise RuntimeError("\n".join(failures))
    return [records[k] for k in sorted(records)]


def _as_they_finish(running: list[_Running], poll_seconds: float = 0.2):
    """``running`` in the order its processes end, each as soon as it has ended."""
    waiting = list(running)
    while waiting:
        ended = [run for run in waiting if run.process.poll() is not None]
        for run in ended:
            waiting.remove(run)
            yield run
        if waiting and not ended:
            time.sleep(poll_seconds)
