#!/usr/bin/env python3
"""Writes N three-axis scenarios like tests/scenarios/eval/attitude: a seeded random start
with |roll|, |pitch|, |yaw| up to 60 deg, level target, within 10 deg at 8 s.

    python3 scripts/attitude_starts.py SEED N DIR
"""
import pathlib
import random
import sys

if len(sys.argv) != 4:
    sys.exit(__doc__)
seed, n, out = int(sys.argv[1]), int(sys.argv[2]), pathlib.Path(sys.argv[3])
rng = random.Random(seed)
out.mkdir(parents=True, exist_ok=True)
for i in range(n):
    start = [round(rng.uniform(-60.0, 60.0), 1) for _ in range(3)]
    (out / f"attitude_s{seed}_{i:03}.toml").write_text(
        f"""# Three-axis start {i} of seed {seed} (scripts/attitude_starts.py): level within 10 deg at 8 s.
name = "attitude_s{seed}_{i:03}"
duration_s = 8.0
control_hz = 240.0
gravity_mps2 = [0.0, 0.0, -0.05]
planar = false

[initial]
attitude_deg = [{start[0]}, {start[1]}, {start[2]}]

[target]
attitude_deg = [0.0, 0.0, 0.0]

[success]
tolerance_deg = 10.0
"""
    )
