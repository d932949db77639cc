"""The monitor stage's entry points, called by the CLI: ``introspect monitor`` (play and record monitored
episodes, with a figure) and ``introspect predict-state`` (the prediction tables from monitor outputs)."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import torch
from threadpoolctl import threadpool_limits

from introspect.behaviours.driver import HeadsDriver
from introspect.behaviours.io import behaviours_file, load_behaviours
from introspect.behaviours.networks import FrozenPolicy
from introspect.choreographer.config import read_run_config
from introspect.choreographer.records import SHIPPED
from introspect.choreographer.trained import trained_driver
from introspect.env import BEHAVIOURS
from introspect.env.options import GYMNASIUM, EnvOptions, check_behaviours_env, check_vae_env
from introspect.env.seeds import MONITOR_STREAM
from introspect.errors import UsageError
from introspect.fileio import atomic_write_json, atomic_write_text, check_target, claim_outputs, protect_inputs
from introspect.introspection.io import BehavioursUsed, behaviours_used, load_vae_file, vae_info, vae_info_path
from introspect.introspection.vae import VAE
from introspect.loading import file_sha256
from introspect.monitor.config import TASKS, MonitorConfig, PredictConfig
from introspect.monitor.figure import FigureEpisodes, plot_traces
from introspect.monitor.play import play_monitored
from introspect.monitor.predict import INTERVAL, MAX_ITER
from introspect.monitor.records import FIXED_ORDER, MonitorProvenance, MonitorRecord, load_record, save_record
from introspect.monitor.tables import tables_markdown
from introspect.monitor.tasks import (
    FAILURE,
    NOISE,
    PHASE,
    Pool,
    StateTables,
    TaskTable,
    failure_table,
    noise_table,
    one_vae,
    phase_table,
    pools,
)
from introspect.monitor.trace import internal_state_trace
from introspect.records import JSONRecord
from introspect.rundir import CONFIG_FILE, MODEL_FILE

RECORD_FILE, SUMMARY_FILE, FIGURE_FILE = "monitor.npz", "monitor.json", "monitor.png"
TABLES_JSON, TABLES_MD = "tables.json", "tables.md"


@dataclass(frozen=True)
class MonitorResult(JSONRecord):
    """What ``introspect monitor`` writes as ``monitor.json`` (its done marker, written last)."""

    provenance: MonitorProvenance
    rows: int
    success: float
    failures: int
    timeouts: dict[str, int]  # episodes whose step limit came in each phase
    figure: FigureEpisodes
    files: list[str]


def named(path: str | Path, origin: Path | None) -> str:
    """A file as a record names it: as given, or relative to ``origin``."""
    return str(path) if origin is None else Path(path).relative_to(origin).as_posix()


def claim_folder(out: Path, files: Sequence[str], inputs: dict[str, Path | None]) -> dict[str, Path]:
    """``out`` must be a new or empty folder; its files are claimed before any work (fileio's rules)."""
    if os.path.lexists(out):
        if not out.is_dir() or out.is_symlink():
            raise UsageError(f"--out {out} exists and is not a folder; choose another --out")
        if any(out.iterdir()):
            raise UsageError(f"--out {out} is not empty; remove it or choose another --out")
    names = {name: out / name for name in files}
    claim_outputs(names, inputs)
    return names


def monitor(out: str | Path, vae: str | Path, config: MonitorConfig, behaviours: str | Path | None = None,
            run: str | Path | None = None, progress: Callable[[int], None] | None = None,
            label: str | None = None, origin: Path | None = None) -> MonitorResult:
    """Play ``config.episodes`` monitored episodes into the folder ``out``: the record (``monitor.npz``), a
    figure of a succeeding and a failing episode (``monitor.png``) and ``monitor.json``. The heads are
    picked in the fixed order, or by the greedy actor-critic of the finished choreographer run ``run``
    (played at ``config.noise``, whatever its training noise); ``vae`` (the FE's, with its ``.json``) reads
    every step's activations. ``label`` names the controller in the record's provenance and the tables
    (default: the run folder as given, or "fixed order"); with ``origin``, the record names its input files
    relative to that folder (a sweep's records are then the same wherever the sweep lies)."""
    config.validate()
    out, vae = Path(out), Path(vae)
    run_dir = None if run is None else Path(run)
    inputs: dict[str, Path | None] = {"behaviours": behaviours_file(behaviours), "VAE": vae,
                                      "VAE's info file": vae_info_path(vae)}
    if run_dir is not None:
        if not run_dir.is_dir():
            raise UsageError(f"--run {run_dir} is not a folder")
        inputs.update({"run config": run_dir / CONFIG_FILE, "run model": run_dir / MODEL_FILE})
    names = claim_folder(out, (RECORD_FILE, FIGURE_FILE, SUMMARY_FILE), inputs)
    run_config = read_run_config(run_dir) if run_dir is not None else None  # before any network loads
    net = load_behaviours(behaviours)
    encoder = load_vae_file(vae, behaviours_used(net, behaviours_file(behaviours)))  # the VAE of these behaviours
    policy = FrozenPolicy(net)
    controller = trained_driver(run_dir, run_config, policy) if run_dir is not None and run_config is not None \
        else HeadsDriver(policy)
    # a run plays where it was trained, the heads alone where they were cloned; the VAE read its own env
    env = policy.env if run_config is None else EnvOptions.of(run_config)
    if run_config is not None:
        check_behaviours_env(policy.env, env, run_config.cross_env)
    info = vae_info(vae)
    check_vae_env(str(vae), info.recorded_env() if info is not None else GYMNASIUM, env)
    provenance = MonitorProvenance(
        controller=label or (FIXED_ORDER if run_dir is None else str(run_dir)),
        variant="" if run_config is None else run_config.variant,
        behaviours=SHIPPED if behaviours is None else named(behaviours, origin), vae=named(vae, origin),
        vae_sha256=file_sha256(vae),
        noise=config.noise, seed=config.seed, episodes=config.episodes, stream=MONITOR_STREAM,
        goal=env.goal, block_yaw=env.block_yaw)
    record = play_monitored(policy, controller, encoder, provenance, progress)
    bad = record.state.non_finite()
    if bad:  # a record of NaN would feed the tables NaN: nothing is written
        raise UsageError(f"VAE {vae} reads these episodes' activations as NaN or inf (its {', '.join(bad)}): its "
                         "weights overflow on them; nothing was written")
    with protect_inputs(inputs):
        save_record(names[RECORD_FILE], record)
        where = FIXED_ORDER if run_dir is None or run_config is None else \
            f"choreographer {run_config.variant} ({'/'.join(run_dir.parts[-2:])})"
        figure = plot_traces(record, names[FIGURE_FILE], f"{where}, noise {config.noise:.2f}\nthe VAE's reading of "
                             "one succeeding and one failing episode (dashed lines: the decision points)")
        result = MonitorResult(provenance=provenance, rows=len(record.phase),
                               success=round(float(record.success.mean()), 4),
                               failures=int((~record.success).sum()), timeouts=_timeouts(record), figure=figure,
                               files=[RECORD_FILE, FIGURE_FILE, SUMMARY_FILE])
        atomic_write_json(names[SUMMARY_FILE], result.to_json())
    return result


def _timeouts(record: MonitorRecord) -> dict[str, int]:
    """Episodes whose step limit came in each driven phase."""
    return {b: int((record.timeout_phase == k).sum()) for k, b in enumerate(BEHAVIOURS)}


def read_monitor_output(path: str | Path) -> MonitorRecord:
    """A monitor output: its folder (``monitor.npz`` in it) or the ``.npz`` itself."""
    p = Path(path)
    return load_record(p / RECORD_FILE if p.is_dir() else p)


def reread(record: MonitorRecord, vae: VAE, vae_name: str, sha256: str) -> MonitorRecord:
    """The record's activations read by another VAE (its provenance says which)."""
    return dataclasses.replace(record, state=internal_state_trace(vae, record.activations),
                               provenance=dataclasses.replace(record.provenance, vae=vae_name,
                                                              vae_sha256=sha256))


def predict_state(monitor_outputs: Sequence[str | Path], out: str | Path, config: PredictConfig,
                  vae: str | Path | None = None, progress: Callable[[str], None] | None = None,
                  origin: Path | None = None) -> StateTables:
    """The tables of the three tasks (:mod:`.tasks`) on the records of ``monitor_outputs``, written to the
    folder ``out`` as ``tables.json`` and ``tables.md``. Failure and phase: per controller and noise level;
    noise: per controller, its levels pooled, only where one VAE read them all (``vae``: read every record's
    activations with this one). ``origin``: as for :func:`monitor`, for the VAE given."""
    config.validate()
    if not monitor_outputs:
        raise UsageError("give at least one monitor output (a folder `introspect monitor` wrote)")
    out = Path(out)
    inputs: dict[str, Path | None] = {f"monitor output {i + 1}": Path(p) for i, p in enumerate(monitor_outputs)}
    if vae is not None:
        inputs.update({"VAE": Path(vae), "VAE's info file": vae_info_path(vae)})
    names = claim_folder(out, (TABLES_JSON, TABLES_MD), inputs)
    records = [read_monitor_output(p) for p in monitor_outputs]
    refuse_duplicates(records, [str(p) for p in monitor_outputs])
    if vae is not None:
        torch.set_num_threads(1)
        # a record does not say which behaviours played it: the VAE's are not compared
        encoder, sha = load_vae_file(vae, BehavioursUsed("the records' behaviours", None)), file_sha256(vae)
        records = [reread(r, encoder, named(vae, origin), sha) for r in records]
    say = progress or (lambda _: None)
    # one BLAS thread: on a shared machine more threads oversubscribe the cores (a fit took 12x as long)
    with threadpool_limits(limits=1):
        tables = _tables(records, config, say)
    result = StateTables(tables=tables, records=[r.provenance for r in records], folds=config.folds,
                         seed=config.seed, permuted=config.permuted, ci=INTERVAL,
                         classifier=f"StandardScaler + LogisticRegression(class_weight='balanced', "
                                    f"max_iter={MAX_ITER}, random_state={config.seed})")
    with protect_inputs(inputs):
        check_target(names[TABLES_MD])
        atomic_write_text(names[TABLES_MD], tables_markdown(result))
        atomic_write_json(names[TABLES_JSON], result.to_json())
    return result


def refuse_duplicates(records: Sequence[MonitorRecord], names: Sequence[str]) -> None:
    """UsageError naming two records that hold the same episodes (the same provenance, or the same content
    under another controller's name): pooled, one episode would be on both sides of a fold, and every score
    would read high. Two controllers may play the same episodes (each choosing the same behaviours): their
    records are never pooled together."""
    by_provenance: dict[MonitorProvenance, str] = {}
    by_content: dict[tuple[str, str], str] = {}
    for record, name in zip(records, names):
        content = (record.provenance.controller, record.content_sha256())
        earlier, what = ((by_provenance[record.provenance], "provenance") if record.provenance in by_provenance
                         else (by_content.get(content), "episodes"))
        if earlier is not None:
            raise UsageError(f"monitor outputs {earlier} and {name} hold the same {what}: give each record once")
        by_provenance[record.provenance], by_content[content] = name, name


def _tables(records: list[MonitorRecord], config: PredictConfig, say: Callable[[str], None]) -> list[TaskTable]:
    """Every table :func:`predict_state` writes, in order: per controller, each noise level's failure and phase
    tables, then the noise table."""
    tables: list[TaskTable] = []
    wanted = TASKS if config.task == "all" else (config.task,)
    folds, seed, permuted = config.folds, config.seed, config.permuted
    try:
        for controller, by_noise in pools(records).items():
            for noise, recs in by_noise.items():
                if FAILURE in wanted:
                    say(f"failure: {controller}, noise {noise:.2f}")
                    tables.append(failure_table(Pool(recs), controller, noise, folds, seed, permuted))
                if PHASE in wanted:
                    say(f"phase: {controller}, noise {noise:.2f}")
                    tables.append(phase_table(Pool(recs), controller, noise, folds, seed, permuted))
            pooled = [r for recs in by_noise.values() for r in recs]
            if NOISE in wanted and len(by_noise) > 1:
                say(f"noise: {controller}")
                if one_vae(pooled):
                    tables.append(noise_table(Pool(pooled), controller, folds, seed, permuted))
                else:
                    episodes, failures = sum(r.episodes for r in pooled), int(sum((~r.success).sum() for r in pooled))
                    tables.append(TaskTable(NOISE, "balanced_accuracy", controller, None, episodes, failures, [], [],
                                            [],
                                            "not scored: different VAEs read these records (their latents differ "
                                            "by more than any noise); pass --vae to read them all with one"))
    except ValueError as exc:  # too few episodes of a class for the folds
        raise UsageError(f"cannot cross-validate: {str(exc).splitlines()[0][:200]}") from None
    return tables
