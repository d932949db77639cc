"""``introspect reproduce``: the whole pipeline as a graph of independent jobs (SPEC §1, §7).

behaviours (once, noise-free) -> activations (per noise) -> VAE (per noise) -> t-SNE and
the choreographer runs that read a VAE; the ``bbrl`` runs need only the behaviours; the
video follows the experiment-2 runs (it shows the best variant) -> statistics -> report.

A job starts as soon as the jobs it ``needs`` are complete; among ready jobs the one
heading the longest chain of expected env steps goes first (the longest run, among
runs), so no core waits for a late VAE and the sweep's tail is short. Every job
writes one artifact under the run folder and is skipped when that artifact is
complete, so a killed ``reproduce`` goes on where it stopped and never redoes a
finished run. Jobs run in separate processes: a local process pool by default, or a
Ray cluster, where a job's input files travel with it and its output files come back
to the driver (no shared disk needed). Each job's cost (wall, CPU, env steps, physics
time) goes to ``costs/<job key>.json``; ``summary.json`` gets the sweep's efficiency.
"""

from __future__ import annotations

import contextlib
import heapq
import json
import os
import platform
import signal
import sys
import tempfile
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field, replace
from datetime import datetime, timezone
from graphlib import TopologicalSorter
from multiprocessing import get_context
from pathlib import Path
from typing import Any, Callable

from introspect.behaviours.io import BEHAVIOURS_FILE
from introspect.env.runner import EPISODE_STEPS
from introspect.choreographer import VAE_VARIANTS
from introspect.errors import InUseError, Interrupted, MachineFault, UsageError
from introspect.experiments.presets import MAX_SEEDS, PRESET_FILE, PRESETS, Preset, preset_from_dict
from introspect.fileio import (
    DirectoryLock,
    atomic_write_bytes,
    atomic_write_json,
    check_writable_dir,
    os_fault,
    read_json,
    read_json_dict,
)
from introspect.introspection.io import vae_info_path
from introspect.options import MAX_WORKERS, WORKERS_WHY, Config, episodes_option, option
from introspect.rundir import CONFIG_FILE, MODEL_FILE, RESULT_FILE, RunDir


def _nk(noise: float) -> str:
    return f"noise_{noise:.2f}"


# ----------------------------------------------------------------------------- cost model
# A job's expected size, in env steps: what the sweep's progress bar counts and what orders
# ready jobs (the longest chain first, see critical_path). Jobs that step the env count their steps; the others get an
# estimate of their seconds on one core converted to "step-equivalents" at STEP_RATE.
STEPS_PER_EPISODE = EPISODE_STEPS
STEP_RATE = 1300.0  # env steps/s of one training run on one core (bench: ~1 560 physics steps/s x ~0.84)
ROWS_PER_EPISODE = 40  # activation rows per episode (hold steps are not recorded)
VAE_SECONDS_PER_ROW_EPOCH = 1.1e-4  # measured: batch 128, one thread, validation pass included
TSNE_SECONDS = (2.0, 4.5e-3)  # fixed, and per embedded point (scikit-learn, one thread; scores included)
VIDEO_SECONDS = 5.0  # one rendered evaluation episode and its GIF
STEPPING_KINDS = ("behaviours", "activations", "choreographer", "video")  # jobs whose physics is timed


def _step_equivalents(seconds: float) -> int:
    return max(1, round(seconds * STEP_RATE))


def choreographer_steps(episodes: int, eval_every: int, eval_episodes: int) -> int:
    """Env steps of one run: training, plus an evaluation every ``eval_every`` episodes and after the last."""
    evaluations = -(-episodes // eval_every)
    return (episodes + evaluations * eval_episodes) * STEPS_PER_EPISODE


@dataclass(frozen=True)
class Job:
    """One unit of work. Paths are relative to the run folder; ``output`` marks completion."""

    kind: str  # behaviours | activations | vae | tsne | choreographer | video
    key: str  # unique, human-readable
    args: dict = field(default_factory=dict)
    inputs: tuple[str, ...] = ()  # files the job reads (shipped to remote workers)
    output_dir: str = ""  # everything the job writes lives here
    done_file: str = ""  # exists only when the job is complete
    needs: tuple[str, ...] = ()  # keys of the jobs whose outputs it reads
    expected_steps: int = 0  # env steps (or step-equivalents, see STEP_RATE) it is expected to take

    def done(self, root: Path) -> bool:
        return (root / self.done_file).exists()

    @classmethod
    def from_dict(cls, d: dict) -> "Job":
        return cls(**{**d, "inputs": tuple(d.get("inputs", ())), "needs": tuple(d.get("needs", ()))})


# ----------------------------------------------------------------------------- job bodies
def _job_behaviours(root: Path, a: dict) -> None:
    from introspect.behaviours.jobs import CloningConfig, train_behaviours

    train_behaviours(CloningConfig(episodes=tuple(a["episodes"]), noise=a["noise"], seed=a["seed"]),
                     root / a["out"], progress=False)


def _behaviours_path(root: Path, a: dict) -> Path | None:
    return root / a["behaviours"] if a.get("behaviours") else None  # None: the shipped behaviours


def _job_activations(root: Path, a: dict) -> None:
    from introspect.introspection.jobs import RecordingConfig, collect_activations

    config = RecordingConfig(episodes=a["episodes"], noise=a["noise"], seed=a["seed"], driver=a["driver"])
    collect_activations(_behaviours_path(root, a), root / a["out"], config)


def _job_vae(root: Path, a: dict) -> None:
    from introspect.introspection.jobs import VAEConfig, train_vae_job

    train_vae_job(root / a["data"], root / a["out"], VAEConfig(epochs=a["epochs"], seed=a["seed"]))


def _job_tsne(root: Path, a: dict) -> None:
    from introspect.introspection.jobs import TsneConfig, tsne_job

    tsne_job(root / a["data"], root / a["vae"], root / a["out"], TsneConfig(a["seed"], a["max_points"]))


def _choreographer_identity(a: dict) -> tuple[Any, dict, dict]:
    """(config, provenance, identity) of a choreographer job: what its run folder's ``config.json`` must hold."""
    from introspect.choreographer.jobs import SHIPPED, ChoreographerConfig

    config = ChoreographerConfig(**a["config"])
    # the inputs as paths relative to the run folder: a run's identity does not depend on where it ran
    provenance = {"behaviours": a.get("behaviours") or SHIPPED, "vae": a.get("vae")}
    return config, provenance, {**asdict(config), **provenance}


def _job_choreographer(root: Path, a: dict) -> None:
    from introspect.behaviours.io import load_behaviours
    from introspect.choreographer.jobs import run_choreographer

    net = load_behaviours(_behaviours_path(root, a))
    if os.environ.get("INTROSPECT_INJECT_NAN") == a["key"]:  # fault injection, for the reliability tests
        with __import__("torch").no_grad():
            net.fc1.weight[0, 0] = float("nan")
    config, provenance, _ = _choreographer_identity(a)
    run_choreographer(config, root / a["out"], net, root / a["vae"] if a.get("vae") else None, progress=False,
                      provenance=provenance)


def run_mismatch(root: Path, job: Job) -> str | None:
    """Why the choreographer run folder of ``job`` is not the run the preset asks for there (its
    ``config.json`` differs: the flags named), or None if it is (or holds no config yet)."""
    from introspect.choreographer.train import ChoreographerConfig
    from introspect.options import flag_of
    from introspect.rundir import MACHINE_KEY

    path = root / job.output_dir / CONFIG_FILE
    try:
        if job.kind != "choreographer" or not path.is_file():
            return None
        old = read_json(path, "run config")
    except (OSError, MachineFault):  # unreadable: the run's loading says so, as for any unreadable run
        return None
    except UsageError as exc:
        return str(exc)
    if not isinstance(old, dict):
        return f"its {CONFIG_FILE} holds a JSON {type(old).__name__}, not a run config"
    want = _choreographer_identity(job.args)[2]
    old = {k: v for k, v in old.items() if k != MACHINE_KEY}
    diff = sorted(k for k in set(old) | set(want) if old.get(k) != want.get(k))
    if not diff:
        return None
    return ("not the run the preset asks for there: its config.json differs in "
            + ", ".join(f"{flag_of(ChoreographerConfig, k)} ({old.get(k)!r}, the preset: {want.get(k)!r})"
                        for k in diff))


def unplanned_runs(root: Path, preset: Preset) -> list[str]:
    """Run folders under ``runs/`` that the preset does not plan (listed by the report, never used)."""
    planned = {job.output_dir for job in plan(preset) if job.kind == "choreographer"}
    runs = root / "runs"
    if not runs.is_dir():
        return []
    found = {str(p.parent.relative_to(root)) for p in runs.glob("*/*/*/*/" + CONFIG_FILE)}
    return sorted(found - planned)


def _job_video(root: Path, a: dict) -> None:
    from introspect.experiments.render import render_episode

    render_episode(root / a["out"], run_dir=root / a["run"], behaviours=_behaviours_path(root, a))


JOB_BODIES = {"behaviours": _job_behaviours, "activations": _job_activations, "vae": _job_vae, "tsne": _job_tsne,
              "choreographer": _job_choreographer, "video": _job_video}


class PhysicsMeter:
    """Counts and times every MuJoCo step of :class:`FetchPickAndPlaceRotEnv` made in this process
    while active: ``steps`` env steps (each ``n_substeps`` sub-steps in one ``mj_step`` call) and
    ``seconds`` inside ``mj_step``. Two ``perf_counter`` calls per env step (~0.1 µs against
    ~600 µs of physics): negligible, measured in the README. Instances that replace
    ``_mujoco_step`` themselves (the bench's timed env) are not counted."""

    def __init__(self) -> None:
        self.steps = 0
        self.seconds = 0.0
        self._saved: Any = None

    def __enter__(self) -> "PhysicsMeter":
        import mujoco

        from introspect.env.fetch_rot import FetchPickAndPlaceRotEnv as env_class

        mj_step, clock, meter = mujoco.mj_step, time.perf_counter, self

        def _mujoco_step(env, action):  # what gymnasium-robotics' MujocoRobotEnv._mujoco_step does, timed
            t = clock()
            mj_step(env.model, env.data, nstep=env.n_substeps)
            meter.seconds += clock() - t
            meter.steps += 1

        self._class, self._saved = env_class, env_class.__dict__.get("_mujoco_step")
        env_class._mujoco_step = _mujoco_step
        return self

    def __exit__(self, *exc) -> None:
        if self._saved is None:
            del self._class._mujoco_step
        else:
            self._class._mujoco_step = self._saved


def execute(job_dict: dict, root: str) -> dict:
    """Run one job in this process (a pool worker or a Ray task). Never raises: failures are reported.

    The status carries the job's ``cost``: wall and CPU seconds of this process, env steps and
    the seconds spent in MuJoCo (jobs that step the env; ``None`` for the others)."""
    wall0, cpu0, started = time.perf_counter(), time.process_time(), time.time()
    import torch

    torch.set_num_threads(1)  # one process per core: more threads only oversubscribe
    job = Job.from_dict(job_dict)
    meter = PhysicsMeter() if job.kind in STEPPING_KINDS else None
    try:
        with meter if meter is not None else contextlib.nullcontext():
            JOB_BODIES[job.kind](Path(root), {**job.args, "key": job.key})
        status = {"key": job.key, "status": "done"}
    except Exception as exc:  # noqa: BLE001 -- a failed run must not stop the sweep (Ctrl-C still does)
        msg = f"{type(exc).__name__}: {exc}".strip().splitlines()[0]
        run = RunDir(Path(root) / job.output_dir, "choreographer run")
        if run.path.is_dir() and job.kind == "choreographer" and not run.failed.exists() \
                and not isinstance(exc, InUseError):  # a run another process holds is not this one's failure
            run.fail(msg + "\n\n" + traceback.format_exc())
        status = {"key": job.key, "status": "failed", "error": msg}
    wall = time.perf_counter() - wall0
    status["seconds"] = wall
    status["cost"] = {"key": job.key, "kind": job.kind, "status": status["status"], "wall_seconds": round(wall, 3),
                      "cpu_seconds": round(time.process_time() - cpu0, 3),
                      "env_steps": meter.steps if meter is not None else 0,
                      "physics_seconds": round(meter.seconds, 3) if meter is not None else None,
                      "expected_steps": job.expected_steps, "started": round(started, 3), "pid": os.getpid(),
                      "host": platform.node()}
    return status


def _execute_remote(job_dict: dict, files: dict[str, bytes]) -> tuple[dict, dict[str, bytes]]:
    """Ray task: materialise the inputs in a private folder, run, send the outputs back."""
    with tempfile.TemporaryDirectory(prefix="introspect-job-") as tmp:
        root = Path(tmp)
        for rel, data in files.items():
            (root / rel).parent.mkdir(parents=True, exist_ok=True)
            (root / rel).write_bytes(data)
        status = execute(job_dict, tmp)
        outputs: dict[str, bytes] = {}
        out_dir = root / job_dict["output_dir"]
        if out_dir.exists():
            paths = [out_dir] if out_dir.is_file() else [p for p in out_dir.rglob("*") if p.is_file()]
            for p in paths:
                rel = str(p.relative_to(root))
                if rel not in files:
                    outputs[rel] = p.read_bytes()
        return status, outputs


# ----------------------------------------------------------------------------- plan
def plan(preset: Preset) -> list[Job]:
    """The jobs of a preset, in a fixed order; each names the jobs it ``needs``."""
    jobs: list[Job] = []
    beh: str | None = None  # trained once, noise-free; every noise level uses them (None: the shipped ones)
    beh_needs: tuple[str, ...] = ()
    if preset.train_behaviours:
        out = f"behaviours/{_nk(0.0)}"
        beh, beh_needs = f"{out}/{BEHAVIOURS_FILE}", (out,)
        jobs.append(Job("behaviours", out, {"episodes": list(preset.behaviour_episodes), "noise": 0.0, "seed": 0,
                                            "out": out}, (), out, beh, (),
                        sum(preset.behaviour_episodes) * STEPS_PER_EPISODE))
    binputs = (beh,) if beh else ()
    rows = preset.activation_episodes * ROWS_PER_EPISODE
    vae: dict[float, str] = {}
    for noise in preset.noise_levels():
        nk = _nk(noise)
        data = activations_file(noise)
        jobs.append(Job("activations", f"activations/{nk}", {"behaviours": beh, "noise": noise, "seed": 0,
                        "episodes": preset.activation_episodes, "out": data, "driver": preset.activation_driver},
                        binputs, data, data, beh_needs, preset.activation_episodes * STEPS_PER_EPISODE))
        vae[noise] = vae_file(noise)
        jobs.append(Job("vae", f"vae/{nk}", {"data": data, "out": vae[noise], "epochs": preset.vae_epochs,
                        "seed": 0}, (data,), f"introspection/{nk}", vae[noise], (f"activations/{nk}",),
                        _step_equivalents(preset.vae_epochs * rows * VAE_SECONDS_PER_ROW_EPOCH)))
    nk0 = _nk(0.0)
    jobs.append(Job("tsne", "tsne", {"data": activations_file(0.0), "vae": vae[0.0],
                    "out": "figures/fig4_tsne.png", "seed": 0, "max_points": preset.tsne_points},
                    (activations_file(0.0), vae[0.0]), "figures", "figures/fig4_tsne.json",
                    (f"activations/{nk0}", f"vae/{nk0}"),
                    _step_equivalents(TSNE_SECONDS[0] + TSNE_SECONDS[1] * min(preset.tsne_points, rows))))
    experiments = [(2, 0.0, preset.exp2_variants, preset.exp2_seeds, preset.episodes)]
    experiments += [(3, n, preset.exp3_variants, preset.exp3_seeds, preset.exp3_episodes or preset.episodes)
                    for n in (preset.exp3_noise if preset.exp3_seeds > 0 else ())]
    exp2_runs: list[str] = []
    for exp, noise, variants, seeds, episodes in experiments:
        steps = choreographer_steps(episodes, preset.eval_every, preset.eval_episodes)
        for variant in variants:
            for seed in range(seeds):
                out = run_dir(exp, noise, variant, seed)
                cfg = {"variant": variant, "episodes": episodes, "eval_every": preset.eval_every,
                       "eval_episodes": preset.eval_episodes, "seed": seed, "noise": noise}
                v = vae[noise] if variant in VAE_VARIANTS else None  # the bbrl_scaled control too
                inputs = tuple(x for x in (beh, v) if x)
                needs = beh_needs + ((f"vae/{_nk(noise)}",) if v else ())
                jobs.append(Job("choreographer", out, {"config": cfg, "behaviours": beh, "vae": v, "out": out},
                                inputs, out, f"{out}/{RESULT_FILE}", needs, steps))
                if exp == 2:
                    exp2_runs.append(out)
    if preset.video:  # which run it shows is decided when it is ready (_prepare_video): the best variant's
        jobs.append(Job("video", "video", {"out": "figures/video.gif", "run": None, "behaviours": beh}, binputs,
                        "figures/video.gif", "figures/video.gif", tuple(exp2_runs), _step_equivalents(VIDEO_SECONDS)))
    return jobs


def activations_file(noise: float) -> str:
    """Where the sweep keeps the activation dataset of a noise level (relative to the run folder)."""
    return f"introspection/{_nk(noise)}/activations.npz"


def vae_file(noise: float) -> str:
    """Where the sweep keeps the VAE of a noise level (relative to the run folder)."""
    return f"introspection/{_nk(noise)}/vae.pt"


def run_dir(exp: int, noise: float, variant: str, seed: int) -> str:
    return f"runs/exp{exp}/{_nk(noise)}/{variant}/seed_{seed}"


def runs_by_key(root: Path, preset: Preset) -> dict[tuple[int, float, str], list[str]]:
    out: dict[tuple[int, float, str], list[str]] = {}
    for job in plan(preset):
        if job.kind == "choreographer":
            exp = int(job.key.split("/")[1][3:])
            cfg = job.args["config"]
            out.setdefault((exp, cfg["noise"], cfg["variant"]), []).append(job.output_dir)
    return out


def _best_variant(root: Path, preset: Preset) -> str:
    """Experiment 2's best variant by mean success among the finished runs (``bbrl`` if none)."""
    from introspect.experiments.stats import summarize_sweep

    try:
        runs = {k: v for k, v in runs_by_key(root, preset).items() if k[0] == 2}
        block = summarize_sweep(runs, base=root, n_resamples=100)["experiment2"] or {}
        return block.get("best_variant_by_mean_success") or "bbrl"
    except (KeyError, TypeError, ValueError, UsageError):
        return "bbrl"


def _prepare_video(root: Path, preset: Preset, job: Job) -> Job | None:
    """The video job, once the experiment-2 runs are done: a GIF of one evaluation episode of the
    best variant (by mean success), or None when that variant's seed-0 run did not finish."""
    run = run_dir(2, 0.0, _best_variant(root, preset), 0)
    if not (root / run / RESULT_FILE).exists():
        return None
    inputs = tuple(x for x in (job.args.get("behaviours"), f"{run}/{MODEL_FILE}", f"{run}/{CONFIG_FILE}") if x)
    return replace(job, args={**job.args, "run": run}, inputs=inputs)


# ----------------------------------------------------------------------------- backends
def _warm_up() -> None:
    """Import what jobs import, in a fresh worker: while the first job (often one that everything
    needs, the behaviours) runs, the other workers get ready instead of waiting cold."""
    try:
        import torch  # noqa: F401

        import introspect.choreographer.train  # noqa: F401
        import introspect.introspection.jobs  # noqa: F401
    except Exception:  # noqa: BLE001 -- the job that needs it will report the error
        pass


_IN_JOB = False  # a worker: is a job running (SIGTERM then unwinds it) or is it idle (it exits at once)?


class _StopWorker(BaseException):
    """Raised in a worker by SIGTERM: unwinds the job (temp files removed), then the worker exits.
    Not an Exception: ``execute`` must not report it as the job's failure."""


def _worker_sigterm(signum, frame) -> None:
    if not _IN_JOB:
        os._exit(0)
    raise _StopWorker


def _worker_init(parent: int) -> None:
    """In each pool worker: Ctrl-C is the driver's to handle (it stops the workers); SIGTERM stops
    the worker quietly; the worker also stops if the driver dies (Linux), so no orphan writes on."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # blocked since the driver spawned us
    signal.signal(signal.SIGTERM, _worker_sigterm)
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG
    except Exception:  # noqa: BLE001 -- not Linux: the driver's signal handling still stops us
        pass
    if os.getppid() != parent:  # the driver died before prctl
        os._exit(0)
    try:  # tqdm's default lock is a multiprocessing semaphore, which a stopped worker would leak
        import threading

        from tqdm import tqdm

        tqdm.set_lock(threading.RLock())
    except Exception:  # noqa: BLE001
        pass


def _run_job(job_dict: dict, root: str) -> dict:
    """:func:`execute` in a pool worker; a SIGTERM meanwhile ends the worker after unwinding the job."""
    global _IN_JOB
    _IN_JOB = True
    try:
        return execute(job_dict, root)
    except _StopWorker:
        os._exit(0)
    finally:
        _IN_JOB = False


@contextlib.contextmanager
def _sigint_blocked():
    """SIGINT blocked in this thread meanwhile: a process started now inherits the block (through
    exec), so a Ctrl-C during its start-up stays pending until it ignores SIGINT; here it is
    delivered when the block ends (not lost)."""
    try:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    except (AttributeError, OSError, ValueError):
        old = None
    try:
        yield
    finally:
        if old is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)


@contextlib.contextmanager
def _signals_ignored(*sigs: int):
    """Signals ignored meanwhile (the main thread only): a process started now inherits SIG_IGN."""
    old = {}
    try:
        for sig in sigs:
            try:
                old[sig] = signal.signal(sig, signal.SIG_IGN)
            except (ValueError, OSError):
                pass
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


class LocalBackend:
    """A process pool, one worker per core by default (spawned: no forked torch state).

    Workers ignore Ctrl-C (started with SIGINT blocked, so not even their start-up sees it): the
    driver stops them with :meth:`abort`, which waits for them before the run folder's lock goes."""

    def __init__(self, workers: int):
        self.pool = ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"),
                                        initializer=_worker_init, initargs=(os.getpid(),))
        self.slots = workers
        with _sigint_blocked():
            for _ in range(workers):  # start every worker now (the pool would start them one job at a time)
                self.pool.submit(_warm_up)

    def submit(self, job: Job, root: Path):
        with _sigint_blocked():  # a worker that died is replaced here
            return self.pool.submit(_run_job, asdict(job), str(root))

    def wait_any(self, futures):
        done, _ = wait(futures, return_when=FIRST_COMPLETED)
        out = []
        for f in done:
            try:
                out.append((f, f.result()))
            except Exception as exc:  # a worker died (OOM, a crash in native code): that job failed
                out.append((f, {"key": "?", "status": "failed", "error": f"worker died: {exc!r}"}))
        return out

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)

    def abort(self, timeout: float = 30.0) -> None:
        """Stop now: SIGTERM to every worker (a running job unwinds, its checkpoint stays), wait for
        them (SIGKILL after ``timeout`` seconds). Ctrl-C and SIGTERM are ignored meanwhile."""
        with _signals_ignored(signal.SIGINT, signal.SIGTERM):
            procs = list((getattr(self.pool, "_processes", None) or {}).values())
            self.pool.shutdown(wait=False, cancel_futures=True)
            for p in procs:
                with contextlib.suppress(Exception):
                    p.terminate()
            deadline = time.time() + timeout
            for p in procs:
                with contextlib.suppress(Exception):
                    p.join(max(0.0, deadline - time.time()))
                    if p.is_alive():
                        p.kill()
                        p.join(5)


class RayBackend:
    """The same jobs as Ray tasks; inputs go with the task, outputs come back to the driver.

    Tasks are submitted when their job is ready, at most one per CPU of the cluster, so the
    driver's longest-first order holds here too."""

    def __init__(self, address: str | None, workers: int):
        try:
            import ray
        except ImportError:
            raise UsageError("--backend ray needs Ray: pip install 'introspect[ray]'") from None
        self.ray = ray
        if not ray.is_initialized():
            kw = {"address": address} if address else {"num_cpus": workers}
            ray.init(include_dashboard=False, log_to_driver=False, **kw)
        self.slots = max(1, int(ray.cluster_resources().get("CPU", workers)))
        self.remote = ray.remote(num_cpus=1)(_execute_remote)
        self.root: Path | None = None
        self.jobs: dict[Any, Job] = {}

    def submit(self, job: Job, root: Path):
        files = {rel: (root / rel).read_bytes() for rel in job.inputs}
        ref = self.remote.remote(asdict(job), files)
        self.root = root
        self.jobs[ref] = job
        return ref

    def wait_any(self, futures):
        done, _ = self.ray.wait(list(futures), num_returns=1)
        out = []
        for ref in done:
            try:
                status, files = self.ray.get(ref)
            except Exception as exc:  # the task's worker died
                status, files = {"key": self.jobs[ref].key, "status": "failed", "error": f"worker died: {exc!r}"}, {}
            # the done-file last: a kill in between leaves a run that is redone, never a half one
            done_file = self.jobs.pop(ref).done_file
            for rel in sorted(files, key=lambda r: r == done_file):
                atomic_write_bytes(self.root / rel, files[rel])
            out.append((ref, status))
        return out

    def close(self) -> None:
        pass

    def abort(self) -> None:
        """Cancel the running tasks (their outputs never come back, so nothing is written)."""
        with _signals_ignored(signal.SIGINT, signal.SIGTERM):
            for ref in list(self.jobs):
                with contextlib.suppress(Exception):
                    self.ray.cancel(ref, force=True)
            self.jobs.clear()


# ----------------------------------------------------------------------------- driver
COSTS_DIR = "costs"  # costs/<job key>.json per job, costs/sweep.json: the sessions (workers, wall) of the sweep


def cost_path(root: Path, key: str) -> Path:
    return Path(root) / COSTS_DIR / f"{key}.json"


class SweepLog:
    """Writes each finished job's cost, and this session's workers and wall time (kept current
    after every job, so a killed sweep's time is counted too) into ``costs/``.

    One folder beside the artifacts, not inside them: the done-files are the artifacts of other
    commands (a .pt, an .npz, a run's result.json) and a run folder is checked on resume."""

    def __init__(self, root: Path, workers: int, start: float | None = None):
        self.root, self.start = Path(root), time.time() if start is None else start
        self.path = self.root / COSTS_DIR / "sweep.json"
        old = read_json_dict(self.path, "sweep log").get("sessions", []) if self.path.exists() else []
        if not isinstance(old, list):
            old = []
        self.sessions = [*old, {"workers": workers, "wall_seconds": 0.0, "start_time": round(self.start, 3),
                                "started": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")}]

    def job_finished(self, job: Job, status: dict) -> None:
        if status.get("cost") is not None:
            atomic_write_json(cost_path(self.root, job.key), status["cost"])
        self.save()

    def save(self) -> None:
        self.sessions[-1]["wall_seconds"] = round(time.time() - self.start, 2)
        atomic_write_json(self.path, {"sessions": self.sessions})


def _progress(total: int, initial: int):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc="sweep", unit="step", unit_scale=True, dynamic_ncols=True,
                file=sys.stderr)


def critical_path(jobs: list[Job]) -> dict[str, int]:
    """Per job, the expected steps of the longest chain of jobs that starts with it: its own plus
    the largest of its dependants'. For a job nothing needs, its own expected steps."""
    children: dict[str, list[str]] = {j.key: [] for j in jobs}
    for j in jobs:
        for n in j.needs:
            if n in children:
                children[n].append(j.key)
    steps = {j.key: j.expected_steps for j in jobs}
    rank: dict[str, int] = {}
    for key in reversed(list(TopologicalSorter({j.key: [n for n in j.needs if n in steps] for j in jobs})
                             .static_order())):
        rank[key] = steps[key] + max((rank[c] for c in children[key]), default=0)
    return rank


def run_jobs(jobs: list[Job], root: Path, backend, bar=None, prepare: Callable[[Job], Job | None] | None = None,
             log: SweepLog | None = None) -> list[dict]:
    """Run the jobs not yet done as a dependency graph; returns the status of every job run.

    A job is submitted as soon as all its ``needs`` are complete (done before, or finished
    now) and a slot is free; among ready jobs the one heading the longest chain of expected
    steps first (:func:`critical_path`; for the runs, which nothing but the video needs, that
    is the run with the most ``expected_steps``; ties: plan order). Plain longest-first would
    leave the smallest upstream job (an activation recording) to the end, and its VAE and
    runs after it, with one core idle. A failed choreographer run (``runs/...``) counts as complete
    for its dependants (the video picks a finished one); any other failure leaves its
    dependants unrun. ``prepare`` may rewrite a job just before it is submitted, or return
    None to skip it. ``bar`` advances by each finished job's expected steps."""
    root = Path(root)
    by_key = {j.key: j for j in jobs}
    order = {j.key: i for i, j in enumerate(jobs)}
    rank = critical_path(jobs)
    graph = TopologicalSorter({j.key: [n for n in j.needs if n in by_key] for j in jobs})
    graph.prepare()
    ready: list[tuple[int, int, str]] = []
    futures: dict[Any, Job] = {}
    results: list[dict] = []
    limit = getattr(backend, "slots", None) or 10**6

    def release() -> None:  # newly ready jobs: the done ones pass straight through, the others queue
        while keys := graph.get_ready():
            for key in keys:
                if by_key[key].done(root):
                    graph.done(key)
                else:
                    heapq.heappush(ready, (-rank[key], order[key], key))

    release()
    while ready or futures:
        while ready and len(futures) < limit:
            job = by_key[heapq.heappop(ready)[2]]
            run = prepare(job) if prepare is not None else job
            if run is None:  # nothing to do
                graph.done(job.key)
                if bar is not None:
                    bar.update(job.expected_steps)
                release()
                continue
            futures[backend.submit(run, root)] = run
        if bar is not None:
            bar.set_postfix(running=len(futures), ready=len(ready),
                            failed=sum(r["status"] == "failed" for r in results))
        if not futures:
            break
        for fut, status in backend.wait_any(list(futures)):
            job = futures.pop(fut)
            status = {**status, "key": job.key}
            results.append(status)
            if log is not None:
                log.job_finished(job, status)
            if status["status"] == "done" or job.key.startswith("runs/"):
                graph.done(job.key)
            if bar is not None:
                bar.update(job.expected_steps)
        release()
    return results


def _fatal(status: dict) -> bool:
    """A failure later stages cannot do without (a broken upstream artifact)."""
    return status["status"] == "failed" and not status["key"].startswith("runs/") and status["key"] != "video"


def _preset_difference(old: dict, new: dict) -> str:
    diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
    return ", ".join(f"{k} {old.get(k)!r} (this command: {new.get(k)!r})" for k in diff[:6]) + \
        (f" and {len(diff) - 6} more" if len(diff) > 6 else "")


def _check_sweep_folder(root: Path, preset: Preset) -> None:
    """``root`` is absent, empty, or holds a sweep of exactly this preset (and its overrides)."""
    try:
        if root.exists() and not root.is_dir():
            raise UsageError(f"--out {root} is not a folder; choose another --out")
        preset_path = root / PRESET_FILE
        if preset_path.exists():
            old = read_json(preset_path, "preset")
            new = json.loads(json.dumps(asdict(preset)))
            if not isinstance(old, dict):
                raise UsageError(f"{preset_path} holds a JSON {type(old).__name__}, not a preset; choose another --out")
            if old != new:
                what = (f"preset {new['name']} with other settings" if old.get("name") == new["name"]
                        else f"a different preset ({old.get('name')})")
                raise UsageError(f"{root} holds a run of {what}: {_preset_difference(old, new)}; use the same "
                                 "preset and overrides, or choose another --out")
            for job in plan(preset):  # a run is skipped as done only if it is the run planned there
                reason = run_mismatch(root, job)
                if reason is not None:
                    raise UsageError(f"{root / job.output_dir} is {reason}; remove that folder to run it again")
        elif root.exists() and any(p.name != ".lock" for p in root.iterdir()):
            raise UsageError(f"{root} is not empty and holds no reproduce run; choose another --out")
    except OSError as exc:
        raise os_fault(exc, "read the run folder", root) from None


@contextlib.contextmanager
def _sigterm_as_interrupt():
    """SIGTERM raises :class:`Interrupted` (a KeyboardInterrupt) in the main thread, as Ctrl-C does,
    unless a handler is installed already (the CLI's) or this is not the main thread."""
    old = None
    try:
        if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
            def handler(signum, frame):
                raise Interrupted(signum)

            old = signal.signal(signal.SIGTERM, handler)
    except (ValueError, OSError):
        old = None
    try:
        yield
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)


BACKENDS = ("local", "ray")


@dataclass
class SweepConfig(Config):
    preset: str = option("quick", "sizes of every stage", choices=tuple(PRESETS))
    workers: int | None = option(None, "parallel runs (default: number of cores)", low=1, high=MAX_WORKERS,
                                 why=WORKERS_WHY)
    backend: str = option("local", "local process pool or a Ray cluster", choices=BACKENDS)
    ray_address: str | None = option(None, "address of a running Ray cluster (default: start one here)")
    seeds: int | None = option(None, "override: experiment-2 seeds", low=1, high=MAX_SEEDS,
                               why="one run per seed and variant")
    episodes: int | None = episodes_option(None, "override: choreographer training episodes")
    eval_episodes: int | None = episodes_option(None, "override: episodes per evaluation")
    overrides: dict = option(None, "any other preset field: {name: value}", cli=False, default_factory=dict)
    plan: bool = option(False, "print the job graph, the expected env steps per kind of job and a projected wall "
                        "time on --workers (a few seconds of calibration); runs nothing, writes nothing")
    rates: str | None = option(None, "with --plan: this machine's rates from an `introspect bench --json` output "
                               "instead of calibrating")


    def settings(self) -> Preset:
        """The preset with this sweep's overrides (validated)."""
        return PRESETS[self.preset].with_overrides(
            **{"exp2_seeds": self.seeds, "episodes": self.episodes, "eval_episodes": self.eval_episodes,
               **self.overrides})


def reproduce(config: SweepConfig, out: str | Path, progress: bool = True, command: str = "") -> dict:
    """Run (or resume) the whole pipeline into ``out``; returns where the report is and what failed."""
    config.validate()
    preset = config.settings()
    workers, backend, ray_address = config.workers or os.cpu_count() or 1, config.backend, config.ray_address
    root = Path(out)
    _check_sweep_folder(root, preset)
    check_writable_dir(root, "run folder")

    start = time.time()
    with _sigterm_as_interrupt(), DirectoryLock(root):
        _check_sweep_folder(root, preset)  # again, under the lock
        atomic_write_json(root / PRESET_FILE, asdict(preset))
        jobs = plan(preset)
        total = sum(j.expected_steps for j in jobs)
        done_before = sum(j.expected_steps for j in jobs if j.done(root))
        be = RayBackend(ray_address, workers) if backend == "ray" else LocalBackend(workers)
        log = SweepLog(root, be.slots, start)
        bar = _progress(total, done_before) if progress else None

        def prepare(job: Job) -> Job | None:
            return _prepare_video(root, preset, job) if job.kind == "video" else job

        finished = False
        try:
            results = run_jobs(jobs, root, be, bar, prepare, log)
            finished = True
        finally:
            # Interrupted (Ctrl-C, SIGTERM) or failed: the workers are stopped and waited for while the
            # lock is still held, so nothing writes into the folder once it is released. A second
            # Ctrl-C meanwhile is ignored.
            with _signals_ignored(signal.SIGINT, signal.SIGTERM):
                if not finished and hasattr(be, "abort"):
                    be.abort()
                else:
                    be.close()
                with contextlib.suppress(Exception):
                    log.save()  # the session's wall: from the start to the last job's result (not the pool's exit)
                if bar is not None:
                    bar.close()
        failures = [r for r in results if r["status"] == "failed"]
        fatal = [r for r in failures if _fatal(r)]
        if fatal:  # a broken upstream artifact: the jobs that need it did not run
            machine = fatal[0]["error"].startswith(("MachineFault", "MemoryError"))  # the disk, not the input
            raise (MachineFault if machine else UsageError)(f"job {fatal[0]['key']} failed: {fatal[0]['error']}")
        wall = time.time() - start
        report = build(root, preset, wall_time=wall, command=command)
    return {**report_paths(root), "failed": [f["key"] for f in failures] + report["failed"],
            "wall_seconds": round(wall, 1)}


# ----------------------------------------------------------------------------- summary
def sweep_cost(root: Path, preset: Preset) -> dict | None:
    """Where the sweep's time went, from ``costs/``: busy core-seconds (the jobs' wall time) against
    ``workers x wall`` of every session (a resumed sweep adds up), MuJoCo's share of it, and per kind
    of job its count, core-seconds, share of the busy time and env steps. None before any job ran."""
    root = Path(root)
    costs = [read_json(p, "job cost") for p in (cost_path(root, j.key) for j in plan(preset)) if p.exists()]
    log = root / COSTS_DIR / "sweep.json"
    sessions = read_json(log, "sweep log").get("sessions", []) if log.exists() else []
    if not costs or not sessions:
        return None
    wall = sum(s["wall_seconds"] for s in sessions)
    capacity = sum(s["workers"] * s["wall_seconds"] for s in sessions)
    busy = sum(c["wall_seconds"] for c in costs)
    physics = sum(c.get("physics_seconds") or 0.0 for c in costs)
    by_kind: dict[str, dict] = {}
    for c in costs:
        k = by_kind.setdefault(c["kind"], {"count": 0, "core_seconds": 0.0, "share": 0.0, "env_steps": 0})
        k["count"] += 1
        k["core_seconds"] += c["wall_seconds"]
        k["env_steps"] += c.get("env_steps", 0)
    for k in by_kind.values():
        k["share"] = round(k["core_seconds"] / busy, 4) if busy else 0.0
        k["core_seconds"] = round(k["core_seconds"], 1)
    return {"workers": sessions[-1]["workers"], "wall_seconds": round(wall, 1), "busy_core_seconds": round(busy, 1),
            "efficiency": round(busy / capacity, 4) if capacity else None, "physics_seconds": round(physics, 1),
            "physics_ratio": round(physics / capacity, 4) if capacity else None, "by_kind": by_kind}


def _vae_health(root: Path, preset: Preset) -> dict:
    from introspect.experiments.stats import noise_key

    out = {}
    for noise in preset.noise_levels():
        p = vae_info_path(root / vae_file(noise))
        if p.exists():
            try:
                health = read_json_dict(p, "VAE result").get("health")
            except UsageError:
                continue
            if health is not None:
                out[noise_key(noise)] = health
    return out


def build(root: Path, preset: Preset | None = None, wall_time: float | None = None, command: str = "") -> dict:
    """Statistics and report from the finished runs in ``root`` (``introspect report``)."""
    from introspect.experiments.report import build_report, write_summary
    from introspect.experiments.stats import summarize_sweep
    from introspect.machine import machine_info

    root = Path(root)
    if preset is None:
        p = root / PRESET_FILE
        try:
            if not root.is_dir():
                raise UsageError(f"{root} is not a folder")
            os.listdir(root)  # readable?
            if not p.exists():
                raise UsageError(f"{root} holds no reproduce run (no {PRESET_FILE})")
        except OSError as exc:
            raise os_fault(exc, "read the run folder", root) from None
        preset = preset_from_dict(read_json(p, "preset"), str(p))
    check_writable_dir(root, "run folder")
    check_writable_dir(root / "figures", "figures folder")
    unusable = {job.output_dir: reason for job in plan(preset) if (reason := run_mismatch(root, job))}
    summary = summarize_sweep(runs_by_key(root, preset), base=root, unusable=unusable)
    summary["unplanned_runs"] = unplanned_runs(root, preset)
    tsne = root / "figures" / "fig4_tsne.json"
    if tsne.exists():
        summary["experiment1"] = {**read_json_dict(tsne, "t-SNE result"), "png": "figures/fig4_tsne.png"}
    try:
        cost = sweep_cost(root, preset)
    except (UsageError, KeyError, TypeError, AttributeError, ValueError):  # a record of time spent, not a result
        cost = None
    if cost is not None:
        summary["sweep_cost"] = cost
    vae = _vae_health(root, preset)
    if vae:
        summary["vae"] = vae
    summary["machine"] = machine_info()
    write_summary(root, summary)
    meta_path = root / "meta.json"
    meta = read_json_dict(meta_path, "meta") if meta_path.exists() else {}
    if wall_time is not None:
        meta["wall_time"] = round(meta.get("wall_time", 0.0) + wall_time, 1)
        meta["command"] = command or meta.get("command", "")
    meta.update({"preset": preset.name, "machine": f"{platform.machine()}, {os.cpu_count()} cores, "
                 f"{platform.system()} {platform.release()}, Python {platform.python_version()}",
                 "date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")})
    atomic_write_json(meta_path, meta)
    extra = {"fig4_tsne": root / "figures" / "fig4_tsne.png", "video": root / "figures" / "video.gif"}
    build_report(root, summary, meta, {k: v for k, v in extra.items() if v.exists()})
    return {**report_paths(root), "failed": [f["run_dir"] for f in summary.get("failed", [])]}


def report_paths(root: Path) -> dict[str, str]:
    """Where a sweep's report and summary are."""
    from introspect.experiments.report import REPORT_HTML, REPORT_MD, SUMMARY_JSON

    return {"report": str(Path(root) / REPORT_HTML), "markdown": str(Path(root) / REPORT_MD),
            "summary": str(Path(root) / SUMMARY_JSON)}
