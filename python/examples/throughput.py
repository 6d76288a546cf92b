"""Throughput of astrodog's vector environment from Python: control steps per second of a
training config's task, stepped with random actions (as an exploring policy would),
on 1 thread and on every core.

    python python/examples/throughput.py [CONFIG] [--envs N] [--seconds S]
"""

import argparse
import os
import time

import numpy as np

import astrodog


def measure(config, envs, threads, seconds):
    venv = astrodog.make_vec_env(config, num_envs=envs, threads=threads)
    obs, _ = venv.reset(seed=0)
    rng = np.random.default_rng(0)
    decisions = 0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        actions = np.clip(rng.normal(0.0, 0.5, size=(envs, 12)), -1, 1).astype(np.float32)
        obs, *_ = venv.step(actions)
        decisions += envs
    wall = time.perf_counter() - start
    return decisions / wall, decisions * venv.decimation / wall


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("config", nargs="?", default="pitch")
    ap.add_argument("--envs", type=int, default=25)
    ap.add_argument("--seconds", type=float, default=10.0)
    a = ap.parse_args()
    cores = os.cpu_count() or 1
    rows = []
    for threads in sorted({1, cores}):
        d, c = measure(a.config, a.envs, threads, a.seconds)
        rows.append((threads, d, c))
        print(f"{a.config}: {a.envs} envs on {threads} thread(s): {d:,.0f} decisions/s, {c:,.0f} control steps/s")
    if len(rows) > 1:
        print(f"speed-up on {rows[-1][0]} threads: {rows[-1][2] / rows[0][2]:.2f}")


if __name__ == "__main__":
    main()
