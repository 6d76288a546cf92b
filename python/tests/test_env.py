"""The Python package against the Rust env it wraps: Gymnasium's checker, bit-for-bit
transitions, the vector env's auto-reset and thread independence, the runner, errors."""

import json
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import astrodog

ROOT = astrodog.source_root()
# the learning test's small task: pitch 30 deg to level in 2 s, 40 decisions an episode
SMALL = ROOT / "tests/train/pitch30.train.toml"


def actions(n, seed=0):
    return np.random.default_rng(seed).uniform(-1, 1, size=(n, 12)).astype(np.float32)


def test_check_env_passes_without_warnings():
    for env_id, kwargs in [("astrodog/Pitch-v0", {"config": str(SMALL)}), ("astrodog/Robust-v0", {})]:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            env = gym.make(env_id, **kwargs).unwrapped
            check_env(env)
        assert env.observation_space.shape == (env._core.observation_len,)
        assert env.action_space.shape == (12,)


def test_a_seeded_episode_gives_the_rust_envs_transitions_bit_for_bit():
    # the robust task: tumbling starts over SO(3), every perturbation drawn, gyro,
    # previous action and time left observed (so its episode ends at the landing,
    # terminated), decimation 8
    for config, seed in [(SMALL, 7), (astrodog.resolve_config("robust"), 123)]:
        env = astrodog.make_env(config)
        acts = actions(env._core.max_steps, seed)
        obs, _ = env.reset(seed=seed)
        got_obs, got_rew, got_term, got_trunc = [obs], [], [], []
        for a in acts:
            obs, r, term, trunc, info = env.step(a)
            got_obs.append(obs)
            got_rew.append(r)
            got_term.append(term)
            got_trunc.append(trunc)
            if term or trunc:
                break
        ref_obs, ref_rew, ref_term, ref_trunc = astrodog.reference_rollout(str(config), seed, acts)
        ends = "terminated" if "robust" in str(config) else "truncated"
        last = {"terminated": (got_term[-1], ref_term[-1]), "truncated": (got_trunc[-1], ref_trunc[-1])}[ends]
        assert all(last) and not info["blew_up"], f"the episode ran to its end, {ends}"
        assert all(env.observation_space.contains(o) for o in got_obs), "within the space's bounds"
        assert np.array_equal(np.stack(got_obs), ref_obs)
        assert np.array_equal(np.array(got_rew), ref_rew)
        assert got_obs[0].tobytes() == ref_obs[0].tobytes()
        assert list(ref_term) == got_term and list(ref_trunc) == got_trunc


def test_reset_with_a_seed_repeats_and_without_one_goes_on():
    env = astrodog.make_env("attitude")
    a, ia = env.reset(seed=5)
    b, ib = env.reset(seed=5)
    assert np.array_equal(a, b) and np.array_equal(ia["start_deg"], ib["start_deg"])
    c, ic = env.reset()
    assert not np.array_equal(ic["start_deg"], ib["start_deg"]), "the next episode of the stream"


def test_the_vector_env_plays_each_envs_episodes_and_resets_in_the_same_step():
    n, seed = 3, 11
    venv = astrodog.make_vec_env(SMALL, num_envs=n)
    singles = [astrodog.make_env(SMALL) for _ in range(n)]
    vobs, _ = venv.reset(seed=seed)
    sobs = [e.reset(seed=seed + i)[0] for i, e in enumerate(singles)]
    assert np.array_equal(vobs, np.stack(sobs))
    acts = actions(100, 3)  # 40 decisions an episode: two resets and a bit
    ends = 0
    for a in acts:
        batch = np.tile(a, (n, 1))
        vobs, vrew, vterm, vtrunc, info = venv.step(batch)
        for i, e in enumerate(singles):
            o, r, term, trunc, _ = e.step(a)
            assert r == vrew[i] and term == vterm[i] and trunc == vtrunc[i]
            if term or trunc:
                ends += 1
                assert info["_final_obs"][i]
                assert np.array_equal(info["final_obs"][i], o), "the ended episode's last observation"
                o, _ = e.reset()
            assert np.array_equal(vobs[i], o)
    assert ends == 2 * n


def test_next_step_autoreset_resets_in_the_call_after_the_end():
    n, seed = 3, 11
    venv = astrodog.AstrodogVectorEnv(SMALL, num_envs=n, autoreset_mode=gym.vector.AutoresetMode.NEXT_STEP)
    assert venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    singles = [astrodog.make_env(SMALL) for _ in range(n)]
    vobs, _ = venv.reset(seed=seed)
    assert np.array_equal(vobs, np.stack([e.reset(seed=seed + i)[0] for i, e in enumerate(singles)]))
    acts = actions(100, 3)
    ended, ends = False, 0
    for a in acts:
        vobs, vrew, vterm, vtrunc, info = venv.step(np.tile(a, (n, 1)))
        assert "final_obs" not in info
        if ended:  # this call reset every environment and ignored the action
            for i, e in enumerate(singles):
                assert np.array_equal(vobs[i], e.reset()[0]), "the new episode's first observation"
            assert not vrew.any() and not vterm.any() and not vtrunc.any()
            ended = False
            continue
        for i, e in enumerate(singles):
            o, r, term, trunc, _ = e.step(a)
            assert np.array_equal(vobs[i], o), "the episode's own observation, the last one included"
            assert r == vrew[i] and term == vterm[i] and trunc == vtrunc[i]
            ended = term or trunc
        ends += ended
    assert ends == 2
    with pytest.raises(ValueError, match="SAME_STEP or NEXT_STEP"):
        astrodog.AstrodogVectorEnv(SMALL, num_envs=2, autoreset_mode=gym.vector.AutoresetMode.DISABLED)


def test_results_do_not_depend_on_the_thread_count():
    runs = []
    for threads in [1, 2]:
        venv = astrodog.make_vec_env("attitude", num_envs=5, threads=threads)
        assert venv.threads == threads
        obs, _ = venv.reset(seed=2)
        rows = [obs]
        for a in actions(30, 4):
            obs, rew, *_ = venv.step(np.tile(a, (5, 1)))
            rows.append(obs)
            rows.append(rew.astype(np.float32)[:, None].repeat(obs.shape[1], 1))
        runs.append(np.stack(rows))
    assert np.array_equal(runs[0], runs[1])


def test_gymnasium_make_and_make_vec_know_the_shipped_tasks():
    env = gym.make("astrodog/Pitch-v0")
    obs, _ = env.reset(seed=0)
    assert obs.shape == (27,)
    venv = gym.make_vec("astrodog/Attitude-v0", num_envs=4, vectorization_mode="vector_entry_point")
    obs, _ = venv.reset(seed=0)
    # the three-axis task observes its attitude as two rotation matrix columns
    assert obs.shape == (4, 30)
    assert venv.observation_space.contains(obs)
    assert venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP


def test_bad_input_raises_one_line_errors():
    with pytest.raises(astrodog.AstrodogError, match="no training config 'nope'"):
        astrodog.make_env("nope")
    with pytest.raises(astrodog.AstrodogError, match="cannot read") as e:
        astrodog.make_env("/no/such/file.train.toml")
    assert "\n" not in str(e.value)
    env = astrodog.make_env(SMALL)
    with pytest.raises(astrodog.AstrodogError, match="reset"):
        env._core.step(np.zeros(12, np.float32))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="12 values"):
        env.step(np.zeros(11, np.float32))
    with pytest.raises(ValueError, match="not finite"):
        env.step(np.full(12, np.nan, np.float32))
    venv = astrodog.make_vec_env(SMALL, num_envs=2)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2, 12\)"):
        venv._core.step(np.zeros((3, 12), np.float32))
    with pytest.raises(astrodog.AstrodogError, match="scenario"):
        astrodog.run(ROOT / "tests/scenarios/missing.toml")


def test_run_flies_a_shipped_policy_and_writes_the_trajectory(tmp_path):
    out = tmp_path / "pitch.json"
    summary, frames = astrodog.run(
        ROOT / "tests/scenarios/pitch.toml", policy=str(ROOT / "policies/pitch.safetensors"), out=out
    )
    assert summary["success"] is True
    assert frames["q"].shape == (1921, 12) and frames["quat_wxyz"].shape == (1921, 4)
    assert abs(frames["euler_deg"][0, 1] - 140.0) < 1e-4
    doc = json.loads(out.read_text())
    assert doc["format"] == "astrodog-trajectory/1"
    assert len(doc["frames"]) == 1921
    assert doc["frames"][-1]["q"] == frames["q"][-1].tolist()
    assert doc["summary"] == summary


def test_run_with_a_python_controller_and_its_errors():
    seen = []

    def hold_crouched(sensed):
        seen.append(sensed["t"])
        return [0.0, 0.9, -1.8] * 4

    summary, frames = astrodog.run(ROOT / "tests/scenarios/zero_g.toml", controller=hold_crouched, decimation=4)
    assert summary["controller"] == "python controller"
    assert len(seen) == 1920 // 4
    assert np.allclose(frames["targets"][-1], [0.0, 0.9, -1.8] * 4)
    assert abs(frames["q"][-1, 1] - 0.9) < 0.05, "the PD law holds the thigh near its target"

    def broken(sensed):
        raise RuntimeError("controller failed")

    with pytest.raises(RuntimeError, match="controller failed"):
        astrodog.run(ROOT / "tests/scenarios/zero_g.toml", controller=broken)
    with pytest.raises(ValueError, match="12 joint targets"):
        astrodog.run(ROOT / "tests/scenarios/zero_g.toml", controller=lambda s: [0.0] * 3)


def onnx_session(policy, path):
    ort = pytest.importorskip("onnxruntime")
    assert policy.export_onnx(path) == path.stat().st_size
    return ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])


def test_an_exported_onnx_policy_acts_as_astrodog_does_in_onnxruntime(tmp_path):
    for name, config in [("pitch", "pitch"), ("robust.stage2", "robust.stage2")]:
        policy = astrodog.Policy(ROOT / f"policies/{name}.safetensors")
        session = onnx_session(policy, tmp_path / f"{name}.onnx")
        # 1,000 observations of real episodes of the policy's task, acted on by the policy
        venv = astrodog.make_vec_env(config, num_envs=25)
        obs, _ = venv.reset(seed=1)
        batches = []
        for _ in range(40):
            batches.append(obs)
            obs, *_ = venv.step(np.clip(policy.act(obs), -1, 1))
        obs = np.concatenate(batches)
        assert obs.shape[0] == 1000
        (onnx_action,) = session.run(["action"], {"obs": obs})
        # astrodog's tanh is a rational approximation (error below 1e-6)
        assert np.abs(onnx_action - policy.act(obs)).max() < 1e-5
        meta = session.get_modelmeta().custom_metadata_map
        assert meta["decimation"] == policy.metadata["decimation"]
        assert meta["joint_names"].split(",") == astrodog.joint_names()
        assert meta["attitude_encoding"] == policy.metadata["attitude_encoding"]
        assert int(meta["observation_dim"]) == policy.obs_dim == obs.shape[1]


def test_an_onnx_policy_flies_an_episode_as_the_policy_file_does(tmp_path):
    policy = astrodog.Policy(ROOT / "policies/pitch.safetensors")
    session = onnx_session(policy, tmp_path / "pitch.onnx")
    actors = {
        "safetensors": lambda o: policy.act(o[None])[0],
        "onnx": lambda o: session.run(["action"], {"obs": o[None]})[0][0],
    }
    for seed in [3, 4]:
        paths = {}
        for name, act in actors.items():
            env = astrodog.make_env("pitch")
            obs, _ = env.reset(seed=seed)
            errors = []
            while True:
                obs, _, term, trunc, info = env.step(np.clip(act(obs), -1, 1))
                errors.append(info["attitude_error_deg"])
                if term or trunc:
                    break
            paths[name] = np.array(errors)
        a, b = paths["safetensors"], paths["onnx"]
        assert a.shape == b.shape
        # the same path until actions a millionth apart part at the flip (the maneuver is
        # chaotic there: they part by a few degrees), and the same outcome: level within
        # the 10 deg tolerance
        assert np.abs(a[:30] - b[:30]).max() < 0.01
        assert np.abs(a[-1]).max() < 10.0 and np.abs(b[-1]).max() < 10.0, (a[-1], b[-1])
