"""The command line: thin. Each command parses, validates, then calls one library function.

Bad input exits 2 with one line on stderr and writes nothing.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Callable

from introspect.errors import NumericalFault, UsageError


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse prints the whole usage)
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


# ---------------------------------------------------------------- validators
def count(text: str) -> int:
    """A positive integer."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def seed_arg(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer seed, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer seed, got {value}")
    return value


def noise_arg(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a noise level in [0, 1], got {text!r}") from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"noise level must be in [0, 1], got {value}")
    return value


def existing_file(text: str) -> Path:
    p = Path(text)
    if not p.is_file():
        raise argparse.ArgumentTypeError(f"file not found: {text}")
    return p


def existing_dir(text: str) -> Path:
    p = Path(text)
    if not p.exists():
        raise argparse.ArgumentTypeError(f"not found: {text}")
    return p


def _emit(result: dict[str, Any], as_json: bool) -> None:
    if as_json:
        print(json.dumps(result, sort_keys=True))
    else:
        for key, value in result.items():
            print(f"{key}: {value}")


# ---------------------------------------------------------------- commands
def cmd_expert(a: argparse.Namespace) -> None:
    from introspect.env.expert import evaluate_expert

    _emit(evaluate_expert(a.episodes, a.seed, a.noise, progress=not a.json), a.json)


# name -> (help, add_arguments, run); filled below, in the order `--help` lists them.
COMMANDS: dict[str, tuple[str, Callable[[argparse.ArgumentParser], None], Callable[[argparse.Namespace], None]]] = {}


def _args_expert(p: argparse.ArgumentParser) -> None:
    p.add_argument("--episodes", type=count, default=100, help="episodes to run (default 100)")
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


def _args_train_behaviours(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, required=True, help="output folder (resumed if it holds the same run)")
    p.add_argument("--noise", type=noise_arg, default=0.0,
                   help="observation noise on the learner's input (default 0; not part of the paper's protocol: "
                        "the reference clones noise-free and experiment 3 uses those behaviours)")
    p.add_argument("--seed", type=seed_arg, default=0, help="run seed (default 0)")
    p.add_argument("--episodes", type=int, nargs=3, metavar=("A", "G", "R"), default=[2500, 2000, 3000],
                   help="episodes of the approach, grasp and retract stages (default 2500 2000 3000); "
                        "with --init a 0 skips that stage")
    p.add_argument("--init", type=existing_dir, default=None,
                   help="continue from these trained behaviours instead of a fresh network")
    p.add_argument("--checkpoint-every", type=count, default=250, help="episodes between checkpoints (default 250)")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")


def cmd_train_behaviours(a: argparse.Namespace) -> None:
    from introspect.behaviours.cloning import CloningConfig, train_behaviours

    cfg = CloningConfig(episodes=tuple(a.episodes), noise=a.noise, seed=a.seed,
                        init=str(a.init) if a.init else None, checkpoint_every=a.checkpoint_every)
    _emit(train_behaviours(cfg, a.out, progress=not a.json), a.json)


def _args_evaluate_behaviours(p: argparse.ArgumentParser) -> None:
    p.add_argument("--behaviours", type=existing_dir, default=None,
                   help="folder (or .pt file) of trained behaviours (default: the shipped, noise-free ones)")
    p.add_argument("--episodes", type=count, default=100, help="episodes (default 100)")
    p.add_argument("--seed", type=seed_arg, default=123, help="evaluation seed (default 123)")
    p.add_argument("--noise", type=noise_arg, default=0.0, help="observation noise level in [0, 1]")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")


def cmd_evaluate_behaviours(a: argparse.Namespace) -> None:
    from introspect.behaviours.driver import evaluate_behaviours
    from introspect.behaviours.io import load_behaviours

    net = load_behaviours(a.behaviours)
    _emit(evaluate_behaviours(net, a.episodes, a.seed, a.noise, progress=not a.json), a.json)


def _args_train_choreographer(p: argparse.ArgumentParser) -> None:
    from introspect.choreographer import VARIANTS

    p.add_argument("--out", type=Path, required=True, help="run folder (resumed if it holds the same run)")
    p.add_argument("--variant", required=True, help=f"actor-critic input: {' | '.join(VARIANTS)}")
    p.add_argument("--behaviours", type=existing_dir, default=None, help="trained behaviours (default: shipped)")
    p.add_argument("--vae", type=existing_file, default=None, help="trained VAE (required by internal-state variants)")
    p.add_argument("--episodes", type=count, default=2000, help="training episodes (default 2000)")
    p.add_argument("--eval-every", type=count, default=100, help="episodes between evaluations (default 100)")
    p.add_argument("--eval-episodes", type=count, default=100, help="episodes per evaluation (default 100)")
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
    from introspect.pipeline_api import run_choreographer

    _emit(run_choreographer(
        out=a.out, variant=a.variant, behaviours=a.behaviours, vae=a.vae, episodes=a.episodes,
        eval_every=a.eval_every, eval_episodes=a.eval_episodes, seed=a.seed, noise=a.noise,
        action_selection=a.action_selection, entropy_coef=a.entropy_coef, init=a.init,
        timeout_decisions=a.timeout_decisions, progress=not a.json), a.json)


def _args_collect(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, required=True, help="output .npz file")
    p.add_argument("--behaviours", type=existing_dir, default=None, help="trained behaviours (default: shipped)")
    p.add_argument("--episodes", type=count, default=2000, help="recorded episodes (default 2000, the paper's)")
    p.add_argument("--noise", type=noise_arg, default=0.0, help="observation noise level in [0, 1]")
    p.add_argument("--seed", type=seed_arg, default=0, help="run seed (default 0)")
    p.add_argument("--point", choices=["post", "pre"], default="post",
                   help="record after the ELU (default, what the encoder reads) or before it")
    p.add_argument("--driver", choices=["behaviours", "expert"], default="behaviours",
                   help="who drives the recorded episodes: the learned heads in the fixed order, sampled "
                        "(default, the reference's code) or the expert (the paper's text)")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")


def cmd_collect(a: argparse.Namespace) -> None:
    from introspect.behaviours.io import load_behaviours
    from introspect.introspection.jobs import collect_activations

    if a.out.exists():
        raise UsageError(f"{a.out} exists; remove it or choose another --out")
    net = load_behaviours(a.behaviours)
    _emit(collect_activations(net, a.out, a.episodes, a.noise, a.seed, a.point, driver=a.driver,
                              progress=not a.json), a.json)


def _args_train_vae(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", type=existing_file, required=True, help="activation dataset (.npz)")
    p.add_argument("--out", type=Path, required=True, help="output state dict (.pt); losses go to the .csv beside it")
    p.add_argument("--epochs", type=count, default=100, help="epochs (default 100)")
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
    p.add_argument("--out", type=Path, required=True, help="output PNG (scores go to the .json beside it)")
    p.add_argument("--seed", type=seed_arg, default=0, help="the VAE's --seed (same validation split; default 0)")
    p.add_argument("--max-points", type=count, default=3000, help="points embedded by t-SNE (default 3000)")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")


def cmd_tsne(a: argparse.Namespace) -> None:
    from introspect.introspection.jobs import tsne_job

    _emit(tsne_job(a.data, a.vae, a.out, a.seed, a.max_points), a.json)


def _args_reproduce(p: argparse.ArgumentParser) -> None:
    from introspect.experiments.presets import PRESETS

    p.add_argument("--preset", choices=list(PRESETS), default="quick", help="sizes of every stage (default quick)")
    p.add_argument("--out", type=Path, default=None, help="run folder (default runs/PRESET); resumed if it exists")
    p.add_argument("--workers", type=count, default=None, help="parallel runs (default: number of cores)")
    p.add_argument("--backend", choices=["local", "ray"], default="local", help="local process pool or a Ray cluster")
    p.add_argument("--ray-address", default=None, help="address of a running Ray cluster (default: start one here)")
    p.add_argument("--seeds", type=count, default=None, help="override: experiment-2 seeds")
    p.add_argument("--episodes", type=count, default=None, help="override: choreographer training episodes")
    p.add_argument("--eval-episodes", type=count, default=None, help="override: episodes per evaluation")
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
    p.add_argument("--episode", type=int, default=0, help="which evaluation episode (default 0)")
    p.add_argument("--out", type=Path, required=True, help="output .gif")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")


def cmd_render(a: argparse.Namespace) -> None:
    from introspect.experiments.render import render_episode

    if a.episode < 0:
        raise UsageError(f"--episode must be non-negative, got {a.episode}")
    _emit(render_episode(a.out, a.run, a.behaviours, a.episode), a.json)


def _args_bench(p: argparse.ArgumentParser) -> None:
    p.add_argument("--episodes", type=count, default=40, help="episodes per measurement (default 40)")
    p.add_argument("--process-episodes", type=int, default=400,
                   help="training episodes of the whole-process measurement (default 400; 0 skips it)")
    from introspect.experiments.presets import PRESETS

    p.add_argument("--sweep-preset", choices=list(PRESETS), default="smoke",
                   help="preset of the sweep measurement: a whole reproduce, its efficiency and physics ratio "
                        "(default smoke)")
    p.add_argument("--sweep-workers", type=count, default=2, help="workers of the sweep measurement (default 2)")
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


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    _, _, run = COMMANDS[args.command]
    try:
        run(args)
    except UsageError as exc:
        sys.stderr.write(f"introspect {args.command}: error: {exc}\n")
        return 2
    except NumericalFault as exc:
        sys.stderr.write(f"introspect {args.command}: failed: {exc}\n")
        return 1
    except KeyboardInterrupt:
        sys.stderr.write(f"introspect {args.command}: interrupted; run the same command again to resume\n")
        return 130
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
