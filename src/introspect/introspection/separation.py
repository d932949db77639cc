"""Experiment 1 helpers: latent means, a number for how well behaviours separate, t-SNE plot."""

from __future__ import annotations

import io
import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from introspect.env import BEHAVIOURS
from introspect.fileio import atomic_write_bytes
from introspect.introspection.records import SeparationScores
from introspect.introspection.vae import VAE

BEHAVIOUR_COLOURS: tuple[str, ...] = ("blue", "red", "green")  # as the paper's Fig. 4


@dataclass
class SeparationConfig:
    knn_k: int = 5  # neighbours of the k-NN classifier
    cv_folds: int = 5  # stratified cross-validation folds
    silhouette_max_rows: int = 5000  # silhouette is O(n^2): score a deterministic subsample
    tsne_max_points: int = 3000  # t-SNE is slow and cluttered beyond a few thousand points
    tsne_perplexity: float = 30.0  # sklearn default, lowered automatically for tiny inputs


CONFIG = SeparationConfig()


def latent_means(vae: VAE, activations: np.ndarray, batch_size: int = 4096) -> np.ndarray:
    """Encoder means (N x latent, float32) for ``activations`` (N x 256)."""
    x = torch.as_tensor(np.asarray(activations, dtype=np.float32))
    was_training = vae.training
    vae.eval()
    out = []
    with torch.no_grad():
        for i in range(0, len(x), batch_size):
            out.append(vae.encode(x[i : i + batch_size])[0])
    vae.train(was_training)
    if not out:
        return np.zeros((0, vae.latent), dtype=np.float32)
    return torch.cat(out).numpy().astype(np.float32, copy=False)


def _subsample(n: int, max_rows: int, seed: int) -> np.ndarray:
    """Sorted row indices: all rows, or ``max_rows`` drawn without replacement from ``seed``."""
    if n <= max_rows:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, size=max_rows, replace=False))


def separation_scores(features: np.ndarray, labels: np.ndarray, seed: int = 0) -> SeparationScores:
    """How well ``labels`` separate in ``features``.

    ``knn_accuracy``: mean accuracy of a 5-NN classifier over 5-fold stratified CV (chance is
    about the majority-class share, reported as ``chance``); ``silhouette``: sklearn's
    silhouette score (-1..1) on at most 5000 rows drawn deterministically from ``seed``.
    """
    from sklearn.metrics import silhouette_score
    from sklearn.model_selection import StratifiedKFold, cross_val_score
    from sklearn.neighbors import KNeighborsClassifier

    x = np.asarray(features, dtype=np.float64)
    y = np.asarray(labels)
    if x.ndim != 2 or len(x) != len(y):
        raise ValueError(f"features must be N x D with N = len(labels); got {x.shape}, {y.shape}")
    classes, counts = np.unique(y, return_counts=True)
    if len(classes) < 2:
        raise ValueError(f"need at least 2 distinct labels, got {classes.tolist()}")
    # Stratified CV needs every class in every fold; shrink the folds for rare classes.
    folds = min(CONFIG.cv_folds, int(counts.min()))
    if folds < 2:
        per_label = dict(zip(classes.tolist(), counts.tolist()))
        raise ValueError(f"every label needs at least 2 rows; counts per label: {per_label}")
    k = min(CONFIG.knn_k, len(x) - len(x) // folds - 1)
    cv = StratifiedKFold(n_splits=folds, shuffle=True, random_state=seed)
    acc = cross_val_score(KNeighborsClassifier(n_neighbors=k), x, y, cv=cv)
    idx = _subsample(len(x), CONFIG.silhouette_max_rows, seed)
    if len(np.unique(y[idx])) < 2:  # a subsample can in principle lose a class
        idx = np.arange(len(x))
    sil = silhouette_score(x[idx], y[idx])
    return SeparationScores(
        knn_accuracy=float(acc.mean()),
        knn_accuracy_std=float(acc.std()),
        knn_k=int(k),
        cv_folds=int(folds),
        silhouette=float(sil),
        silhouette_rows=int(len(idx)),
        chance=float(counts.max() / counts.sum()),
        n_rows=int(len(x)),
    )


def tsne_2d(
    features: np.ndarray, seed: int, max_points: int = CONFIG.tsne_max_points
) -> tuple[np.ndarray, np.ndarray]:
    """2-D t-SNE (PCA init) of at most ``max_points`` rows; returns ``(embedding, index)``.

    ``index`` are the sorted rows of ``features`` that were embedded, so callers can pick the
    matching labels with ``labels[index]``.
    """
    from sklearn.manifold import TSNE

    x = np.asarray(features, dtype=np.float32)
    if x.ndim != 2 or len(x) < 3:
        raise ValueError(f"t-SNE needs an N x D array with N >= 3, got shape {x.shape}")
    index = _subsample(len(x), max_points, seed)
    sub = x[index]
    # sklearn requires perplexity < n_samples.
    perplexity = min(CONFIG.tsne_perplexity, max(1.0, (len(sub) - 1) / 3))
    tsne = TSNE(n_components=2, init="pca", random_state=seed, perplexity=perplexity)
    return tsne.fit_transform(sub).astype(np.float32), index


def plot_tsne(
    embedding: np.ndarray, labels: np.ndarray, path: str | os.PathLike[str], title: str,
    names: Sequence[str] = BEHAVIOURS,
) -> None:
    """Scatter the 2-D embedding coloured by label to a PNG: label k is ``names[k]`` (by default the behaviours,
    0 approach, 1 grasp, 2 retract, in the paper's Fig. 4 colours; other labels in matplotlib's cycle).

    Uses the Agg canvas directly (no pyplot) so no global backend is set and no window can
    open; the file is written atomically.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    emb = np.asarray(embedding)
    lab = np.asarray(labels).astype(int)
    if emb.ndim != 2 or emb.shape[1] != 2 or len(emb) != len(lab):
        raise ValueError(f"need an N x 2 embedding and N labels, got {emb.shape}, {lab.shape}")
    bad = sorted(set(np.unique(lab).tolist()) - set(range(len(names))))
    if bad:
        raise ValueError(f"labels must be 0 to {len(names) - 1} ({', '.join(names)}), got {bad}")
    colours = BEHAVIOUR_COLOURS if tuple(names) == tuple(BEHAVIOURS) else [f"C{k % 10}" for k in range(len(names))]
    fig = Figure(figsize=(6, 5), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    for code, (name, colour) in enumerate(zip(names, colours)):
        sel = lab == code
        if sel.any():
            ax.scatter(emb[sel, 0], emb[sel, 1], s=4, c=colour, label=name, alpha=0.7, linewidths=0)
    ax.set_title(title)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.legend(markerscale=3, loc="best")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    atomic_write_bytes(path, buf.getvalue())
