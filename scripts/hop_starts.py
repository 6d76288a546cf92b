#!/usr/bin/env python3
"""Writes N hops like tests/scenarios/eval/hop: the A1 standing in its crouch on the
ground (level in half of them, else a slope of up to 20 deg rising along +x, friction
0.8), any heading, pushes off to a flight of 6 to 10 s and 0 to 3 m of travel in any
direction, with takeoff errors (each leg's push 0.85 to 1.15 of the commanded, each
starting 0 to 50 ms late) and under the realistic level of sensing, actuation and model
error of scripts/robust_starts.py. Every third hop (2, 5, 8, ...) is on rough ground:
rocks up to 3 to 5 cm tall (`roughness_m`), laid by a seed of their own, drawn from a
stream apart from the rest so that the other hops' draws are those of a set without
rocks. A push from standing is bounded by friction: the
liftoff velocity must lie within the friction cone about the ground's normal (astrodog
refuses a hop outside it), so the travel is drawn again until the push it needs is
within 70 % of the cone (on 6 s of flight that is up to about 0.5 m, on 10 s about
1.4 m). The target is standing square on the ground, any heading; the episode lasts
the flight and 13 s more (the push-off, and 10 s to come to rest after the touchdown).

    python3 scripts/hop_starts.py SEED N DIR
"""
import math
import pathlib
import random
import sys

from robust_starts import realistic_perturb


FRICTION = 0.8
GRAVITY = 0.05


def push_angle_ratio(slope_deg, direction_deg, flight_s, distance_m):
    """Tangential over normal liftoff speed of a hop (free flight from and to the
    ground's plane, the plane rising along +x, travel towards `direction_deg` about
    its normal from the plane's x axis): the tangent of the push's angle from the
    normal."""
    s, d = math.radians(slope_deg), math.radians(direction_deg)
    n = (-math.sin(s), 0.0, math.cos(s))
    g_n = GRAVITY * math.cos(s)
    # gravity's part along the plane, and the direction of travel on it
    g_t = [0.0 + n[k] * g_n for k in range(3)]
    g_t[2] -= GRAVITY
    h = (math.cos(d) * math.cos(s), math.sin(d), math.cos(d) * math.sin(s))
    v_t = [(distance_m * h[k] - 0.5 * g_t[k] * flight_s**2) / flight_s for k in range(3)]
    return math.sqrt(sum(x * x for x in v_t)) / (0.5 * g_n * flight_s)


def main():
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    seed, n, out = int(sys.argv[1]), int(sys.argv[2]), pathlib.Path(sys.argv[3])
    rng = random.Random(seed)
    rock_rng = random.Random(f"rocks-{seed}")
    out.mkdir(parents=True, exist_ok=True)
    for i in range(n):
        slope = 0.0 if i % 2 == 0 else round(rng.uniform(0.0, 20.0), 2)
        yaw = round(rng.uniform(-180.0, 180.0), 2)
        flight = round(rng.uniform(6.0, 10.0), 2)
        for _ in range(1000):
            distance = round(rng.uniform(0.0, 3.0), 3)
            heading = round(rng.uniform(-180.0, 180.0), 2)
            if push_angle_ratio(slope, yaw + heading, flight, distance) <= 0.7 * FRICTION:
                break
        strength = [round(rng.uniform(0.85, 1.15), 3) for _ in range(4)]
        delay = [round(rng.uniform(0.0, 0.05), 4) for _ in range(4)]
        perturb = realistic_perturb(rng)
        ground = "level ground" if slope == 0.0 else f"a {slope} deg slope"
        rocks = ""
        if i % 3 == 2:
            roughness = round(rock_rng.uniform(0.03, 0.05), 3)
            rocks = f"roughness_m = {roughness}\nseed = {rock_rng.randrange(2**31)}\n"
            ground = f"{ground} with rocks up to {roughness} m"
        (out / f"hop_s{seed}_{i:03}.toml").write_text(
            f"""# Hop {i} of seed {seed} (scripts/hop_starts.py): from {ground}, {flight} s of flight
# and {distance} m of travel, with takeoff errors, under the realistic level.
name = "hop_s{seed}_{i:03}"
duration_s = {round(flight + 13.0, 2)}
control_hz = 240.0
gravity_mps2 = [0.0, 0.0, -0.05]

[initial]
attitude_deg = [0.0, 0.0, {yaw}]

[hop]
flight_s = {flight}
distance_m = {distance}
heading_deg = {heading}
leg_strength = {strength}
push_delay_s = {delay}

[target]
attitude_deg = [0.0, {-slope}, 0.0]
free_yaw = true

[success]
tolerance_deg = 10.0

[ground]
slope_deg = {slope}
friction = {FRICTION}
{rocks}
{perturb}"""
        )


if __name__ == "__main__":
    main()
