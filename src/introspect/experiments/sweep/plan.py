"""The sweep as a graph of jobs (protocol §1, §7): it plans and never runs.

behaviours (once, noise-free) -> activations (per noise) -> VAE (per noise) -> t-SNE and
the choreographer runs that read a VAE; the ``bbrl`` runs need only the behaviours; the
video follows the experiment-2 runs (it shows the best variant).

Each job holds a spec of its kind, which holds the stage's own config dataclass, and the
paths (relative to the sweep folder, :mod:`~introspect.experiments.layout`) it reads and
writes. A job writes one artifact; its ``done_file`` exists only when that is complete.
:func:`plan` makes a :class:`SweepPlan`, once per sweep: the jobs, and what reading the sweep's
results needs of them (each group's run folders, the VAEs), so no reader re-derives them.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

from introspect.behaviours.cloning import CloningConfig
from introspect.choreographer import VAE_VARIANTS
from introspect.choreographer.config import ChoreographerConfig
from introspect.choreographer.records import SHIPPED, Provenance, run_identity
from introspect.env.runner import EPISODE_STEPS
from introspect.experiments import layout
from introspect.experiments.layout import GroupKey, RunKey
from introspect.experiments.presets import Preset
from introspect.introspection.config import RecordingConfig, TsneConfig, VAEConfig
from introspect.introspection.io import vae_info_path
from introspect.monitor.config import FAILURE, NOISE, PHASE
from introspect.monitor.jobs import RECORD_FILE, SUMMARY_FILE, TABLES_JSON, MonitorConfig, PredictConfig
from introspect.rundir import CONFIG_FILE, MODEL_FILE, RESULT_FILE

# ----------------------------------------------------------------------------- cost model
# A job's expected size, in env steps: what the sweep's progress bar counts and what orders
# ready jobs (the longest chain first, see schedule.critical_path). Jobs that step the env count
# their steps; the others get an estimate of their seconds on one core, in "step-equivalents" at STEP_RATE.
STEPS_PER_EPISODE = EPISODE_STEPS
STEP_RATE = 1300.0  # env steps/s of one training run on one core (bench: ~1 560 physics steps/s x ~0.84)
ROWS_PER_EPISODE = 40  # activation rows per episode (hold steps are not recorded)
VAE_SECONDS_PER_ROW_EPOCH = 1.1e-4  # measured: batch 128, one thread, validation pass included
TSNE_SECONDS = (2.0, 4.5e-3)  # fixed, and per embedded point (scikit-learn, one thread; scores included)
VIDEO_SECONDS = 5.0  # one rendered evaluation episode and its GIF
# the prediction tables: CPU seconds per recorded row for each task (5 folds and the permuted control, one BLAS
# thread), measured on the quick preset's 9 records of 200 episodes at ~2 400 raw env steps/s per core
PREDICT_SECONDS_PER_ROW = {FAILURE: 4e-4, PHASE: 1.3e-3, NOISE: 3.0e-3}
BRIEF_SHARE = 10  # experiment 4's brief choreographer trains for 1/BRIEF_SHARE of the preset's episodes
MONITOR_ROWS_PER_EPISODE = 50  # driven steps of a monitored episode (measured: 49; hold steps are not recorded)


def _step_equivalents(seconds: float) -> int:
    return max(1, round(seconds * STEP_RATE))


def choreographer_steps(config: ChoreographerConfig) -> int:
    """Env steps of one run: its training episodes and its evaluations' episodes."""
    return (config.episodes + len(config.evaluation_points()) * config.eval_episodes) * STEPS_PER_EPISODE


class JobKind(str, enum.Enum):
    BEHAVIOURS = "behaviours"
    ACTIVATIONS = "activations"
    VAE = "vae"
    TSNE = "tsne"
    CHOREOGRAPHER = "choreographer"
    VIDEO = "video"
    MONITOR = "monitor"
    PREDICT = "predict"

    @property
    def steps_env(self) -> bool:
        """Does a job of this kind step the env (its physics is timed)?"""
        return self in (JobKind.BEHAVIOURS, JobKind.ACTIVATIONS, JobKind.CHOREOGRAPHER, JobKind.VIDEO,
                        JobKind.MONITOR)

    @property
    def optional(self) -> bool:
        """Can the sweep go on without a failed job of this kind? A run (its group has fewer seeds), the
        video, experiment 4's records and tables (the tables read the records that exist); every other kind
        writes an artifact later jobs cannot do without."""
        return self in (JobKind.CHOREOGRAPHER, JobKind.VIDEO, JobKind.MONITOR, JobKind.PREDICT)


class Monitored(str, enum.Enum):
    """Experiment 4's controllers: who picks the heads in the monitored episodes."""

    FIXED = "fixed"  # the behaviours in the fixed order 0-1-2
    TRAINED = "trained"  # experiment 2's seed-0 run of the monitored variant
    BRIEF = "brief"  # a choreographer trained for a tenth of the preset's episodes: it fails often


class JobStatus(str, enum.Enum):
    """How a job that ran ended."""

    DONE = "done"
    FAILED = "failed"


def _info(vae: str) -> str:
    """The VAE's info file: an input of every job that reads the VAE (it says which network it belongs to)."""
    return str(vae_info_path(vae))


# ----------------------------------------------------------------------------- specs: what each kind runs
@dataclass(frozen=True)
class BehavioursSpec:
    config: CloningConfig
    out: str
    kind = JobKind.BEHAVIOURS


@dataclass(frozen=True)
class ActivationsSpec:
    config: RecordingConfig
    behaviours: str | None  # None: the shipped behaviours
    out: str
    kind = JobKind.ACTIVATIONS


@dataclass(frozen=True)
class VAESpec:
    config: VAEConfig
    data: str
    out: str
    kind = JobKind.VAE


@dataclass(frozen=True)
class TsneSpec:
    config: TsneConfig
    data: str
    vae: str
    out: str
    kind = JobKind.TSNE


@dataclass(frozen=True)
class ChoreographerSpec:
    run: RunKey | None  # None: a run no experiment's statistics read (experiment 4's brief choreographer)
    config: ChoreographerConfig
    behaviours: str | None
    vae: str | None
    out: str
    kind = JobKind.CHOREOGRAPHER

    def provenance(self) -> Provenance:
        """The inputs as paths relative to the sweep folder: a run's identity does not depend on where it ran."""
        return Provenance(self.behaviours or SHIPPED, self.vae)

    def identity(self) -> dict[str, Any]:
        """What the run folder's ``config.json`` must hold (apart from the machine record)."""
        return run_identity(self.config, self.provenance())


@dataclass(frozen=True)
class VideoSpec:
    behaviours: str | None
    out: str
    run: str | None = None  # which run it shows: decided when it is ready (the best variant's seed 0)
    kind = JobKind.VIDEO


@dataclass(frozen=True)
class MonitorSpec:
    """Experiment 4: monitored episodes of one controller at one noise level, read by that level's VAE."""

    config: MonitorConfig
    controller: Monitored
    label: str  # how the record and the tables name the controller
    behaviours: str | None
    vae: str
    run: str | None  # the choreographer run that picks the heads (None: the fixed order)
    out: str
    kind = JobKind.MONITOR


@dataclass(frozen=True)
class PredictSpec:
    """Experiment 4: one task's tables on the monitored records (those that exist when it starts)."""

    config: PredictConfig
    records: tuple[str, ...]  # monitor output folders
    vae: str | None  # read every record with this VAE (the noise task); None: each record's own
    out: str
    kind = JobKind.PREDICT

    def inputs(self) -> tuple[str, ...]:
        """The files the job reads: each record, and the VAE that reads them all (with its info file)."""
        return tuple(f"{r}/{RECORD_FILE}" for r in self.records) + ((self.vae, _info(self.vae)) if self.vae else ())


JobSpec = (BehavioursSpec | ActivationsSpec | VAESpec | TsneSpec | ChoreographerSpec | VideoSpec | MonitorSpec
           | PredictSpec)


@dataclass(frozen=True)
class Job:
    """One unit of work. Paths are relative to the sweep folder; ``done_file`` marks completion."""

    key: str  # unique, human-readable; names its cost record
    spec: JobSpec
    inputs: tuple[str, ...] = ()  # files the job reads (shipped to remote workers)
    output_dir: str = ""  # everything the job writes lives here
    done_file: str = ""  # exists only when the job is complete
    needs: tuple[str, ...] = ()  # keys of the jobs whose outputs it reads
    expected_steps: int = 0  # env steps (or step-equivalents, see STEP_RATE) it is expected to take

    @property
    def kind(self) -> JobKind:
        return self.spec.kind

    def done(self, root: str | Path) -> bool:
        """Is its artifact complete in the sweep folder ``root``?"""
        return (Path(root) / self.done_file).exists()


# ----------------------------------------------------------------------------- the plan
def _experiments(preset: Preset) -> list[tuple[int, float, tuple[str, ...], int, int]]:
    """(experiment, noise, variants, seeds, episodes) of each block of choreographer runs."""
    out = [(2, 0.0, preset.exp2_variants, preset.exp2_seeds, preset.episodes)]
    out += [(3, n, preset.exp3_variants, preset.exp3_seeds, preset.exp3_episodes or preset.episodes)
            for n in (preset.exp3_noise if preset.exp3_seeds > 0 else ())]
    return out


RunFolders = Mapping[GroupKey, tuple[str, ...]]  # the run folders of each group of the statistics, in plan order


@dataclass(frozen=True)
class SweepPlan:
    """A preset's sweep, planned once: its jobs, and what reading the sweep's results needs of them."""

    preset: Preset
    jobs: tuple[Job, ...]  # in a fixed order; each names the jobs it ``needs``
    runs: RunFolders  # every feature-network draw's runs, pooled
    runs_by_draw: tuple[RunFolders, ...]  # each draw's runs alone, by draw
    vaes: Mapping[float, str]  # draw 0's VAE of each noise level, by noise (the summary keeps their health)


def plan(preset: Preset) -> SweepPlan:
    """The plan of a preset: its jobs in a fixed order, each naming the jobs it ``needs``. Each feature-network
    draw (``preset.fe_draws``) has its own behaviours, recordings, VAEs and runs; draw 0's keys and paths are
    those of a sweep of one draw, and only draw 0 has the t-SNE and the video."""
    jobs: list[Job] = []
    by_draw: list[RunFolders] = []
    for draw in range(preset.fe_draws):
        draw_jobs, runs = _draw_jobs(preset, draw)
        jobs += draw_jobs
        by_draw.append(runs)
        if draw == 0:
            tsne_at = len(jobs) - sum(isinstance(j.spec, ChoreographerSpec) for j in jobs)
            jobs.insert(tsne_at, _tsne_job(preset))
    if preset.exp4_episodes:
        jobs += _monitor_jobs(preset)
    if preset.video:
        beh = layout.behaviours_file() if preset.train_behaviours else None
        exp2_runs = tuple(run for group, runs in by_draw[0].items() if group.exp == 2 for run in runs)
        jobs.append(Job(key="video", spec=VideoSpec(beh, layout.VIDEO_GIF), inputs=(beh,) if beh else (),
                        output_dir=layout.VIDEO_GIF, done_file=layout.VIDEO_GIF, needs=exp2_runs,
                        expected_steps=_step_equivalents(VIDEO_SECONDS)))
    pooled: dict[GroupKey, tuple[str, ...]] = {}
    for runs in by_draw:  # draw by draw, as the jobs are
        for group, folders in runs.items():
            pooled[group] = pooled.get(group, ()) + folders
    return SweepPlan(preset, tuple(jobs), pooled, tuple(by_draw),
                     {noise: layout.vae_file(noise) for noise in sorted(set(preset.noise_levels()))})


def _tsne_job(preset: Preset) -> Job:
    data0, vae0 = layout.activations_file(0.0), layout.vae_file(0.0)
    rows = preset.activation_episodes * ROWS_PER_EPISODE
    return Job(key="tsne", spec=TsneSpec(TsneConfig(0, preset.tsne_points), data0, vae0, layout.TSNE_PNG),
               inputs=(data0, vae0, _info(vae0)), output_dir=layout.FIGURES_DIR, done_file=layout.TSNE_JSON,
               needs=(layout.activations_key(0.0), layout.vae_key(0.0)),
               expected_steps=_step_equivalents(TSNE_SECONDS[0] + TSNE_SECONDS[1] * min(preset.tsne_points, rows)))


def _draw_jobs(preset: Preset, draw: int) -> tuple[list[Job], RunFolders]:
    """One draw's jobs: behaviours (cloned with seed ``draw``, when trained) -> activations and VAE per noise
    level -> the choreographer runs; and the run folders of each group, in plan order."""
    jobs: list[Job] = []
    runs: dict[GroupKey, tuple[str, ...]] = {}
    beh: str | None = None  # trained once, noise-free; every noise level uses them (None: the shipped ones)
    beh_needs: tuple[str, ...] = ()
    if preset.train_behaviours:
        out = layout.behaviours_dir(draw)
        beh, beh_needs = layout.behaviours_file(draw), (out,)
        cloning = CloningConfig(episodes=cast(tuple[int, int, int], tuple(preset.behaviour_episodes)), noise=0.0,
                                seed=draw, goal=preset.goal, block_yaw=preset.block_yaw)  # three stages
        jobs.append(Job(key=out, spec=BehavioursSpec(cloning, out), output_dir=out, done_file=beh,
                        expected_steps=sum(preset.behaviour_episodes) * STEPS_PER_EPISODE))
    binputs = (beh,) if beh else ()
    rows = preset.activation_episodes * ROWS_PER_EPISODE
    vae: dict[float, str] = {}
    for noise in preset.noise_levels():
        data = layout.activations_file(noise, draw)
        recording = RecordingConfig(episodes=preset.activation_episodes, noise=noise, seed=0,
                                    driver=preset.activation_driver)
        jobs.append(Job(key=layout.activations_key(noise, draw), spec=ActivationsSpec(recording, beh, data),
                        inputs=binputs, output_dir=data, done_file=data, needs=beh_needs,
                        expected_steps=preset.activation_episodes * STEPS_PER_EPISODE))
        vae[noise] = layout.vae_file(noise, draw)
        jobs.append(Job(key=layout.vae_key(noise, draw),
                        spec=VAESpec(VAEConfig(epochs=preset.vae_epochs, seed=0), data, vae[noise]),
                        inputs=(data,), output_dir=layout.introspection_dir(noise, draw), done_file=vae[noise],
                        needs=(layout.activations_key(noise, draw),),
                        expected_steps=_step_equivalents(preset.vae_epochs * rows * VAE_SECONDS_PER_ROW_EPOCH)))
    for exp, noise, variants, seeds, episodes in _experiments(preset):
        for variant in variants:
            for seed in range(seeds):
                key = RunKey(exp, noise, variant, seed, draw)
                config = ChoreographerConfig(variant=variant, episodes=episodes, eval_every=preset.eval_every,
                                             eval_episodes=preset.eval_episodes, seed=seed, noise=noise,
                                             goal=preset.goal, block_yaw=preset.block_yaw)
                v = vae[noise] if variant in VAE_VARIANTS else None  # the bbrl_scaled control too
                needs = beh_needs + ((layout.vae_key(noise, draw),) if v else ())
                jobs.append(Job(key=key.folder, spec=ChoreographerSpec(key, config, beh, v, key.folder),
                                inputs=tuple(x for x in (beh, v, v and _info(v)) if x), output_dir=key.folder,
                                done_file=f"{key.folder}/{RESULT_FILE}", needs=needs,
                                expected_steps=choreographer_steps(config)))
                runs[key.group] = runs.get(key.group, ()) + (key.folder,)
    return jobs, runs


def monitored_variant(preset: Preset) -> str:
    """The variant experiment 4 monitors (its seed-0 run of experiment 2, and the brief run): ``means`` (the
    paper's 2B), else experiment 2's first variant that reads the VAE, else ``bbrl``."""
    vae_variants = [v for v in preset.exp2_variants if v in VAE_VARIANTS]
    return "means" if "means" in vae_variants else (vae_variants[0] if vae_variants else "bbrl")


def brief_episodes(preset: Preset) -> int:
    """Training episodes of experiment 4's brief choreographer: a tenth of the preset's (200 of the paper's
    2 000: it still fails often), and at least one evaluation interval."""
    return max(preset.episodes // BRIEF_SHARE, preset.eval_every)


def monitor_label(controller: Monitored, variant: str, run: str | None) -> str:
    """How experiment 4's records and tables name a controller."""
    return "fixed order 0-1-2" if run is None else f"{controller.value} {variant} ({run})"


def _monitor_jobs(preset: Preset) -> list[Job]:
    """Experiment 4 on draw 0: the brief choreographer; each controller's monitored episodes at each noise
    level; the tables of each task (failure and phase: each record read by its own level's VAE; the noise
    level: every record read by the noise-0 VAE, when there are two levels or more)."""
    beh = layout.behaviours_file() if preset.train_behaviours else None
    beh_needs = (layout.behaviours_dir(),) if beh else ()
    variant = monitored_variant(preset)
    vae0 = layout.vae_file(0.0)
    uses_vae = variant in VAE_VARIANTS
    brief = ChoreographerConfig(variant=variant, episodes=brief_episodes(preset), eval_every=preset.eval_every,
                                eval_episodes=preset.eval_episodes, seed=0, noise=0.0, goal=preset.goal,
                                block_yaw=preset.block_yaw)
    brief_vae = vae0 if uses_vae else None
    jobs = [Job(key=layout.BRIEF_RUN, spec=ChoreographerSpec(None, brief, beh, brief_vae, layout.BRIEF_RUN),
                inputs=tuple(x for x in (beh, brief_vae, brief_vae and _info(brief_vae)) if x),
                output_dir=layout.BRIEF_RUN, done_file=f"{layout.BRIEF_RUN}/{RESULT_FILE}",
                needs=beh_needs + ((layout.vae_key(0.0),) if uses_vae else ()),
                expected_steps=choreographer_steps(brief))]
    runs = {Monitored.FIXED: None, Monitored.TRAINED: RunKey(2, 0.0, variant, 0).folder,
            Monitored.BRIEF: layout.BRIEF_RUN}
    records: list[str] = []
    for controller, run in runs.items():
        for noise in preset.noise_levels():
            out, vae = layout.monitor_dir(controller.value, noise), layout.vae_file(noise)
            spec = MonitorSpec(MonitorConfig(episodes=preset.exp4_episodes, noise=noise, seed=0), controller,
                               monitor_label(controller, variant, run), beh, vae, run, out)
            run_files = (f"{run}/{CONFIG_FILE}", f"{run}/{MODEL_FILE}") if run else ()
            jobs.append(Job(key=out, spec=spec, inputs=tuple(x for x in (beh, vae, _info(vae), *run_files) if x),
                            output_dir=out, done_file=f"{out}/{SUMMARY_FILE}",
                            needs=beh_needs + (layout.vae_key(noise),) + ((run,) if run else ()),
                            expected_steps=preset.exp4_episodes * STEPS_PER_EPISODE))
            records.append(out)
    tasks: list[tuple[str, str, str | None]] = [(FAILURE, layout.MONITOR_FAILURE_TABLES, None),
                                                (PHASE, layout.MONITOR_PHASE_TABLES, None)]
    if len(preset.noise_levels()) > 1:
        tasks.append((NOISE, layout.MONITOR_NOISE_TABLES, vae0))
    rows = preset.exp4_episodes * MONITOR_ROWS_PER_EPISODE * len(records)
    for task, tables, reader in tasks:
        predict = PredictSpec(PredictConfig(task=task), tuple(records), reader, tables)
        jobs.append(Job(key=tables, spec=predict, inputs=predict.inputs(), output_dir=tables,
                        done_file=f"{tables}/{TABLES_JSON}", needs=tuple(records),
                        expected_steps=_step_equivalents(PREDICT_SECONDS_PER_ROW[task] * rows)))
    return jobs
