#!/usr/bin/env python3
"""Writes N perturbed takeoffs like tests/scenarios/eval/robust: a start drawn uniformly
over all of SO(3) (upside down included), tumbling at up to 10 deg/s per axis, to a
landing attitude with any heading (level in a third of them, else a slope tilted up to
30 deg), under the realistic level of sensing, actuation and model error (README,
"Robustness"): latency 0 to 5 control steps (up to 20.8 ms), attitude noise 2 deg rms
and a bias up to 2 deg per axis, joint noise 0.005 rad and 0.05 rad/s, mass, inertia
and PD gains within +-20 %, payload up to 1 kg. Within 10 deg at 8 s.

    python3 scripts/robust_starts.py SEED N DIR
"""
import math
import pathlib
import random
import sys


def uniform_rotation(rng):
    """Shoemake's uniform unit quaternion (w, x, y, z)."""
    u1, u2, u3 = rng.random(), rng.random(), rng.random()
    a, b = math.sqrt(1 - u1), math.sqrt(u1)
    t = 2 * math.pi
    return (a * math.sin(t * u2), a * math.cos(t * u2), b * math.sin(t * u3), b * math.cos(t * u3))


def euler_deg(q):
    """[roll, pitch, yaw] of R = Rz(yaw) Rx(roll) Ry(pitch) (astrodog_sim::attitude)."""
    w, x, y, z = q
    r21 = 2 * (y * z + w * x)
    r20 = 2 * (x * z - w * y)
    r22 = 1 - 2 * (x * x + y * y)
    r01 = 2 * (x * y - w * z)
    r11 = 1 - 2 * (x * x + z * z)
    roll = math.asin(max(-1.0, min(1.0, r21)))
    pitch = math.atan2(-r20, r22)
    yaw = math.atan2(-r01, r11)
    return [round(math.degrees(v), 2) for v in (roll, pitch, yaw)]


def realistic_perturb(rng):
    """A `[perturb]` table drawn at the realistic level (the module's docstring)."""
    u = lambda lo, hi: round(rng.uniform(lo, hi), 4)
    latency_steps = rng.randint(0, 5)
    bias = [u(-2.0, 2.0) for _ in range(3)]
    return f"""[perturb]
latency_s = {latency_steps / 240.0:.6f}
attitude_noise_deg = 2.0
attitude_bias_deg = {bias}
joint_noise_rad = 0.005
joint_speed_noise_radps = 0.05
kp_scale = {u(0.8, 1.2)}
kd_scale = {u(0.8, 1.2)}
mass_scale = {u(0.8, 1.2)}
inertia_scale = {u(0.8, 1.2)}
payload_kg = {u(0.0, 1.0)}
seed = {rng.randrange(1 << 32)}
"""


def main():
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    seed, n, out = int(sys.argv[1]), int(sys.argv[2]), pathlib.Path(sys.argv[3])
    rng = random.Random(seed)
    out.mkdir(parents=True, exist_ok=True)
    for i in range(n):
        start = euler_deg(uniform_rotation(rng))
        rate = [round(rng.uniform(-10.0, 10.0), 2) for _ in range(3)]
        if i % 3 == 0:
            target = [0.0, 0.0, 0.0]
        else:
            # a slope: tilt up to 30 deg toward a random direction
            tilt, heading = rng.uniform(0.0, 30.0), rng.uniform(0.0, 2 * math.pi)
            target = [round(tilt * math.sin(heading), 2), round(tilt * math.cos(heading), 2), 0.0]
        perturb = realistic_perturb(rng)
        (out / f"robust_s{seed}_{i:03}.toml").write_text(
            f"""# Perturbed takeoff {i} of seed {seed} (scripts/robust_starts.py): any start, tumbling,
# to a landing attitude with any heading, under the realistic level; within 10 deg at 8 s.
name = "robust_s{seed}_{i:03}"
duration_s = 8.0
control_hz = 240.0
gravity_mps2 = [0.0, 0.0, -0.05]

[initial]
attitude_deg = {start}
body_rate_dps = {rate}

[target]
attitude_deg = {target}
free_yaw = true

[success]
tolerance_deg = 10.0

{perturb}"""
        )


if __name__ == "__main__":
    main()
