"""VAE weights that read NaN do not load, and monitor writes no record its VAE reads as NaN."""

from __future__ import annotations

import contextlib
import io
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from introspect import cli
from introspect.behaviours.io import load_behaviours, save_behaviours
from introspect.introspection.dataset import load_dataset
from introspect.introspection.io import vae_info_path
from introspect.introspection.jobs import RecordingConfig, collect_activations, train_vae_job
from introspect.introspection.vae import VAE, VAEConfig, load_vae
from introspect.loading import safe_torch_load


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def main(*args) -> tuple[int, str]:
    """The CLI in this process: exit status and stderr."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = cli.main([str(a) for a in args])
    return code, err.getvalue()


def refused(code_err: tuple[int, str], *needles: object) -> str:
    code, err = code_err
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert "Traceback" not in err and all(str(n) in lines[0] for n in needles), lines[0]
    return lines[0]


@pytest.fixture(scope="module")
def made(tmp_path_factory) -> Path:
    """The shipped behaviours' recording and VAE (``own``), other behaviours (the shipped ones with one weight
    moved, saved in ``other/``) with theirs (``foreign``), and a second VAE of the shipped behaviours' recording
    (``own_seed1``: another file, the same recording)."""
    d = tmp_path_factory.mktemp("made")
    other = load_behaviours()
    with torch.no_grad():
        other.fc1.weight[0, 0] += 0.5
    save_behaviours(other, d / "other")
    collect_activations(None, d / "own.npz", RecordingConfig(episodes=4, seed=0))
    collect_activations(d / "other", d / "foreign.npz", RecordingConfig(episodes=4, seed=0))
    with contextlib.redirect_stderr(io.StringIO()):  # the collapse warning of a one-epoch VAE
        train_vae_job(d / "own.npz", d / "own.pt", VAEConfig(epochs=1))
        train_vae_job(d / "foreign.npz", d / "foreign.pt", VAEConfig(epochs=1))
        train_vae_job(d / "own.npz", d / "own_seed1.pt", VAEConfig(epochs=1, seed=1))
    return d


def _choreographer(vae: Path, out: Path, *extra) -> tuple[int, str]:
    return main("train-choreographer", "--out", out, "--variant", "means", "--vae", vae, "--episodes", "2",
                "--eval-every", "2", "--eval-episodes", "1", *extra)


def _monitor(vae: Path, out: Path, *extra) -> tuple[int, str]:
    return main("monitor", "--vae", vae, "--episodes", "2", "--out", out, "--json", *extra)


# ----------------------------------------------------------------------------- weights that read NaN
def _fill(key: str, value: float):
    def change(state: dict) -> dict:
        state[key].fill_(value)
        return state
    return change


BROKEN = {
    "a tiny input_std": (_fill("input_std", 1e-40), "NaN or inf"),
    "a huge weight": (_fill("enc1.weight", 3e38), "NaN or inf"),
    "a huge input mean": (_fill("input_mean", 1e30), "its KL, reconstruction error"),
    "float16": (lambda s: {k: v.half() for k, v in s.items()}, "float16 tensor"),
    "complex": (lambda s: {k: v.to(torch.complex64) for k, v in s.items()}, "complex64 tensor"),
    "bool": (lambda s: {k: v.bool() for k, v in s.items()}, "bool tensor"),
    "float64": (lambda s: {k: v.double() for k, v in s.items()}, "float64 tensor"),
    "meta": (lambda s: {k: v.to("meta") for k, v in s.items()}, "device meta"),
}


@pytest.mark.parametrize("case", BROKEN, ids=str)
def test_vae_weights_that_read_nan_or_are_not_float32_do_not_load(case, made, tmp_path):
    change, words = BROKEN[case]
    with pytest.raises(ValueError, match=words):
        load_vae(change(VAE().state_dict()))
    # as a file with its info file (rewritten for it): one line, exit 2, nothing written
    vae = tmp_path / "vae.pt"
    torch.save(change(safe_torch_load(made / "own.pt")), vae)
    shutil.copy(made / "own.json", vae_info_path(vae))
    refused(_monitor(vae, tmp_path / "m"), vae, words)
    refused(_choreographer(vae, tmp_path / "run"), vae, words)
    assert not (tmp_path / "m").exists() and not (tmp_path / "run").exists()


def test_monitor_refuses_to_write_a_record_its_vae_reads_as_nan(made, tmp_path):
    """Weights that read an input of ones as finite numbers but the episodes' activations as inf: a subnormal
    ``input_std`` where ``input_mean`` is 1 divides a zero by it for the ones, and any other value overflows."""
    state = safe_torch_load(made / "own.pt")
    state["input_mean"][0], state["input_std"][0] = 1.0, 1e-45
    load_vae(state)  # loads: an input of ones reads finite
    vae = tmp_path / "vae.pt"
    torch.save(state, vae)
    shutil.copy(made / "own.json", vae_info_path(vae))
    assert np.isfinite(load_dataset(made / "own.npz").activations).all()
    refused(_monitor(vae, tmp_path / "m"), vae, "NaN or inf", "nothing was written")
    assert not (tmp_path / "m").exists()
