"""astrodog's training with its rollouts on Ray actors (astrodog.distributed), on a local
Ray of 2 CPUs: the same run as `astrodog train` with as many threads, bit for bit, and the
learning test's small task learnt."""

import csv
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import astrodog
from astrodog import distributed

ray = pytest.importorskip("ray")

ROOT = astrodog.source_root()
SMALL = ROOT / "tests/train/pitch30.train.toml"
# timing columns differ from run to run; every other column is a function of the seed
TIMING = {"wall_s", "rollout_steps_per_s", "rollout_s", "update_s", "physics_share"}


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, logging_level="warning")
    yield
    ray.shutdown()


def astrodog_bin() -> Path:
    b = Path(os.environ.get("ASTRODOG_BIN", ROOT / "target/debug/astrodog"))
    assert b.exists(), f"{b}: the CLI is built by the test command (cargo test) before these tests"
    return b


def small_config(tmp_path, threads):
    """The learning test's config, with absolute paths and a fixed thread count."""
    text = SMALL.read_text().replace('"../scenarios/', f'"{ROOT}/tests/scenarios/')
    text = text.replace("seed = 7\n", f"seed = 7\nthreads = {threads}\n")
    path = tmp_path / "small.train.toml"
    path.write_text(text)
    return path


def rows(run):
    with open(run / "metrics.csv") as f:
        return [{k: v for k, v in r.items() if k not in TIMING} for r in csv.DictReader(f)]


def same_policy(a, b):
    pa, pb = astrodog.Policy(a), astrodog.Policy(b)
    obs = np.random.default_rng(0).normal(size=(64, pa.obs_dim)).astype(np.float32)
    return np.array_equal(pa.act(obs), pb.act(obs))


def test_a_ray_run_is_astrodog_train_with_as_many_threads_bit_for_bit(tmp_path, local_ray):
    config = small_config(tmp_path, threads=2)
    steps = 6 * 1600
    subprocess.run(
        [astrodog_bin(), "train", "--config", config, "--steps", str(steps), "--out", tmp_path / "cli"],
        check=True,
        capture_output=True,
    )
    seen = []
    summary = distributed.train(
        config, tmp_path / "ray", actors=2, steps=steps, on_update=lambda rec, total: seen.append(rec)
    )
    assert summary["updates"] == 6 and summary["steps"] == steps
    assert [r["update"] for r in seen] == list(range(1, 7))
    assert rows(tmp_path / "ray") == rows(tmp_path / "cli")
    assert same_policy(tmp_path / "ray/policy.safetensors", tmp_path / "cli/policy.safetensors")

    # resumed on Ray for 3 more updates = 9 updates of `astrodog train` at once
    subprocess.run(
        [astrodog_bin(), "train", "--config", config, "--steps", str(steps + 3 * 1600), "--out", tmp_path / "cli9"],
        check=True,
        capture_output=True,
    )
    distributed.train(config, tmp_path / "ray", actors=2, steps=steps + 3 * 1600, resume=True, on_update=None)
    assert rows(tmp_path / "ray") == rows(tmp_path / "cli9")
    assert same_policy(tmp_path / "ray/policy.safetensors", tmp_path / "cli9/policy.safetensors")


def test_two_ray_actors_learn_the_small_pitch_task_and_write_a_policy_file(tmp_path, local_ray):
    records = []
    summary = distributed.train(SMALL, tmp_path / "run", actors=2, on_update=lambda rec, total: records.append(rec))
    policy = Path(summary["policy"])
    assert policy.exists() and (tmp_path / "run/checkpoint.safetensors").exists()
    assert len(records) == summary["updates"] == 150
    meta = astrodog.Policy(policy).metadata
    assert meta["control_hz"] == "20" and meta["training_config"] == SMALL.read_text()

    # judged as tests/learning.rs judges `astrodog train`'s policy: pitch starts 25..35 deg
    scenario = (ROOT / "tests/scenarios/pitch30_2s.toml").read_text()
    ok = {}
    for pitch in [25.0, 28.0, 30.0, 32.0, 35.0]:
        path = tmp_path / f"pitch{pitch:.0f}.toml"
        path.write_text(scenario.replace("attitude_deg = [0.0, 30.0, 0.0]", f"attitude_deg = [0.0, {pitch}, 0.0]", 1))
        trained, _ = astrodog.run(path, policy=str(policy))
        zero, _ = astrodog.run(path)
        assert zero["success"] is False, "the zero policy cannot turn the trunk"
        ok[pitch] = trained["success"]
    assert sum(ok.values()) >= 4, f"the Ray-trained policy succeeds on {ok}"


def test_bad_input_is_refused_in_one_line(tmp_path):
    trainer = astrodog._astrodog.Trainer(str(SMALL), str(tmp_path / "run"))
    with pytest.raises(ValueError, match=r"workers must be in \[1, 40\]"):
        trainer.plan(41)
    with pytest.raises(astrodog.AstrodogError, match="call learner"):
        trainer.apply([])
    trainer.learner()
    with pytest.raises(astrodog.AstrodogError, match="hold 0 environments"):
        trainer.apply([])
    with pytest.raises(astrodog.AstrodogError, match="not a task"):
        astrodog._astrodog.RolloutWorker("run = 1")
    worker = astrodog._astrodog.RolloutWorker(trainer.task())
    with pytest.raises(astrodog.AstrodogError, match="checkpoint"):
        worker.collect(b"not a learner", 0, 0, 0, 20)
    part = worker.collect(trainer.learner(), 0, 0, 0, 20)
    assert part["obs"].shape[:2] == (40, 20) and part["actions"].shape == (40, 20, 12)
    assert part["dones"].dtype == np.bool_ and part["dones"][-1].all(), "every episode ends with the update"
    with pytest.raises(astrodog.AstrodogError, match="rollout part 1 holds 40 steps of 6 observations"):
        trainer.apply([part, dict(part, obs=part["obs"][:10])])
    with pytest.raises(astrodog.AstrodogError, match="--resume: no checkpoint"):
        astrodog._astrodog.Trainer(str(SMALL), str(tmp_path / "none"), resume=True)
    trainer.finish()
    with pytest.raises(astrodog.AstrodogError, match="finished"):
        trainer.learner()


def test_the_command_line_refuses_bad_input_in_one_line_before_starting_ray(tmp_path):
    for args, message in [
        ([str(tmp_path / "none.train.toml"), str(tmp_path / "run")], "cannot read"),
        ([str(SMALL), str(tmp_path / "run2"), "--actors", "41"], "workers must be in [1, 40]"),
    ]:
        p = subprocess.run(
            [sys.executable, "-m", "astrodog.distributed", *args], capture_output=True, text=True
        )
        assert p.returncode == 1, p.stderr
        lines = p.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], p.stderr
