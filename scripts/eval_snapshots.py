#!/usr/bin/env python3
"""Evaluates the snapshots of a training run (`run.snapshot_every`) on a scenario set: one
row per snapshot, printed as it is measured and written to a CSV at the end.

    python3 scripts/eval_snapshots.py RUN_DIR SCENARIO_DIR [--fidelity fast|accurate]
        [--every N] [--csv FILE] [key=value ...]

key=value pairs are set in each snapshot's metadata before it flies (with
scripts/policy_meta.py), for example `hold_pose=aim` for the robust recipes, trained with
the steered hold and flown with the aimed one. `--every N` keeps the snapshots whose
update is a multiple of N. The binary is target/release/astrodog (build it first with
`cargo build --release -p astrodog`). The CSV (default RUN_DIR/snapshots.FIDELITY.csv)
has: update, steps, landing_ready, success, work_j, contact_frames_pct,
joint_speed_end_median_radps.
"""
import argparse
import csv
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "scripts"))
import policy_meta  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir")
    ap.add_argument("scenario_dir")
    ap.add_argument("--fidelity", default="fast", choices=["fast", "accurate"])
    ap.add_argument("--every", type=int, default=1)
    ap.add_argument("--csv")
    ap.add_argument("pairs", nargs="*", help="key=value set in each snapshot's metadata")
    a = ap.parse_intermixed_args()
    if a.every < 1:
        sys.exit("--every must be at least 1")
    if any("=" not in p for p in a.pairs):
        sys.exit("metadata pairs are key=value")
    binary = os.path.join(ROOT, "target", "release", "astrodog")
    if not os.access(binary, os.X_OK):
        sys.exit(f"{binary} missing: cargo build --release -p astrodog")
    snaps = os.path.join(a.run_dir, "snapshots")
    if not os.path.isdir(snaps):
        sys.exit(f"{snaps}: no snapshots (run.snapshot_every in the training config)")
    found = []
    for name in os.listdir(snaps):
        m = re.fullmatch(r"policy\.(\d+)\.safetensors", name)
        if m and int(m.group(1)) % a.every == 0:
            found.append((int(m.group(1)), os.path.join(snaps, name)))
    if not found:
        sys.exit(f"{snaps}: no snapshot with an update that is a multiple of {a.every}")
    found.sort()
    steps_of = {}
    metrics = os.path.join(a.run_dir, "metrics.csv")
    if os.path.exists(metrics):
        with open(metrics) as f:
            for row in csv.DictReader(f):
                steps_of[int(row["update"])] = int(row["steps"])
    out = a.csv or os.path.join(a.run_dir, f"snapshots.{a.fidelity}.csv")
    cols = ["update", "steps", "landing_ready", "success", "work_j",
            "contact_frames_pct", "joint_speed_end_median_radps"]
    rows = []
    print(" ".join(cols), flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        for update, path in found:
            policy = path
            if a.pairs:
                policy = os.path.join(tmp, "policy.safetensors")
                policy_meta.main(["policy_meta.py", path, policy] + a.pairs)
            r = subprocess.run([binary, "eval", "--policy", policy, "--scenario",
                                a.scenario_dir, "--fidelity", a.fidelity, "--json"],
                               capture_output=True, text=True)
            if r.returncode != 0:
                sys.exit(f"eval of {path}: {r.stderr.strip()}")
            d = json.loads(r.stdout)
            row = [update, steps_of.get(update, ""),
                   round(d["landing_ready_rate"], 4), round(d["success_rate"], 4),
                   round(d["mean_work_j"], 1),
                   round(100 * d["self_collision_frame_fraction"], 3),
                   round(statistics.median(e["joint_speed_rms_end"]
                                           for e in d["episodes"]), 4)]
            rows.append(row)
            print(" ".join(str(x) for x in row), flush=True)
    tmp_csv = out + ".tmp"
    with open(tmp_csv, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        w.writerows(rows)
    os.replace(tmp_csv, out)
    print(f"-> {out}")


if __name__ == "__main__":
    main()
