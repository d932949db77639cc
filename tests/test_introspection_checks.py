"""The introspection stage checks what it is given: which network a VAE belongs to, VAE weights and inputs,
recordings of a Stable-Baselines3 policy (seeded, bounded, labels, layers, per-env episodes) and the
arguments of its public functions."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from torch import nn

from introspect import cli
from introspect.errors import UsageError
from introspect.introspection import VAE, ActivationRecorder, VAEConfig, load_vae, train_vae, vae_health
from introspect.introspection.io import BehavioursUsed, load_vae_file
from introspect.introspection.jobs import train_vae_job
from introspect.loading import safe_torch_load
from introspect.options import ConfigError

ENV_ID = "CartPole-v1"
LAYERS = ["mlp_extractor.policy_net.0", "mlp_extractor.policy_net.2"]
FE_META = {"episodes": 6, "noise": 0.0, "seed": 0, "point": "post", "driver": "expert", "success": 1.0}
SHIPPED = BehavioursUsed("the shipped behaviours", None)  # these tests' recordings say no behaviours: none compared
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


# ----------------------------------------------------------------------------- which network a VAE belongs to
def test_train_choreographer_refuses_a_vae_of_another_networks_recording(vaes, tmp_path):
    refused(_choreographer(vaes / "v_sb3.pt", tmp_path / "run"), "not trained on the behaviours' feature network")
    assert not (tmp_path / "run").exists()
    # the same comparison tsne makes of a dataset and a VAE
    refused(main("tsne", "--data", vaes / "fe.npz", "--vae", vaes / "v_sb3.pt", "--out", tmp_path / "t.png"),
            "source")


def test_train_choreographer_refuses_a_vae_without_its_info_file(vaes, tmp_path):
    bare = tmp_path / "bare.pt"
    torch.save(safe_torch_load(vaes / "v_fe.pt"), bare)
    refused(_choreographer(bare, tmp_path / "run"), "no info file")
    assert not (tmp_path / "run").exists()
    assert isinstance(load_vae_file(vaes / "v_fe.pt", SHIPPED), VAE)  # the feature network's own VAE loads


def test_one_check_decides_for_every_user_of_a_vae(vaes):
    from introspect.introspection.io import FE_RECORDING, fe_vae_problem, recording_problem, vae_info

    fe, sb3 = vae_info(vaes / "v_fe.pt"), vae_info(vaes / "v_sb3.pt")
    vae = load_vae(safe_torch_load(vaes / "v_fe.pt"))
    assert fe_vae_problem(fe, vae, SHIPPED, None) is None
    assert "source" in fe_vae_problem(sb3, vae, SHIPPED, None) and "layers" in fe_vae_problem(sb3, vae, SHIPPED, None)
    assert "no info file" in fe_vae_problem(None, vae, SHIPPED, None)
    assert "reads 32 activations" in fe_vae_problem(fe, VAE(32), SHIPPED, None)
    assert "pre-activation" in recording_problem({**FE_META, "point": "pre"}, FE_RECORDING, "the FE")


def test_render_refuses_a_run_whose_encoder_is_not_the_feature_networks(tmp_path):
    from introspect.behaviours.io import load_behaviours
    from introspect.behaviours.networks import FrozenPolicy
    from introspect.choreographer.actor_critic import ActorCritic
    from introspect.choreographer.config import ChoreographerConfig
    from introspect.choreographer.readouts import make_readout
    from introspect.choreographer.trained import trained_driver
    from introspect.rundir import MODEL_FILE

    readout = make_readout("means", VAE(32))
    torch.save({"model": ActorCritic(readout.d_in).state_dict(), "readout": readout.state_dict()},
               tmp_path / MODEL_FILE)
    with pytest.raises(UsageError, match="reads 32 activations"):
        trained_driver(tmp_path, ChoreographerConfig("means"), FrozenPolicy(load_behaviours()))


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
    with pytest.raises(TypeError, match="torch.float32 tensor"):
        vae.encode(np.zeros((4, 32), dtype=np.float32))
    with pytest.raises(TypeError, match=r"torch.float32 tensor .*x.float\(\) converts\), got a torch.float64"):
        vae.encode(torch.zeros(4, 32, dtype=torch.float64))  # named, not torch's matmul dtype error
    with pytest.raises(ValueError, match=r"N x 32"):
        vae_health(vae, np.zeros((4, 16), dtype=np.float32))
    for rows in (0, 1):  # a variance over the data needs two rows (one gave NaN)
        with pytest.raises(ValueError, match=f"has {rows} row"):
            vae_health(vae, np.zeros((rows, 32), dtype=np.float32))
    with pytest.raises(ConfigError, match="latent"):
        VAEConfig(latent=0).validate()  # a 0-d state
    with pytest.raises(TypeError, match="vae must be"):
        vae_health(None, np.zeros((4, 32), dtype=np.float32))


# ----------------------------------------------------------------------------- the recorder
def test_a_conv_layer_and_a_linear_layer_record_together_flattened_per_row():
    torch.manual_seed(0)
    net = nn.Sequential(nn.Conv2d(1, 2, 3), nn.ReLU(), nn.Flatten(), nn.Linear(8, 5), nn.ReLU())
    x = torch.randn(3, 1, 4, 4)
    with ActivationRecorder(net, ["0", "3"]) as rec:
        net(x)
    acts = rec.activations()
    assert acts.shape == (3, 2 * 2 * 2 + 5)
    with torch.no_grad():
        conv = net[1](net[0](x))
        lin = net[4](net[3](net[2](conv)))
    torch.testing.assert_close(acts, torch.cat([conv.reshape(3, -1), lin], dim=1))


# ----------------------------------------------------------------------------- save_activations
def _recording(rows: int = 12) -> dict:
    return {"activations": np.zeros((rows, 4), dtype=np.float32), "episodes": np.repeat([0, 1], rows // 2),
            "labels": np.zeros(rows, dtype=np.int64), "label_names": np.array(["none"]),
            "steps": np.tile(np.arange(rows // 2), 2), "meta": np.array(json.dumps({"seed": 0}))}


def test_save_activations_refuses_object_arrays_and_says_an_existing_file_exists(tmp_path):
    from introspect.introspection.sb3 import save_activations

    ragged = {**_recording(), "activations": np.array([np.zeros(3), np.zeros(4)], dtype=object)}
    with pytest.raises(ValueError, match="object"):
        save_activations(tmp_path / "a.npz", ragged)
    with pytest.raises(ValueError, match="object"):
        save_activations(tmp_path / "a.npz", {**_recording(), "extra": np.array([{"a": 1}], dtype=object)})
    with pytest.raises(ValueError, match="episodes"):
        save_activations(tmp_path / "a.npz", {**_recording(), "episodes": np.zeros(5, dtype=np.int64)})
    assert not (tmp_path / "a.npz").exists()
    save_activations(tmp_path / "a.npz", _recording())
    with pytest.raises(UsageError, match="exists") as caught:
        save_activations(tmp_path / "a.npz", _recording())
    assert "another process" not in str(caught.value)


# ----------------------------------------------------------------------------- recording an SB3 policy
class _Fixed(gym.Env):
    """CartPole's spaces; every episode lasts ``length`` steps (never ends if None); ``info`` on every step."""

    def __init__(self, length: int | None, info: dict | None = None) -> None:
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
        self.action_space = gym.spaces.Discrete(2)
        self.length, self.info, self.t = length, info or {}, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.observation_space.sample(), dict(self.info)

    def step(self, action):
        self.t += 1
        done = self.length is not None and self.t >= self.length
        return self.observation_space.sample(), 1.0, done, False, dict(self.info)


@pytest.fixture(scope="module")
def teacher():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    return PPO("MlpPolicy", ENV_ID, n_steps=64, batch_size=32, seed=0, device="cpu")  # untrained


def test_a_sampled_recording_is_repeated_by_its_seed(teacher):
    from introspect.introspection.sb3 import record_sb3_activations

    rng_before = torch.get_rng_state()
    a = record_sb3_activations(teacher, LAYERS, episodes=3, seed=3, deterministic=False)
    b = record_sb3_activations(teacher, LAYERS, episodes=3, seed=3, deterministic=False)
    assert len(a["activations"]) == len(b["activations"])
    np.testing.assert_array_equal(a["activations"], b["activations"])
    assert torch.equal(torch.get_rng_state(), rng_before)  # torch's global generator is left as it was


def test_large_label_values_are_refused_before_any_names_are_made(teacher):
    from introspect.introspection.sb3 import record_sb3_activations

    with pytest.raises(ValueError, match="label 5000 is not below"):
        record_sb3_activations(teacher, LAYERS, episodes=2, env=_Fixed(5, {"label": 5000}))


def test_an_episode_that_never_ends_is_refused_at_max_steps(teacher):
    from introspect.introspection.sb3 import MAX_EPISODE_STEPS, record_sb3_activations

    with pytest.raises(ValueError, match="ran 50 steps without ending"):
        record_sb3_activations(teacher, LAYERS, episodes=1, env=_Fixed(None), max_steps=50)
    assert MAX_EPISODE_STEPS == 100_000
    data = record_sb3_activations(teacher, LAYERS, episodes=2, env=_Fixed(50), max_steps=50)  # at the bound: kept
    assert len(data["activations"]) == 100 and json.loads(str(data["meta"]))["max_steps"] == 50


def test_one_layer_name_and_a_label_that_is_not_an_int(teacher):
    from introspect.introspection.sb3 import record_sb3_activations

    data = record_sb3_activations(teacher, "mlp_extractor.policy_net.0", episodes=1, env=_Fixed(4))
    assert data["activations"].shape == (4, 64)
    with pytest.raises(ValueError, match=r"info\['label'\] at step 0 of env 0's episode 0 is 'left'"):
        record_sb3_activations(teacher, LAYERS, episodes=1, env=_Fixed(4, {"label": "left"}))
    with pytest.raises(ValueError, match=r"label_fn\(obs, info\) at step 0 .* is 1.5"):
        record_sb3_activations(teacher, LAYERS, episodes=1, env=_Fixed(4), label_fn=lambda obs, info: 1.5)


def test_a_vec_env_plays_its_share_of_episodes_on_each_env(teacher):
    from stable_baselines3.common.vec_env import DummyVecEnv

    from introspect.introspection.sb3 import record_sb3_activations

    venv = DummyVecEnv([lambda: _Fixed(3), lambda: _Fixed(20)])
    data = record_sb3_activations(teacher, LAYERS, episodes=4, env=venv)
    assert np.bincount(data["episodes"]).tolist() == [3, 3, 20, 20]  # env 0's two episodes, then env 1's
    assert data["returns"].tolist() == [3.0, 3.0, 20.0, 20.0]
    odd = record_sb3_activations(teacher, LAYERS, episodes=3, env=DummyVecEnv([lambda: _Fixed(3), lambda: _Fixed(20)]))
    assert np.bincount(odd["episodes"]).tolist() == [3, 3, 20]


def test_the_wrapper_refuses_a_vae_of_another_teacher(teacher):
    from stable_baselines3 import PPO

    from introspect.introspection.sb3 import InternalStateObservation, record_sb3_activations

    data = record_sb3_activations(teacher, LAYERS, episodes=2, env=_Fixed(10))
    state, _ = train_vae(data["activations"], data["episodes"], VAEConfig(epochs=1))
    vae = load_vae(state)
    env = InternalStateObservation(gym.make(ENV_ID), teacher, vae, recording=data)  # its own teacher: accepted
    assert env.observation_space.shape == (54,)
    other = PPO("MlpPolicy", ENV_ID, n_steps=64, batch_size=32, seed=1, device="cpu")
    with pytest.raises(ValueError, match="policy_sha256"):
        InternalStateObservation(gym.make(ENV_ID), other, vae, recording=data)
    with pytest.raises(ValueError, match="layers"):
        InternalStateObservation(gym.make(ENV_ID), teacher, vae, layers=LAYERS[::-1], recording=data)


def test_a_vae_healths_text_is_one_short_line():
    """print(vae_health(...)) shows what a reader checks first, not the per-dimension lists."""
    from introspect.introspection.records import VaeHealth

    health = VaeHealth(rows=400, latent=50, active_units=3, kl_total=12.5, recon_r2=0.25, collapsed=True,
                       kl_per_dim=[0.25] * 50, var_mu_per_dim=[0.5] * 50)
    text = str(health)
    assert text == "VaeHealth(3/50 active units, KL 12.5 nats, reconstruction R² 0.250, on 400 validation rows, " \
                   "collapsed)"
    assert "\n" not in text and len(text) < 120 and repr(health) != text  # the repr keeps every field
