"""Sim-to-sim: fly an astrodog policy, exported to ONNX, in MuJoCo.

MuJoCo loads ``urdf/a1.urdf`` itself (its own URDF importer: masses, inertias, joint
ranges; the fixed feet merged into the calves), the trunk gets a free joint, gravity is
the scenario's, and each joint gets the seed's PD law as a MuJoCo position actuator
(``kp (target - q) - kd qd``, clamped to the URDF's effort); self-contact is frictionless
between links astrodog lets touch; the URDF's joint speed limit is enforced after each
MuJoCo step, momentum kept, as astrodog enforces it. Only what a policy sees and
commands comes from astrodog (``astrodog.Flight``: the observation built by astrodog's
own code from MuJoCo's state, the action's joint targets, the scenario's start and
target); the physics is MuJoCo's. The policy runs in onnxruntime from the file
``astrodog export --onnx`` writes.

    python python/examples/sim2sim_mujoco.py --scenario tests/scenarios/pitch.toml \\
        --policy policies/pitch.safetensors [--onnx pitch.onnx] [--out mujoco.json]
    python python/examples/sim2sim_mujoco.py --set tests/scenarios/eval/pitch --policy policies/pitch.safetensors

It prints the final attitude error and success per scenario (and the success rate of a
set), and with ``--out`` writes the MuJoCo episode as astrodog's trajectory JSON, which
``astrodog serve --trajectories`` shows beside astrodog's own.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import mujoco
import numpy as np
import onnxruntime as ort

import astrodog

INTEGRATORS = {
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}


def build_model(urdf: Path, sc: dict, integrator: str, substeps: int) -> mujoco.MjModel:
    """The URDF in MuJoCo with a free trunk, the scenario's gravity and the PD drive."""
    spec = mujoco.MjSpec.from_file(str(urdf))
    spec.option.gravity = sc["gravity_mps2"]
    spec.option.timestep = 1.0 / sc["control_hz"] / substeps
    spec.option.integrator = INTEGRATORS[integrator]
    # no drag anywhere: momentum is what the maneuver works with
    spec.option.density = 0.0
    spec.option.viscosity = 0.0
    spec.body("trunk").add_freejoint()
    # self-contact as astrodog has it: frictionless (normal force only), between links
    # of different legs and between a leg and the trunk; MuJoCo already leaves out a
    # link and its parent, astrodog also a leg's hip and calf (the foot is the calf's here)
    for g in spec.geoms:
        g.condim = 1
    for leg in ["FL", "FR", "RL", "RR"]:
        e = spec.add_exclude()
        e.bodyname1 = f"{leg}_hip"
        e.bodyname2 = f"{leg}_calf"
    for k, name in enumerate(astrodog.joint_names()):
        a = spec.add_actuator()
        a.name = name
        a.target = name
        a.trntype = mujoco.mjtTrn.mjTRN_JOINT
        # a position servo: force = gain ctrl + bias, gain kp, bias -kp q - kd qd
        a.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        a.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        gain = np.zeros(10)
        gain[0] = sc["kp"]
        bias = np.zeros(10)
        bias[1:3] = [-sc["kp"], -sc["kd"]]
        a.gainprm = gain
        a.biasprm = bias
        a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        a.forcerange = [-sc["effort_nm"][k], sc["effort_nm"][k]]
    model = spec.compile()
    # MuJoCo's URDF importer adds no joint damping, friction or armature: nothing but the
    # drive acts between the links
    assert not model.dof_damping.any() and not model.dof_frictionloss.any() and not model.dof_armature.any()
    return model


def clamp_joint_speeds(model, data, vadr, limit, M):
    """The URDF's joint speed limit, which MuJoCo (like rapier) does not enforce, as
    astrodog enforces it: joint speeds past it are cut back to it, and the trunk's
    velocity changes so that the whole robot's momentum stays (the cut is internal:
    ``dv_root = -M_rr^-1 M_rj dv_joints``, M MuJoCo's own mass matrix)."""
    qd = data.qvel[vadr]
    cut = np.clip(qd, -limit, limit) - qd
    if not cut.any():
        return False
    mujoco.mj_fullM(model, data, M)
    root = -np.linalg.solve(M[:6, :6], M[:6, vadr] @ cut)
    data.qvel[:6] += root
    data.qvel[vadr] += cut
    return True


def fly(flight: astrodog.Flight, session: ort.InferenceSession, urdf: Path, integrator="rk4", substeps=1):
    """One episode in MuJoCo; returns (summary, trajectory document)."""
    sc = flight.scenario
    if sc["planar"]:
        raise SystemExit(f"{sc['name']}: planar (air-bearing) scenarios are not modelled in MuJoCo here")
    model = build_model(urdf, sc, integrator, substeps)
    data = mujoco.MjData(model)
    names = astrodog.joint_names()
    qadr = [model.joint(n).qposadr[0] for n in names]
    vadr = [model.joint(n).dofadr[0] for n in names]
    free = model.joint(0)
    assert free.type[0] == mujoco.mjtJoint.mjJNT_FREE
    data.qpos[3:7] = sc["initial_quat_wxyz"]
    data.qpos[qadr] = sc["initial_joints"]
    # the free joint's angular velocity is in the trunk's frame, as the scenario's rate
    data.qvel[3:6] = sc["initial_body_rate_radps"]
    data.ctrl[:] = sc["initial_joints"]
    commanded = list(sc["initial_joints"])
    mujoco.mj_forward(model, data)

    previous = np.zeros(12, np.float32)
    limit = np.array(sc["speed_limit_radps"])
    M = np.zeros((model.nv, model.nv))
    frames = []
    tol = sc["tolerance_deg"]
    within_since = None

    trunk = model.body("trunk").id
    drift = [0.0]
    mujoco.mj_subtreeVel(model, data)
    l0 = data.subtree_angmom[trunk].copy()

    def frame(t):
        # the whole robot's angular momentum about its centre of mass (no external
        # torque acts: it should not change)
        mujoco.mj_subtreeVel(model, data)
        drift[0] = max(drift[0], float(np.linalg.norm(data.subtree_angmom[trunk] - l0)))
        quat = data.qpos[3:7].tolist()
        err = flight.error_deg(quat)
        frames.append(
            {
                "t": t,
                "base_pos": data.qpos[0:3].tolist(),
                "quat_wxyz": quat,
                "euler_deg": flight.euler_deg(quat),
                "q": data.qpos[qadr].tolist(),
                "qd": data.qvel[vadr].tolist(),
                "tau": data.actuator_force.tolist(),
                "targets": data.ctrl.tolist(),
                "self_collisions": [],
                "reward": {},
                "attitude_error_deg": err,
            }
        )
        return err

    err = frame(0.0)
    for step in range(sc["steps"]):
        if flight.decides(
            step,
            data.qpos[qadr].tolist(),
            data.qvel[vadr].tolist(),
            data.qpos[3:7].tolist(),
            data.qvel[3:6].tolist(),
        ):
            obs = flight.observe(
                data.qpos[qadr].tolist(),
                data.qvel[vadr].tolist(),
                data.qpos[3:7].tolist(),
                data.qvel[3:6].tolist(),
                previous.tolist(),
                step / sc["control_hz"],
            )
            (action,) = session.run(["action"], {"obs": obs[None].astype(np.float32)})
            previous = np.clip(action[0], -1.0, 1.0).astype(np.float32)
            commanded = flight.targets(previous.tolist())
        elif (
            held := flight.hold_targets(
                step,
                data.qpos[qadr].tolist(),
                data.qvel[vadr].tolist(),
                data.qpos[3:7].tolist(),
                data.qvel[3:6].tolist(),
            )
        ) is not None:
            commanded = held
        # the policy's command filter, if its file has one, as astrodog drives it
        data.ctrl[:] = flight.drive(step, commanded)
        for _ in range(substeps):
            mujoco.mj_step(model, data)
            clamp_joint_speeds(model, data, vadr, limit, M)
        t = (step + 1) / sc["control_hz"]
        err = frame(t)
        if tol is not None and max(abs(e) for e in err) <= tol:
            within_since = t if within_since is None else within_since
        else:
            within_since = None
    success = None if tol is None else bool(max(abs(e) for e in err) <= tol)
    summary = {
        "scenario": sc["name"],
        "controller": "onnx policy in MuJoCo",
        "engine": f"mujoco {mujoco.__version__}, {integrator}, {substeps} step(s) per control step",
        "steps": sc["steps"],
        "final_error_deg": err,
        "time_to_tolerance_s": within_since,
        "success": success,
        # largest change of angular momentum about the centre of mass (N m s)
        "angular_momentum_drift": drift[0],
    }
    doc = {
        "format": "astrodog-trajectory/1",
        "control_hz": sc["control_hz"],
        "joint_names": names,
        "scenario": sc["name"],
        "frames": frames,
        "summary": summary,
    }
    return summary, doc


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    where = ap.add_mutually_exclusive_group(required=True)
    where.add_argument("--scenario", type=Path, help="one scenario file")
    where.add_argument("--set", type=Path, help="a folder of scenarios (an eval set)")
    ap.add_argument("--policy", type=Path, required=True, help="the astrodog policy file (safetensors)")
    ap.add_argument("--onnx", type=Path, help="its ONNX export (made from --policy when absent)")
    ap.add_argument("--urdf", type=Path, default=astrodog.source_root() / "urdf/a1.urdf")
    ap.add_argument("--integrator", choices=sorted(INTEGRATORS), default="rk4")
    ap.add_argument("--substeps", type=int, default=1, help="MuJoCo steps per control step")
    ap.add_argument("--limit", type=int, help="at most this many scenarios of a set")
    ap.add_argument("--out", type=Path, help="the trajectory JSON (one scenario) or a folder (a set)")
    ap.add_argument("--json", action="store_true", help="print the summaries as one JSON object")
    a = ap.parse_args(argv)

    onnx = a.onnx
    if onnx is None:
        onnx = Path(tempfile.mkdtemp()) / "policy.onnx"
        astrodog.Policy(a.policy).export_onnx(onnx)
    session = ort.InferenceSession(str(onnx), providers=["CPUExecutionProvider"])
    scenarios = [a.scenario] if a.scenario else sorted(a.set.glob("*.toml"))[: a.limit]
    if not scenarios:
        raise SystemExit(f"no scenarios in {a.set}")
    summaries = []
    for path in scenarios:
        flight = astrodog.Flight(path, a.policy, a.urdf)
        summary, doc = fly(flight, session, a.urdf, a.integrator, a.substeps)
        summaries.append(summary)
        if a.out:
            out = a.out if a.scenario else a.out / f"{path.stem}.json"
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_text(json.dumps(doc))
        if not a.json:
            e = summary["final_error_deg"]
            print(f"{path.stem}: final error roll {e[0]:.2f} pitch {e[1]:.2f} yaw {e[2]:.2f} deg, success {summary['success']}")
    rate = np.mean([bool(s["success"]) for s in summaries])
    if a.json:
        print(json.dumps({"episodes": summaries, "success_rate": rate}))
    else:
        print(f"success {rate:.0%} of {len(summaries)} in MuJoCo ({summaries[0]['engine']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
