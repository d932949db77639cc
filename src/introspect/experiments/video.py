"""``introspect render``: a GIF of one evaluation episode, with phase and chosen behaviour on each frame.

The same episode runner as everywhere else; an ``on_step`` observer grabs the
offscreen frame (MuJoCo EGL works on CPU-only machines).
"""

from __future__ import annotations

import contextlib
import gc
import io
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from PIL import Image, ImageDraw

from introspect.behaviours.driver import HeadsDriver
from introspect.behaviours.io import load_behaviours
from introspect.behaviours.networks import FrozenPolicy
from introspect.choreographer.config import read_run_config
from introspect.choreographer.train import ChoreographerDriver
from introspect.choreographer.trained import trained_driver
from introspect.env.options import EnvOptions, check_behaviours_env
from introspect.env.runner import BEHAVIOURS, HOLD, PHASES, EpisodeRunner, StepRecord, make_env
from introspect.env.seeds import EVAL_SEED, EVAL_STREAM, EpisodeSeed
from introspect.errors import UsageError
from introspect.experiments.config import RenderConfig
from introspect.fileio import atomic_write_bytes, claim_outputs, protect_inputs
from introspect.machine import renderer_missing
from introspect.rundir import CONFIG_FILE, MODEL_FILE


def render_episode(out: str | Path, run_dir: str | Path | None = None, behaviours: str | Path | None = None,
                   config: RenderConfig | None = None) -> dict[str, str | int | bool]:
    """Render one evaluation episode; the choreographer of ``run_dir`` picks behaviours if given."""
    config = config or RenderConfig()
    config.validate()
    episode, size = config.episode, config.size
    out = Path(out)
    if out.suffix.lower() != ".gif":
        raise UsageError(f"--out must be a .gif file, got {out}")
    inputs = {"behaviours": behaviours}
    if run_dir is not None:
        inputs.update({"run config": Path(run_dir) / CONFIG_FILE, "run model": Path(run_dir) / MODEL_FILE})
    claim_outputs({"GIF": out}, inputs)  # before any work: not a folder or a device, writable
    torch.set_num_threads(1)
    run = None
    if run_dir is not None:
        if not Path(run_dir).is_dir():
            raise UsageError(f"--run {run_dir} is not a folder")
        _check_is_a_run(Path(run_dir))
        run = read_run_config(run_dir)  # before the behaviours load: a bad config is refused first
    policy = FrozenPolicy(load_behaviours(behaviours))
    driver: ChoreographerDriver | HeadsDriver
    if run is not None and run_dir is not None:
        driver, title = trained_driver(Path(run_dir), run, policy), f"choreographer: {run.variant}"
    else:
        driver, title = HeadsDriver(policy), "fixed order"
    env_options = policy.env  # a run plays where it was trained; the heads alone, where they were cloned
    if run is not None:
        env_options = EnvOptions.of(run)
        check_behaviours_env(policy.env, env_options, run.cross_env)
    env = make_env(env_options, render_mode="rgb_array", width=size[0], height=size[1])
    _open_renderer(env)
    runner = EpisodeRunner(env, run.noise if run is not None else 0.0, policy.approach_input_offset)
    frames: list[Image.Image] = []

    def grab(rec: StepRecord) -> None:
        img = Image.fromarray(np.asarray(env.render()))
        draw = ImageDraw.Draw(img)
        behaviour = BEHAVIOURS[driver.behaviour] if rec.phase < HOLD else "-"
        draw.rectangle([0, 0, size[0], 30], fill=(0, 0, 0))
        draw.text((4, 2), f"{title}  step {rec.step:2d}", fill=(255, 255, 255))
        draw.text((4, 16), f"phase: {PHASES[rec.phase]}   behaviour: {behaviour}", fill=(255, 255, 0))
        frames.append(img.convert("P", palette=Image.Palette.ADAPTIVE))

    result = runner.run(driver, EpisodeSeed.derive(EVAL_SEED, episode, EVAL_STREAM), on_step=grab)
    env.close()
    buf = io.BytesIO()
    frames[0].save(buf, format="GIF", save_all=True, append_images=frames[1:], duration=80, loop=0)
    with protect_inputs(inputs):
        atomic_write_bytes(out, buf.getvalue())
    return {"out": str(out), "frames": len(frames), "success": bool(result.success)}


def _open_renderer(env: gym.Env) -> None:
    """Render one frame, so that a renderer this machine cannot open is one line (UsageError naming what is
    missing) before the episode runs. The GL libraries' own warnings, and the complaints of a viewer that
    failed half-built as it is collected, say nothing more: they are dropped."""
    env.reset(seed=0)
    message = None
    hook, sys.unraisablehook = sys.unraisablehook, lambda _: None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                env.render()
            except Exception as exc:  # noqa: BLE001 - GL libraries raise their own (NullFunctionError...)
                message = renderer_missing(exc)
        if message is not None:  # out of the except block: the half-built viewer is freed here
            with contextlib.suppress(Exception):
                env.close()
            gc.collect()
    finally:
        sys.unraisablehook = hook
    if message is not None:
        raise UsageError(message)


def _check_is_a_run(folder: Path) -> None:
    """A folder without a run's config.json, but with run folders inside (a variant's ``seed_*``): name them."""
    if (folder / CONFIG_FILE).exists():
        return
    runs = sorted(p.name for p in folder.iterdir() if p.is_dir() and (p / CONFIG_FILE).is_file())
    if runs:
        shown = ", ".join(runs[:5]) + (f", ... ({len(runs)} in all)" if len(runs) > 5 else "")
        raise UsageError(f"--run {folder} is not a run folder but holds runs: {shown}; give one of them, e.g. "
                         f"--run {folder / runs[0]}")
