#!/usr/bin/env python3
"""Writes N landings like tests/scenarios/eval/landing: the A1 in mid-air just above the
ground (its lowest foot 1 to 5 cm above it), legs in the landing stance (each foot under
its hip), coming down at 0.1 to 0.5 m/s along the ground's normal and sliding along it at
up to 0.1 m/s, tilted up to 10 deg from standing square on the ground, any heading,
turning at up to 3 deg/s per axis; the ground level in half of them, else a slope of up to
20 deg (friction 0.8). 12 s: the touchdown and 10 s more to come to rest.

    python3 scripts/landing_starts.py SEED N DIR
"""
import math
import pathlib
import random
import sys

from robust_starts import euler_deg

# the A1's feet in the landing stance (astrodog_env::touchdown::STANCE), trunk frame (m),
# and their collision spheres' radius (urdf/a1.urdf)
FEET = [(sx * 0.183, sy * 0.132, -0.2) for sx in (1, -1) for sy in (1, -1)]
FOOT_RADIUS = 0.02


def qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def axis_angle(axis, angle):
    s = math.sin(angle / 2)
    return (math.cos(angle / 2), axis[0] * s, axis[1] * s, axis[2] * s)


def rotate(q, v):
    w, x, y, z = qmul(qmul(q, (0.0, *v)), (q[0], -q[1], -q[2], -q[3]))
    return (x, y, z)


def main():
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    seed, n, out = int(sys.argv[1]), int(sys.argv[2]), pathlib.Path(sys.argv[3])
    rng = random.Random(seed)
    out.mkdir(parents=True, exist_ok=True)
    for i in range(n):
        slope = 0.0 if i % 2 == 0 else round(rng.uniform(0.0, 20.0), 2)
        s = math.radians(slope)
        # the plane rises along +x: standing square on it is a pitch of -slope
        normal = (-math.sin(s), 0.0, math.cos(s))
        heading = rng.uniform(0.0, 2 * math.pi)
        tilt_dir = rng.uniform(0.0, 2 * math.pi)
        tilt = math.radians(rng.uniform(0.0, 10.0))
        q = qmul(
            qmul(axis_angle((0, 1, 0), -s), axis_angle((0, 0, 1), heading)),
            axis_angle((math.cos(tilt_dir), math.sin(tilt_dir), 0.0), tilt),
        )
        start = euler_deg(q)
        rate = [round(rng.uniform(-3.0, 3.0), 2) for _ in range(3)]
        down = rng.uniform(0.1, 0.5)
        slide_dir = rng.uniform(0.0, 2 * math.pi)
        slide = rng.uniform(0.0, 0.1)
        # along the plane: its x direction (cos s, 0, sin s) and y
        along = (
            slide * math.cos(slide_dir) * math.cos(s),
            slide * math.sin(slide_dir),
            slide * math.cos(slide_dir) * math.sin(s),
        )
        vel = [round(along[k] - down * normal[k], 4) for k in range(3)]
        gap = rng.uniform(0.01, 0.05)
        # the plane through (0, 0, h) with the lowest foot `gap` above it
        lowest = min(sum(n_k * p_k for n_k, p_k in zip(normal, rotate(q, f))) for f in FEET)
        height = round((lowest - FOOT_RADIUS - gap) / normal[2], 4)
        stance = "".join(
            f"{leg}_thigh_joint = 1.0471975511965976\n{leg}_calf_joint = -2.0943951023931953\n"
            for leg in ("FL", "FR", "RL", "RR")
        )
        (out / f"landing_s{seed}_{i:03}.toml").write_text(
            f"""# Landing {i} of seed {seed} (scripts/landing_starts.py): {down:.2f} m/s down onto
# {'level ground' if slope == 0.0 else f'a {slope} deg slope'}, tilted {math.degrees(tilt):.1f} deg, legs in the landing stance.
name = "landing_s{seed}_{i:03}"
duration_s = 12.0
control_hz = 240.0
gravity_mps2 = [0.0, 0.0, -0.05]

[initial]
attitude_deg = {start}
body_rate_dps = {rate}
base_velocity_mps = {vel}

[initial.joints]
{stance}
[target]
attitude_deg = [0.0, {-slope}, 0.0]
free_yaw = true

[success]
tolerance_deg = 10.0

[ground]
height_m = {height}
slope_deg = {slope}
friction = 0.8
"""
        )


if __name__ == "__main__":
    main()
