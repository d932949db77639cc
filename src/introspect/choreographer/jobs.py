"""The choreographer stage's entry point, called by the CLI (``train-choreographer``) and the sweep."""

from __future__ import annotations

from pathlib import Path

from introspect.behaviours.io import behaviours_file, load_behaviours
from introspect.behaviours.networks import ReactiveNet
from introspect.choreographer.config import ChoreographerConfig
from introspect.choreographer.diagnostics import FEDiagnostics, FEDiagnosticsConfig, fe_diagnostics
from introspect.choreographer.records import SHIPPED, Provenance, RunResult
from introspect.choreographer.train import train_choreographer
from introspect.env.options import GYMNASIUM, EnvOptions, check_behaviours_env, check_vae_env
from introspect.errors import UsageError
from introspect.introspection.io import behaviours_used, load_vae_file, vae_info

__all__ = ["ChoreographerConfig", "FEDiagnostics", "FEDiagnosticsConfig", "fe_diagnostics", "run_choreographer"]


def run_choreographer(
    config: ChoreographerConfig,
    out: str | Path,
    behaviours: ReactiveNet | str | Path | None = None,
    vae: str | Path | None = None,
    progress: bool = False,
    provenance: Provenance | None = None,
) -> RunResult:
    """Validate everything first (nothing is written on bad input), load the inputs, train one run.

    ``behaviours``: the network, or a trained-behaviours folder or file (None: the shipped ones); ``vae``: the VAE file
    the internal-state variants and the control read. ``provenance`` (default: these paths as given;
    required with an in-memory network) is part of the run's identity in its ``config.json``."""
    config.validate()
    if config.uses_vae() and vae is None:
        raise UsageError(f"variant {config.variant}{' with --fc2-centre' if config.fc2_centre else ''} needs a "
                         "trained VAE: pass --vae FILE")
    if not config.uses_vae() and vae is not None:
        raise UsageError("variant bbrl reads the feature network only: drop --vae")
    if isinstance(behaviours, ReactiveNet) and provenance is None:
        raise UsageError("an in-memory network needs a Provenance(behaviours=..., vae=...): where it came "
                         "from is part of the run's identity (a resumed run must use the same one)")
    net = behaviours if isinstance(behaviours, ReactiveNet) else load_behaviours(behaviours)
    env = EnvOptions.of(config)
    check_behaviours_env(net.env_options(), env, config.cross_env)
    # the VAE must be of these behaviours: named by their file, or an in-memory network's by its provenance
    name = behaviours_file(behaviours) if not isinstance(behaviours, ReactiveNet) else \
        provenance.behaviours if provenance is not None and provenance.behaviours != SHIPPED else None
    encoder = load_vae_file(vae, behaviours_used(net, name)) if vae is not None else None
    if vae is not None:  # an internal state is the VAE's reading of its own environment: no crossing
        info = vae_info(vae)
        check_vae_env(str(vae), info.recorded_env() if info is not None else GYMNASIUM, env)
    if provenance is None:
        provenance = Provenance(str(behaviours) if behaviours else SHIPPED, str(vae) if vae else None)
    return train_choreographer(config, out, net, encoder, progress=progress, provenance=provenance)
