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
    """Control steps per second of `envs` environments on `threads` threads, and where a
    `step` call's time goes (ms per call)."""
    venv = astrodog.make_vec_env(config, num_envs=envs, threads=threads)
    obs, _ = venv.reset(seed=0)
    rng = np.random.default_rng(0)
    decisions = 0
    in_step = 0.0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        actions = np.clip(rng.normal(0.0, 0.5, size=(envs, 12)), -1, 1).astype(np.float32)
        t = time.perf_counter()
        obs, *_ = venv.step(actions)
        in_step += time.perf_counter() - t
        decisions += envs
    wall = time.perf_counter() - start
    t = venv._core.timings()
    calls = t["calls"]
    split = {
        "call": 1000 * in_step / calls,
        "parallel": 1000 * t["parallel_s"] / calls,
        "rust_serial": 1000 * t["serial_s"] / calls,
        "python": 1000 * (in_step - t["parallel_s"] - t["serial_s"]) / calls,
    }
    return decisions / wall, decisions * venv.decimation / wall, split


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("config", nargs="?", default="pitch")
    ap.add_argument("--envs", type=int, default=25)
    ap.add_argument("--seconds", type=float, default=10.0)
    a = ap.parse_args()
    cores = os.cpu_count() or 1
    rows = []
    for threads in sorted({1, cores}):
        d, c, split = measure(a.config, a.envs, threads, a.seconds)
        rows.append((threads, d, c))
        print(f"{a.config}: {a.envs} envs on {threads} thread(s): {d:,.0f} decisions/s, {c:,.0f} control steps/s")
        print(
            f"  per step call: {split['call']:.3f} ms = {split['parallel']:.3f} stepping the environments"
            f" + {split['rust_serial']:.3f} gathering and building arrays in Rust + {split['python']:.3f} in Python around it"
        )
    # the overhead of a call itself: one environment, one thread
    _, _, split = measure(a.config, 1, 1, min(a.seconds, 3.0))
    print(
        f"one environment: {split['call']:.3f} ms per step call, of which {split['rust_serial'] + split['python']:.3f} ms"
        " is not stepping (arrays, dicts, the GIL, the threads)"
    )
    if len(rows) > 1:
        print(f"speed-up on {rows[-1][0]} threads: {rows[-1][2] / rows[0][2]:.2f}")


if __name__ == "__main__":
    main()
