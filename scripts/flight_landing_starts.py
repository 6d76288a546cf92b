#!/usr/bin/env python3
"""Turns takeoffs like tests/scenarios/eval/robust (any attitude, tumbling, perturbed, to a
landing attitude within 30 deg of level) into whole flights with a landing, like
tests/scenarios/eval/flight_landing: the same start, target and perturbation, and a ground
square to the target attitude (its normal the target's up axis; friction 0.8) whose
plane passes 1 m below the trunk's origin, the trunk moving along the normal so that free
flight brings it down after about 8 s (the stepper predicts the touchdown exactly from
the start); 18 s in all: the flight and 10 s to come to rest.

    python3 scripts/flight_landing_starts.py SRC_DIR OUT_DIR
"""
import math
import pathlib
import sys
import tomllib

FLIGHT_S = 8.0
CLEARANCE_M = 1.0
# the centre of mass's height standing in the landing stance (Robot::standing_heights), m
STANDING_COM_M = 0.20
GRAVITY = 0.05


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    src, out = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])
    out.mkdir(parents=True, exist_ok=True)
    for path in sorted(src.glob("*.toml")):
        text = path.read_text()
        sc = tomllib.loads(text)
        roll, pitch, _ = (math.radians(a) for a in sc["target"]["attitude_deg"])
        # the target's up axis: Rx(roll) Ry(pitch) z (astrodog_sim::attitude)
        n = (
            math.sin(pitch),
            -math.cos(pitch) * math.sin(roll),
            math.cos(pitch) * math.cos(roll),
        )
        # h(t) = h0 + v t - g n_z t^2 / 2 reaches the standing height at FLIGHT_S
        v = (STANDING_COM_M - CLEARANCE_M + 0.5 * GRAVITY * n[2] * FLIGHT_S**2) / FLIGHT_S
        velocity = [round(v * k, 5) for k in n]
        height = round(-CLEARANCE_M / n[2], 5)
        name = sc["name"].replace("robust", "flight_landing")
        lines = []
        for line in text.splitlines():
            if line.startswith("name = "):
                line = f'name = "{name}"'
            elif line.startswith("duration_s = "):
                line = f"duration_s = {FLIGHT_S + 10.0}"
            elif line.startswith("body_rate_dps"):
                line += f"\nbase_velocity_mps = {velocity}"
            elif line.startswith("# Perturbed takeoff"):
                line = f"# From {path.name} (scripts/flight_landing_starts.py): its start, target and perturbation,"
            elif line.startswith("# to a landing attitude"):
                line = "# a ground square to the target about 8 s of flight away, and 10 s to come to rest."
            lines.append(line)
        lines += [
            "",
            "[ground]",
            f"height_m = {height}",
            f"normal = [{n[0]:.6f}, {n[1]:.6f}, {n[2]:.6f}]",
            "friction = 0.8",
            "",
        ]
        (out / path.name.replace("robust", "flight_landing")).write_text("\n".join(lines))


if __name__ == "__main__":
    main()
