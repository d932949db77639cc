"""``introspect reproduce``: the whole pipeline as stages of independent jobs (SPEC §1, §7).

behaviours (per noise) -> activations (per noise) -> VAE (per noise) -> t-SNE and
choreographer runs (variant x seed x noise) -> statistics -> report.

Every job writes one artifact under the run folder and is skipped when that
artifact is complete, so a killed ``reproduce`` goes on where it stopped and
never redoes a finished run. Jobs run in separate processes: a local process
pool by default, or a Ray cluster, where a job's input files travel with it and
its output files come back to the driver (no shared disk needed).
"""

from __future__ import annotations

import fcntl
import json
import os
import platform
import sys
import tempfile
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from introspect.errors import UsageError
from introspect.experiments.presets import PRESETS, Preset
from introspect.fileio import atomic_write_bytes, atomic_write_json, read_json


def _nk(noise: float) -> str:
    return f"noise_{noise:.2f}"


@dataclass(frozen=True)
class Job:
    """One unit of work. Paths are relative to the run folder; ``output`` marks completion."""

    kind: str  # behaviours | activations | vae | tsne | choreographer | video
    key: str  # unique, human-readable
    args: dict = field(default_factory=dict)
    inputs: tuple[str, ...] = ()  # files the job reads (shipped to remote workers)
    output_dir: str = ""  # everything the job writes lives here
    done_file: str = ""  # exists only when the job is complete

    def done(self, root: Path) -> bool:
        return (root / self.done_file).exists()


# ----------------------------------------------------------------------------- job bodies
def _job_behaviours(root: Path, a: dict) -> None:
    from introspect.behaviours.cloning import CloningConfig, train_behaviours

    train_behaviours(CloningConfig(episodes=tuple(a["episodes"]), noise=a["noise"], seed=a["seed"]),
                     root / a["out"], progress=False)


def _behaviours_ref(root: Path, a: dict):
    from introspect.behaviours.io import load_behaviours

    return load_behaviours(root / a["behaviours"] if a.get("behaviours") else None, a["noise"])


def _job_activations(root: Path, a: dict) -> None:
    from introspect.introspection.jobs import collect_activations

    collect_activations(_behaviours_ref(root, a), root / a["out"], a["episodes"], a["noise"], a["seed"])


def _job_vae(root: Path, a: dict) -> None:
    from introspect.introspection.jobs import train_vae_job
    from introspect.introspection.vae import VAEConfig

    train_vae_job(root / a["data"], root / a["out"], VAEConfig(epochs=a["epochs"], seed=a["seed"]))


def _job_tsne(root: Path, a: dict) -> None:
    from introspect.introspection.jobs import tsne_job

    tsne_job(root / a["data"], root / a["vae"], root / a["out"], a["seed"], a["max_points"])


def _job_choreographer(root: Path, a: dict) -> None:
    from introspect.behaviours.io import load_behaviours
    from introspect.choreographer.train import ChoreographerConfig, train_choreographer
    from introspect.pipeline_api import load_encoder

    cfg = ChoreographerConfig(**a["config"])
    net = load_behaviours(root / a["behaviours"] if a.get("behaviours") else None, cfg.noise)
    encoder = load_encoder(root / a["vae"]) if a.get("vae") else None
    if os.environ.get("INTROSPECT_INJECT_NAN") == a["key"]:  # fault injection, for the reliability tests
        with __import__("torch").no_grad():
            net.fc1.weight[0, 0] = float("nan")
    provenance = {"behaviours": a.get("behaviours") or "shipped", "vae": a.get("vae")}
    train_choreographer(cfg, root / a["out"], net, encoder, progress=False, provenance=provenance)


def _job_video(root: Path, a: dict) -> None:
    from introspect.experiments.render import render_episode

    render_episode(root / a["out"], run_dir=root / a["run"], behaviours=root / a["behaviours"]
                   if a.get("behaviours") else None)


JOB_BODIES = {"behaviours": _job_behaviours, "activations": _job_activations, "vae": _job_vae, "tsne": _job_tsne,
              "choreographer": _job_choreographer, "video": _job_video}


def execute(job_dict: dict, root: str) -> dict:
    """Run one job in this process (a pool worker or a Ray task). Never raises: failures are reported."""
    import torch

    torch.set_num_threads(1)  # one process per core: more threads only oversubscribe
    job = Job(**{**job_dict, "inputs": tuple(job_dict["inputs"])})
    start = time.time()
    try:
        JOB_BODIES[job.kind](Path(root), {**job.args, "key": job.key})
        return {"key": job.key, "status": "done", "seconds": time.time() - start}
    except Exception as exc:  # noqa: BLE001 -- a failed run must not stop the sweep (Ctrl-C still does)
        msg = f"{type(exc).__name__}: {exc}".strip().splitlines()[0]
        out = Path(root) / job.output_dir
        if out.is_dir() and job.kind == "choreographer" and not (out / "FAILED").exists():
            atomic_write_bytes(out / "FAILED", (msg + "\n\n" + traceback.format_exc()).encode())
        return {"key": job.key, "status": "failed", "error": msg, "seconds": time.time() - start}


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
def plan(preset: Preset) -> list[list[Job]]:
    """The jobs of a preset in waves; jobs of a wave are independent of each other."""
    waves: list[list[Job]] = [[], [], [], []]
    beh: dict[float, str | None] = {}
    vae: dict[float, str] = {}
    for noise in preset.noise_levels():
        nk = _nk(noise)
        if preset.train_behaviours:
            out = f"behaviours/{nk}"
            waves[0].append(Job("behaviours", f"behaviours/{nk}", {"episodes": list(preset.behaviour_episodes),
                                "noise": noise, "seed": 0, "out": out}, (), out, f"{out}/behaviours.pt"))
            beh[noise] = f"{out}/behaviours.pt"
        else:
            beh[noise] = None
        binputs = (beh[noise],) if beh[noise] else ()
        data = f"introspection/{nk}/activations.npz"
        waves[1].append(Job("activations", f"activations/{nk}", {"behaviours": beh[noise], "noise": noise, "seed": 0,
                            "episodes": preset.activation_episodes, "out": data}, binputs, data, data))
        vae[noise] = f"introspection/{nk}/vae.pt"
        waves[2].append(Job("vae", f"vae/{nk}", {"data": data, "out": vae[noise], "epochs": preset.vae_epochs,
                            "seed": 0}, (data,), f"introspection/{nk}", vae[noise]))
    waves[3].append(Job("tsne", "tsne", {"data": f"introspection/{_nk(0.0)}/activations.npz", "vae": vae[0.0],
                        "out": "figures/fig4_tsne.png", "seed": 0, "max_points": preset.tsne_points},
                        (f"introspection/{_nk(0.0)}/activations.npz", vae[0.0]), "figures",
                        "figures/fig4_tsne.json"))
    experiments = [(2, 0.0, preset.exp2_variants, preset.exp2_seeds, preset.episodes)]
    experiments += [(3, n, preset.exp3_variants, preset.exp3_seeds, preset.exp3_episodes or preset.episodes)
                    for n in (preset.exp3_noise if preset.exp3_seeds > 0 else ())]
    for exp, noise, variants, seeds, episodes in experiments:
        for variant in variants:
            for seed in range(seeds):
                out = run_dir(exp, noise, variant, seed)
                cfg = {"variant": variant, "episodes": episodes, "eval_every": preset.eval_every,
                       "eval_episodes": preset.eval_episodes, "seed": seed, "noise": noise}
                v = vae[noise] if variant != "bbrl" else None
                inputs = tuple(x for x in (beh[noise], v) if x)
                waves[3].append(Job("choreographer", out, {"config": cfg, "behaviours": beh[noise], "vae": v,
                                    "out": out}, inputs, out, f"{out}/result.json"))
    return waves


def run_dir(exp: int, noise: float, variant: str, seed: int) -> str:
    return f"runs/exp{exp}/{_nk(noise)}/{variant}/seed_{seed}"


def runs_by_key(root: Path, preset: Preset) -> dict[tuple[int, float, str], list[str]]:
    out: dict[tuple[int, float, str], list[str]] = {}
    for job in plan(preset)[3]:
        if job.kind == "choreographer":
            exp = int(job.key.split("/")[1][3:])
            cfg = job.args["config"]
            out.setdefault((exp, cfg["noise"], cfg["variant"]), []).append(job.output_dir)
    return out


# ----------------------------------------------------------------------------- backends
class LocalBackend:
    """A process pool, one worker per core by default (spawned: no forked torch state)."""

    def __init__(self, workers: int):
        self.pool = ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"))

    def submit(self, job: Job, root: Path):
        return self.pool.submit(execute, asdict(job), str(root))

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


class RayBackend:
    """The same jobs as Ray tasks; inputs go with the task, outputs come back to the driver."""

    def __init__(self, address: str | None, workers: int):
        try:
            import ray
        except ImportError:
            raise UsageError("--backend ray needs Ray: pip install 'introspect[ray]'") from None
        self.ray = ray
        if not ray.is_initialized():
            kw = {"address": address} if address else {"num_cpus": workers}
            ray.init(include_dashboard=False, log_to_driver=False, **kw)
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


# ----------------------------------------------------------------------------- driver
class DirectoryLock:
    """An exclusive lock on a run folder: two ``reproduce`` on one folder cannot corrupt it."""

    def __init__(self, root: Path):
        self.path = root / ".lock"
        self.fh = None

    def __enter__(self):
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.fh = open(self.path, "a+")
        try:
            fcntl.flock(self.fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.fh.seek(0)
            holder = self.fh.read().strip() or "another process"
            self.fh.close()
            raise UsageError(f"{self.path.parent} is in use by {holder}; wait for it or choose another --out") from None
        self.fh.seek(0)
        self.fh.truncate()
        self.fh.write(f"pid {os.getpid()} on {platform.node()}\n")
        self.fh.flush()
        return self

    def __exit__(self, *exc):
        fcntl.flock(self.fh, fcntl.LOCK_UN)
        self.fh.close()


def _progress(total: int, initial: int):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc="sweep", unit="job", dynamic_ncols=True, file=sys.stderr)


def run_jobs(jobs: list[Job], root: Path, backend, progress: bool, bar) -> list[dict]:
    pending = [j for j in jobs if not j.done(root)]
    futures: dict[Any, Job] = {}
    results: list[dict] = []
    queue = list(pending)
    limit = getattr(backend, "slots", None) or 10**6
    while queue or futures:
        while queue and len(futures) < limit:
            job = queue.pop(0)
            futures[backend.submit(job, root)] = job
        for fut, status in backend.wait_any(list(futures)):
            job = futures.pop(fut)
            status = {**status, "key": job.key}
            results.append(status)
            if bar is not None:
                bar.update(1)
                failed = sum(r["status"] == "failed" for r in results)
                bar.set_postfix(running=len(futures), left=len(queue), failed=failed)
    return results


def reproduce(preset_name: str, out: str | Path, workers: int | None = None, backend: str = "local",
              ray_address: str | None = None, progress: bool = True, overrides: dict | None = None,
              command: str = "") -> dict:
    """Run (or resume) the whole pipeline into ``out``; returns where the report is and what failed."""
    if preset_name not in PRESETS:
        raise UsageError(f"unknown preset {preset_name!r}; choose from {', '.join(PRESETS)}")
    preset = PRESETS[preset_name].with_overrides(**(overrides or {}))
    workers = workers or os.cpu_count() or 1
    if workers <= 0:
        raise UsageError(f"--workers must be positive, got {workers}")
    if backend not in ("local", "ray"):
        raise UsageError(f"unknown backend {backend!r}; choose local or ray")
    root = Path(out)
    preset_path = root / "preset.json"
    if preset_path.exists():
        old = read_json(preset_path, "preset")
        if old != json.loads(json.dumps(asdict(preset))):
            raise UsageError(f"{root} holds a run of a different preset ({old.get('name')}); choose another --out")
    elif root.exists() and any(p.name != ".lock" for p in root.iterdir()):
        raise UsageError(f"{root} is not empty and holds no reproduce run; choose another --out")

    start = time.time()
    with DirectoryLock(root):
        atomic_write_json(preset_path, asdict(preset))
        waves = plan(preset)
        total = sum(len(w) for w in waves)
        done_before = sum(j.done(root) for w in waves for j in w)
        bar = _progress(total, done_before) if progress else None
        be = RayBackend(ray_address, workers) if backend == "ray" else LocalBackend(workers)
        if backend == "local":
            be.slots = workers
        failures: list[dict] = []
        try:
            for wave in waves:
                results = run_jobs(wave, root, be, progress, bar)
                failures += [r for r in results if r["status"] == "failed"]
                fatal = [r for r in failures if not r["key"].startswith("runs/")]
                if fatal:  # a broken upstream artifact: later stages cannot run
                    raise UsageError(f"job {fatal[0]['key']} failed: {fatal[0]['error']}")
            build(root, preset)  # the summary says which variant is best: the video shows that one
            video = _video_job(root, preset)
            if video is not None and not video.done(root):
                r = run_jobs([video], root, be, progress, None)
                failures += [x for x in r if x["status"] == "failed"]
        finally:
            be.close()
            if bar is not None:
                bar.close()
        wall = time.time() - start
        report = build(root, preset, wall_time=wall, command=command)
    return {"report": str(root / "report.html"), "markdown": str(root / "report.md"),
            "summary": str(root / "summary.json"), "failed": [f["key"] for f in failures] + report["failed"],
            "wall_seconds": round(wall, 1)}


def _video_job(root: Path, preset: Preset) -> Job | None:
    """A GIF of one evaluation episode of the best experiment-2 variant (by mean success)."""
    if not preset.video:
        return None
    summary_path = root / "summary.json"
    best = "bbrl"
    if summary_path.exists():
        try:
            best = read_json(summary_path, "summary")["experiment2"]["best_variant_by_mean_success"] or "bbrl"
        except (KeyError, TypeError, UsageError):
            pass
    run = run_dir(2, 0.0, best, 0)
    if not (root / run / "result.json").exists():
        return None
    beh = f"behaviours/{_nk(0.0)}/behaviours.pt" if preset.train_behaviours else None
    inputs = tuple(x for x in (beh, f"{run}/model.pt", f"{run}/config.json") if x)
    return Job("video", "video", {"out": "figures/video.gif", "run": run, "behaviours": beh}, inputs,
               "figures/video.gif", "figures/video.gif")


def build(root: Path, preset: Preset | None = None, wall_time: float | None = None, command: str = "") -> dict:
    """Statistics and report from the finished runs in ``root`` (``introspect report``)."""
    from introspect.experiments.report import build_report, write_summary
    from introspect.experiments.stats import summarize_sweep

    root = Path(root)
    if preset is None:
        p = root / "preset.json"
        if not p.exists():
            raise UsageError(f"{root} holds no reproduce run (no preset.json)")
        d = read_json(p, "preset")
        try:
            preset = Preset(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})
        except TypeError as exc:
            raise UsageError(f"{p} is not a preset: {exc}") from None
    summary = summarize_sweep(runs_by_key(root, preset), base=root)
    tsne = root / "figures" / "fig4_tsne.json"
    if tsne.exists():
        summary["experiment1"] = {**read_json(tsne, "t-SNE result"), "png": "figures/fig4_tsne.png"}
    write_summary(root, summary)
    meta_path = root / "meta.json"
    meta = read_json(meta_path, "meta") if meta_path.exists() else {}
    if wall_time is not None:
        meta["wall_time"] = round(meta.get("wall_time", 0.0) + wall_time, 1)
        meta["command"] = command or meta.get("command", "")
    meta.update({"preset": preset.name, "machine": f"{platform.machine()}, {os.cpu_count()} cores, "
                 f"{platform.system()} {platform.release()}, Python {platform.python_version()}",
                 "date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")})
    atomic_write_json(meta_path, meta)
    extra = {"fig4_tsne": root / "figures" / "fig4_tsne.png", "video": root / "figures" / "video.gif"}
    build_report(root, summary, meta, {k: v for k, v in extra.items() if v.exists()})
    return {"failed": [f["run_dir"] for f in summary.get("failed", [])]}
