"""Experiment 4 (the monitor) on a Stable-Baselines3 policy: does its internal state tell that an episode fails?

1. train the PPO teacher of ``examples/sb3_internal_states.py`` (the same defaults and seeds: the same
teacher); 2. record its actor MLP's activations on clean episodes and train the project's VAE on them;
3. play greedy episodes at several observation-noise levels (Gaussian, std = level × each observation
dimension's std on the clean recording, added by a seeded ``ObservationWrapper`` before the policy sees
it), recording every step's noisy observation and activations, and each episode's outcome (failure: it
ended before ``--max-episode-steps``, 200 steps, CartPole-v0's limit); 4. read every step with the VAE
(``internal_state_trace``); 5. one table with the monitor's classifier, cross-validated by episode
(``introspect.monitor.predict``): failure at every step (AUROC) per noise level and pooled, and the noise
level (balanced accuracy), from the observation, the activations, the latent means, means + log-variances
and reconstruction error + KL, and the reconstruction error and the KL read as scores: ``OUT/table.md``,
``OUT/results.json``.

    pip install 'introspect[sb3]'
    OMP_NUM_THREADS=1 python examples/sb3_monitor.py --out runs/sb3-monitor

Every hyperparameter is a field of ``Args`` (one flag each: ``--episodes 50``, ``--no-permuted``).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch


def arg(default: Any, help: str) -> Any:
    """An ``Args`` field: its default and the help its flag shows."""
    return dataclasses.field(default=default, metadata={"help": help})


@dataclass
class Args:
    seed: int = arg(0, 'the one seed: teacher, recording, VAE, monitored episodes, noise and folds derive from it')
    env_id: str = arg("CartPole-v1", 'a stock task that needs no extra install')
    out: str = arg("runs/sb3-monitor", 'output folder: table.md, results.json')
    threads: int = arg(1, 'torch threads')
    # the teacher, its recording and its VAE: examples/sb3_internal_states.py's defaults (the same teacher)
    teacher_steps: int = arg(50_000, "PPO teacher's env steps")
    n_steps: int = arg(512, 'PPO rollout length')
    batch_size: int = arg(64, 'PPO minibatch')
    n_epochs: int = arg(10, 'PPO epochs per rollout')
    learning_rate: float = arg(3e-4, 'PPO Adam learning rate')
    eval_episodes: int = arg(5, "greedy evaluation episodes of the teacher, on sb3_internal_states.py's seeds")
    record_episodes: int = arg(50, "clean teacher episodes recorded for the VAE (and the observations' std)")
    layers: str = arg("mlp_extractor.policy_net.0,mlp_extractor.policy_net.2",
                      "recorded layers (post-Tanh), comma-separated")
    vae_epochs: int = arg(30, 'VAE passes over its training split (80/20 split by episode, best validation kept)')
    vae_batch_size: int = arg(128, 'VAE minibatch')
    # the monitored episodes
    noise_levels: str = arg("0,0.05,0.1", "observation-noise levels, × each observation dimension's clean std")
    episodes: int = arg(100, 'greedy monitored episodes per noise level')
    # CartPole-v0's 200, not v1's 500: this teacher (greedy return 200) lets the cart leave the track after
    # 166-237 steps in every episode
    max_episode_steps: int = arg(200, "the step limit of a monitored episode; one that ends before it failed")
    # the table
    folds: int = arg(5, "cross-validation folds, grouped by episode (StratifiedGroupKFold)")
    permuted: bool = arg(True, 'also score each classifier on labels permuted across episodes (--no-permuted: skip)')


def parse_args(argv: list[str] | None = None) -> Args:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    for f in dataclasses.fields(Args):
        flag = "--" + f.name.replace("_", "-")
        if isinstance(f.default, bool):
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=f.default,
                                help=f.metadata["help"])
        else:
            parser.add_argument(flag, type=type(f.default), default=f.default, help=f.metadata["help"])
    return Args(**vars(parser.parse_args(argv)))


def derived_seeds(seed: int, n: int) -> list[int]:
    """``n`` independent seeds from the one seed (SeedSequence), each < 2**31; the first ``k`` of them do not
    depend on ``n``, so the first four are sb3_internal_states.py's teacher, recording, VAE and eval seeds."""
    return [int(s) % (2**31 - 1) for s in np.random.SeedSequence(seed).generate_state(n)]


def evaluate(model, env: gym.Env, seeds: list[int]) -> float:
    """Mean return of greedy episodes on fixed seeds (as sb3_internal_states.py evaluates its teacher)."""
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


class GaussianObservationNoise(gym.ObservationWrapper):
    """Add N(0, std²) to each observation (std per dimension), from its own seeded generator: the policy
    acts on the noisy observation; the env's dynamics and termination stay those of the true state."""

    def __init__(self, env: gym.Env, std: np.ndarray, seed: int) -> None:
        super().__init__(env)
        self.std = np.asarray(std, dtype=np.float64)
        if self.std.shape != env.observation_space.shape or (self.std < 0).any():
            raise ValueError(f"std must be {env.observation_space.shape} non-negative numbers, got {self.std}")
        self._rng = np.random.default_rng(seed)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        noisy = observation + self._rng.normal(0.0, 1.0, size=self.std.shape) * self.std
        return noisy.astype(self.observation_space.dtype)


class SeenObservations:
    """A ``label_fn`` for ``record_sb3_activations``: keeps each observation the policy saw (one per recorded
    row, in order) and labels every row ``label``."""

    def __init__(self, label: int = 0) -> None:
        self.label, self.rows = label, []

    def __call__(self, obs: np.ndarray, info: dict) -> int:
        self.rows.append(np.array(obs, dtype=np.float32, copy=True))
        return self.label

    def array(self) -> np.ndarray:
        return np.stack(self.rows)


def record(teacher, layers: list[str], episodes: int, seed: int, env: gym.Env | None = None,
           label: int = 0) -> dict[str, np.ndarray]:
    """``record_sb3_activations``' arrays, plus ``observations``: what the policy saw at each row."""
    from introspect.introspection.sb3 import record_sb3_activations

    seen = SeenObservations(label)
    data = record_sb3_activations(teacher, layers, episodes=episodes, seed=seed, env=env, label_fn=seen)
    data["observations"] = seen.array()
    if len(data["observations"]) != len(data["activations"]):
        raise RuntimeError(f"{len(data['observations'])} observations for {len(data['activations'])} rows")
    return data


def monitored_episodes(args: Args, teacher, layers: list[str], vae, levels: list[float], obs_std: np.ndarray,
                       seeds: list[int]) -> dict[str, Any]:
    """``args.episodes`` greedy episodes at each noise level, every step read by the VAE: per row the
    observation seen, the activations, the VAE's trace, the episode (numbered across levels) and the level's
    index; per episode its length, whether it failed (ended before ``args.max_episode_steps``) and its level."""
    from introspect.monitor import internal_state_trace

    obs, acts, episode, level, lengths, ep_level = [], [], [], [], [], []
    for k, noise in enumerate(levels):
        env_seed, noise_seed = seeds[2 * k], seeds[2 * k + 1]
        env = GaussianObservationNoise(gym.make(args.env_id, max_episode_steps=args.max_episode_steps),
                                       noise * obs_std, noise_seed)
        data = record(teacher, layers, args.episodes, env_seed, env=env, label=k)
        n = np.bincount(data["episodes"], minlength=args.episodes)
        if not np.allclose(n, data["returns"]):  # CartPole pays 1 a step: a row per step, none lost
            raise RuntimeError("an episode's rows do not match its return")
        obs.append(data["observations"])
        acts.append(data["activations"])
        episode.append(data["episodes"] + k * args.episodes)
        level.append(np.full(len(data["episodes"]), k, dtype=np.int64))
        lengths.append(n)
        ep_level.append(np.full(args.episodes, k, dtype=np.int64))
    acts_all = np.concatenate(acts)
    lengths_all = np.concatenate(lengths)
    return {"observations": np.concatenate(obs), "activations": acts_all,
            "state": internal_state_trace(vae, acts_all), "episode": np.concatenate(episode),
            "level": np.concatenate(level), "lengths": lengths_all,
            "failed": (lengths_all < args.max_episode_steps).astype(np.int64),
            "episode_level": np.concatenate(ep_level)}


def table_inputs(m: dict[str, Any]) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """The classifier's inputs by the name the table gives them (with their widths), and the VAE's two signals
    read as scores (higher: failure, or noisier) — the monitor's inputs and detectors of the Fetch tables."""
    s = m["state"]
    inputs = {
        f"observation ({m['observations'].shape[1]})": m["observations"],
        f"activations ({m['activations'].shape[1]})": m["activations"],
        f"latent means ({s.latent_mean.shape[1]})": s.latent_mean,
        f"means + log-variances ({2 * s.latent_mean.shape[1]})": np.concatenate([s.latent_mean, s.latent_logvar], 1),
        "reconstruction error + KL (2)": np.stack([s.recon_error, s.kl], axis=1),
    }
    detectors = {"reconstruction error, as a score": s.recon_error, "KL, as a score": s.kl}
    return inputs, detectors


def score_table(m: dict[str, Any], levels: list[float], folds: int, seed: int, permuted: bool,
                say=print) -> tuple[list[str], list[str], list, list[str]]:
    """The one table's rows, columns, cells (``introspect.monitor.tasks.Cell``: a ``Score`` or None) and notes.
    Failure columns: every step of one level's episodes (or all levels'), labelled with its episode's outcome;
    a column is scored only where at least ``folds`` episodes failed and ``folds`` did not. Noise: the level
    of every step over all levels, and each detector's AUROC of a noisier level against the first."""
    from threadpoolctl import threadpool_limits

    from introspect.monitor.predict import AUROC, BALANCED_ACCURACY, cross_validated, detector
    from introspect.monitor.tasks import Cell

    inputs, detectors = table_inputs(m)
    episode, level = m["episode"], m["level"]
    failed = m["failed"][episode]  # per row: its episode's outcome
    cells, notes, columns = [], [], []
    with threadpool_limits(limits=1):  # one BLAS thread: more oversubscribe a shared machine's cores
        pools = [(f"failure, noise {v:.2f}", level == k) for k, v in enumerate(levels)]
        pools.append(("failure, levels pooled", np.ones(len(episode), dtype=bool)))
        for column, rows in pools:
            columns.append(column)
            y, groups = failed[rows], episode[rows]
            fewest = min(len(np.unique(groups[y == c])) for c in (0, 1))
            if fewest < folds:
                notes.append(f"{column}: not scored, fewer than {folds} failing or {folds} succeeding episodes")
                cells += [Cell(name, column, None) for name in (*inputs, *detectors)]
                continue
            t = time.perf_counter()
            for name, x in inputs.items():
                cells.append(Cell(name, column, cross_validated(x[rows], y, groups, AUROC, folds, seed, permuted)))
            for name, score in detectors.items():
                cells.append(Cell(name, column, detector(score[rows], y, groups, folds, seed)))
            say(f"  {column}: {time.perf_counter() - t:.0f} s")
        t = time.perf_counter()
        column = f"noise level ({len(levels)} levels)"
        columns.append(column)
        for name, x in inputs.items():
            cells.append(Cell(name, column, cross_validated(x, level, episode, BALANCED_ACCURACY, folds, seed,
                                                            permuted)))
        for k in range(1, len(levels)):
            column = f"{levels[k]:.2f} vs {levels[0]:.2f} (AUROC)"
            columns.append(column)
            pair = np.isin(level, (0, k))
            for name, score in detectors.items():
                cells.append(Cell(name, column, detector(score[pair], (level[pair] == k).astype(np.int64),
                                                         episode[pair], folds, seed)))
        say(f"  noise level: {time.perf_counter() - t:.0f} s")
    return [*inputs, *detectors], columns, cells, notes


def table_markdown(rows: list[str], columns: list[str], cells: list, notes: list[str], heading: str) -> str:
    """The table as Markdown, each cell as the monitor's tables write it (``introspect.monitor.tables``), and
    a last row with each column's chance level."""
    from introspect.monitor.predict import MAX_ITER
    from introspect.monitor.tables import METRIC_NAMES, cell_text

    at = {(c.row, c.column): c.score for c in cells}
    lines = [heading, "", "| input | " + " | ".join(columns) + " |", "|---|" + "---|" * len(columns)]
    for r in rows:
        lines.append(f"| {r} | " + " | ".join(cell_text(at.get((r, c))) for c in columns) + " |")
    chance = []
    for c in columns:
        scored = [at[(r, c)] for r in rows if at.get((r, c)) is not None]
        chance.append(f"{scored[0].chance:.2f} ({METRIC_NAMES[scored[0].metric]})" if scored else "—")
    lines.append("| *chance* | " + " | ".join(chance) + " |")
    lines += ["", "Failure columns: AUROC of \"this episode will fail\" at every step (failure the positive class). "
              "Noise level: balanced accuracy over the levels, every step of every level. Columns marked AUROC: "
              "the score read as it is, a noisier level against the first. A cell: mean over the test folds "
              "[95 % t-interval over the folds] (perm.: the same classifier on labels permuted across episodes, "
              "on the same folds)."]
    if any(s is not None and s.unconverged for s in at.values()):
        lines += ["", f"\\* some of the cell's fits stopped at {MAX_ITER} iterations before converging."]
    lines += ["", *[n[0].upper() + n[1:] + "." for n in notes]] if notes else []
    return "\n".join(lines) + "\n"


def main(args: Args) -> dict[str, Any]:
    """Run it all, write ``OUT/table.md`` and ``OUT/results.json``; returns what was measured (the monitored
    arrays under ``"monitored"``, the cells, the counts)."""
    from stable_baselines3 import PPO

    from introspect.fileio import atomic_write_json, atomic_write_text
    from introspect.introspection import VAEConfig, load_vae, split_by_episode, train_vae, vae_health
    from introspect.monitor.predict import CI_LEVEL, MAX_ITER

    start = time.perf_counter()
    torch.set_num_threads(args.threads)
    levels = [float(v) for v in args.noise_levels.split(",")]
    if levels != sorted(set(levels)) or levels[0] < 0:
        raise ValueError(f"--noise-levels must be increasing non-negative numbers, got {args.noise_levels}")
    # the first four: sb3_internal_states.py's teacher, recording, VAE and evaluation seeds; then, per level,
    # the monitored episodes' env seed and noise seed
    teacher_seed, record_seed, vae_seed, eval_seed, *monitor_seeds = derived_seeds(args.seed, 4 + 2 * len(levels))
    eval_seeds = derived_seeds(eval_seed, args.eval_episodes)
    layers = args.layers.split(",")

    teacher = PPO("MlpPolicy", args.env_id, n_steps=args.n_steps, batch_size=args.batch_size, n_epochs=args.n_epochs,
                  learning_rate=args.learning_rate, seed=teacher_seed, device="cpu")
    teacher.learn(args.teacher_steps)
    teacher_return = evaluate(teacher, gym.make(args.env_id), eval_seeds)
    print(f"teacher: {args.teacher_steps} steps, greedy eval return {teacher_return:.1f} "
          f"({time.perf_counter() - start:.0f} s)")

    clean = record(teacher, layers, args.record_episodes, record_seed)
    obs_std = clean["observations"].std(axis=0).astype(np.float64)
    print(f"recorded {len(clean['activations'])} rows × {clean['activations'].shape[1]} activations from "
          f"{args.record_episodes} clean episodes (mean return {clean['returns'].mean():.1f}); observation std "
          + ", ".join(f"{s:.3f}" for s in obs_std))
    vae_config = VAEConfig(epochs=args.vae_epochs, batch_size=args.vae_batch_size, seed=vae_seed)
    state, history = train_vae(clean["activations"], clean["episodes"], vae_config)
    vae = load_vae(state)
    _, val = split_by_episode(clean["episodes"], vae_config.val_fraction, vae_config.seed)
    health = vae_health(vae, clean["activations"][val])  # on the validation episodes, unseen in training
    print(f"VAE health (validation split): {health.active_units} of {health.latent} active units, "
          f"reconstruction R² {health.recon_r2:.3f}, KL {health.kl_total:.1f} nats"
          + (" — COLLAPSED" if health.collapsed else ""))

    t = time.perf_counter()
    m = monitored_episodes(args, teacher, layers, vae, levels, obs_std, monitor_seeds)
    counts = []
    for k, noise in enumerate(levels):
        mine = m["episode_level"] == k
        counts.append({"noise": noise, "episodes": int(mine.sum()), "failed": int(m["failed"][mine].sum()),
                       "rows": int((m["level"] == k).sum()), "mean_length": round(float(m["lengths"][mine].mean()), 2)})
        too_few = "" if min(counts[-1]["failed"], counts[-1]["episodes"] - counts[-1]["failed"]) >= args.folds else \
            f" — fewer than {args.folds} failing or succeeding episodes: its failure column is not scored"
        print(f"noise {noise:.2f}: {counts[-1]['failed']} of {counts[-1]['episodes']} episodes failed (ended before "
              f"{args.max_episode_steps} steps), mean length {counts[-1]['mean_length']:.1f}, "
              f"{counts[-1]['rows']} rows{too_few}")
    print(f"monitored {len(m['lengths'])} episodes, {len(m['episode'])} rows ({time.perf_counter() - t:.0f} s)")

    t = time.perf_counter()
    print(f"cross-validating ({args.folds} folds grouped by episode{', with the permuted control' * args.permuted})")
    rows, columns, cells, notes = score_table(m, levels, args.folds, args.seed, args.permuted)
    print(f"table: {time.perf_counter() - t:.0f} s")

    wall = time.perf_counter() - start
    heading = (f"#### Will this episode fail? Which noise level? — SB3 PPO on {args.env_id}: "
               + "; ".join(f"noise {c['noise']:.2f}, {c['episodes']} episodes, {c['failed']} failed" for c in counts))
    table = table_markdown(rows, columns, cells, notes, heading)
    classifier = (f"StandardScaler + LogisticRegression(class_weight='balanced', max_iter={MAX_ITER}, "
                  f"random_state={args.seed})")
    results = {
        "args": dataclasses.asdict(args), "levels": levels,
        "seeds": {"teacher": teacher_seed, "record": record_seed, "vae": vae_seed, "eval": eval_seed,
                  "monitor": monitor_seeds},
        "teacher_eval_return": teacher_return,
        "recording": {"rows": int(len(clean["activations"])), "episodes": args.record_episodes,
                      "mean_return": float(clean["returns"].mean()), "observation_std": obs_std.tolist()},
        "vae_health": health.to_json(), "vae_best_epoch": min(history, key=lambda h: h.val_loss).epoch,
        "counts": counts, "lengths": {f"{v:.2f}": m["lengths"][m["episode_level"] == k].tolist()
                                      for k, v in enumerate(levels)},
        "table": {"rows": rows, "columns": columns, "cells": [c.to_json() for c in cells], "notes": notes,
                  "folds": args.folds, "grouped_by": "episode (StratifiedGroupKFold, shuffled, seed "
                  f"{args.seed})", "classifier": classifier, "ci": f"{CI_LEVEL:.0%} t-interval over the folds",
                  "permuted": args.permuted},
        "wall_seconds": round(wall, 1),
    }
    out = Path(args.out)
    atomic_write_text(out / "table.md", table)
    atomic_write_json(out / "results.json", results)
    print(table)
    print(f"wall time {wall:.0f} s; wrote {out / 'table.md'} and {out / 'results.json'}")
    return {"out": out, "levels": levels, "counts": counts, "rows": rows, "columns": columns, "cells": cells,
            "monitored": m, "teacher": teacher, "health": health}


if __name__ == "__main__":
    main(parse_args())
