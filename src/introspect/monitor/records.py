"""The monitor's records: a network's internal state step by step (:class:`InternalStateTrace`), and the
monitored episodes (:class:`MonitorRecord`: arrays plus :class:`MonitorProvenance`), saved as one ``.npz``."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from introspect.env.fetch_rot import NET_INPUT_DIM
from introspect.env.options import GYMNASIUM, EnvOptions
from introspect.env.runner import HOLD
from introspect.errors import UsageError
from introspect.fileio import atomic_savez
from introspect.loading import safe_np_load
from introspect.records import JSONRecord, optional_field

DECISIONS = HOLD  # decision points per episode: the starts of approach, grasp and retract
NOT_REACHED = -1  # a decision step of a phase the episode never ran (a time-out came first)
FIXED_ORDER = "fixed order"  # the controller when no choreographer run is given: behaviours 0-1-2


@dataclass(frozen=True)
class InternalStateTrace:
    """What a VAE reads in N rows of activations: its latent means and log-variances (N × latent), the
    reconstruction error decoded from the mean and the KL to the prior (N each)."""

    latent_mean: np.ndarray
    latent_logvar: np.ndarray
    recon_error: np.ndarray  # squared error summed over the standardised input dimensions
    kl: np.ndarray  # KL(q(z|x) || N(0, I)) summed over the latent dimensions

    def __post_init__(self) -> None:
        n = len(self.recon_error)
        if self.latent_mean.shape != self.latent_logvar.shape or self.latent_mean.shape[0] != n or len(self.kl) != n:
            raise ValueError(f"an internal-state trace needs N rows in each array, got means "
                             f"{self.latent_mean.shape}, log-variances {self.latent_logvar.shape}, "
                             f"{n} reconstruction errors, {len(self.kl)} KLs")

    def non_finite(self) -> list[str]:
        """The readings that hold NaN or inf (a VAE whose weights overflow on these activations), by name."""
        return [name for name, values in (("latent means", self.latent_mean), ("log-variances", self.latent_logvar),
                                          ("reconstruction errors", self.recon_error), ("KLs", self.kl))
                if not np.isfinite(values).all()]


@dataclass(frozen=True)
class MonitorProvenance(JSONRecord):
    """Where a record's episodes came from: who drove them, which networks read them, at which noise."""

    controller: str  # FIXED_ORDER, or the choreographer run folder as given
    variant: str  # the run's readout variant ("" for the fixed order)
    behaviours: str  # the behaviours as given ("shipped": the package's own)
    vae: str  # the VAE file that read the activations, as given
    vae_sha256: str
    noise: float
    seed: int
    episodes: int
    stream: int  # EpisodeSeed stream of the episodes
    # the environment the episodes ran in (introspect.env.options); None: not recorded, Gymnasium's
    goal: str | None = optional_field()
    block_yaw: str | None = optional_field()

    def env(self) -> EnvOptions:
        """The environment of the episodes (UsageError for a name no environment has)."""
        try:
            return EnvOptions(self.goal or GYMNASIUM.goal, self.block_yaw or GYMNASIUM.block_yaw)
        except ValueError as exc:
            raise UsageError(f"monitor provenance: {exc}") from None


@dataclass(frozen=True)
class MonitorRecord:
    """Monitored episodes: one row per driven step (the steps whose command a network computed: approach,
    grasp and retract; hold steps run no network), one entry per episode for the outcome."""

    net_input: np.ndarray  # [N, 29] the (noisy) network input of the step
    activations: np.ndarray  # [N, 256] the FE's activation vector fc1 ⊕ fc2 (post-ELU) on it
    state: InternalStateTrace  # the VAE's reading of the activations
    phase: np.ndarray  # [N] 0 approach, 1 grasp, 2 retract
    step: np.ndarray  # [N] env step index within the episode, from 0
    episode: np.ndarray  # [N] episode index, from 0
    behaviour: np.ndarray  # [N] the head that drove the step
    success: np.ndarray  # [E] the episode's outcome
    decision_steps: np.ndarray  # [E, 3] step of each decision point, NOT_REACHED if its phase never ran
    timeout_phase: np.ndarray  # [E] the driven phase the step limit ended, NOT_REACHED if none did
    provenance: MonitorProvenance

    def __post_init__(self) -> None:
        n, e = len(self.phase), len(self.success)
        per_row = {"net_input": self.net_input, "activations": self.activations, "step": self.step,
                   "episode": self.episode, "behaviour": self.behaviour, "state": self.state.recon_error}
        wrong = [k for k, v in per_row.items() if len(v) != n]
        if wrong or self.net_input.shape[1:] != (NET_INPUT_DIM,) or self.decision_steps.shape != (e, DECISIONS) \
                or self.timeout_phase.shape != (e,):
            raise ValueError(f"a monitor record's arrays do not fit: {n} rows, {e} episodes (mismatched: "
                             f"{wrong or 'net_input decision_steps or timeout_phase shape'})")

    @property
    def episodes(self) -> int:
        return len(self.success)

    def content_sha256(self) -> str:
        """sha256 of what the episodes were: their network inputs, activations and outcomes (not the VAE's
        reading, which another VAE changes): two records with the same digest hold the same episodes."""
        digest = hashlib.sha256()
        for a in (self.net_input, self.activations, self.phase, self.step, self.success):
            digest.update(np.ascontiguousarray(a).tobytes())
        return digest.hexdigest()

    def decision_rows(self, decision: int) -> np.ndarray:
        """Per episode, the row of decision point ``decision`` (its phase's first input), or -1 where the
        episode never reached it or no network ran after it."""
        rows = np.full(self.episodes, -1, dtype=np.int64)
        for e, s in enumerate(self.decision_steps[:, decision]):
            if s == NOT_REACHED:
                continue
            hit = np.flatnonzero((self.episode == e) & (self.step == s))
            if len(hit):
                rows[e] = hit[0]
        return rows


_ARRAYS = ("net_input", "activations", "phase", "step", "episode", "behaviour", "success", "decision_steps",
           "timeout_phase")
_STATE = ("latent_mean", "latent_logvar", "recon_error", "kl")


def save_record(path: str | Path, record: MonitorRecord) -> None:
    """The record as one ``.npz`` (its provenance as a JSON string), written atomically; never replaces a file."""
    arrays = {k: getattr(record, k) for k in _ARRAYS}
    arrays.update({k: getattr(record.state, k) for k in _STATE})
    atomic_savez(path, exclusive=True, provenance=np.array(json.dumps(record.provenance.to_json())), **arrays)


def load_record(path: str | Path) -> MonitorRecord:
    """A record written by :func:`save_record` (UsageError naming the file and what is wrong in it)."""
    data = safe_np_load(path, "monitor record")
    missing = [k for k in (*_ARRAYS, *_STATE, "provenance") if k not in data]
    if missing:
        raise UsageError(f"monitor record {path} has no {', '.join(missing)}: it is not what `introspect "
                         "monitor` writes")
    try:
        provenance = MonitorProvenance.from_json(json.loads(str(data["provenance"])))
        state = InternalStateTrace(**{k: data[k] for k in _STATE})
        record = MonitorRecord(state=state, provenance=provenance, **{k: data[k] for k in _ARRAYS})
    except (ValueError, TypeError) as exc:
        raise UsageError(f"monitor record {path}: {str(exc).splitlines()[0][:200]}") from None
    bad = [where for name in ("net_input", "activations")
           if (where := _first_non_finite(name, getattr(record, name)))]
    bad += record.state.non_finite()
    if bad:
        raise UsageError(f"monitor record {path} holds NaN or inf ({'; '.join(bad)}): it is not what "
                         "`introspect monitor` writes")
    return record


def _first_non_finite(name: str, values: np.ndarray) -> str:
    """"<name> row r, column c" of the first NaN or inf in a 2-D array, or "" if it has none."""
    if not np.issubdtype(values.dtype, np.floating):
        return ""
    where = np.argwhere(~np.isfinite(values))
    return f"{name} row {where[0][0]}, column {where[0][1]}" if len(where) else ""
