"""The MuJoCo sim-to-sim script: an ONNX policy flown in MuJoCo's physics from a
scenario's start, written as astrodog's trajectory JSON."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import astrodog

mujoco = pytest.importorskip("mujoco")
sys.path.insert(0, str(astrodog.source_root() / "python/examples"))
import sim2sim_mujoco  # noqa: E402

ROOT = astrodog.source_root()


def test_the_pitch_policy_levels_the_robot_in_mujoco_and_the_file_fits_the_contract(tmp_path):
    out = tmp_path / "pitch.json"
    assert sim2sim_mujoco.main(
        ["--scenario", str(ROOT / "tests/scenarios/pitch.toml"), "--policy", str(ROOT / "policies/pitch.safetensors"), "--out", str(out)]
    ) == 0
    doc = json.loads(out.read_text())
    assert doc["format"] == "astrodog-trajectory/1"
    assert doc["joint_names"] == astrodog.joint_names()
    frames = doc["frames"]
    assert len(frames) == 1921 and frames[0]["t"] == 0.0
    for key, n in [("base_pos", 3), ("quat_wxyz", 4), ("euler_deg", 3), ("q", 12), ("qd", 12), ("tau", 12)]:
        assert all(len(f[key]) == n for f in frames), key
    assert abs(frames[0]["euler_deg"][1] - 140.0) < 1e-6
    assert doc["summary"]["success"] is True
    assert max(abs(e) for e in doc["summary"]["final_error_deg"]) < 10.0
    # the drive honours the URDF: torques within the effort, joint speeds within the limit
    assert max(abs(t) for f in frames for t in f["tau"]) <= 33.5 + 1e-9
    assert max(abs(v) for f in frames for v in f["qd"]) <= 21.0 + 1e-6
    # astrodog's Rerun recorder takes MuJoCo's file as it takes its own
    binary = Path(os.environ.get("ASTRODOG_BIN", ROOT / "target/debug/astrodog"))
    assert binary.exists(), f"{binary}: the CLI is built by the test command (cargo test) before these tests"
    rrd = tmp_path / "pitch.rrd"
    done = subprocess.run(
        [str(binary), "record", "--scenario", str(ROOT / "tests/scenarios/pitch.toml"), "--trajectory", str(out), "--out", str(rrd)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    if "without the `record` feature" in done.stderr:
        pytest.skip("astrodog built without Rerun")
    assert done.returncode == 0, done.stderr
    assert "1921 frames" in done.stderr and rrd.stat().st_size > 0


def test_the_speed_limit_cut_keeps_the_robots_momentum():
    flight = astrodog.Flight(ROOT / "tests/scenarios/zero_g.toml", ROOT / "policies/attitude.safetensors")
    sc = flight.scenario
    model = sim2sim_mujoco.build_model(ROOT / "urdf/a1.urdf", sc, "rk4", 1)
    data = mujoco.MjData(model)
    names = astrodog.joint_names()
    vadr = [model.joint(n).dofadr[0] for n in names]
    data.qpos[3:7] = [1, 0, 0, 0]
    data.qpos[[model.joint(n).qposadr[0] for n in names]] = sc["initial_joints"]
    data.qvel[vadr] = np.linspace(-40, 40, 12)
    mujoco.mj_forward(model, data)

    def momentum():
        M = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, M)
        return (M @ data.qvel)[:6]

    before = momentum()
    assert sim2sim_mujoco.clamp_joint_speeds(model, data, vadr, np.array(sc["speed_limit_radps"]), np.zeros((model.nv, model.nv)))
    assert np.abs(data.qvel[vadr]).max() <= 21.0 + 1e-12
    assert np.allclose(momentum(), before, atol=1e-9)


def with_hold(src, dst, seconds, pose, **extra):
    """A copy of a policy file whose metadata asks for another landing hold."""
    raw = src.read_bytes()
    n = int.from_bytes(raw[:8], "little")
    header = json.loads(raw[8 : 8 + n])
    header["__metadata__"].update({"hold_last_s": str(seconds), "hold_pose": pose, **extra})
    # the tensors' offsets count from the header's end: keep them by padding to 8
    text = json.dumps(header).encode()
    text += b" " * (-len(text) % 8)
    dst.write_bytes(len(text).to_bytes(8, "little") + text + raw[8 + n :])
    return dst


def test_an_aimed_hold_aims_the_observation_until_the_hold_starts(tmp_path):
    pitch, scenario = ROOT / "policies/pitch.safetensors", ROOT / "tests/scenarios/pitch.toml"
    aimed = astrodog.Flight(scenario, with_hold(pitch, tmp_path / "aim.safetensors", 2.0, "aim"))
    steered = astrodog.Flight(scenario, with_hold(pitch, tmp_path / "steer.safetensors", 2.0, "steer"))
    sc = aimed.scenario
    start_t = (sc["steps"] - int(2.0 * sc["control_hz"])) / sc["control_hz"]
    # tumbling: the aim (where the hold's drift starts) is not the goal
    state = (sc["initial_joints"], [0.0] * 12, [1.0, 0.0, 0.0, 0.0], [0.2, -0.1, 0.1], [0.0] * 12)
    assert not np.allclose(aimed.observe(*state, t=1.0), steered.observe(*state, t=1.0))
    assert np.allclose(aimed.observe(*state, t=start_t), steered.observe(*state, t=start_t))


def test_a_steered_landing_hold_decides_from_the_state_every_decimation_steps(tmp_path):
    policy = with_hold(ROOT / "policies/pitch.safetensors", tmp_path / "steer.safetensors", 2.0, "steer")
    flight = astrodog.Flight(ROOT / "tests/scenarios/pitch.toml", policy)
    sc, dec = flight.scenario, flight.decimation
    start = sc["steps"] - int(2.0 * sc["control_hz"])
    assert flight.decides(start - dec) and not flight.decides(start)
    q, qd = sc["initial_joints"], [0.0] * 12
    level = [1.0, 0.0, 0.0, 0.0]
    assert flight.hold_targets(start - 1, q, qd, level, [0.0, 0.0, 0.0]) is None
    with pytest.raises(ValueError, match="needs q, qd, quat_wxyz and body_rate"):
        flight.hold_targets(start)
    first = flight.hold_targets(start, q, qd, level, [0.0, 0.0, 0.0])
    assert first is not None and len(first) == 12
    assert flight.hold_targets(start + 1, q, qd, level, [0.0, 0.0, 0.0]) is None
    assert flight.hold_targets(start + dec, q, qd, level, [0.0, 0.0, 0.0]) is not None
    # the steered hold flies in MuJoCo as astrodog flies it: level at the end
    out = tmp_path / "steer.json"
    assert sim2sim_mujoco.main(["--scenario", str(ROOT / "tests/scenarios/pitch.toml"), "--policy", str(policy), "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["summary"]["success"] is True
    last = [f["qd"] for f in doc["frames"][-int(sc["control_hz"] * 0.9) :]]
    assert np.sqrt(np.mean(np.square(last))) < 0.5, "the legs are still in the last second"


def test_an_early_handover_starts_the_hold_at_a_decision_from_which_the_trunk_lands_on_the_goal(tmp_path):
    policy = with_hold(
        ROOT / "policies/pitch.safetensors", tmp_path / "drift.safetensors", 2.0, "drift", hold_handover_deg="5"
    )
    flight = astrodog.Flight(ROOT / "tests/scenarios/pitch.toml", policy)
    sc, dec = flight.scenario, flight.decimation
    with pytest.raises(ValueError, match="hands over early: decides needs"):
        flight.decides(dec)
    q, still = sc["initial_joints"], [0.0] * 12
    pitched = sc["initial_quat_wxyz"]
    level = [1.0, 0.0, 0.0, 0.0]
    # the first decision never hands over; far from the goal, none does
    assert flight.decides(0) and flight.decides(dec, q, still, pitched, [0.0, 0.0, 0.0])
    assert flight.hold_targets(dec, q, still, pitched, [0.0, 0.0, 0.0]) is None
    # level and still, legs in the pose the hold moves them to: the hold starts here
    assert not flight.decides(2 * dec, q, still, level, [0.0, 0.0, 0.0])
    assert flight.hold_targets(2 * dec, q, still, level, [0.0, 0.0, 0.0]) is not None
    assert not flight.decides(3 * dec, q, still, level, [0.0, 0.0, 0.0])


def test_the_command_filter_drives_as_astrodog_drives_and_gives_way_to_the_hold(tmp_path):
    pitch, scenario = ROOT / "policies/pitch.safetensors", ROOT / "tests/scenarios/pitch.toml"
    plain = astrodog.Flight(scenario, with_hold(pitch, tmp_path / "plain.safetensors", 2.0, "nominal"))
    smooth = astrodog.Flight(
        scenario, with_hold(pitch, tmp_path / "smooth.safetensors", 2.0, "nominal", action_filter_s="0.04")
    )
    assert plain.action_filter_s == 0.0 and smooth.action_filter_s == 0.04
    sc = smooth.scenario
    q0 = np.array(sc["initial_joints"])
    commanded = (q0 + 0.3).tolist()
    gain = 1.0 - np.exp(-1.0 / (0.04 * sc["control_hz"]))
    # without a filter the drive takes the commanded targets as they are
    assert plain.drive(0, commanded) == commanded
    # with it, a step command is closed by the same share every control step
    first = np.array(smooth.drive(0, commanded))
    second = np.array(smooth.drive(1, commanded))
    assert np.allclose(first, q0 + gain * 0.3)
    assert np.allclose(second, q0 + (1.0 - (1.0 - gain) ** 2) * 0.3)
    # from the hold's start on, the hold's targets act at once
    start = sc["steps"] - int(2.0 * sc["control_hz"])
    held = q0.tolist()
    assert smooth.drive(start, held) == held
    with pytest.raises(ValueError, match="12 values"):
        smooth.drive(start + 1, [0.0] * 3)
