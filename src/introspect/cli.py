"""The command line: thin. Each command parses, validates, then calls one library function.

Bad input exits 2 with one line on stderr and writes nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from introspect import signals
from introspect.cli_arguments import (
    Command,
    ConfigRef,
    OneLineParser,
    VersionAction,
    again_hint,
    behaviours_flag,
    emit,
    existing_dir,
    existing_file,
    json_flag,
    out_path,
)
from introspect.errors import Interrupted, MachineFault, NumericalFault, UsageError, os_error_line
from introspect.machine import mujoco_gl_problem
from introspect.options import ConfigError, flag_of

if TYPE_CHECKING:  # the configs, for the annotations only: at run time a command imports its own stage
    from introspect.behaviours.config import BehaviourEvaluationConfig, CloningConfig
    from introspect.choreographer.config import ChoreographerConfig, FEDiagnosticsConfig
    from introspect.env.config import EvaluationConfig
    from introspect.experiments.config import BenchConfig, RenderConfig, SweepConfig
    from introspect.introspection.config import RecordingConfig, TsneConfig, VAEConfig
    from introspect.monitor.config import MonitorConfig, PredictConfig


# ---------------------------------------------------------------- commands
def cmd_expert(a: argparse.Namespace, config: EvaluationConfig) -> None:
    from introspect.env.jobs import evaluate_expert

    emit(evaluate_expert(config, progress=not a.json), a.json)


def _args_train_behaviours(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=out_path, required=True, help="output folder (resumed if it holds the same run)")
    json_flag(p)


def cmd_train_behaviours(a: argparse.Namespace, config: CloningConfig) -> None:
    from introspect.behaviours.jobs import train_behaviours

    emit(train_behaviours(config, a.out, progress=not a.json), a.json)


def _args_behaviours(p: argparse.ArgumentParser) -> None:  # --behaviours and --json
    behaviours_flag(p)
    json_flag(p)


def cmd_evaluate_behaviours(a: argparse.Namespace, config: BehaviourEvaluationConfig) -> None:
    from introspect.behaviours.jobs import evaluate_behaviours

    emit(evaluate_behaviours(a.behaviours, config, progress=not a.json), a.json)


def _args_train_choreographer(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=out_path, required=True, help="run folder (resumed if it holds the same run)")
    behaviours_flag(p)
    p.add_argument("--vae", type=existing_file, default=None,
                   help="trained VAE, with the .json train-vae writes beside it (required by bbrl_scaled and the "
                   "internal-state variants)")
    json_flag(p)


def cmd_train_choreographer(a: argparse.Namespace, config: ChoreographerConfig) -> None:
    from introspect.choreographer.jobs import run_choreographer

    emit(run_choreographer(config, a.out, a.behaviours, a.vae, progress=not a.json).to_json(), a.json)


def cmd_fe_diagnostics(a: argparse.Namespace, config: FEDiagnosticsConfig) -> None:
    from introspect.choreographer.jobs import fe_diagnostics

    def say(step: str) -> None:
        if not a.json:
            print(f"... {step}", file=sys.stderr, flush=True)

    emit(fe_diagnostics(a.behaviours, config, progress=say).to_json(), a.json)


def _args_collect(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=out_path, required=True, help="output .npz file")
    behaviours_flag(p)
    json_flag(p)


def cmd_collect(a: argparse.Namespace, config: RecordingConfig) -> None:
    from introspect.introspection.jobs import collect_activations

    emit(collect_activations(a.behaviours, a.out, config, progress=not a.json).to_json(keep_nan=True), a.json)


DATASET_HELP = "activation dataset (.npz from collect-activations, or any network's from save_activations)"


def _args_train_vae(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", type=existing_file, required=True, help=DATASET_HELP)
    p.add_argument("--out", type=out_path, required=True,
                   help="output state dict (.pt); beside it: losses (.csv), info (.json), checkpoint (.ckpt)")
    json_flag(p)


def cmd_train_vae(a: argparse.Namespace, config: VAEConfig) -> None:
    from introspect.introspection.jobs import train_vae_job

    emit(train_vae_job(a.data, a.out, config, progress=not a.json).to_json(keep_nan=True), a.json)


def _args_tsne(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", type=existing_file, required=True, help=DATASET_HELP)
    p.add_argument("--vae", type=existing_file, required=True, help="trained VAE state dict, with its .json beside it")
    p.add_argument("--out", type=out_path, required=True, help="output .png (scores go to the .json beside it)")
    json_flag(p)


def cmd_tsne(a: argparse.Namespace, config: TsneConfig) -> None:
    from introspect.introspection.jobs import tsne_job

    emit(tsne_job(a.data, a.vae, a.out, config).to_json(keep_nan=True), a.json)


def _args_reproduce(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=out_path, default=None,
                   help="run folder (default runs/PRESET, the preset's name); resumed if it exists")
    json_flag(p)


def cmd_reproduce(a: argparse.Namespace, config: SweepConfig) -> None:
    from introspect.experiments.jobs import ending_line, format_projection, plan_sweep, reproduce, starting_line

    if config.plan:
        projection = plan_sweep(config, a.out)
        print(json.dumps(projection.to_json(), sort_keys=True) if a.json else format_projection(projection))
        return
    if config.rates:
        raise UsageError("--rates is read only with --plan")
    out = a.out or Path("runs") / config.settings().name
    if not a.json:  # the preset, its jobs and their projection here: a user who wanted another can stop it now
        print(starting_line(config, out), file=sys.stderr, flush=True)
    outcome = reproduce(config, out, progress=not a.json, command="introspect " + " ".join(sys.argv[1:]))
    print(json.dumps(outcome.to_json(), sort_keys=True) if a.json else ending_line(config, outcome))


def _args_report(p: argparse.ArgumentParser) -> None:
    p.add_argument("dir", type=existing_dir, help="a reproduce run folder")
    json_flag(p)


def cmd_report(a: argparse.Namespace, config: None) -> None:
    from introspect.experiments.jobs import report

    emit(report(a.dir).to_json(), a.json)


def _args_render(p: argparse.ArgumentParser) -> None:
    behaviours_flag(p)
    p.add_argument("--run", type=existing_dir, default=None,
                   help="a finished train-choreographer folder: its actor-critic picks the behaviours")
    p.add_argument("--out", type=out_path, required=True, help="output .gif")
    json_flag(p)


def cmd_render(a: argparse.Namespace, config: RenderConfig) -> None:
    from introspect.experiments.jobs import render_episode

    emit(render_episode(a.out, a.run, a.behaviours, config), a.json)


def cmd_bench(a: argparse.Namespace, config: BenchConfig) -> None:
    from introspect.experiments.jobs import format_bench, run_bench

    result = run_bench(config)
    print(json.dumps(result.to_json(), sort_keys=True) if a.json else format_bench(result))


def _args_monitor(p: argparse.ArgumentParser) -> None:
    behaviours_flag(p)
    p.add_argument("--vae", type=existing_file, required=True,
                   help="trained VAE of the feature network, with the .json train-vae writes beside it: it reads "
                   "every step's activations")
    p.add_argument("--run", type=existing_dir, default=None,
                   help="a finished train-choreographer folder: its greedy actor-critic picks the behaviours "
                   "(default: the fixed order approach, grasp, retract)")
    p.add_argument("--out", type=out_path, required=True,
                   help="a new or empty output folder: monitor.npz, monitor.png, monitor.json")
    json_flag(p)


def cmd_monitor(a: argparse.Namespace, config: MonitorConfig) -> None:
    from introspect.monitor.jobs import monitor

    bars: list[Any] = []  # made at the first episode: bad input is refused before any bar is drawn

    def played(episode: int) -> None:
        if a.json:
            return
        if not bars:
            from tqdm import tqdm

            bars.append(tqdm(total=config.episodes, desc="monitor", dynamic_ncols=True))
        bars[0].update(1)

    try:
        result = monitor(a.out, a.vae, config, a.behaviours, a.run, progress=played)
    finally:
        for bar in bars:
            bar.close()
    emit(result.to_json(), a.json)


def _args_predict_state(p: argparse.ArgumentParser) -> None:
    p.add_argument("monitor_dirs", type=existing_dir, nargs="+", help="folders `introspect monitor` wrote")
    p.add_argument("--vae", type=existing_file, default=None,
                   help="read every record's activations with this VAE (with its .json) instead of each record's "
                   "own: needed to compare noise levels read by different VAEs")
    p.add_argument("--out", type=out_path, required=True, help="a new or empty output folder: tables.json, tables.md")
    json_flag(p)


def cmd_predict_state(a: argparse.Namespace, config: PredictConfig) -> None:
    from introspect.monitor.jobs import predict_state

    def say(step: str) -> None:
        if not a.json:
            print(f"... {step}", file=sys.stderr, flush=True)

    result = predict_state(a.monitor_dirs, a.out, config, a.vae, progress=say)
    summary = {"out": str(a.out), "tables": len(result.tables), "records": len(result.records)}
    print(json.dumps(summary, sort_keys=True) if a.json else "\n".join(f"{k}: {v}" for k, v in summary.items()))


# name -> Command, in the order `--help` lists them.
COMMANDS: dict[str, Command] = {
    "expert": Command(
        "run the hand-coded expert (observation noise is applied but never reaches it)",
        ConfigRef("introspect.env.config", "EvaluationConfig"), json_flag, cmd_expert, resumes=False),
    "train-behaviours": Command(
        "staged behaviour cloning of the reactive behaviours",
        ConfigRef("introspect.behaviours.config", "CloningConfig"), _args_train_behaviours, cmd_train_behaviours),
    "evaluate-behaviours": Command(
        "the learned heads drive all phases in the fixed order",
        ConfigRef("introspect.behaviours.config", "BehaviourEvaluationConfig"), _args_behaviours,
        cmd_evaluate_behaviours, resumes=False),
    "collect-activations": Command(
        "record the feature network's activations on driven episodes",
        ConfigRef("introspect.introspection.config", "RecordingConfig"), _args_collect, cmd_collect),
    "train-vae": Command("train the VAE on an activation dataset",
                         ConfigRef("introspect.introspection.config", "VAEConfig"), _args_train_vae, cmd_train_vae),
    "tsne": Command(
        "experiment 1: t-SNE of the latent and how well it separates the dataset's labels (behaviours)",
        ConfigRef("introspect.introspection.config", "TsneConfig"), _args_tsne, cmd_tsne),
    "train-choreographer": Command(
        "train the LSTM actor-critic that orders the behaviours (one run)",
        ConfigRef("introspect.choreographer.config", "ChoreographerConfig"), _args_train_choreographer,
        cmd_train_choreographer, required=("variant",)),
    "fe-diagnostics": Command(
        "what BBRL reads from a trained feature network, and how freely a greedy actor-critic explores on it",
        ConfigRef("introspect.choreographer.config", "FEDiagnosticsConfig"), _args_behaviours, cmd_fe_diagnostics,
        resumes=False),
    "monitor": Command(
        "experiment 4: play episodes and record each step's internal state (latent, reconstruction error, KL)",
        ConfigRef("introspect.monitor.config", "MonitorConfig"), _args_monitor, cmd_monitor),
    "predict-state": Command(
        "experiment 4: predict failure, noise level and phase from monitored episodes (grouped cross-validation)",
        ConfigRef("introspect.monitor.config", "PredictConfig"), _args_predict_state, cmd_predict_state),
    "reproduce": Command(
        "the whole pipeline, resumable: figures, numbers and report",
        ConfigRef("introspect.experiments.config", "SweepConfig"), _args_reproduce, cmd_reproduce),
    "report": Command("rebuild summary.json and the report from finished runs", None, _args_report, cmd_report),
    "render": Command(
        "a GIF of one evaluation episode",
        ConfigRef("introspect.experiments.config", "RenderConfig"), _args_render, cmd_render),
    "bench": Command("throughput against the physics bound",
                     ConfigRef("introspect.experiments.config", "BenchConfig"), json_flag, cmd_bench, resumes=False),
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; only ``command``'s options are built (a config's module is imported only for the
    command that uses it, so ``introspect --help`` and every command start fast)."""
    parser = OneLineParser(
        prog="introspect",
        description="Robot introspection: learn internal states of a BBRL controller from its neuron activations.",
    )
    parser.add_argument("--version", action=VersionAction)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=OneLineParser)
    for name, cmd in COMMANDS.items():
        p = sub.add_parser(name, help=cmd.help, description=cmd.help)
        if name == command:
            cmd.add_options(p)
    return parser


def _command_in(argv: list[str]) -> str | None:
    """The subcommand named in ``argv`` (its first non-option word), if any."""
    return next((w for w in argv if not w.startswith("-")), None)


def _close_progress_bars() -> None:
    """Close every open tqdm bar first, so the error is the last line on stderr (a bar left open is
    redrawn after it, e.g. at exit)."""
    tqdm_module = sys.modules.get("tqdm.std")
    if tqdm_module is None:
        return
    for bar in list(getattr(tqdm_module.tqdm, "_instances", ())):
        try:
            bar.leave = False  # no last frame; the bar's line is cleared
            bar.close()
        except Exception:  # noqa: BLE001 -- a bar that cannot close must not hide the error
            pass
    sys.stderr.write("\r\x1b[K" if sys.stderr.isatty() else "")


def _fail(command: str, kind: str, message: str, status: int) -> int:
    text = " ".join(str(message).split()) or kind
    _close_progress_bars()
    sys.stderr.write(f"introspect{' ' + command if command else ''}: {kind}: {text}\n")
    return status


def main(argv: list[str] | None = None) -> int:
    """Run one command. Every failure is one line on stderr: exit 2 for bad input, 1 for a fault of
    the machine or a numerical fault, 130 (143 for SIGTERM) when interrupted; 0 on success."""
    with signals.command_handlers():
        return _run(argv)


def _run(argv: list[str] | None) -> int:
    command = ""
    if signals.PENDING:  # Ctrl-C while the console script loaded the CLI: nothing has started
        signum = signals.PENDING[0]
        return _fail("", signals.stop_word(signum), "nothing was done", 128 + signum)
    try:
        argv = sys.argv[1:] if argv is None else [str(x) for x in argv]
        named = _command_in(argv)
        # before its options import MuJoCo:
        if named in COMMANDS and (gl_problem := mujoco_gl_problem(renders=named == "render")):
            command = named
            raise UsageError(gl_problem)
        parser = build_parser(named)
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:  # --help (0), or one line of bad arguments (2): said already
            return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
        if args.command is None:
            return _fail("", "error", "choose a command (introspect --help lists them)", 2)
        command = args.command
        cmd = COMMANDS[command]
        cmd.run(args, cmd.config_from(args))
        if signals.RECEIVED:  # a signal whose exception some library swallowed: never exit 0 as if none came
            signum = signals.RECEIVED[-1]
            return _fail(command, signals.stop_word(signum),
                         again_hint(COMMANDS.get(command), " (finished work is kept)"), 128 + signum)
    except ConfigError as exc:  # a config field, and any other it names: each written as its flag
        config = COMMANDS[command].config_class() if COMMANDS[command].config else None
        return _fail(command, "error", exc.text(lambda name: flag_of(config, name) if config else name), 2)
    except UsageError as exc:
        return _fail(command, "error", str(exc), 2)
    except (NumericalFault, MachineFault) as exc:
        return _fail(command, "failed", str(exc), 1)
    except KeyboardInterrupt as exc:
        signum = exc.signum if isinstance(exc, Interrupted) else signal.SIGINT
        return _fail(command, signals.stop_word(signum), again_hint(COMMANDS.get(command)), 128 + signum)
    except MemoryError:
        return _fail(command, "failed", "out of memory", 1)
    except OSError as exc:
        status, line = os_error_line(exc)
        return _fail(command, "failed" if status == 1 else "error", line, status)
    except Exception as exc:  # a bug: one line (INTROSPECT_TRACEBACK=1 shows the traceback)
        if signals.RECEIVED:  # an interrupt surfaced as another error (e.g. during an import)
            signum = signals.RECEIVED[-1]
            return _fail(command, "interrupted", again_hint(COMMANDS.get(command)), 128 + signum)
        if os.environ.get("INTROSPECT_TRACEBACK"):
            raise
        return _fail(command, "internal error", f"{type(exc).__name__}: {exc} (INTROSPECT_TRACEBACK=1 shows where; "
                     "please report it)", 1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
