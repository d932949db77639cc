"""Every user of a VAE checks it against the behaviours it runs and against its own info file, and VAE weights
that read NaN do not load: recordings name the behaviours that made them, ``vae.json`` its ``.pt`` and those
behaviours, and the one check (``fe_vae_problem``) compares both."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from introspect import cli
from introspect.behaviours.io import BEHAVIOURS_FILE, behaviours_file, load_behaviours, save_behaviours
from introspect.choreographer.config import ChoreographerConfig
from introspect.choreographer.jobs import run_choreographer
from introspect.choreographer.records import Provenance
from introspect.errors import UsageError
from introspect.fileio import atomic_write_json
from introspect.introspection.config import VAEConfig
from introspect.introspection.dataset import load_dataset
from introspect.introspection.io import behaviours_sha256, behaviours_used, load_vae_file, vae_info, vae_info_path
from introspect.introspection.jobs import RecordingConfig, collect_activations, train_vae_job
from introspect.introspection.vae import VAE, load_vae
from introspect.loading import file_sha256, safe_torch_load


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


# ----------------------------------------------------------------------------- what is recorded
def test_recordings_and_vae_info_files_name_their_behaviours_and_their_file(made):
    shipped, other = load_behaviours(), load_behaviours(made / "other")
    own, foreign = load_dataset(made / "own.npz").meta, load_dataset(made / "foreign.npz").meta
    assert own["behaviours_sha256"] == behaviours_sha256(shipped) != foreign["behaviours_sha256"]
    assert foreign["behaviours_sha256"] == behaviours_sha256(other)
    # the same digest for the network in memory as for its file: a recording of either is the same recording
    collect_activations(other, made / "in_memory.npz", RecordingConfig(episodes=2, seed=0))
    assert load_dataset(made / "in_memory.npz").meta["behaviours_sha256"] == foreign["behaviours_sha256"]
    # ... and unchanged by saving the behaviours again (another file's bytes, the same network)
    save_behaviours(other, made / "resaved")
    assert behaviours_sha256(load_behaviours(made / "resaved")) == foreign["behaviours_sha256"]
    for name, meta in (("own", own), ("foreign", foreign)):
        info = vae_info(made / f"{name}.pt")
        assert info is not None and info.vae_sha256 == file_sha256(made / f"{name}.pt")
        assert info.behaviours_sha256 == meta["behaviours_sha256"]


# ----------------------------------------------------------------------------- a VAE of other behaviours
def test_train_choreographer_refuses_a_vae_of_other_behaviours_naming_both_files(made, tmp_path):
    line = refused(_choreographer(made / "foreign.pt", tmp_path / "run"), made / "foreign.pt",
                   behaviours_file(None), "other behaviours")
    assert "Traceback" not in line and not (tmp_path / "run").exists()
    # the other way round: the shipped behaviours' VAE with the other behaviours
    refused(_choreographer(made / "own.pt", tmp_path / "run", "--behaviours", made / "other"), made / "own.pt",
            made / "other" / BEHAVIOURS_FILE, "other behaviours")
    assert not (tmp_path / "run").exists()
    # each VAE with its own behaviours loads, from their file or in memory
    assert isinstance(load_vae_file(made / "foreign.pt", behaviours_used(load_behaviours(made / "other"))), VAE)
    assert isinstance(load_vae_file(made / "own.pt", behaviours_used(load_behaviours())), VAE)


def test_a_sweeps_run_with_behaviours_in_memory_refuses_a_vae_of_other_behaviours(made, tmp_path):
    """reproduce's runs get the behaviours it loaded, in memory, and their path as provenance."""
    config = ChoreographerConfig("means", episodes=2, eval_every=2, eval_episodes=1)
    with pytest.raises(UsageError, match="other behaviours than behaviours/noise_0.00"):
        run_choreographer(config, tmp_path / "run", load_behaviours(), made / "foreign.pt",
                          provenance=Provenance("behaviours/noise_0.00", "introspection/vae.pt"))
    assert not (tmp_path / "run").exists()


def test_monitor_refuses_a_vae_of_other_behaviours(made, tmp_path):
    refused(_monitor(made / "foreign.pt", tmp_path / "m"), made / "foreign.pt", behaviours_file(None),
            "other behaviours")
    refused(_monitor(made / "own.pt", tmp_path / "m", "--behaviours", made / "other"), made / "own.pt",
            made / "other" / BEHAVIOURS_FILE)
    assert not (tmp_path / "m").exists()


# ----------------------------------------------------------------------------- a VAE beside another's info file
def _swapped(made: Path, where: Path) -> Path:
    """``own_seed1.pt`` (a VAE of the same recording) placed beside a copy of ``own.pt``'s info file."""
    shutil.copy(made / "own_seed1.pt", where / "vae.pt")
    shutil.copy(made / "own.json", where / "vae.json")
    return where / "vae.pt"


def test_a_vae_beside_another_vaes_info_file_is_refused_by_every_command(made, tmp_path):
    vae = _swapped(made, tmp_path)
    refused(_choreographer(vae, tmp_path / "run"), vae, "not the VAE its info file")
    refused(_monitor(vae, tmp_path / "m"), vae, "not the VAE its info file")
    refused(main("tsne", "--data", made / "own.npz", "--vae", vae, "--out", tmp_path / "t.png"), vae,
            "not the VAE its info file")
    assert not any((tmp_path / name).exists() for name in ("run", "m", "t.png", "t.json"))
    # an info file made before it recorded the sha256s (and a recording before it named its behaviours): not
    # recorded, so accepted, with any behaviours
    old = {k: v for k, v in json.loads((made / "own_seed1.json").read_text()).items()
           if k not in ("vae_sha256", "behaviours_sha256")}
    old["recording"].pop("behaviours_sha256")
    (tmp_path / "vae.json").write_text(json.dumps(old))
    for net in (load_behaviours(), load_behaviours(made / "other")):
        assert isinstance(load_vae_file(vae, behaviours_used(net)), VAE)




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
    info = dataclasses.replace(vae_info(made / "own.pt"), vae_sha256=file_sha256(vae))
    atomic_write_json(vae_info_path(vae), info.to_json(keep_nan=True))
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
    info = dataclasses.replace(vae_info(made / "own.pt"), vae_sha256=file_sha256(vae))
    atomic_write_json(vae_info_path(vae), info.to_json(keep_nan=True))
    assert np.isfinite(load_dataset(made / "own.npz").activations).all()
    refused(_monitor(vae, tmp_path / "m"), vae, "NaN or inf", "nothing was written")
    assert not (tmp_path / "m").exists()
