"""RLlib's PPO (python/examples/rllib_ppo.py) on astrodog's vector environment in an RLlib
env runner, on a local Ray of 2 CPUs: it samples whole episodes of the task's length
(next-step autoreset as RLlib expects it: a wrong reset protocol shows as episodes of
another length) and trains. Needs python/requirements-torch.txt."""

import ray

import astrodog
from conftest import load_example

ROOT = astrodog.source_root()
SMALL = ROOT / "tests/train/pitch30.train.toml"


def example():
    return load_example("rllib_ppo")


def test_rllib_ppo_samples_whole_episodes_and_trains():
    ray.init(num_cpus=2, include_dashboard=False, logging_level="warning")
    try:
        lines = []
        r = example().train(SMALL, steps=3 * 1600, log=lines.append)
    finally:
        ray.shutdown()
    assert len(lines) == 3 and r["steps"] == 3 * 1600
    # 40 environments x 40 decisions an iteration: every episode is 2 s at 20 Hz
    assert r["episodes"] == 3 * 40
    assert r["episode_len_mean"] == 40.0
    assert 0.0 <= r["success"] <= 1.0 and 0.0 < r["final_error_deg"] < 180.0
