"""The introspection stage checks what it is given: VAE weights and inputs, and the arguments of its public
functions."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from introspect import cli
from introspect.fileio import safe_torch_load
from introspect.introspection import VAE, VAEConfig, load_vae, vae_health
from introspect.introspection.jobs import train_vae_job

FE_META = {"episodes": 6, "noise": 0.0, "seed": 0, "point": "post", "driver": "expert", "success": 1.0}
SB3_META = {"source": "stable-baselines3", "policy": "ActorCriticPolicy", "layers": ["a.0", "a.2"], "point": "post",
            "episodes": 6, "seed": 3, "deterministic": True, "mean_return": 10.0}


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


def refused(code_err: tuple[int, str], needle: str) -> None:
    code, err = code_err
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert "Traceback" not in err and needle.lower() in lines[0].lower(), lines[0]


def _dataset(path: Path, meta: dict, episodes: int = 6, rows: int = 10) -> None:
    rng = np.random.default_rng(0)
    n = episodes * rows
    labels = np.tile(np.arange(rows) % 3, episodes)
    np.savez(path, activations=rng.normal(size=(n, 256)).astype(np.float32), labels=labels.astype(np.int64),
             episodes=np.repeat(np.arange(episodes), rows), steps=np.tile(np.arange(rows), episodes),
             meta=np.array(json.dumps(meta)))


@pytest.fixture(scope="module")
def vaes(tmp_path_factory) -> Path:
    """A VAE of the feature network's recording and one of a 256-wide SB3 recording, as train-vae writes them."""
    d = tmp_path_factory.mktemp("vaes")
    _dataset(d / "fe.npz", FE_META)
    _dataset(d / "sb3_256.npz", SB3_META)
    with contextlib.redirect_stderr(io.StringIO()):  # the collapse warning of a one-epoch VAE
        train_vae_job(d / "fe.npz", d / "v_fe.pt", VAEConfig(epochs=1))
        train_vae_job(d / "sb3_256.npz", d / "v_sb3.pt", VAEConfig(epochs=1))
    return d


def _choreographer(vae: Path, out: Path) -> tuple[int, str]:
    return main("train-choreographer", "--out", out, "--variant", "means", "--vae", vae, "--episodes", "2",
                "--eval-every", "2", "--eval-episodes", "1")


# ----------------------------------------------------------------------------- broken VAE weights
def _state(**change) -> dict:
    state = VAE(32).state_dict()
    with torch.no_grad():
        for key, (index, value) in change.items():
            state[key][index] = value
    return state


def test_broken_vae_weights_do_not_load(vaes, tmp_path):
    with pytest.raises(ValueError, match="input_std must be positive"):
        load_vae(_state(input_std=(0, 0.0)))
    with pytest.raises(ValueError, match="enc1.weight holds NaN"):
        load_vae(_state(**{"enc1.weight": ((0, 0), float("nan"))}))
    # a VAE file with its info file, but a zero std: refused as one line
    state = safe_torch_load(vaes / "v_fe.pt")
    state["input_std"][3] = 0.0
    (tmp_path / "v.json").write_bytes((vaes / "v_fe.json").read_bytes())
    torch.save(state, tmp_path / "v.pt")
    refused(_choreographer(tmp_path / "v.pt", tmp_path / "run"), "input_std")


def test_encode_and_vae_health_refuse_non_finite_input():
    vae = load_vae(VAE(32).state_dict())
    x = torch.randn(10, 32)
    x[3, 5] = float("nan")
    with pytest.raises(ValueError, match="NaN or inf"):
        vae.encode(x)
    with pytest.raises(ValueError, match="NaN or inf"):
        vae_health(vae, x.numpy())
    x[3, 5] = float("inf")
    with pytest.raises(ValueError, match="NaN or inf"):
        vae.encode(x)


# ----------------------------------------------------------------------------- public functions check their arguments
def test_public_functions_name_the_bad_argument():
    vae = load_vae(VAE(32).state_dict())
    with pytest.raises(TypeError, match="state_dict must be"):
        load_vae(None)
    with pytest.raises(TypeError, match=r"state_dict\['.*'\] is a ndarray, expected a torch.Tensor"):
        load_vae({k: v.numpy() for k, v in VAE(32).state_dict().items()})
    with pytest.raises(ValueError, match="32 columns"):
        vae.encode(torch.zeros(4, 16))
    with pytest.raises(TypeError, match="floating-point torch.Tensor"):
        vae.encode(np.zeros((4, 32), dtype=np.float32))
    with pytest.raises(ValueError, match=r"N x 32"):
        vae_health(vae, np.zeros((4, 16), dtype=np.float32))
    with pytest.raises(ValueError, match="no rows"):
        vae_health(vae, np.zeros((0, 32), dtype=np.float32))
    with pytest.raises(TypeError, match="vae must be"):
        vae_health(None, np.zeros((4, 32), dtype=np.float32))
