"""The sweep as a graph of jobs (protocol §1, §7): it plans and never runs.

behaviours (once, noise-free) -> activations (per noise) -> VAE (per noise) -> t-SNE and
the choreographer runs that read a VAE; the ``bbrl`` runs need only the behaviours; the
video follows the experiment-2 runs (it shows the best variant).

Each job holds a spec of its kind, which holds the stage's own config dataclass, and the
paths (relative to the sweep folder, :mod:`~introspect.experiments.layout`) it reads and
writes. A job writes one artifact; its ``done_file`` exists only when that is complete.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import cast

from introspect.behaviours.cloning import CloningConfig
from introspect.choreographer import VAE_VARIANTS
from introspect.choreographer.config import ChoreographerConfig
from introspect.choreographer.records import SHIPPED, Provenance, run_identity
from introspect.env.runner import EPISODE_STEPS
from introspect.experiments import layout
from introspect.experiments.layout import GroupKey, RunKey, noise_folder
from introspect.experiments.presets import Preset
from introspect.introspection.io import vae_info_path
from introspect.introspection.jobs import RecordingConfig, TsneConfig
from introspect.introspection.vae import VAEConfig
from introspect.rundir import RESULT_FILE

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

    @property
    def steps_env(self) -> bool:
        """Does a job of this kind step the env (its physics is timed)?"""
        return self in (JobKind.BEHAVIOURS, JobKind.ACTIVATIONS, JobKind.CHOREOGRAPHER, JobKind.VIDEO)

    @property
    def optional(self) -> bool:
        """Can the sweep go on without a failed job of this kind? A run (its group has fewer seeds)
        or the video; every other kind writes an artifact later jobs read."""
        return self in (JobKind.CHOREOGRAPHER, JobKind.VIDEO)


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
    run: RunKey
    config: ChoreographerConfig
    behaviours: str | None
    vae: str | None
    out: str
    kind = JobKind.CHOREOGRAPHER

    def provenance(self) -> Provenance:
        """The inputs as paths relative to the sweep folder: a run's identity does not depend on where it ran."""
        return Provenance(self.behaviours or SHIPPED, self.vae)

    def identity(self) -> dict:
        """What the run folder's ``config.json`` must hold (apart from the machine record)."""
        return run_identity(self.config, self.provenance())


@dataclass(frozen=True)
class VideoSpec:
    behaviours: str | None
    out: str
    run: str | None = None  # which run it shows: decided when it is ready (the best variant's seed 0)
    kind = JobKind.VIDEO


JobSpec = BehavioursSpec | ActivationsSpec | VAESpec | TsneSpec | ChoreographerSpec | VideoSpec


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

    def done(self, root) -> bool:
        """Is its artifact complete in the sweep folder ``root``?"""
        return (Path(root) / self.done_file).exists()


# ----------------------------------------------------------------------------- the plan
def _experiments(preset: Preset) -> list[tuple[int, float, tuple[str, ...], int, int]]:
    """(experiment, noise, variants, seeds, episodes) of each block of choreographer runs."""
    out = [(2, 0.0, preset.exp2_variants, preset.exp2_seeds, preset.episodes)]
    out += [(3, n, preset.exp3_variants, preset.exp3_seeds, preset.exp3_episodes or preset.episodes)
            for n in (preset.exp3_noise if preset.exp3_seeds > 0 else ())]
    return out


def plan(preset: Preset) -> list[Job]:
    """The jobs of a preset, in a fixed order; each names the jobs it ``needs``. Each feature-network draw
    (``preset.fe_draws``) has its own behaviours, recordings, VAEs and runs; draw 0's keys and paths are those
    of a sweep of one draw, and only draw 0 has the t-SNE and the video."""
    jobs: list[Job] = []
    exp2_runs: list[str] = []
    for draw in range(preset.fe_draws):
        jobs += _draw_jobs(preset, draw, exp2_runs)
        if draw == 0:
            tsne_at = len(jobs) - sum(isinstance(j.spec, ChoreographerSpec) for j in jobs)
            jobs.insert(tsne_at, _tsne_job(preset))
    if preset.video:
        beh = layout.behaviours_file() if preset.train_behaviours else None
        jobs.append(Job(key="video", spec=VideoSpec(beh, layout.VIDEO_GIF), inputs=(beh,) if beh else (),
                        output_dir=layout.VIDEO_GIF, done_file=layout.VIDEO_GIF, needs=tuple(exp2_runs),
                        expected_steps=_step_equivalents(VIDEO_SECONDS)))
    return jobs


def _key(draw: int, key: str) -> str:
    """A job key of a draw: draw 0's as in a sweep of one draw, draw d's under ``fe_<d>/``."""
    return layout.draw_prefix(draw) + key


def _tsne_job(preset: Preset) -> Job:
    nk0, data0, vae0 = noise_folder(0.0), layout.activations_file(0.0), layout.vae_file(0.0)
    rows = preset.activation_episodes * ROWS_PER_EPISODE
    return Job(key="tsne", spec=TsneSpec(TsneConfig(0, preset.tsne_points), data0, vae0, layout.TSNE_PNG),
               inputs=(data0, vae0, _info(vae0)), output_dir=layout.FIGURES_DIR, done_file=layout.TSNE_JSON,
               needs=(f"activations/{nk0}", f"vae/{nk0}"),
               expected_steps=_step_equivalents(TSNE_SECONDS[0] + TSNE_SECONDS[1] * min(preset.tsne_points, rows)))


def _draw_jobs(preset: Preset, draw: int, exp2_runs: list[str]) -> list[Job]:
    """One draw's jobs: behaviours (cloned with seed ``draw``, when trained) -> activations and VAE per noise
    level -> the choreographer runs; its experiment-2 run folders are added to ``exp2_runs``."""
    jobs: list[Job] = []
    beh: str | None = None  # trained once, noise-free; every noise level uses them (None: the shipped ones)
    beh_needs: tuple[str, ...] = ()
    if preset.train_behaviours:
        out = layout.behaviours_dir(draw)
        beh, beh_needs = layout.behaviours_file(draw), (out,)
        cloning = CloningConfig(episodes=cast(tuple[int, int, int], tuple(preset.behaviour_episodes)), noise=0.0,
                                seed=draw)  # a preset's three stages (Preset.validate)
        jobs.append(Job(key=out, spec=BehavioursSpec(cloning, out), output_dir=out, done_file=beh,
                        expected_steps=sum(preset.behaviour_episodes) * STEPS_PER_EPISODE))
    binputs = (beh,) if beh else ()
    rows = preset.activation_episodes * ROWS_PER_EPISODE
    vae: dict[float, str] = {}
    for noise in preset.noise_levels():
        nk, data = noise_folder(noise), layout.activations_file(noise, draw)
        recording = RecordingConfig(episodes=preset.activation_episodes, noise=noise, seed=0,
                                    driver=preset.activation_driver)
        jobs.append(Job(key=_key(draw, f"activations/{nk}"), spec=ActivationsSpec(recording, beh, data),
                        inputs=binputs, output_dir=data, done_file=data, needs=beh_needs,
                        expected_steps=preset.activation_episodes * STEPS_PER_EPISODE))
        vae[noise] = layout.vae_file(noise, draw)
        jobs.append(Job(key=_key(draw, f"vae/{nk}"),
                        spec=VAESpec(VAEConfig(epochs=preset.vae_epochs, seed=0), data, vae[noise]),
                        inputs=(data,), output_dir=layout.introspection_dir(noise, draw), done_file=vae[noise],
                        needs=(_key(draw, f"activations/{nk}"),),
                        expected_steps=_step_equivalents(preset.vae_epochs * rows * VAE_SECONDS_PER_ROW_EPOCH)))
    for exp, noise, variants, seeds, episodes in _experiments(preset):
        for variant in variants:
            for seed in range(seeds):
                key = RunKey(exp, noise, variant, seed, draw)
                config = ChoreographerConfig(variant=variant, episodes=episodes, eval_every=preset.eval_every,
                                             eval_episodes=preset.eval_episodes, seed=seed, noise=noise)
                v = vae[noise] if variant in VAE_VARIANTS else None  # the bbrl_scaled control too
                needs = beh_needs + ((_key(draw, f"vae/{noise_folder(noise)}"),) if v else ())
                jobs.append(Job(key=key.folder, spec=ChoreographerSpec(key, config, beh, v, key.folder),
                                inputs=tuple(x for x in (beh, v, v and _info(v)) if x), output_dir=key.folder,
                                done_file=f"{key.folder}/{RESULT_FILE}", needs=needs,
                                expected_steps=choreographer_steps(config)))
                if exp == 2 and draw == 0:
                    exp2_runs.append(key.folder)
    return jobs


def runs_by_group(jobs: Sequence[Job], draw: int | None = None) -> dict[GroupKey, list[str]]:
    """The run folders of each (experiment, noise, variant) of a plan's ``jobs``, in plan order: every draw's
    (pooled), or one ``draw``'s."""
    out: dict[GroupKey, list[str]] = {}
    for job in jobs:
        if isinstance(job.spec, ChoreographerSpec) and draw in (None, job.spec.run.draw):
            out.setdefault(job.spec.run.group, []).append(job.output_dir)
    return out
