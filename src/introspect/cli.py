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
from typing import Any, Callable

from introspect.errors import Interrupted, MachineFault, NumericalFault, UsageError, os_error_line

# Upper bounds of the size arguments: beyond them a command would run for months or exhaust memory,
# which is never what was meant (a typo, an extra zero). Seeds: what every RNG used here accepts.
MAX_SEED = 2**32 - 1  # scikit-learn's random_state (t-SNE, cross-validation) takes at most this
MAX_EPISODES = 10_000_000  # ~110 core-hours of one run's physics (50 steps of ~0.8 ms per episode)
MAX_RECORDED_EPISODES = 1_000_000  # activations are kept in memory: ~40 kB per episode (40 GB here)
MAX_EPOCHS = 1_000_000
MAX_POINTS = 1_000_000
MIN_POINTS = 10  # t-SNE (its perplexity must stay below the number of points) and 5-NN scores need a few
MAX_WORKERS = 1024
MAX_SEEDS = 1000


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse prints the whole usage)
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


# ---------------------------------------------------------------- validators
def _int(text: str, what: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None


def count(text: str) -> int:
    """A positive integer (at most 10**9)."""
    value = _int(text, "a positive integer")
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    if value > 10**9:
        raise argparse.ArgumentTypeError(f"{value} is too large (at most 1000000000)")
    return value


def bounded(limit: int, why: str, low: int = 1) -> Callable[[str], int]:
    """An integer in [low, limit]; above it, one line saying why the limit is there."""
    def parse(text: str) -> int:
        value = _int(text, "a positive integer" if low == 1 else f"an integer >= {low}")
        if value < low:
            raise argparse.ArgumentTypeError(
                f"expected a positive integer, got {value}" if low == 1 else f"must be at least {low}, got {value}")
        if value > limit:
            raise argparse.ArgumentTypeError(f"{value} is more than the limit {limit} ({why})")
        return value
    parse.__name__ = "integer"
    return parse


episodes_arg = bounded(MAX_EPISODES, "about 110 core-hours of physics per run already")
epochs_arg = bounded(MAX_EPOCHS, "far beyond any useful VAE training")


def seed_arg(text: str) -> int:
    value = _int(text, "a non-negative integer seed")
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer seed, got {value}")
    if value > MAX_SEED:
        raise argparse.ArgumentTypeError(f"seed {value} is larger than {MAX_SEED} (2**32 - 1, what every "
                                         "random generator used here accepts)")
    return value


def noise_arg(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a noise level in [0, 1], got {text!r}") from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"noise level must be in [0, 1], got {value}")
    return value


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


def _emit(result: dict[str, Any], as_json: bool) -> None:
    if as_json:
        print(json.dumps(result, sort_keys=True))
    else:
        for key, value in result.items():
            print(f"{key}: {value}")


# ---------------------------------------------------------------- commands
def cmd_expert(a: argparse.Namespace) -> None:
    from introspect.env.jobs import evaluate_expert

    _emit(evaluate_expert(a.episodes, a.seed, a.noise, progress=not a.json), a.json)


# name -> (help, add_arguments, run); filled below, in the order `--help` lists them.
COMMANDS: dict[str, tuple[str, Callable[[argparse.ArgumentParser], None], Callable[[argparse.Namespace], None]]] = {}


def _args_expert(p: argparse.ArgumentParser) -> None:
    p.add_argument("--episodes", type=episodes_arg, default=100, help="episodes to run (default 100)")
    p.add_argument("--seed", type=seed_arg, default=0, help="run seed (default 0)")
    p.add_argument("--noise", type=noise_arg, default=0.0, help="observation noise level in [0, 1] (never reaches the expert)")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="introspect",
        description="Robot introspection: learn internal states of a BBRL controller from its neuron activations.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name, (help_text, add_args, _) in COMMANDS.items():
        add_args(sub.add_parser(name, help=help_text, description=help_text))
    return parser


def _stage_episodes(text: str) -> int:
    value = _int(text, "an episode count")
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative episode count, got {value}")
    if value > MAX_EPISODES:
        raise argparse.ArgumentTypeError(f"{value} is more than the limit {MAX_EPISODES} (about 110 core-hours)")
    return value


def _args_train_behaviours(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=out_path, required=True, help="output folder (resumed if it holds the same run)")
    p.add_argument("--noise", type=noise_arg, default=0.0,
                   help="observation noise on the learner's input (default 0; not part of the paper's protocol: "
                        "the reference clones noise-free and experiment 3 uses those behaviours)")
    p.add_argument("--seed", type=seed_arg, default=0, help="run seed (default 0)")
    p.add_argument("--episodes", type=_stage_episodes, nargs=3, metavar=("A", "G", "R"), default=[2500, 2000, 3000],
                   help="episodes of the approach, grasp and retract stages (default 2500 2000 3000); "
                        "with --init a 0 skips that stage")
    p.add_argument("--init", type=existing_dir, default=None,
                   help="continue from these trained behaviours instead of a fresh network")
    p.add_argument("--checkpoint-every", type=count, default=250, help="episodes between checkpoints (default 250)")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")


def cmd_train_behaviours(a: argparse.Namespace) -> None:
    from introspect.behaviours.jobs import CloningConfig, train_behaviours

    cfg = CloningConfig(episodes=tuple(a.episodes), noise=a.noise, seed=a.seed,
                        init=str(a.init) if a.init else None, checkpoint_every=a.checkpoint_every)
    _emit(train_behaviours(cfg, a.out, progress=not a.json), a.json)


def _args_evaluate_behaviours(p: argparse.ArgumentParser) -> None:
    p.add_argument("--behaviours", type=existing_dir, default=None,
                   help="folder (or .pt file) of trained behaviours (default: the shipped, noise-free ones)")
    p.add_argument("--episodes", type=episodes_arg, default=100, help="episodes (default 100)")
    p.add_argument("--seed", type=seed_arg, default=123, help="evaluation seed (default 123)")
    p.add_argument("--noise", type=noise_arg, default=0.0, help="observation noise level in [0, 1]")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")


def cmd_evaluate_behaviours(a: argparse.Namespace) -> None:
    from introspect.behaviours.jobs import evaluate_behaviours

    _emit(evaluate_behaviours(a.behaviours, a.episodes, a.seed, a.noise, progress=not a.json), a.json)


def _args_train_choreographer(p: argparse.ArgumentParser) -> None:
    from introspect.choreographer import VARIANTS

    p.add_argument("--out", type=out_path, required=True, help="run folder (resumed if it holds the same run)")
    p.add_argument("--variant", required=True, help=f"actor-critic input: {' | '.join(VARIANTS)}")
    p.add_argument("--behaviours", type=existing_dir, default=None, help="trained behaviours (default: shipped)")
    p.add_argument("--vae", type=existing_file, default=None, help="trained VAE (required by internal-state variants)")
    p.add_argument("--episodes", type=episodes_arg, default=2000, help="training episodes (default 2000)")
    p.add_argument("--eval-every", type=episodes_arg, default=100, help="episodes between evaluations (default 100)")
    p.add_argument("--eval-episodes", type=episodes_arg, default=100, help="episodes per evaluation (default 100)")
    p.add_argument("--seed", type=seed_arg, default=0, help="run seed (default 0)")
    p.add_argument("--noise", type=noise_arg, default=0.0, help="observation noise level in [0, 1]")
    p.add_argument("--action-selection", choices=["greedy", "sample"], default="greedy",
                   help="greedy arg-max (reference, default) or sampling from the policy")
    p.add_argument("--entropy-coef", type=float, default=0.0, help="entropy bonus weight (default 0: reference)")
    p.add_argument("--init", choices=["reference", "xavier_all"], default="reference",
                   help="actor-critic init: Xavier on actor/critic weights only (reference, default) or on every "
                        "weight with zero biases")
    p.add_argument("--timeout-decisions", choices=["reference", "stop"], default="reference",
                   help="after a time-out, take the remaining decisions (reference, default) or stop deciding")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")


def cmd_train_choreographer(a: argparse.Namespace) -> None:
    from introspect.choreographer.jobs import run_choreographer
    from introspect.choreographer.train import ChoreographerConfig

    config = ChoreographerConfig(
        variant=a.variant, episodes=a.episodes, eval_every=a.eval_every, eval_episodes=a.eval_episodes,
        seed=a.seed, noise=a.noise, action_selection=a.action_selection, entropy_coef=a.entropy_coef,
        init=a.init, timeout_decisions=a.timeout_decisions)
    _emit(run_choreographer(config, a.out, a.behaviours, a.vae, progress=not a.json), a.json)


def _args_collect(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=out_path, required=True, help="output .npz file")
    p.add_argument("--behaviours", type=existing_dir, default=None, help="trained behaviours (default: shipped)")
    p.add_argument("--episodes", type=bounded(MAX_RECORDED_EPISODES, "activations are kept in memory, ~40 kB an episode"),
                   default=2000, help="recorded episodes (default 2000, the paper's)")
    p.add_argument("--noise", type=noise_arg, default=0.0, help="observation noise level in [0, 1]")
    p.add_argument("--seed", type=seed_arg, default=0, help="run seed (default 0)")
    p.add_argument("--point", choices=["post", "pre"], default="post",
                   help="record after the ELU (default, what the encoder reads) or before it")
    p.add_argument("--driver", choices=["behaviours", "expert"], default="behaviours",
                   help="who drives the recorded episodes: the learned heads in the fixed order, sampled "
                        "(default, the reference's code) or the expert (the paper's text)")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")


def cmd_collect(a: argparse.Namespace) -> None:
    from introspect.introspection.jobs import collect_activations

    _emit(collect_activations(a.behaviours, a.out, a.episodes, a.noise, a.seed, a.point, driver=a.driver,
                              progress=not a.json), a.json)


def _args_train_vae(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", type=existing_file, required=True, help="activation dataset (.npz)")
    p.add_argument("--out", type=out_path, required=True,
                   help="output state dict (.pt); beside it: losses (.csv), info (.json), checkpoint (.ckpt)")
    p.add_argument("--epochs", type=epochs_arg, default=100, help="epochs (default 100)")
    p.add_argument("--seed", type=seed_arg, default=0, help="seed of init, split and batches (default 0)")
    p.add_argument("--no-standardize", dest="standardize", action="store_false",
                   help="train on raw activations (an ablation: the posterior collapses, 0 active units)")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")


def cmd_train_vae(a: argparse.Namespace) -> None:
    from introspect.introspection.jobs import train_vae_job
    from introspect.introspection.vae import VAEConfig

    cfg = VAEConfig(epochs=a.epochs, seed=a.seed, standardize=a.standardize)
    _emit(train_vae_job(a.data, a.out, cfg, progress=not a.json), a.json)


def _args_tsne(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", type=existing_file, required=True, help="activation dataset (.npz)")
    p.add_argument("--vae", type=existing_file, required=True, help="trained VAE state dict")
    p.add_argument("--out", type=out_path, required=True, help="output .png (scores go to the .json beside it)")
    p.add_argument("--seed", type=seed_arg, default=None,
                   help="the VAE's --seed (its validation split; default: read from the VAE's .json, else 0)")
    p.add_argument("--max-points", type=bounded(MAX_POINTS, "t-SNE is quadratic in memory", low=MIN_POINTS),
                   default=3000,
                   help=f"points embedded by t-SNE (default 3000, at least {MIN_POINTS})")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")


def cmd_tsne(a: argparse.Namespace) -> None:
    from introspect.introspection.jobs import tsne_job

    _emit(tsne_job(a.data, a.vae, a.out, a.seed, a.max_points), a.json)


def _args_reproduce(p: argparse.ArgumentParser) -> None:
    from introspect.experiments.presets import PRESETS

    p.add_argument("--preset", choices=list(PRESETS), default="quick", help="sizes of every stage (default quick)")
    p.add_argument("--out", type=out_path, default=None, help="run folder (default runs/PRESET); resumed if it exists")
    p.add_argument("--workers", type=bounded(MAX_WORKERS, "one process each"), default=None,
                   help="parallel runs (default: number of cores)")
    p.add_argument("--backend", choices=["local", "ray"], default="local", help="local process pool or a Ray cluster")
    p.add_argument("--ray-address", default=None, help="address of a running Ray cluster (default: start one here)")
    p.add_argument("--seeds", type=bounded(MAX_SEEDS, "one run per seed and variant"), default=None,
                   help="override: experiment-2 seeds")
    p.add_argument("--episodes", type=episodes_arg, default=None, help="override: choreographer training episodes")
    p.add_argument("--eval-episodes", type=episodes_arg, default=None, help="override: episodes per evaluation")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")


def cmd_reproduce(a: argparse.Namespace) -> None:
    from introspect.experiments.pipeline import reproduce

    overrides = {"exp2_seeds": a.seeds, "episodes": a.episodes, "eval_episodes": a.eval_episodes}
    out = a.out or Path("runs") / a.preset
    result = reproduce(a.preset, out, a.workers, a.backend, a.ray_address, progress=not a.json,
                       overrides=overrides, command="introspect " + " ".join(sys.argv[1:]))
    _emit(result, a.json)


def _args_report(p: argparse.ArgumentParser) -> None:
    p.add_argument("dir", type=existing_dir, help="a reproduce run folder")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")


def cmd_report(a: argparse.Namespace) -> None:
    from introspect.experiments.pipeline import build

    r = build(a.dir)
    _emit({"report": str(a.dir / "report.html"), "markdown": str(a.dir / "report.md"), **r}, a.json)


def _args_render(p: argparse.ArgumentParser) -> None:
    p.add_argument("--behaviours", type=existing_dir, default=None, help="trained behaviours (default: shipped)")
    p.add_argument("--run", type=existing_dir, default=None,
                   help="a finished train-choreographer folder: its actor-critic picks the behaviours")
    p.add_argument("--episode", type=bounded(2**31 - 1, "an episode index", low=0), default=0,
                   help="which evaluation episode (default 0)")
    p.add_argument("--out", type=out_path, required=True, help="output .gif")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")


def cmd_render(a: argparse.Namespace) -> None:
    from introspect.experiments.render import render_episode

    if a.episode < 0:
        raise UsageError(f"--episode must be non-negative, got {a.episode}")
    _emit(render_episode(a.out, a.run, a.behaviours, a.episode), a.json)


def _args_bench(p: argparse.ArgumentParser) -> None:
    p.add_argument("--episodes", type=episodes_arg, default=40, help="episodes per measurement (default 40)")
    p.add_argument("--process-episodes", type=bounded(MAX_EPISODES, "about 110 core-hours", low=0), default=400,
                   help="training episodes of the whole-process measurement (default 400; 0 skips it)")
    from introspect.experiments.presets import PRESETS

    p.add_argument("--sweep-preset", choices=list(PRESETS), default="smoke",
                   help="preset of the sweep measurement: a whole reproduce, its efficiency and physics ratio "
                        "(default smoke)")
    p.add_argument("--sweep-workers", type=bounded(MAX_WORKERS, "one process each"), default=2,
                   help="workers of the sweep measurement (default 2)")
    p.add_argument("--no-sweep", action="store_true", help="skip the sweep measurement")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")


def cmd_bench(a: argparse.Namespace) -> None:
    from introspect.experiments.bench import format_bench, run_bench

    if a.process_episodes < 0:
        raise UsageError(f"--process-episodes must be 0 or positive, got {a.process_episodes}")
    result = run_bench(a.episodes, a.process_episodes, None if a.no_sweep else a.sweep_preset, a.sweep_workers)
    print(json.dumps(result, sort_keys=True) if a.json else format_bench(result))


COMMANDS["expert"] = ("run the hand-coded expert", _args_expert, cmd_expert)
COMMANDS["train-behaviours"] = ("staged behaviour cloning of the reactive behaviours", _args_train_behaviours,
                                cmd_train_behaviours)
COMMANDS["evaluate-behaviours"] = ("the learned heads drive all phases in the fixed order",
                                   _args_evaluate_behaviours, cmd_evaluate_behaviours)
COMMANDS["collect-activations"] = ("record the feature network's activations on driven episodes", _args_collect,
                                   cmd_collect)
COMMANDS["train-vae"] = ("train the VAE on an activation dataset", _args_train_vae, cmd_train_vae)
COMMANDS["tsne"] = ("experiment 1: t-SNE of the latent and how well it separates behaviours", _args_tsne, cmd_tsne)
COMMANDS["train-choreographer"] = ("train the LSTM actor-critic that orders the behaviours (one run)",
                                   _args_train_choreographer, cmd_train_choreographer)
COMMANDS["reproduce"] = ("the whole pipeline, resumable: figures, numbers and report", _args_reproduce,
                         cmd_reproduce)
COMMANDS["report"] = ("rebuild summary.json and the report from finished runs", _args_report, cmd_report)
COMMANDS["render"] = ("a GIF of one evaluation episode", _args_render, cmd_render)
COMMANDS["bench"] = ("throughput against the physics bound", _args_bench, cmd_bench)


_SIGNALLED: list[int] = []  # the signals received while a command ran (an interrupt can surface as another error)


def _on_signal(signum: int, frame) -> None:
    _SIGNALLED.append(signum)
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise Interrupted(signum)


def _install_handlers() -> dict:
    """SIGINT and SIGTERM both stop the command the same way (an exception: temp files are removed,
    ``reproduce`` stops its workers and releases its lock last); returns the previous handlers."""
    old = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            if signal.getsignal(sig) is signal.SIG_IGN:  # e.g. started in the background with SIGINT ignored
                continue
            old[sig] = signal.signal(sig, _on_signal)
        except (ValueError, OSError):  # not the main thread
            pass
    return old


def _fail(command: str, kind: str, message: str, status: int) -> int:
    text = " ".join(str(message).split()) or kind
    sys.stderr.write(f"introspect{' ' + command if command else ''}: {kind}: {text}\n")
    return status


def main(argv: list[str] | None = None) -> int:
    """Run one command. Every failure is one line on stderr: exit 2 for bad input, 1 for a fault of
    the machine or a numerical fault, 130 (143 for SIGTERM) when interrupted; 0 on success."""
    _SIGNALLED.clear()
    old = _install_handlers()
    command = ""
    try:
        parser = build_parser()
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:  # --help (0), or one line of bad arguments (2): said already
            return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
        if args.command is None:
            return _fail("", "error", "choose a command (introspect --help lists them)", 2)
        command = args.command
        _, _, run = COMMANDS[args.command]
        run(args)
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
        for sig, handler in old.items():
            try:
                signal.signal(sig, handler)
            except (ValueError, OSError, TypeError):
                pass
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
