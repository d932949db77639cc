"""The command line: thin. Each command parses, validates, then calls one library function.

Bad input exits 2 with one line on stderr and writes nothing.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import re
import signal
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

from introspect.errors import Interrupted, MachineFault, NumericalFault, UsageError, os_error_line
from introspect.options import ConfigError


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2 (argparse prints the whole usage)
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


# ---------------------------------------------------------------- paths (every other option is a config field)
def _exists(p: Path) -> bool:
    try:
        return p.exists()
    except (OSError, ValueError):  # a name too long, an embedded NUL...
        return False


def existing_file(text: str) -> Path:
    p = Path(text)
    try:
        ok = p.is_file()
    except (OSError, ValueError):
        ok = False
    if not ok:
        raise argparse.ArgumentTypeError(f"file not found: {text}" if not _exists(p) else f"not a file: {text}")
    return p


def existing_dir(text: str) -> Path:
    p = Path(text)
    if not _exists(p):
        raise argparse.ArgumentTypeError(f"not found: {text}")
    return p


def out_path(text: str) -> Path:
    if not text or "\0" in text:
        raise argparse.ArgumentTypeError(f"not a usable path: {text!r}")
    return Path(text)


def _json_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")


def _behaviours_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument("--behaviours", type=existing_dir, default=None,
                   help="folder (or .pt file) of trained behaviours (default: the shipped, noise-free ones)")


def _emit(result: dict[str, Any], as_json: bool) -> None:
    if as_json:
        print(json.dumps(result, sort_keys=True))
    else:
        for key, value in result.items():
            print(f"{key}: {value}")


@dataclass(frozen=True)
class Command:
    """One subcommand: its help line, its config class (``"module:Class"``, whose fields are its
    options; imported only when the command runs or shows its help), its other arguments (paths,
    ``--json``) and its body."""

    help: str
    config: str | None
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace, Any], None]
    required: tuple[str, ...] = ()  # config fields with no default on the command line

    def config_class(self) -> type:
        module, name = str(self.config).split(":")
        return getattr(importlib.import_module(module), name)

    def add_options(self, p: argparse.ArgumentParser) -> None:
        from introspect.options import add_options

        self.add_arguments(p)
        if self.config is not None:
            add_options(p, self.config_class(), required=self.required)

    def config_from(self, a: argparse.Namespace) -> Any:
        from introspect.options import config_from_args

        return config_from_args(self.config_class(), a) if self.config is not None else None


# ---------------------------------------------------------------- commands
def cmd_expert(a: argparse.Namespace, config) -> None:
    from introspect.env.jobs import evaluate_expert

    _emit(evaluate_expert(config, progress=not a.json), a.json)


def _args_train_behaviours(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=out_path, required=True, help="output folder (resumed if it holds the same run)")
    _json_flag(p)


def cmd_train_behaviours(a: argparse.Namespace, config) -> None:
    from introspect.behaviours.jobs import train_behaviours

    _emit(train_behaviours(config, a.out, progress=not a.json), a.json)


def _args_evaluate_behaviours(p: argparse.ArgumentParser) -> None:
    _behaviours_flag(p)
    _json_flag(p)


def cmd_evaluate_behaviours(a: argparse.Namespace, config) -> None:
    from introspect.behaviours.jobs import evaluate_behaviours

    _emit(evaluate_behaviours(a.behaviours, config, progress=not a.json), a.json)


def _args_train_choreographer(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=out_path, required=True, help="run folder (resumed if it holds the same run)")
    _behaviours_flag(p)
    p.add_argument("--vae", type=existing_file, default=None,
                   help="trained VAE, with the .json train-vae writes beside it (required by bbrl_scaled and the "
                   "internal-state variants)")
    _json_flag(p)


def cmd_train_choreographer(a: argparse.Namespace, config) -> None:
    from introspect.choreographer.jobs import run_choreographer

    _emit(run_choreographer(config, a.out, a.behaviours, a.vae, progress=not a.json).to_json(), a.json)


def _args_fe_diagnostics(p: argparse.ArgumentParser) -> None:
    _behaviours_flag(p)
    _json_flag(p)


def cmd_fe_diagnostics(a: argparse.Namespace, config) -> None:
    from introspect.choreographer.jobs import fe_diagnostics

    def say(step: str) -> None:
        if not a.json:
            print(f"... {step}", file=sys.stderr, flush=True)

    _emit(fe_diagnostics(a.behaviours, config, progress=say).to_json(), a.json)


def _args_collect(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=out_path, required=True, help="output .npz file")
    _behaviours_flag(p)
    _json_flag(p)


def cmd_collect(a: argparse.Namespace, config) -> None:
    from introspect.introspection.jobs import collect_activations

    _emit(collect_activations(a.behaviours, a.out, config, progress=not a.json), a.json)


DATASET_HELP = "activation dataset (.npz from collect-activations, or any network's from save_activations)"


def _args_train_vae(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", type=existing_file, required=True, help=DATASET_HELP)
    p.add_argument("--out", type=out_path, required=True,
                   help="output state dict (.pt); beside it: losses (.csv), info (.json), checkpoint (.ckpt)")
    _json_flag(p)


def cmd_train_vae(a: argparse.Namespace, config) -> None:
    from introspect.introspection.jobs import train_vae_job

    _emit(train_vae_job(a.data, a.out, config, progress=not a.json), a.json)


def _args_tsne(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", type=existing_file, required=True, help=DATASET_HELP)
    p.add_argument("--vae", type=existing_file, required=True, help="trained VAE state dict, with its .json beside it")
    p.add_argument("--out", type=out_path, required=True, help="output .png (scores go to the .json beside it)")
    _json_flag(p)


def cmd_tsne(a: argparse.Namespace, config) -> None:
    from introspect.introspection.jobs import tsne_job

    _emit(tsne_job(a.data, a.vae, a.out, config), a.json)


def _args_reproduce(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=out_path, default=None, help="run folder (default runs/PRESET); resumed if it exists")
    _json_flag(p)


def cmd_reproduce(a: argparse.Namespace, config) -> None:
    from introspect.experiments.jobs import format_projection, plan_sweep, reproduce

    if config.plan:
        projection = plan_sweep(config)
        print(json.dumps(projection.to_json(), sort_keys=True) if a.json else format_projection(projection))
        return
    if config.rates:
        raise UsageError("--rates is read only with --plan")
    out = a.out or Path("runs") / config.preset
    _emit(reproduce(config, out, progress=not a.json, command="introspect " + " ".join(sys.argv[1:])), a.json)


def _args_report(p: argparse.ArgumentParser) -> None:
    p.add_argument("dir", type=existing_dir, help="a reproduce run folder")
    _json_flag(p)


def cmd_report(a: argparse.Namespace, config) -> None:
    from introspect.experiments.jobs import report

    _emit(report(a.dir), a.json)


def _args_render(p: argparse.ArgumentParser) -> None:
    _behaviours_flag(p)
    p.add_argument("--run", type=existing_dir, default=None,
                   help="a finished train-choreographer folder: its actor-critic picks the behaviours")
    p.add_argument("--out", type=out_path, required=True, help="output .gif")
    _json_flag(p)


def cmd_render(a: argparse.Namespace, config) -> None:
    from introspect.experiments.jobs import render_episode

    _emit(render_episode(a.out, a.run, a.behaviours, config), a.json)


def cmd_bench(a: argparse.Namespace, config) -> None:
    from introspect.experiments.jobs import format_bench, run_bench

    result = run_bench(config)
    print(json.dumps(result.to_json(), sort_keys=True) if a.json else format_bench(result))


def _args_monitor(p: argparse.ArgumentParser) -> None:
    _behaviours_flag(p)
    p.add_argument("--vae", type=existing_file, required=True,
                   help="trained VAE of the feature network, with the .json train-vae writes beside it: it reads "
                   "every step's activations")
    p.add_argument("--run", type=existing_dir, default=None,
                   help="a finished train-choreographer folder: its greedy actor-critic picks the behaviours "
                   "(default: the fixed order approach, grasp, retract)")
    p.add_argument("--out", type=out_path, required=True,
                   help="a new or empty output folder: monitor.npz, monitor.png, monitor.json")
    _json_flag(p)


def cmd_monitor(a: argparse.Namespace, config) -> None:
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
    _emit(result.to_json(), a.json)


def _args_predict_state(p: argparse.ArgumentParser) -> None:
    p.add_argument("monitor_dirs", type=existing_dir, nargs="+", help="folders `introspect monitor` wrote")
    p.add_argument("--vae", type=existing_file, default=None,
                   help="read every record's activations with this VAE (with its .json) instead of each record's "
                   "own: needed to compare noise levels read by different VAEs")
    p.add_argument("--out", type=out_path, required=True, help="a new or empty output folder: tables.json, tables.md")
    _json_flag(p)


def cmd_predict_state(a: argparse.Namespace, config) -> None:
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
        "introspect.env.jobs:EvaluationConfig", _json_flag, cmd_expert),
    "train-behaviours": Command(
        "staged behaviour cloning of the reactive behaviours",
        "introspect.behaviours.jobs:CloningConfig", _args_train_behaviours, cmd_train_behaviours),
    "evaluate-behaviours": Command(
        "the learned heads drive all phases in the fixed order",
        "introspect.behaviours.jobs:BehaviourEvaluationConfig", _args_evaluate_behaviours, cmd_evaluate_behaviours),
    "collect-activations": Command(
        "record the feature network's activations on driven episodes",
        "introspect.introspection.jobs:RecordingConfig", _args_collect, cmd_collect),
    "train-vae": Command(
        "train the VAE on an activation dataset",
        "introspect.introspection.jobs:VAEConfig", _args_train_vae, cmd_train_vae),
    "tsne": Command(
        "experiment 1: t-SNE of the latent and how well it separates the dataset's labels (behaviours)",
        "introspect.introspection.jobs:TsneConfig", _args_tsne, cmd_tsne),
    "train-choreographer": Command(
        "train the LSTM actor-critic that orders the behaviours (one run)",
        "introspect.choreographer.jobs:ChoreographerConfig", _args_train_choreographer, cmd_train_choreographer,
        required=("variant",)),
    "fe-diagnostics": Command(
        "what BBRL reads from a trained feature network, and how freely a greedy actor-critic explores on it",
        "introspect.choreographer.jobs:FEDiagnosticsConfig", _args_fe_diagnostics, cmd_fe_diagnostics),
    "monitor": Command(
        "experiment 4: play episodes and record each step's internal state (latent, reconstruction error, KL)",
        "introspect.monitor.jobs:MonitorConfig", _args_monitor, cmd_monitor),
    "predict-state": Command(
        "experiment 4: predict failure, noise level and phase from monitored episodes (grouped cross-validation)",
        "introspect.monitor.jobs:PredictConfig", _args_predict_state, cmd_predict_state),
    "reproduce": Command(
        "the whole pipeline, resumable: figures, numbers and report",
        "introspect.experiments.jobs:SweepConfig", _args_reproduce, cmd_reproduce),
    "report": Command(
        "rebuild summary.json and the report from finished runs",
        None, _args_report, cmd_report),
    "render": Command(
        "a GIF of one evaluation episode",
        "introspect.experiments.jobs:RenderConfig", _args_render, cmd_render),
    "bench": Command(
        "throughput against the physics bound",
        "introspect.experiments.jobs:BenchConfig", _json_flag, cmd_bench),
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; only ``command``'s options are built (a config's module is imported only for the
    command that uses it, so ``introspect --help`` and every command start fast)."""
    parser = _Parser(
        prog="introspect",
        description="Robot introspection: learn internal states of a BBRL controller from its neuron activations.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name, cmd in COMMANDS.items():
        p = sub.add_parser(name, help=cmd.help, description=cmd.help)
        if name == command:
            cmd.add_options(p)
    return parser


def _command_in(argv: list[str]) -> str | None:
    """The subcommand named in ``argv`` (its first non-option word), if any."""
    return next((w for w in argv if not w.startswith("-")), None)


_SIGNALLED: list[int] = []  # the signals received while a command ran (an interrupt can surface as another error)
# Signals the console script (``_introspect_entry``) received while it imported this module, before main's handlers.
PENDING_SIGNALS: list[int] = []


_DEFERRED: list[int] = []  # a signal that came during an import, to be raised once the import is over
_RETRY_SECONDS = 0.02


def _in_import(frame) -> bool:
    """Is ``frame`` (or a caller) running an import? An exception raised there can cross C++ frames that
    cannot take it: torch's import then aborts the process (pybind11's error_already_set, SIGABRT)."""
    while frame is not None:
        if frame.f_code.co_filename.startswith("<frozen importlib"):
            return True
        frame = frame.f_back
    return False


def _raise_for(signum: int) -> None:
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise Interrupted(signum)


def _on_signal(signum: int, frame) -> None:
    _SIGNALLED.append(signum)
    if _in_import(frame):  # deferred: raised by _retry once the import has finished
        _DEFERRED.append(signum)
        signal.setitimer(signal.ITIMER_REAL, _RETRY_SECONDS)
        return
    _raise_for(signum)


def _retry(signum: int, frame) -> None:
    """SIGALRM: raise a deferred signal now, unless an import is still running (then look again soon)."""
    if not _DEFERRED:
        return
    if _in_import(frame):
        signal.setitimer(signal.ITIMER_REAL, _RETRY_SECONDS)
        return
    pending = _DEFERRED[0]
    _DEFERRED.clear()
    _raise_for(pending)


def _install_handlers() -> dict:
    """SIGINT and SIGTERM both stop the command the same way (an exception: temp files are removed,
    ``reproduce`` stops its workers and releases its lock last); returns the previous handlers."""
    old = {}
    _DEFERRED.clear()
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            if signal.getsignal(sig) is signal.SIG_IGN:  # e.g. started in the background with SIGINT ignored
                continue
            old[sig] = signal.signal(sig, _on_signal)
        except (ValueError, OSError):  # not the main thread
            pass
    if old:
        try:
            old[signal.SIGALRM] = signal.signal(signal.SIGALRM, _retry)
        except (ValueError, OSError):
            pass
    return old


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


_GL_OFF = ("disable", "disabled", "off", "false", "0")
_GL_DEFAULT = ("enable", "enabled", "on", "true", "1", "glfw", "")
_GL_PLATFORM = {"Linux": ("egl", "osmesa", "glx"), "Windows": ("wgl",), "Darwin": ("cgl",)}
_GL_RENDER = {"Linux": ("egl", "osmesa", "glfw")}  # what Gymnasium's offscreen renderer opens (elsewhere: glfw)


def _mujoco_gl_problem(command: str) -> str | None:
    """Why the MUJOCO_GL setting cannot work here, in one line, or None. MuJoCo refuses a value it does not
    know as it is imported, for every command; ``render`` needs one that renders."""
    value = os.environ.get("MUJOCO_GL")
    if value is None:
        return None
    system = platform.system()
    render = _GL_RENDER.get(system, ("glfw",))
    takes = f"one of {', '.join(render)}, or unset it (then: egl)"
    if value.lower().strip() not in _GL_OFF + _GL_DEFAULT + _GL_PLATFORM.get(system, ()):
        return f"the environment variable MUJOCO_GL is {value!r}, not a value MuJoCo takes: set it to {takes}"
    if command == "render" and value not in render:
        return f"the environment variable MUJOCO_GL is {value!r}, which does not render: set it to {takes}"
    return None


def main(argv: list[str] | None = None) -> int:
    """Run one command. Every failure is one line on stderr: exit 2 for bad input, 1 for a fault of
    the machine or a numerical fault, 130 (143 for SIGTERM) when interrupted; 0 on success."""
    _SIGNALLED.clear()
    old = _install_handlers()
    command = ""
    if PENDING_SIGNALS:  # Ctrl-C while the console script loaded the CLI: nothing has started
        signum = PENDING_SIGNALS[0]
        return _fail("", "terminated" if signum == signal.SIGTERM else "interrupted", "nothing was done",
                     128 + signum)
    try:
        argv = sys.argv[1:] if argv is None else [str(x) for x in argv]
        named = _command_in(argv)
        if named in COMMANDS and (gl_problem := _mujoco_gl_problem(named)):  # before its options import MuJoCo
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
        if _SIGNALLED:  # a signal whose exception some library swallowed: never exit 0 as if none came
            signum = _SIGNALLED[-1]
            return _fail(command, "terminated" if signum == signal.SIGTERM else "interrupted",
                         "run the same command again to resume (finished work is kept)", 128 + signum)
    except ConfigError as exc:  # a config field: named by its flag
        from introspect.options import flag_of

        config = COMMANDS[command].config_class() if COMMANDS[command].config else None
        flag = flag_of(config, exc.field) if config else exc.field
        text = str(exc)  # the field as the flag the user typed: where the message starts with it, ...
        text = flag + text[len(exc.field):] if text.startswith(exc.field + " ") else f"{flag}: {text}"
        for name in exc.fields[1:]:  # ... and the other fields of a rule across fields, wherever named
            text = re.sub(rf"(?<![\w-]){re.escape(name)}(?!\w)", flag_of(config, name) if config else name, text)
        return _fail(command, "error", text, 2)
    except UsageError as exc:
        return _fail(command, "error", str(exc), 2)
    except (NumericalFault, MachineFault) as exc:
        return _fail(command, "failed", str(exc), 1)
    except KeyboardInterrupt as exc:
        signum = exc.signum if isinstance(exc, Interrupted) else signal.SIGINT
        what = "terminated" if signum == signal.SIGTERM else "interrupted"
        return _fail(command, what, "run the same command again to resume", 128 + signum)
    except MemoryError:
        return _fail(command, "failed", "out of memory", 1)
    except OSError as exc:
        status, line = os_error_line(exc)
        return _fail(command, "failed" if status == 1 else "error", line, status)
    except Exception as exc:  # noqa: BLE001 -- a bug: one line (INTROSPECT_TRACEBACK=1 shows the traceback)
        if _SIGNALLED:  # an interrupt surfaced as another error (e.g. during an import)
            signum = _SIGNALLED[-1]
            return _fail(command, "interrupted", "run the same command again to resume", 128 + signum)
        if os.environ.get("INTROSPECT_TRACEBACK"):
            raise
        return _fail(command, "internal error", f"{type(exc).__name__}: {exc} (INTROSPECT_TRACEBACK=1 shows where; "
                     "please report it)", 1)
    finally:
        if signal.SIGALRM in old:
            signal.setitimer(signal.ITIMER_REAL, 0)  # no deferred signal fires after the command
        for sig, handler in old.items():
            try:
                signal.signal(sig, handler)
            except (ValueError, OSError, TypeError):
                pass
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
