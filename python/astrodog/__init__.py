"""astrodog from Python.

A four-legged robot rights itself in mid-air on an asteroid. This package exposes
astrodog's Rust simulator and MDP (the same observations, actions, rewards, decimation,
perturbations and termination as ``astrodog train``) as Gymnasium environments, and its
one episode runner for scripting::

    import astrodog, gymnasium as gym
    env = astrodog.make_env("attitude")            # policies/attitude.train.toml
    obs, info = env.reset(seed=0)
    envs = astrodog.make_vec_env("pitch", num_envs=32)   # stepped in Rust on every core
    env = gym.make("astrodog/Pitch-v0")
    summary, frames = astrodog.run("tests/scenarios/pitch.toml", policy="policies/pitch.safetensors")

``astrodog.distributed.train(config, out, actors=N)`` is ``astrodog train`` with its
rollouts on Ray actors (``pip install ./python[ray]``), on one machine or a cluster.

A config is a training config file (``*.train.toml``) or the name of a shipped one
(``attitude``, ``pitch``, ``roll``, ``yaw``, ``airbearing``, ``robust``), found in the
``policies/`` folder of the repository the package was built from.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional, Union

import gymnasium

from . import _astrodog
from ._astrodog import AstrodogError, Flight, Policy, joint_names, reference_rollout, run
from .envs import AstrodogEnv, AstrodogVectorEnv, resolve_config

__version__ = _astrodog.__version__

__all__ = [
    "AstrodogEnv",
    "AstrodogVectorEnv",
    "AstrodogError",
    "Policy",
    "Flight",
    "make_env",
    "make_vec_env",
    "run",
    "reference_rollout",
    "joint_names",
    "resolve_config",
    "source_root",
    "ENV_IDS",
]


def source_root() -> Path:
    """The repository the package was built from (policies, configs, scenarios)."""
    return Path(_astrodog.source_root()).resolve()


def make_env(config: Union[str, Path] = "attitude", urdf: Optional[Union[str, Path]] = None) -> AstrodogEnv:
    """One environment of a training config's task (a path, or a shipped config's name)."""
    return AstrodogEnv(config=config, urdf=urdf)


def make_vec_env(
    config: Union[str, Path] = "attitude",
    num_envs: int = 8,
    threads: Optional[int] = None,
    urdf: Optional[Union[str, Path]] = None,
) -> AstrodogVectorEnv:
    """``num_envs`` environments stepped together in Rust on ``threads`` threads (all cores by default)."""
    return AstrodogVectorEnv(config=config, num_envs=num_envs, threads=threads, urdf=urdf)


#: Gymnasium ids, one per shipped training config: ``gymnasium.make(id)`` and
#: ``gymnasium.make_vec(id, num_envs, vectorization_mode="vector_entry_point")``.
ENV_IDS = {
    "astrodog/Attitude-v0": "attitude",
    "astrodog/Pitch-v0": "pitch",
    "astrodog/Roll-v0": "roll",
    "astrodog/Yaw-v0": "yaw",
    "astrodog/Airbearing-v0": "airbearing",
    "astrodog/Robust-v0": "robust",
}

for _id, _name in ENV_IDS.items():
    if _id not in gymnasium.registry:
        gymnasium.register(
            id=_id,
            entry_point="astrodog.envs:AstrodogEnv",
            vector_entry_point="astrodog.envs:AstrodogVectorEnv",
            # the MDP ends its own episodes at the scenario's duration
            disable_env_checker=False,
            kwargs={"config": _name},
        )
