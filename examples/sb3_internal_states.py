"""Internal states for a Stable-Baselines3 learner, end to end, on a stock Gymnasium task.

1. train a PPO teacher; 2. record its actor MLP's activations; 3. train the project's VAE on them and
print its health; 4. train fresh PPO learners over several seeds: on the plain observation (``none``),
with the teacher's internal state appended (``means``: the VAE's latent means, via
``InternalStateObservation``) and with the scaling control (``scaled``: the teacher's standardised
activations, no VAE); 5. report the evaluation curves with bootstrap CIs and Welch's test
(``introspect.experiments.analysis.stats``): ``OUT/curves.png``, ``OUT/results.md``, ``OUT/results.json``.

    pip install 'introspect[sb3]'
    OMP_NUM_THREADS=1 python examples/sb3_internal_states.py --out runs/sb3-example

Every hyperparameter is a field of ``Args`` (one flag each: ``--learner-steps 10000``).
"""

from __future__ import annotations

import argparse
import dataclasses
import io
import time
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch


def arg(default: Any, help: str) -> Any:
    """An ``Args`` field: its default and the help its flag shows."""
    return dataclasses.field(default=default, metadata={"help": help})


@dataclass
class Args:
    seed: int = arg(0, 'the one seed: teacher, recording, VAE, learners and evaluation seeds all derive from it')
    env_id: str = arg("CartPole-v1", 'a stock task that needs no extra install (LunarLander needs box2d)')
    out: str = arg("runs/sb3-example", 'output folder: curves.png, results.md, results.json, activations.npz, vae.pt')
    threads: int = arg(1, 'torch threads (1, as in the measured run of docs/sb3-example.md)')
    teacher_steps: int = arg(50_000, "PPO teacher's env steps")
    record_episodes: int = arg(50, 'teacher episodes recorded for the VAE')
    layers: str = arg("mlp_extractor.policy_net.0,mlp_extractor.policy_net.2",
                      "recorded layers (post-Tanh), comma-separated")
    vae_epochs: int = arg(30, 'VAE passes over its training split (80/20 split by episode, best validation kept)')
    vae_batch_size: int = arg(128, 'VAE minibatch')
    variants: str = arg("none,means,scaled", "learners: none = plain obs; means = obs ⊕ VAE means; scaled = obs ⊕ "
                        "standardised activations")
    learner_seeds: int = arg(5, 'learners per variant')
    learner_steps: int = arg(25_000, 'env steps per learner')
    n_steps: int = arg(512, 'PPO rollout length (teacher and learners)')
    batch_size: int = arg(64, 'PPO minibatch')
    n_epochs: int = arg(10, 'PPO epochs per rollout')
    learning_rate: float = arg(3e-4, 'PPO Adam learning rate')
    eval_every: int = arg(2_500, 'env steps between evaluations of a learner (and one before training)')
    eval_episodes: int = arg(5, 'greedy evaluation episodes, on fixed seeds shared by every learner')
    bootstrap_resamples: int = arg(10_000, 'resamples of every bootstrap CI')


def parse_args() -> Args:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    for f in dataclasses.fields(Args):
        parser.add_argument("--" + f.name.replace("_", "-"), type=type(f.default), default=f.default,
                            help=f.metadata["help"])
    return Args(**vars(parser.parse_args()))


def derived_seeds(seed: int, n: int) -> list[int]:
    """``n`` independent seeds from the one seed (SeedSequence), each < 2**31."""
    return [int(s) % (2**31 - 1) for s in np.random.SeedSequence(seed).generate_state(n)]


def make_env(args: Args, variant: str, teacher, vae) -> gym.Env:
    from introspect.introspection.sb3 import InternalStateObservation

    env = gym.make(args.env_id)
    if variant == "none":
        return env
    return InternalStateObservation(env, teacher, vae, variant=variant, layers=args.layers.split(","))


def evaluate(model, env: gym.Env, seeds: list[int]) -> float:
    """Mean return of greedy episodes on fixed seeds."""
    total = 0.0
    for s in seeds:
        obs, _ = env.reset(seed=s)
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, term, trunc, _ = env.step(action)
            total += float(reward)
            done = term or trunc
    return total / len(seeds)


def train_learner(args: Args, variant: str, seed: int, eval_seeds: list[int], teacher, vae) -> list[float]:
    """A fresh PPO on ``variant``'s observations; its evaluation returns at 0, eval_every, 2·eval_every, ..."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback

    eval_env = make_env(args, variant, teacher, vae)
    model = PPO("MlpPolicy", make_env(args, variant, teacher, vae), n_steps=args.n_steps, batch_size=args.batch_size,
                n_epochs=args.n_epochs, learning_rate=args.learning_rate, seed=seed, device="cpu")
    curve = [evaluate(model, eval_env, eval_seeds)]

    class Evaluate(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % args.eval_every == 0:
                curve.append(evaluate(model, eval_env, eval_seeds))
            return True

    model.learn(args.learner_steps, callback=Evaluate())
    return curve


def report(args: Args, steps: np.ndarray, curves: dict[str, np.ndarray], header: dict) -> tuple[str, dict]:
    """The Markdown table and the JSON summary: per variant, mean evaluation return over training and final,
    with bootstrap 95 % CIs over seeds; each pair of variants, the difference (bootstrap CI) and Welch's p."""
    from introspect.experiments.analysis.stats import bootstrap_ci, bootstrap_diff_ci, welch

    B = args.bootstrap_resamples
    metrics = {v: {"mean over training": c.mean(axis=1), "final": c[:, -1]} for v, c in curves.items()}
    names = {"none": "plain observation", "means": "obs ⊕ internal state (VAE means)",
             "means_logvar": "obs ⊕ means ⊕ log-variances", "sample": "obs ⊕ latent sample",
             "scaled": "control: obs ⊕ standardised activations (no VAE)"}
    lines = ["| variant | seeds | mean eval return over training [95 % CI] | final eval return [95 % CI] |",
             "|---|---|---|---|"]
    summary: dict = {"header": header, "steps": steps.tolist(), "variants": {}, "comparisons": []}
    for v, m in metrics.items():
        cells, block = [], {}
        for key, x in m.items():
            lo, hi = bootstrap_ci(x, n_resamples=B, seed=args.seed)
            cells.append(f"{x.mean():.1f} [{lo:.1f}, {hi:.1f}]")
            block[key] = {"mean": float(x.mean()), "ci": [lo, hi], "per_seed": x.tolist()}
        summary["variants"][v] = {**block, "curve": curves[v].tolist()}
        lines.append(f"| {names.get(v, v)} (`{v}`) | {len(m['final'])} | {cells[0]} | {cells[1]} |")
    lines += ["", "| comparison | Δ mean over training [95 % CI], Welch p | Δ final [95 % CI], Welch p |",
              "|---|---|---|"]
    # each variant against the plain observation, and the internal state against the scaling control
    pairs = [(a, "none") for a in curves if a != "none" and "none" in curves]
    pairs += [(a, "scaled") for a in curves if a not in ("none", "scaled") and "scaled" in curves]
    for a, b in pairs:
        cells, block = [], {"a": a, "b": b}
        for key in ("mean over training", "final"):
            x, y = metrics[a][key], metrics[b][key]
            lo, hi = bootstrap_diff_ci(x, y, n_resamples=B, seed=args.seed)
            p = welch(x, y)["p"]
            cells.append(f"{x.mean() - y.mean():+.1f} [{lo:+.1f}, {hi:+.1f}], p = {p:.2g}")
            block[key] = {"diff": float(x.mean() - y.mean()), "ci": [lo, hi], "welch_p": p}
        summary["comparisons"].append(block)
        lines.append(f"| `{a}` − `{b}` | {cells[0]} | {cells[1]} |")
    return "\n".join(lines) + "\n", summary


def plot(args: Args, steps: np.ndarray, curves: dict[str, np.ndarray]) -> bytes:
    """The mean evaluation curve per variant with its per-point bootstrap 95 % CI band, as PNG bytes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from introspect.experiments.analysis.stats import bootstrap_ci

    fig, ax = plt.subplots(figsize=(7, 4.2))
    for v, c in curves.items():
        ci = np.array([bootstrap_ci(c[:, j], n_resamples=args.bootstrap_resamples, seed=args.seed)
                       for j in range(c.shape[1])])
        (line,) = ax.plot(steps, c.mean(axis=0), label=f"{v} ({c.shape[0]} seeds)")
        ax.fill_between(steps, ci[:, 0], ci[:, 1], alpha=0.2, color=line.get_color())
    ax.set_xlabel("learner env steps")
    ax.set_ylabel(f"greedy eval return ({args.eval_episodes} episodes)")
    ax.set_title(f"PPO on {args.env_id}: with and without the teacher's internal state")
    ax.legend()
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def main(args: Args) -> None:
    from stable_baselines3 import PPO

    from introspect.fileio import (
        atomic_savez,
        atomic_torch_save,
        atomic_write_bytes,
        atomic_write_json,
        atomic_write_text,
    )
    from introspect.introspection import VAEConfig, load_vae, train_vae, vae_health
    from introspect.introspection.sb3 import record_sb3_activations
    from introspect.introspection.vae_training import split_by_episode

    start = time.perf_counter()
    torch.set_num_threads(args.threads)
    teacher_seed, record_seed, vae_seed, eval_seed, *learner_seeds = derived_seeds(args.seed, 4 + args.learner_seeds)
    eval_seeds = derived_seeds(eval_seed, args.eval_episodes)
    layers = args.layers.split(",")

    teacher = PPO("MlpPolicy", args.env_id, n_steps=args.n_steps, batch_size=args.batch_size, n_epochs=args.n_epochs,
                  learning_rate=args.learning_rate, seed=teacher_seed, device="cpu")
    teacher.learn(args.teacher_steps)
    teacher_return = evaluate(teacher, gym.make(args.env_id), eval_seeds)
    print(f"teacher: {args.teacher_steps} steps, greedy eval return {teacher_return:.1f} "
          f"({time.perf_counter() - start:.0f} s)")

    data = record_sb3_activations(teacher, layers, episodes=args.record_episodes, seed=record_seed)
    print(f"recorded {len(data['activations'])} rows × {data['activations'].shape[1]} activations "
          f"from {args.record_episodes} episodes (mean return {data['returns'].mean():.1f})")
    vae_config = VAEConfig(epochs=args.vae_epochs, batch_size=args.vae_batch_size, seed=vae_seed)
    state, history = train_vae(data["activations"], data["episodes"], vae_config)
    vae = load_vae(state)
    _, val = split_by_episode(data["episodes"], vae_config.val_fraction, vae_config.seed)
    health = vae_health(vae, data["activations"][val])  # on the validation episodes, unseen in training
    print(f"VAE health (validation split): {health.active_units} of {health.latent} active units, "
          f"reconstruction R² {health.recon_r2:.3f}, KL {health.kl_total:.1f} nats"
          + (" — COLLAPSED" if health.collapsed else ""))

    variants = args.variants.split(",")
    curves: dict[str, np.ndarray] = {}
    for v in variants:
        runs = []
        for i, s in enumerate(learner_seeds):
            t = time.perf_counter()
            runs.append(train_learner(args, v, s, eval_seeds, teacher, vae))
            print(f"learner {v} seed {i}: final eval return {runs[-1][-1]:.1f} ({time.perf_counter() - t:.0f} s)")
        curves[v] = np.array(runs)
    steps = np.arange(curves[variants[0]].shape[1]) * args.eval_every

    wall = time.perf_counter() - start
    header = {"args": dataclasses.asdict(args), "teacher_eval_return": teacher_return,
              "recorded_rows": int(len(data["activations"])), "recording_mean_return": float(data["returns"].mean()),
              "vae_health": {"active_units": health.active_units, "latent": health.latent, "recon_r2": health.recon_r2,
                             "kl_total": health.kl_total, "collapsed": health.collapsed},
              "vae_best_epoch": min(history, key=lambda h: h.val_loss).epoch, "wall_seconds": round(wall, 1)}
    table, summary = report(args, steps, curves, header)
    from pathlib import Path

    out = Path(args.out)
    atomic_write_bytes(out / "curves.png", plot(args, steps, curves))
    atomic_write_text(out / "results.md", table)
    atomic_write_json(out / "results.json", summary)
    atomic_torch_save(out / "vae.pt", state)
    atomic_savez(out / "activations.npz", **data)  # the keys of an activation dataset
    print(table)
    print(f"wall time {wall:.0f} s; wrote {out}/curves.png, results.md, results.json, vae.pt, activations.npz")


if __name__ == "__main__":
    main(parse_args())
