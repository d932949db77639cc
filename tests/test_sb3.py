"""Introspection of a Stable-Baselines3 policy: recording, the VAE on it, the observation wrapper, a learner."""

import json

import gymnasium as gym
import numpy as np
import pytest
import torch

pytest.importorskip("stable_baselines3")

from gymnasium.utils.env_checker import check_env
from stable_baselines3 import PPO

from introspect.errors import UsageError
from introspect.introspection import VAEConfig, load_vae, train_vae, vae_health
from introspect.introspection.sb3 import (
    SB3_VARIANTS,
    InternalStateObservation,
    policy_layers,
    record_sb3_activations,
    save_activations,
)
from introspect.loading import safe_np_load

ENV_ID = "CartPole-v1"
LAYERS = ["mlp_extractor.policy_net.0", "mlp_extractor.policy_net.2"]  # SB3's default [64, 64] actor MLP


@pytest.fixture(scope="module")
def teacher():
    torch.set_num_threads(1)
    model = PPO("MlpPolicy", ENV_ID, n_steps=128, batch_size=64, n_epochs=2, seed=0, device="cpu")
    model.learn(256)
    return model


@pytest.fixture(scope="module")
def recording(teacher):
    return record_sb3_activations(teacher, LAYERS, episodes=8, seed=3)


@pytest.fixture(scope="module")
def vae(recording):
    state, history = train_vae(recording["activations"], recording["episodes"], VAEConfig(epochs=3, batch_size=64))
    assert len(history) == 3
    return load_vae(state)


def test_default_layers_are_the_actor_mlp(teacher):
    assert policy_layers(teacher) == LAYERS


def test_recording_has_one_row_per_step_of_complete_episodes(recording):
    acts, episodes, steps = recording["activations"], recording["episodes"], recording["steps"]
    assert acts.shape[1] == 128 and acts.dtype == np.float32  # 64 ⊕ 64
    assert len(acts) == len(episodes) == len(steps) == len(recording["labels"])
    assert sorted(set(episodes.tolist())) == list(range(8))
    # CartPole pays 1 per step: an episode's return is its number of rows, so no step is lost or doubled
    lengths = np.bincount(episodes)
    assert np.allclose(lengths, recording["returns"])
    for e in range(8):
        assert steps[episodes == e].tolist() == list(range(lengths[e]))
    # post-Tanh values: inside (-1, 1), and not all equal
    assert np.abs(acts).max() <= 1.0 and acts.std() > 1e-3
    assert recording["label_names"].tolist() == ["none"] and (recording["labels"] == 0).all()
    assert json.loads(str(recording["meta"]))["layers"] == LAYERS


def test_recording_is_the_policys_own_forward(teacher, recording):
    """The first row of episode 0 is the actor MLP's hidden output on that episode's first observation."""
    env = gym.make(ENV_ID)
    obs, _ = env.reset(seed=3)
    net = teacher.policy.mlp_extractor.policy_net
    with torch.no_grad():
        x = torch.as_tensor(obs).unsqueeze(0)
        h1 = net[1](net[0](x))
        h2 = net[3](net[2](h1))
    expected = torch.cat([h1, h2], dim=-1).numpy()[0]
    np.testing.assert_allclose(recording["activations"][0], expected, rtol=1e-5, atol=1e-6)


def test_recording_is_deterministic_and_labels_come_from_label_fn(teacher, recording):
    again = record_sb3_activations(teacher, LAYERS, episodes=8, seed=3, label_fn=lambda obs, info: int(obs[2] > 0),
                                   label_names=["pole left", "pole right"])
    np.testing.assert_allclose(again["activations"], recording["activations"], atol=1e-6)
    assert set(np.unique(again["labels"]).tolist()) == {0, 1}
    assert again["label_names"].tolist() == ["pole left", "pole right"]
    other = record_sb3_activations(teacher, LAYERS, episodes=8, seed=4)
    assert other["activations"].shape != recording["activations"].shape or not np.allclose(
        other["activations"], recording["activations"])


def test_labels_from_the_envs_info(teacher):
    class Labelled(gym.Wrapper):
        def reset(self, **kw):
            obs, info = self.env.reset(**kw)
            return obs, {**info, "label": 2}

        def step(self, action):
            obs, r, term, trunc, info = self.env.step(action)
            return obs, r, term, trunc, {**info, "label": 1}

    data = record_sb3_activations(teacher, LAYERS, episodes=3, seed=0, env=Labelled(gym.make(ENV_ID)))
    first = np.r_[True, data["episodes"][1:] != data["episodes"][:-1]]  # each episode's first row: a reset's info
    assert (data["labels"][first] == 2).all() and (data["labels"][~first] == 1).all()
    assert data["label_names"].tolist() == ["0", "1", "2"]


def test_saved_dataset_has_the_activation_dataset_keys(tmp_path, recording):
    out = tmp_path / "activations.npz"
    save_activations(out, recording)
    data = safe_np_load(out)
    for key in ("activations", "labels", "label_names", "episodes", "steps", "meta"):
        assert key in data
    np.testing.assert_allclose(data["activations"], recording["activations"])
    with pytest.raises(UsageError, match="exists"):  # a dataset is never replaced
        save_activations(out, recording)


def test_vae_on_the_recording_reports_its_health(vae, recording):
    assert vae.input_dim == 128
    health = vae_health(vae, recording["activations"])
    assert health.rows == len(recording["activations"]) and health.latent == 50
    assert 0 <= health.active_units <= 50 and np.isfinite(health.recon_r2)
    assert health.standardized


@pytest.mark.parametrize("variant", SB3_VARIANTS)
def test_wrapper_passes_check_env(teacher, vae, variant):
    env = InternalStateObservation(gym.make(ENV_ID), teacher, vae, variant=variant)
    # the base env's rendering needs pygame, which the wrapper does not touch
    check_env(env, skip_render_check=True)
    extra = {"means": 50, "sample": 50, "means_logvar": 100, "scaled": 128}[variant]
    assert env.observation_space.shape == (4 + extra,)


def test_a_verbose_teacher_wraps_and_the_wrapper_shares_it(vae):
    """A model whose logger writes to stdout (verbose=1) cannot be deep-copied; the wrapper keeps the frozen
    policy and VAE as given, and spec.make() rebuilds it around the same ones."""
    loud = PPO("MlpPolicy", ENV_ID, n_steps=64, batch_size=32, n_epochs=1, seed=0, device="cpu", verbose=1)
    loud.learn(64)
    env = InternalStateObservation(gym.make(ENV_ID), loud, vae, variant="means")
    assert env.policy is loud.policy and env.vae is vae
    check_env(env, skip_render_check=True)


def test_wrapper_appends_the_latent_of_the_policys_activations(teacher, vae, recording):
    env = InternalStateObservation(gym.make(ENV_ID), teacher, vae, variant="means_logvar")
    obs, _ = env.reset(seed=3)  # the recording's first observation (same seed)
    raw, appended = obs[:4], obs[4:]
    with torch.no_grad():
        mu, logvar = vae.encode(torch.from_numpy(recording["activations"][:1]))
    np.testing.assert_allclose(appended, torch.cat([mu, logvar], -1).numpy()[0], rtol=1e-4, atol=1e-5)
    scaled = InternalStateObservation(gym.make(ENV_ID), teacher, vae, variant="scaled")
    obs2, _ = scaled.reset(seed=3)
    np.testing.assert_allclose(obs2[:4], raw)
    expected = vae.scale(torch.from_numpy(recording["activations"][:1])).numpy()[0]
    np.testing.assert_allclose(obs2[4:], expected, rtol=1e-4, atol=1e-5)


def test_sample_variant_is_reproducible_from_the_reset_seed(teacher, vae):
    env = InternalStateObservation(gym.make(ENV_ID), teacher, vae, variant="sample")
    a, _ = env.reset(seed=5)
    b, _ = env.reset(seed=5)
    np.testing.assert_allclose(a, b)
    c, *_ = env.step(0)
    d, *_ = env.step(0)
    assert not np.allclose(c[4:], d[4:])  # a fresh sample each step


def test_bad_input_is_a_value_error_naming_the_problem(teacher, vae):
    with pytest.raises(ValueError, match="unknown variant 'latent'"):
        InternalStateObservation(gym.make(ENV_ID), teacher, vae, variant="latent")
    with pytest.raises(ValueError, match=r"unknown module name.*mlp_extractor\.policy_net\.9"):
        InternalStateObservation(gym.make(ENV_ID), teacher, vae, layers=["mlp_extractor.policy_net.9"])
    with pytest.raises(ValueError, match="VAE takes 128 inputs but layers .* give 64"):
        InternalStateObservation(gym.make(ENV_ID), teacher, vae, layers=["mlp_extractor.policy_net.0"])
    with pytest.raises(ValueError, match="did not run in the policy's predict"):
        record_sb3_activations(teacher, ["mlp_extractor.value_net.0"], episodes=1)
    with pytest.raises(ValueError, match="unknown module name"):
        record_sb3_activations(teacher, ["fc1"], episodes=1)
    with pytest.raises(ValueError, match="episodes must be a positive int"):
        record_sb3_activations(teacher, LAYERS, episodes=0)


def test_a_learner_trains_1000_steps_on_the_wrapped_env(teacher, vae):
    env = InternalStateObservation(gym.make(ENV_ID), teacher, vae, variant="means")
    before = [p.detach().clone() for p in teacher.policy.parameters()]
    learner = PPO("MlpPolicy", env, n_steps=256, batch_size=64, n_epochs=2, seed=1, device="cpu")
    learner.learn(1000)
    assert learner.num_timesteps >= 1000
    assert learner.observation_space.shape == (54,)
    # the teacher is frozen: learning on its internal state does not change it
    assert all(torch.equal(a, b) for a, b in zip(before, teacher.policy.parameters()))
    action, _ = learner.predict(env.reset(seed=0)[0], deterministic=True)
    assert env.action_space.contains(int(action))


def test_sac_records_its_actor_layers():
    from stable_baselines3 import SAC

    model = SAC("MlpPolicy", "Pendulum-v1", learning_starts=50, buffer_size=1000, seed=0, device="cpu",
                policy_kwargs={"net_arch": [32, 32]})
    model.learn(60)
    assert policy_layers(model) == ["actor.latent_pi.0", "actor.latent_pi.2"]
    data = record_sb3_activations(model, episodes=2, seed=0)
    assert data["activations"].shape == (400, 64)  # Pendulum: 200 steps an episode; 32 ⊕ 32 post-ReLU
    assert (data["activations"] >= 0).all()
