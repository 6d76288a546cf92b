"""Stable-Baselines3's PPO (python/examples/sb3_ppo.py) on astrodog's vector environment
learns the learning test's small task: pitch 30 deg to level in 2 s, judged on episodes
it never trained on, against the zero policy. Needs python/requirements-torch.txt."""

import tempfile
from pathlib import Path

import numpy as np
from stable_baselines3.common.vec_env import VecNormalize

import astrodog
from conftest import load_example
from astrodog.sb3 import Sb3VecEnv

ROOT = astrodog.source_root()
SMALL = ROOT / "tests/train/pitch30.train.toml"


def example():
    return load_example("sb3_ppo")


def test_the_adapter_follows_sb3s_vec_env_contract():
    venv = Sb3VecEnv(SMALL, num_envs=4)
    venv.seed(3)
    obs = venv.reset()
    assert obs.shape == (4, venv.observation_space.shape[0])
    again = Sb3VecEnv(SMALL, num_envs=4)
    again.seed(3)
    assert np.array_equal(again.reset(), obs), "seed(s) then reset() repeats"
    assert venv.get_attr("render_mode") == [None] * 4 and venv.env_is_wrapped(object) == [False] * 4
    for t in range(40):
        obs, rewards, dones, infos = venv.step(np.zeros((4, 12), np.float32))
        assert rewards.dtype == np.float32 and len(infos) == 4
    assert dones.all(), "a 2 s episode at 20 Hz ends at its 40th decision"
    for info in infos:
        assert info["TimeLimit.truncated"] is True
        assert info["terminal_observation"].shape == obs.shape[1:]
        assert not np.array_equal(info["terminal_observation"], obs[0])
    assert isinstance(VecNormalize(venv), VecNormalize)


def test_sb3_ppo_learns_the_small_pitch_task():
    before = set(Path(tempfile.gettempdir()).glob("SB3-*"))
    r = example().train(SMALL, seed=0)
    assert set(Path(tempfile.gettempdir()).glob("SB3-*")) == before, "no log folder left behind"
    assert r["steps"] >= 240_000
    assert r["zero_success"] == 0.0, "the zero policy cannot turn the trunk"
    assert r["success"] >= 0.8, f"SB3's policy rights {100 * r['success']:.0f} % of unseen starts"
    assert r["final_error_deg"] < r["zero_final_error_deg"] / 2
