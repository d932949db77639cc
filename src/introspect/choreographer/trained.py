"""A finished run's greedy actor-critic, loaded from its ``model.pt`` as it was trained: what the video
(``introspect render``) and the monitor (``introspect monitor --run``) play."""

from __future__ import annotations

from pathlib import Path

from introspect.behaviours.networks import FrozenPolicy
from introspect.choreographer import INTERNAL_STATE_VARIANTS
from introspect.choreographer.actor_critic import ActorCritic
from introspect.choreographer.config import ChoreographerConfig
from introspect.choreographer.readouts import make_readout
from introspect.choreographer.train import ChoreographerDriver
from introspect.errors import UsageError
from introspect.introspection.io import BehavioursUsed, fe_vae_problem
from introspect.introspection.records import VaeInfo
from introspect.introspection.vae import VAE, load_vae
from introspect.loading import safe_torch_load
from introspect.rundir import MODEL_FILE


def trained_driver(run_dir: Path, run: ChoreographerConfig, policy: FrozenPolicy) -> ChoreographerDriver:
    """The greedy actor-critic of the finished run in ``run_dir`` (its config ``run``), as it was trained:
    its readout (its own fine-tuned encoder), its phase commands and its rule after a time-out."""
    ck = safe_torch_load(run_dir / MODEL_FILE, "choreographer model")
    if not isinstance(ck, dict) or not {"model", "readout"} <= set(ck):
        raise UsageError(f"{run_dir} is not a finished train-choreographer run ({MODEL_FILE})")
    encoder: VAE | None = None
    if run.variant == "bbrl_scaled" or run.fc2_centre:  # only the VAE's statistics, which the readout carries
        encoder = VAE()
    elif run.variant in INTERNAL_STATE_VARIANTS:
        enc_state = {k[len("encoder."):]: v for k, v in ck["readout"].items() if k.startswith("encoder.")}
        try:
            encoder = load_vae(enc_state)
        except (ValueError, TypeError) as exc:
            raise UsageError(f"{run_dir / MODEL_FILE}: {exc}") from None
        # a run's encoder carries no info file: nothing recorded says whose activations it learned on
        problem = fe_vae_problem(VaeInfo(), encoder, BehavioursUsed("the behaviours", None), None)
        if problem is not None:
            raise UsageError(f"{run_dir / MODEL_FILE}: its encoder {problem}")
    readout = make_readout(run.variant, encoder, fc2_gain=run.fc2_gain, fc2_centre=run.fc2_centre)
    model = ActorCritic(readout.d_in, run.init)
    try:
        model.load_state_dict(ck["model"])
        readout.load_state_dict(ck["readout"])
    except (RuntimeError, KeyError) as exc:
        raise UsageError(f"{run_dir / MODEL_FILE} does not match variant {run.variant}: "
                         f"{str(exc).splitlines()[0][:160]}") from None
    return ChoreographerDriver(policy, readout, model, "greedy", learn=False,
                               decides_after_timeout=run.timeout_decisions == "reference",
                               phase_commands=run.phase_commands)
