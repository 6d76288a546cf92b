"""Gymnasium environments over astrodog's MDP (``astrodog_env::MdpEnv``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional, Union

import numpy as np
from gymnasium import Env, spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import _astrodog

NUM_JOINTS = 12


def resolve_config(config: Union[str, Path]) -> Path:
    """A training config's path: a file, or the name of a shipped one (``pitch``)."""
    p = Path(config)
    if p.suffix == ".toml" or p.exists():
        return p
    shipped = Path(_astrodog.source_root()) / "policies" / f"{config}.train.toml"
    if shipped.exists():
        return shipped.resolve()
    raise _astrodog.AstrodogError(
        f"no training config {config!r}: give a *.train.toml path or the name of one in {shipped.parent.resolve()}"
    )


def _urdf(urdf: Optional[Union[str, Path]]) -> Optional[str]:
    return None if urdf is None else str(urdf)


def _first_seed(env, seed: Optional[int]) -> Optional[int]:
    """The seed of a reset: a first reset without one draws a stream from Gymnasium's
    generator (seeded from the OS); later ones without one go on with the stream."""
    if seed is None and not env._started:
        seed = int(env.np_random.integers(0, 2**62))
    env._started = True
    return seed


def _no_render(render_mode: Optional[str]) -> None:
    if render_mode is not None:
        raise ValueError("astrodog environments do not render; watch episodes with `astrodog serve`")


def _spaces(bounds) -> tuple[spaces.Box, spaces.Box]:
    low, high = bounds
    obs = spaces.Box(low, high, dtype=np.float32)
    act = spaces.Box(-1.0, 1.0, shape=(NUM_JOINTS,), dtype=np.float32)
    return obs, act


class _Task:
    """What the single and the vector environment share: the task's rates and reset."""

    @property
    def decision_hz(self) -> float:
        """Decisions (steps of the environment) per second of simulated time."""
        return self._core.decision_hz

    @property
    def decimation(self) -> int:
        """Control steps per decision."""
        return self._core.decimation

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict[str, Any]] = None):
        super().reset(seed=seed)
        return self._core.reset(_first_seed(self, seed))


class AstrodogEnv(_Task, Env):
    """One environment of a training config's task, as ``astrodog train`` steps it.

    Observation: ``observation_layout`` (joint angles and speeds, the attitude relative to
    the target, and, where the config observes them, the gyro, the previous action and
    the time left to the landing), float32. Action: 12 values in [-1, 1], one per joint
    (``astrodog.joint_names()``), mapped onto each joint's range and held for
    ``decimation`` control steps. Reward: the config's. ``truncated`` at the scenario's
    duration, except for a config that observes the time left: its episode ends there
    (``terminated``: the landing); ``terminated`` also where the physics blew up. ``info``: ``attitude_error_deg`` (roll, pitch, yaw), ``reward_terms``,
    ``self_collision``, ``blew_up``, ``t``.

    ``reset(seed=s)`` draws the episode as the trainer's environment does from a
    ``ChaCha8Rng`` seeded ``s``, so it is reproducible bit for bit.
    """

    metadata = {"render_modes": []}

    def __init__(self, config: Union[str, Path] = "attitude", urdf: Optional[Union[str, Path]] = None, render_mode: Optional[str] = None):
        _no_render(render_mode)
        self.config = resolve_config(config)
        self._core = _astrodog.Env(str(self.config), _urdf(urdf))
        self.observation_space, self.action_space = _spaces(self._core.observation_bounds)
        self.render_mode = None
        self._started = False

    @property
    def observation_layout(self) -> str:
        """What an observation holds, in order."""
        return self._core.observation_layout

    def step(self, action):
        a = np.ascontiguousarray(action, dtype=np.float32).reshape(-1)
        obs, reward, terminated, truncated, info = self._core.step(a)
        return obs, float(reward), bool(terminated), bool(truncated), info


class AstrodogVectorEnv(_Task, VectorEnv):
    """``num_envs`` environments of one task, stepped together in Rust on every core.

    One ``step`` call steps every environment in parallel with the GIL released (each
    environment has its own random stream, so results do not depend on ``threads``).
    Autoreset is same-step (``metadata["autoreset_mode"]``): where an episode ended, the
    returned observation is the next episode's first and ``info["final_obs"][i]`` the
    ended episode's last (``info["_final_obs"]`` marks which). ``reset(seed=s)`` seeds
    environment i with ``s + i``: it then plays the episodes of
    ``AstrodogEnv.reset(seed=s + i)`` followed by seedless resets.

    ``autoreset_mode=AutoresetMode.NEXT_STEP`` (what RLlib's env runners expect) instead
    returns an ended episode's last observation, and the next ``step`` call resets that
    environment (ignoring its action: reward 0, neither terminated nor truncated) and
    returns the new episode's first observation.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(
        self,
        config: Union[str, Path] = "attitude",
        num_envs: int = 8,
        threads: Optional[int] = None,
        urdf: Optional[Union[str, Path]] = None,
        render_mode: Optional[str] = None,
        autoreset_mode: Union[str, AutoresetMode] = AutoresetMode.SAME_STEP,
    ):
        _no_render(render_mode)
        mode = AutoresetMode(autoreset_mode)
        if mode not in (AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP):
            raise ValueError(f"autoreset_mode must be SAME_STEP or NEXT_STEP, got {mode}")
        self.metadata = dict(self.metadata, autoreset_mode=mode)
        self.config = resolve_config(config)
        self._core = _astrodog.VecEnv(
            str(self.config), int(num_envs), threads, _urdf(urdf),
            "next_step" if mode == AutoresetMode.NEXT_STEP else "same_step",
        )
        self.num_envs = int(num_envs)
        self.single_observation_space, self.single_action_space = _spaces(self._core.observation_bounds)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.render_mode = None
        self._started = False

    @property
    def threads(self) -> int:
        """Threads that step the environments."""
        return self._core.threads

    def step(self, actions):
        a = np.ascontiguousarray(actions, dtype=np.float32).reshape(self.num_envs, NUM_JOINTS)
        obs, rewards, terminated, truncated, final_obs, info = self._core.step(a)
        done = terminated | truncated
        if done.any() and self.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP:
            final = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(done):
                final[i] = final_obs[i]
            info["final_obs"] = final
            info["_final_obs"] = done
        return obs, rewards, terminated, truncated, info
