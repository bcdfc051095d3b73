"""Training sweeps on Ray Tune (``deepflight sweep SWEEP.yaml``).

A sweep file names a preset, the settings every trial shares, and a search space over the
preset's ``--set`` keys and the training seed; each trial is one ``deepflight train`` run::

    preset: fast                  # paper, fast or finetune (init_from: under set)
    forest: [paper]               # the lanes' forests, as train --forest (default: the preset's)
    steps: 600                    # environment steps per trial (train --steps)
    episode_steps: 200            # optional: training and validation episodes end after this many steps
    set: {eval_every: 200, eval_episodes: 3, learning_starts: 200, buffer_size: 5000}
    search: grid                  # grid: every combination; random: `samples` draws
    space:                        # a --set key -> a list (grid; random: one of them), or, random only,
      learning_rate: [2.5e-4, 1e-3]   # {uniform: [lo, hi]}, {loguniform: [lo, hi]} or {randint: [lo, hi]}
    seeds: [0, 1]                 # every configuration with each training seed
    early_stop: {grace_steps: 200, reduction_factor: 2}   # ASHA on validation avoidance
    concurrent: 2                 # trials at once (default: the cluster's CPUs / cpus_per_trial)

Each trial trains in its own run directory, ``OUT/trials/TRIAL_ID`` (the layout ``train --out``
writes: ``checkpoint.pt`` and ``replay.npz``, ``best.pt``, ``snapshots/``, ``metrics.jsonl``,
TensorBoard; ``trial.json`` holds its settings), runs validation to validation
(``eval_every``) and reports each validation to Tune: ``avoidance`` (the mean over the
trial's forests, what the scheduler stops on), ``collision_free_50m``, ``distance_m``.

Early stopping on validation avoidance: ASHA (``scheduler: asha``, the default) stops a trial
whose avoidance at a rung (``grace_steps`` × ``reduction_factor``^k steps) is below the best
1/``reduction_factor`` of the trials that got there; ``min_avoidance`` stops any trial below it
after ``grace_steps``, ``target_avoidance`` any trial that reached it (good enough).

Resume: Tune keeps the sweep's state in ``OUT/tune``; ``deepflight sweep`` run again on the same
``OUT`` restores it, and every unfinished trial continues from its run directory's checkpoint
exactly as ``train --resume`` does (same steps, same weights as an uninterrupted trial), while
finished trials stay as they are. The table ranks the trials by their best validation
(avoidance, then distance): ``OUT/sweep.json`` has it, each trial's settings and validations.

Several nodes: ``OUT`` must be on a filesystem every node sees (Tune's own rule for its
storage), since a trial may be resumed on another node.
"""
from __future__ import annotations

import contextlib
import io
import json
import math
import os
from dataclasses import dataclass, field

SEARCHES = ("grid", "random")
DISTRIBUTIONS = ("uniform", "loguniform", "randint")
SPEC_KEYS = ("name", "preset", "forest", "steps", "envs", "episode_steps", "threads", "set", "search", "space",
             "samples", "seeds", "random_seed", "early_stop", "concurrent", "cpus_per_trial")
EARLY_STOP_KEYS = ("scheduler", "grace_steps", "reduction_factor", "min_avoidance", "target_avoidance")
TUNE_DIR = "tune"


class SweepError(ValueError):
    """A bad sweep file or output folder: one line, exit 2."""


@dataclass(frozen=True)
class SweepSpec:
    preset: str
    steps: int
    name: str = "sweep"
    forest: tuple = ()
    envs: int | None = None
    episode_steps: int | None = None
    threads: int = 1
    fixed: dict = field(default_factory=dict)  # the file's `set`
    search: str = "grid"
    space: dict = field(default_factory=dict)
    samples: int = 1
    seeds: tuple = (0,)
    random_seed: int = 0
    scheduler: str = "asha"
    grace_steps: int = 0  # 0: the first validation
    reduction_factor: float = 2.0
    min_avoidance: float | None = None
    target_avoidance: float | None = None
    concurrent: int | None = None
    cpus_per_trial: float = 1.0

    def train_config(self, overrides: dict):
        """The TrainConfig of one trial (``overrides``: its point of the space, seed included)."""
        from deepflight.policy.train import preset

        options = dict(total_steps=self.steps, envs=self.envs)
        if self.forest:
            options["forests"] = ",".join(self.forest)
        return preset(self.preset, **{**options, **self.fixed, **overrides})

    @property
    def trial_count(self) -> int:
        """Trials the sweep runs: every grid point (random: ``samples`` draws) with every seed."""
        points = self.samples
        if self.search == "grid":
            for dim in self.space.values():
                points *= len(dim)
        return points * len(self.seeds)

    def env_config(self):
        from deepflight.sim.config import EnvConfig

        return EnvConfig() if self.episode_steps is None else EnvConfig(max_steps=self.episode_steps)

    def as_dict(self) -> dict:
        """What the sweep's output folder records, to refuse resuming it with another file."""
        from dataclasses import asdict

        return json.loads(json.dumps(asdict(self)))


def _typed(path: str, key: str, value) -> dict:
    """``{key: value}`` typed and checked as ``train --set key=value`` does."""
    from deepflight.policy.train import parse_overrides

    text = str(value).lower() if isinstance(value, bool) else str(value)
    try:
        return parse_overrides([f"{key}={text}"])
    except ValueError as e:
        raise SweepError(f"{path}: {str(e).replace('--set ', '')}") from None


def load_spec(path: str) -> SweepSpec:
    """Read and check a sweep file (SweepError naming what is wrong)."""
    import yaml

    try:
        with open(path) as f:
            raw = yaml.safe_load(f)
    except OSError as e:
        raise SweepError(f"{path}: {e.strerror}") from None
    except yaml.YAMLError as e:
        raise SweepError(f"{path}: not YAML ({str(e).splitlines()[0]})") from None
    if not isinstance(raw, dict):
        raise SweepError(f"{path}: expected a mapping of settings (preset, steps, space, ...)")
    unknown = [k for k in raw if k not in SPEC_KEYS]
    if unknown:
        raise SweepError(f"{path}: unknown setting {unknown[0]!r}; known: {', '.join(SPEC_KEYS)}")
    if "steps" not in raw:
        raise SweepError(f"{path}: needs steps (environment steps per trial)")

    def integer(key, low=1, value=None):
        value = raw.get(key) if value is None else value
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise SweepError(f"{path}: {key}: {value!r} is not an integer >= {low}")
        return value

    fixed = {}
    for key, value in (raw.get("set") or {}).items():
        if key in ("seed", "total_steps", "forests"):
            raise SweepError(f"{path}: set: {key}: use {'seeds' if key == 'seed' else 'steps' if key == 'total_steps' else 'forest'}")
        fixed.update(_typed(path, key, value))
    search = raw.get("search", "grid")
    if search not in SEARCHES:
        raise SweepError(f"{path}: search: {search!r}; choose grid or random")
    space = {}
    for key, dim in (raw.get("space") or {}).items():
        if key == "seed":
            raise SweepError(f"{path}: space: seed: list the training seeds under seeds")
        if isinstance(dim, list) and dim:
            space[key] = [next(iter(_typed(path, key, v).values())) for v in dim]
        elif isinstance(dim, dict) and len(dim) == 1 and next(iter(dim)) in DISTRIBUTIONS:
            if search != "random":
                raise SweepError(f"{path}: space: {key}: a distribution needs search: random (grid takes lists)")
            kind, bounds = next(iter(dim.items()))
            if not (isinstance(bounds, list) and len(bounds) == 2):
                raise SweepError(f"{path}: space: {key}: {kind} takes [low, high]")
            lo, hi = (next(iter(_typed(path, key, b).values())) for b in bounds)
            if not lo < hi or (kind == "loguniform" and lo <= 0):
                raise SweepError(f"{path}: space: {key}: {kind} [{lo}, {hi}] is empty")
            space[key] = {kind: [lo, hi]}
        else:
            raise SweepError(f"{path}: space: {key}: expected a list of values or one of "
                             f"{{{', '.join(DISTRIBUTIONS)}: [low, high]}}")
    seeds = raw.get("seeds", [0])
    if not isinstance(seeds, list) or not seeds:
        raise SweepError(f"{path}: seeds: expected a list of training seeds")
    seeds = tuple(next(iter(_typed(path, "seed", s).values())) for s in seeds)
    stop = raw.get("early_stop") or {}
    if not isinstance(stop, dict) or any(k not in EARLY_STOP_KEYS for k in stop):
        raise SweepError(f"{path}: early_stop: takes {', '.join(EARLY_STOP_KEYS)}")
    scheduler = stop.get("scheduler", "asha")
    if scheduler not in ("asha", "none"):
        raise SweepError(f"{path}: early_stop: scheduler: {scheduler!r}; choose asha or none")
    for key in ("min_avoidance", "target_avoidance"):
        if key in stop and not (isinstance(stop[key], (int, float)) and 0 <= stop[key] <= 1):
            raise SweepError(f"{path}: early_stop: {key}: {stop[key]!r} is not an avoidance rate in [0, 1]")
    rf = stop.get("reduction_factor", 2)
    if not isinstance(rf, (int, float)) or rf < 1.5:
        raise SweepError(f"{path}: early_stop: reduction_factor: {rf!r}; must be >= 1.5")
    forest = raw.get("forest", [])
    forest = tuple([forest] if isinstance(forest, str) else forest)
    try:
        cpus = float(raw.get("cpus_per_trial", 1))
    except (TypeError, ValueError):
        cpus = -1.0
    if not 0 < cpus <= 64:
        raise SweepError(f"{path}: cpus_per_trial: {raw.get('cpus_per_trial')!r}; must be in (0, 64]")
    spec = SweepSpec(
        preset=str(raw.get("preset", "fast")), steps=integer("steps"),
        name=str(raw.get("name") or os.path.splitext(os.path.basename(path))[0]), forest=forest,
        envs=integer("envs") if "envs" in raw else None,
        episode_steps=integer("episode_steps") if "episode_steps" in raw else None,
        threads=integer("threads") if "threads" in raw else 1, fixed=fixed, search=search, space=space,
        samples=integer("samples") if "samples" in raw else 1, seeds=seeds,
        random_seed=integer("random_seed", 0) if "random_seed" in raw else 0, scheduler=scheduler,
        grace_steps=integer("grace_steps", 0, stop.get("grace_steps", 0)), reduction_factor=float(rf),
        min_avoidance=stop.get("min_avoidance"), target_avoidance=stop.get("target_avoidance"),
        concurrent=integer("concurrent") if "concurrent" in raw else None, cpus_per_trial=cpus)
    # Every grid point (and, random, every bound) must make a valid run before anything starts.
    points = [{}]
    for key, dim in space.items():
        values = dim if isinstance(dim, list) else next(iter(dim.values()))
        points = [{**p, key: v} for p in points for v in values]
    try:
        for p in points:
            cfg = spec.train_config({**p, "seed": seeds[0]})
        for s in seeds:
            spec.train_config({"seed": s})
        spec.env_config()
    except ValueError as e:
        raise SweepError(f"{path}: {e}") from None
    if not (cfg.eval_episodes >= 1 and cfg.eval_every <= cfg.total_steps):
        raise SweepError(f"{path}: trials are ranked and stopped on validation: set eval_episodes >= 1 and "
                         f"eval_every <= steps (now {cfg.eval_episodes} episodes every {cfg.eval_every} steps)")
    return spec


# -- one trial: a training run, validation to validation ------------------------------------
def validation_rows(run_dir: str) -> list:
    """``[{step, avoidance, collision_free_50m, distance_m}]`` of a run, the mean over its forests."""
    from deepflight.policy.train import read_metrics

    if not os.path.isfile(os.path.join(run_dir, "metrics.jsonl")):
        return []
    by_step = {}
    for row in read_metrics(run_dir):
        if row.get("kind") == "validation":
            by_step.setdefault(row["step"], {}).setdefault(row.get("forest"), row)  # the first, if re-flown
    out = []
    for step in sorted(by_step):
        rows = list(by_step[step].values())
        out.append({"step": step, **{k: float(sum(r[k] for r in rows) / len(rows))
                                     for k in ("avoidance", "collision_free_50m", "distance_m")}})
    return out


def trial(config: dict, spec: dict, out: str) -> None:
    """Tune's function trainable: one training run in ``OUT/trials/TRIAL_ID``, resumed from its
    checkpoint when it holds one."""
    import torch
    from ray import tune

    from deepflight.policy.train import Trainer

    sweep = SweepSpec(**{**spec, "forest": tuple(spec["forest"]), "seeds": tuple(spec["seeds"])})
    trial_id = tune.get_context().get_trial_id()
    run_dir = os.path.join(out, "trials", trial_id)
    point = {k: config[k] for k in [*sweep.space, "seed"]}
    cfg = sweep.train_config(point)
    torch.set_num_threads(sweep.threads)
    os.makedirs(run_dir, exist_ok=True)
    with open(os.path.join(run_dir, "trial.json"), "w") as f:
        json.dump({"trial_id": trial_id, "point": point, "preset": sweep.preset, "total_steps": cfg.total_steps},
                  f, indent=1)
    trainer = Trainer(cfg, run_dir, env_config=sweep.env_config(), progress=False)
    try:
        if os.path.exists(os.path.join(run_dir, "checkpoint.pt")):
            trainer.load()
        while trainer.step < cfg.total_steps:
            trainer.train(until=min(cfg.total_steps, (trainer.step // cfg.eval_every + 1) * cfg.eval_every))
            rows = [r for r in validation_rows(run_dir) if r["step"] == trainer.step]
            if rows:
                tune.report(rows[0])
    finally:
        trainer.close()


# -- the sweep ------------------------------------------------------------------------------
def _space(sweep: SweepSpec) -> dict:
    from ray import tune

    dims = {}
    for key, dim in sweep.space.items():
        if isinstance(dim, list):
            dims[key] = tune.grid_search(dim) if sweep.search == "grid" else tune.choice(dim)
        else:
            (kind, (lo, hi)), = dim.items()
            dims[key] = {"uniform": tune.uniform, "loguniform": tune.loguniform,
                         "randint": lambda a, b: tune.randint(a, b + 1)}[kind](lo, hi)
    dims["seed"] = tune.grid_search(list(sweep.seeds))
    return dims


STOPPED = "stopped.jsonl"  # in OUT: one line per trial an early-stopping rule stopped


def _record_stop(out: str, trial_id: str, result: dict, rule: str) -> None:
    with open(os.path.join(out, STOPPED), "a") as f:
        f.write(json.dumps({"trial_id": trial_id, "step": result.get("step"), "rule": rule}) + "\n")


def _stopped(out: str) -> dict:
    path = os.path.join(out, STOPPED)
    if not os.path.isfile(path):
        return {}
    with open(path) as f:
        return {r["trial_id"]: r for r in map(json.loads, f) if r.get("trial_id")}


def _scheduler(sweep: SweepSpec, out: str):
    """ASHA on ``step`` and validation avoidance (or none), recording every trial it stops, so
    the table tells a trial stopped early from one an interruption cut short."""
    from ray.tune.schedulers import ASHAScheduler, FIFOScheduler, TrialScheduler

    if sweep.scheduler == "none":
        return FIFOScheduler()

    class RecordingASHA(ASHAScheduler):
        def on_trial_result(self, tune_controller, trial, result):
            decision = super().on_trial_result(tune_controller, trial, result)
            if decision == TrialScheduler.STOP and result.get("step", 0) < sweep.steps:
                _record_stop(out, trial.trial_id, result, "asha")
            return decision

    grace = sweep.grace_steps or sweep.train_config({"seed": sweep.seeds[0]}).eval_every
    return RecordingASHA(time_attr="step", max_t=sweep.steps, grace_period=grace,
                         reduction_factor=sweep.reduction_factor)


def _avoidance_stopper(sweep: SweepSpec, out: str):
    from ray import tune

    class AvoidanceStopper(tune.Stopper):
        """min_avoidance / target_avoidance, from grace_steps on."""

        def __call__(self, trial_id, result):
            if result.get("step", 0) < sweep.grace_steps or "avoidance" not in result:
                return False
            low = sweep.min_avoidance is not None and result["avoidance"] < sweep.min_avoidance
            good = sweep.target_avoidance is not None and result["avoidance"] >= sweep.target_avoidance
            if (low or good) and result.get("step", 0) < sweep.steps:
                _record_stop(out, trial_id, result, "min_avoidance" if low else "target_avoidance")
            return low or good

        def stop_all(self):
            return False

    return AvoidanceStopper() if sweep.min_avoidance is not None or sweep.target_avoidance is not None else None


def run(sweep: SweepSpec, out: str) -> tuple:
    """Run (or resume) the sweep into ``out``; returns ``(ranked trials (:func:`rank`), finished)``:
    not finished when it was interrupted (SIGINT, or SIGUSR1 as Tune takes it) before every
    trial ended, and running it again resumes it."""
    from ray import tune
    from ray.tune.search.basic_variant import BasicVariantGenerator

    from deepflight.scale.cluster import cluster_cpus

    out = os.path.abspath(out)
    os.makedirs(out, exist_ok=True)
    recorded = os.path.join(out, "sweep_spec.json")
    if os.path.isfile(recorded):
        with open(recorded) as f:
            if json.load(f) != sweep.as_dict():
                raise SweepError(f"{out} holds a sweep of another file: choose another --out")
    else:
        with open(recorded, "w") as f:
            json.dump(sweep.as_dict(), f, indent=1)
    trainable = tune.with_resources(tune.with_parameters(trial, spec=sweep.as_dict(), out=out),
                                    {"cpu": sweep.cpus_per_trial})
    path = os.path.join(out, TUNE_DIR)
    if tune.Tuner.can_restore(path):
        tuner = tune.Tuner.restore(path, trainable, resume_unfinished=True, resume_errored=True)
    else:
        concurrent = sweep.concurrent or max(1, int(cluster_cpus() // sweep.cpus_per_trial))
        tuner = tune.Tuner(
            trainable, param_space=_space(sweep),
            tune_config=tune.TuneConfig(
                metric="avoidance", mode="max", scheduler=_scheduler(sweep, out), num_samples=sweep.samples,
                reuse_actors=True,  # a trial builds its Trainer afresh; a new actor would only re-import torch
                # (Tune ignores max_concurrent_trials beside a search algorithm of this kind)
                search_alg=BasicVariantGenerator(max_concurrent=concurrent, random_state=sweep.random_seed)),
            run_config=tune.RunConfig(name=TUNE_DIR, storage_path=out, verbose=0,
                                      stop=_avoidance_stopper(sweep, out),
                                      failure_config=tune.FailureConfig(max_failures=2)))
    # Tune prints its own experiment banner and progress to stdout even at verbose=0; they go to
    # OUT/tune.log, so stdout carries the ranking alone.
    log = io.StringIO()
    try:
        with contextlib.redirect_stdout(log):
            grid = tuner.fit()
    finally:
        with open(os.path.join(out, "tune.log"), "a") as f:
            f.write(log.getvalue())
    errors = {(r.metrics or {}).get("trial_id") for r in grid if r.error}
    ranked = rank(out, sweep, errors)
    finished = len(ranked) == sweep.trial_count and all(r["ended"] != "interrupted" for r in ranked)
    from deepflight.policy.evaluate import write_json

    write_json({"name": sweep.name, "spec": sweep.as_dict(), "finished": finished, "trials": ranked},
               os.path.join(out, "sweep.json"))
    return ranked, finished


def rank(out: str, sweep: SweepSpec, errors=()) -> list:
    """Every trial of the sweep in ``out``, best first: its best validation (avoidance, then
    distance), settings, steps reached and how it ended: done, stopped early (by a rule),
    error (``errors``: its trial ids), or interrupted (it resumes)."""
    trials_dir = os.path.join(out, "trials")
    stopped = _stopped(out)
    rows = []
    for trial_id in sorted(os.listdir(trials_dir)) if os.path.isdir(trials_dir) else []:
        run_dir = os.path.join(trials_dir, trial_id)
        with open(os.path.join(run_dir, "trial.json")) as f:
            info = json.load(f)
        vals = validation_rows(run_dir)
        best = max(vals, key=lambda v: (v["avoidance"], v["distance_m"]), default=None)
        reached = _steps_reached(run_dir)
        ended = "done" if reached >= info["total_steps"] else "stopped early" if trial_id in stopped \
            else "error" if trial_id in errors else "interrupted"
        rows.append({"trial_id": trial_id, "point": info["point"], "run_dir": run_dir, "steps": reached,
                     "total_steps": info["total_steps"], "ended": ended, "best": best, "validations": vals})
    rows.sort(key=lambda r: (-r["best"]["avoidance"], -r["best"]["distance_m"]) if r["best"] else (math.inf, 0))
    for i, r in enumerate(rows, 1):
        r["rank"] = i
    return rows


def _steps_reached(run_dir: str) -> int:
    from deepflight.policy.train import read_metrics

    try:
        return max((r["step"] for r in read_metrics(run_dir)), default=0)
    except FileNotFoundError:
        return 0


def format_table(rows: list) -> str:
    points = [" ".join(f"{k}={_short(v)}" for k, v in r["point"].items()) for r in rows]
    width = max([len("settings")] + [len(p) for p in points])
    head = f"{'rank':>4}  {'trial':<12} {'settings':<{width}} {'steps':>8} {'best at':>8} {'avoidance':>10} " \
           f"{'P(50 m)':>8} {'distance':>9}  ended"
    lines = [head, "-" * len(head)]
    for r, p in zip(rows, points):
        b = r["best"]
        best = f"{b['step']:>8} {100 * b['avoidance']:>9.1f}% {b['collision_free_50m']:>8.2f} {b['distance_m']:>8.1f}m" \
            if b else f"{'-':>8} {'-':>10} {'-':>8} {'-':>9}"
        lines.append(f"{r['rank']:>4}  {r['trial_id']:<12} {p:<{width}} {r['steps']:>8} {best}  {r['ended']}")
    return "\n".join(lines)


def _short(v) -> str:
    return f"{v:.3g}" if isinstance(v, float) else str(v)
