"""Experiment 1 (protocol §6): t-SNE of a VAE's validation latent means, and how well the behaviours separate
in them against the raw activations. One job, one figure and its scores, written atomically.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from introspect.errors import UsageError
from introspect.fileio import (
    atomic_write_json,
    claim_outputs,
    protect_inputs,
)
from introspect.introspection.config import MIN_TSNE_POINTS, VAE_DEFAULTS, TsneConfig
from introspect.introspection.dataset import ActivationDataset, load_dataset
from introspect.introspection.health import vae_health
from introspect.introspection.io import (
    BehavioursUsed,
    info_file_problem,
    load_any_vae_file,
    load_vae_file,
    recording_differences,
    vae_info,
    vae_info_path,
)
from introspect.introspection.records import TsneResult, VaeInfo
from introspect.introspection.separation import latent_means, plot_tsne, separation_scores, tsne_2d
from introspect.introspection.vae_training import split_by_episode
from introspect.loading import file_sha256, read_json
from introspect.options import MAX_SEED

TSNE_RESULT_KEYS = ("latent", "raw_activations")  # what marks a .json as an earlier t-SNE result



@dataclass(frozen=True)
class TsneOutputs:
    """The fixed set of files ``tsne --out OUT`` writes: the figure (``OUT``) and its scores (``.json``)."""

    figure: Path
    scores: Path

    def by_role(self) -> dict[str, Path]:
        """The files by the role a message names them by (``claim_outputs``'s ``{role: path}``)."""
        return {"figure": self.figure, "scores file": self.scores}


def tsne_outputs(out_png: str | Path) -> TsneOutputs:
    """The files ``tsne --out OUT`` writes."""
    out = Path(out_png)
    if out.name in ("", ".", ".."):
        raise UsageError(f"--out {out} names no file")
    return TsneOutputs(figure=out, scores=out.with_suffix(".json"))


def _vae_split(info: VaeInfo | None, vae_path: Path, seed: int | None,
               val_fraction: float | None) -> tuple[int, float]:
    """The VAE's validation split (seed, fraction): read from its info file, else the config's defaults; a
    different --seed is refused."""
    vae_seed, vae_frac = info.recorded_split() if info is not None else (None, None)
    if vae_seed is not None and (not isinstance(vae_seed, int) or isinstance(vae_seed, bool) or vae_seed < 0):
        raise UsageError(f"VAE info {vae_info_path(vae_path)}: split seed {vae_seed!r} is not a seed")
    if vae_frac is not None and not (isinstance(vae_frac, (int, float)) and 0 < vae_frac < 1):
        raise UsageError(f"VAE info {vae_info_path(vae_path)}: val_fraction {vae_frac!r} is not in (0, 1)")
    if seed is not None and vae_seed is not None and seed != vae_seed:
        raise UsageError(f"--seed {seed} is not the seed of VAE {vae_path} ({vae_seed}): its validation split "
                         "would hold rows the VAE trained on; drop --seed (the VAE's is used)")
    if val_fraction is not None and vae_frac is not None and abs(val_fraction - vae_frac) > 1e-12:
        raise UsageError(f"validation fraction {val_fraction} is not VAE {vae_path}'s ({vae_frac})")
    # the option given, else the VAE's, else (an info file that does not say) the config's default
    split_seed = next(v for v in (seed, vae_seed, VAE_DEFAULTS.seed) if v is not None)
    if split_seed > MAX_SEED:
        raise UsageError(f"seed {split_seed} is larger than {MAX_SEED}, which scikit-learn's t-SNE cannot take")
    return split_seed, float(next(v for v in (val_fraction, vae_frac, VAE_DEFAULTS.val_fraction) if v is not None))


def _check_pair(info: VaeInfo | None, data: ActivationDataset, data_path: Path, vae_path: Path) -> None:
    """Refuse a dataset the VAE was not trained on (sha256, else the recording's settings: the comparison
    :func:`~.io.recording_problem` makes for every user of a VAE)."""
    if info is None:
        return
    rec, meta = info.recording, data.meta
    diff = recording_differences(rec, meta) if rec is not None and meta else []
    if rec is not None and diff:
        what = ", ".join(f"{k} (VAE: {rec.get(k)!r}, data: {meta.get(k)!r})" for k in diff)
        raise UsageError(f"activation dataset {data_path} is not the one VAE {vae_path} was trained on: "
                         f"its recording differs in {what}")
    if isinstance(info.data_sha256, str) and info.data_sha256 != file_sha256(data_path):
        raise UsageError(f"activation dataset {data_path} is not the one VAE {vae_path} was trained on "
                         f"({info.data or 'another file'}): its sha256 differs")


PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _is_png(path: Path) -> bool:
    """Does ``path`` start with the PNG signature (so replacing it loses only an image)?"""
    try:
        with open(path, "rb") as f:
            return f.read(len(PNG_SIGNATURE)) == PNG_SIGNATURE
    except IsADirectoryError:
        return False


def tsne_job(data_path: str | Path, vae_path: str | Path, out_png: str | Path, config: TsneConfig) -> TsneResult:
    """Experiment 1: t-SNE of the validation latent means, and separation scores (latent vs raw).

    The validation split is the VAE's (seed and fraction from its info file; a different ``seed`` is
    refused), and the dataset must be the one it was trained on. The figure and its scores file are
    claimed before any work; an existing scores file that is not a t-SNE result is never replaced.
    Returns the scores file's record, with the figure's path (as given) for its ``png``."""

    data_path, vae_path, out_png = Path(data_path), Path(vae_path), Path(out_png)
    if out_png.suffix.lower() != ".png":
        raise UsageError(f"--out must be a .png file, got {out_png}")
    config.validate()
    seed, max_points, val_fraction = config.seed, config.max_points, config.val_fraction
    outputs = tsne_outputs(out_png)
    inputs = {"activation dataset": data_path, "VAE": vae_path, "VAE's info file": vae_info_path(vae_path)}
    claim_outputs(outputs.by_role(), inputs)
    scores = outputs.scores
    if scores.exists():
        old = read_json(scores, "existing scores file")
        if not (isinstance(old, dict) and all(k in old for k in TSNE_RESULT_KEYS)):
            raise UsageError(f"{scores} exists and is not a t-SNE result (the scores of --out {out_png} would "
                             "replace it); remove it or choose another --out")
    if out_png.exists() and not _is_png(out_png):
        raise UsageError(f"--out {out_png} exists and is not a PNG: it would be replaced; remove it or choose "
                         "another --out")
    data = load_dataset(data_path)
    if data.labels is None:
        raise UsageError(f"activation dataset {data_path} has no 'labels' array: t-SNE colours and scores the "
                         "points by their labels (a VAE trains without them)")
    labelled = data.labels
    # a recording of the behaviours' feature network, naming them: the check of every user of its VAE; any
    # other recorded network's VAE (or one of a recording made before it named them): the pair check below
    # ties it to this dataset
    fe = "behaviours_sha256" in data.meta
    vae = load_vae_file(vae_path, BehavioursUsed(f"those that recorded {data_path}", data.meta[
        "behaviours_sha256"])) if fe else load_any_vae_file(vae_path)
    if vae.input_dim != data.activations.shape[1]:
        raise UsageError(f"VAE {vae_path} reads {vae.input_dim} activations; dataset {data_path} holds "
                         f"{data.activations.shape[1]} per row")
    info = vae_info(vae_path)
    if info is None:  # its split and its dataset are unknown: the t-SNE could show rows the VAE trained on
        raise UsageError(f"VAE {vae_path} has no info file (the .json train-vae writes beside it): nothing says "
                         "which dataset and split it was trained on")
    seed, val_fraction = _vae_split(info, vae_path, seed, val_fraction)
    problem = None if fe else info_file_problem(info, file_sha256(vae_path))
    if problem is not None:
        raise UsageError(f"VAE {vae_path} {problem}")
    _check_pair(info, data, data_path, vae_path)
    _, val = split_by_episode(data.episodes, val_fraction, seed)
    acts, labels = data.activations[val], labelled[val]
    counts = np.unique(labels, return_counts=True)[1]
    if len(acts) < MIN_TSNE_POINTS or len(counts) < 2 or counts.min() < 2:
        raise UsageError(f"activation dataset {data_path}: its validation split has {len(acts)} rows and "
                         f"{len(counts)} label(s) (fewest rows of one: {counts.min() if len(counts) else 0}); "
                         "t-SNE and separation need more")
    with protect_inputs(inputs):
        try:
            mu = latent_means(vae, acts)
            result = TsneResult(  # scores first: nothing is written if they fail
                png=out_png.name,  # beside this file: the record does not depend on the cwd or --out's spelling
                rows=int(len(acts)),
                split_seed=seed,
                latent=separation_scores(mu, labels, seed=seed),
                raw_activations=separation_scores(acts, labels, seed=seed),
                health=vae_health(vae, acts),
            )
            emb, idx = tsne_2d(mu, seed=seed, max_points=max_points)
        except ValueError as exc:
            raise UsageError(f"t-SNE of {data_path}: {str(exc).splitlines()[0][:200]}") from None
        plot_tsne(emb, labels[idx], out_png, title="VAE latent means (validation set), t-SNE",
                  names=data.label_names)
        atomic_write_json(scores, result.to_json(keep_nan=True))
    return replace(result, png=str(out_png))
