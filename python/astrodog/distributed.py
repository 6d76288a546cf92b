"""astrodog's own training on Ray: its PPO, its configs, its checkpoints and policy files,
with the rollouts spread over Ray actors.

The driver holds the learner (a :class:`astrodog._astrodog.Trainer`: PPO update, metrics,
checkpoints, the policy file, exactly as ``astrodog train`` writes them). Each actor holds
a :class:`astrodog._astrodog.RolloutWorker`, the Rust environments of its share of the
config's ``run.envs``, and is sent the current weights at every update; it steps its
environments in Rust with the GIL released and returns its part of the batch as NumPy
arrays. Actor ``w`` draws the random stream of (seed, update, ``w``), as thread ``w`` of
``astrodog train`` does, so a run on N actors is bit for bit ``astrodog train`` with
``run.threads = N``, on one machine or on a cluster; resuming works the same way
(``resume=True``).

On one machine::

    python -m astrodog.distributed policies/pitch.train.toml runs/pitch-ray --actors 2

On a Ray cluster (astrodog installed on every node; the config is read on the driver
and sent to the actors, so the nodes need no copy of the repository)::

    python -m astrodog.distributed policies/attitude.train.toml runs/att --address auto --actors 64
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any, Callable, Optional, Union

from . import _astrodog
from .envs import resolve_config

_Path = Union[str, Path]


class _Worker:
    """The body of a Ray actor: one RolloutWorker."""

    def __init__(self, task: str, urdf: Optional[str]) -> None:
        self.worker = _astrodog.RolloutWorker(task, urdf)

    def collect(self, learner: bytes, update: int, index: int, first: int, end: int) -> dict:
        return self.worker.collect(learner, update, index, first, end)


def _print_update(rec: dict, total: int) -> None:
    print(
        f"update {rec['update']:>5}  steps {rec['steps']:>10}/{total}  "
        f"return {rec['mean_return']:8.3f}  success {100 * rec['success_rate']:5.1f} %  "
        f"rollout {rec['rollout_s']:6.2f} s ({rec['rollout_steps_per_s']:8.0f} steps/s)  "
        f"update {rec['update_s']:5.2f} s",
        flush=True,
    )


def train(
    config: _Path,
    out: _Path,
    *,
    actors: Optional[int] = None,
    address: Optional[str] = None,
    steps: Optional[int] = None,
    resume: bool = False,
    force: bool = False,
    urdf: Optional[_Path] = None,
    on_update: Optional[Callable[[dict, int], Any]] = _print_update,
) -> dict:
    """Trains the config ``config`` (a path or a shipped config's name) into the folder
    ``out`` with its rollouts on ``actors`` Ray actors (default: one per CPU of the Ray
    cluster, at most ``run.envs``).

    Connects to the Ray cluster at ``address`` (``"auto"``, ``"ray://host:10001"``) or,
    when Ray is not initialised yet and no address is given, starts a local one.
    ``on_update(record, total_steps)`` is called after every update with the metrics row
    (``metrics.csv``'s columns). Returns the run's summary (``policy`` is the policy
    file's path). On Ctrl-C the checkpoint and the policy are saved before the
    ``KeyboardInterrupt`` goes on (resume with ``resume=True``).
    """
    import ray

    if address is not None and ray.is_initialized():
        raise ValueError("Ray is already initialised: pass address=None")
    urdf_s = None if urdf is None else str(urdf)
    # the run is opened (config, folder, checkpoint checked) before Ray starts
    trainer = _astrodog.Trainer(str(resolve_config(config)), str(out), steps, resume, force, urdf_s)
    started_ray = not ray.is_initialized()
    if started_ray:
        ray.init(address=address, include_dashboard=False, logging_level="warning")
    workers = []
    try:
        if actors is None:
            cpus = int(ray.cluster_resources().get("CPU", 1))
            actors = max(1, min(cpus, trainer.num_envs))
        plan = trainer.plan(actors)
        task = trainer.task()
        remote_worker = ray.remote(num_cpus=1)(_Worker)
        workers = [remote_worker.remote(task, urdf_s) for _ in plan]
        while not trainer.done:
            learner = ray.put(trainer.learner())
            update = trainer.update
            parts = ray.get(
                [
                    w.collect.remote(learner, update, i, first, end)
                    for i, (w, (first, end)) in enumerate(zip(workers, plan))
                ]
            )
            rec = trainer.apply(parts)
            if on_update is not None:
                on_update(rec, trainer.total_steps)
    except KeyboardInterrupt:
        trainer.finish(interrupted=True)
        raise
    finally:
        for w in workers:
            ray.kill(w)
        if started_ray:
            ray.shutdown()
    return trainer.finish()


def main(argv: Optional[list] = None) -> int:
    """``python -m astrodog.distributed CONFIG OUT [--actors N] [--address A] ...``"""
    p = argparse.ArgumentParser(
        prog="python -m astrodog.distributed",
        description="astrodog's training (its PPO, config and policy file) with the rollouts on Ray actors",
    )
    p.add_argument("config", help="training config (*.train.toml) or a shipped config's name")
    p.add_argument("out", help="run folder: metrics.csv, checkpoint.safetensors, policy.safetensors")
    p.add_argument("--actors", type=int, help="rollout actors (default: one per CPU of the cluster)")
    p.add_argument("--address", help="Ray cluster address (default: start a local Ray)")
    p.add_argument("--steps", type=int, help="override the config's total steps")
    p.add_argument("--resume", action="store_true", help="continue from the checkpoint in OUT")
    p.add_argument("--force", action="store_true", help="move a previous run in OUT aside")
    p.add_argument("--urdf", help="robot URDF (default: the built-in A1); must exist on every node")
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    try:
        s = train(
            a.config,
            a.out,
            actors=a.actors,
            address=a.address,
            steps=a.steps,
            resume=a.resume,
            force=a.force,
            urdf=a.urdf,
        )
    except (_astrodog.AstrodogError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted: checkpoint saved; continue with --resume", file=sys.stderr)
        return 130
    print(
        f"trained {s['steps']} steps in {s['updates']} updates "
        f"({time.perf_counter() - t0:.1f} s this sitting); policy: {s['policy']}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
