"""Stable-Baselines3 on astrodog's vector environment.

SB3 has its own vector-environment API (``stable_baselines3.common.vec_env.VecEnv``:
``reset()`` returns observations only, ``step`` returns ``dones`` and a list of info
dicts with ``terminal_observation``). :class:`Sb3VecEnv` puts
:class:`astrodog.AstrodogVectorEnv` (N environments stepped in Rust on every core in one
call) behind it, so SB3's algorithms train on it with no Python loop per environment::

    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize
    from astrodog.sb3 import Sb3VecEnv

    venv = VecNormalize(Sb3VecEnv("pitch", num_envs=40), gamma=0.95)
    PPO("MlpPolicy", venv).learn(200_000)

Needs ``stable-baselines3`` (and so torch), which the package itself does not depend on:
``pip install -r python/requirements-sb3.txt``. ``python/examples/sb3_ppo.py`` trains
the learning test's task with it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional, Union

import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from .envs import AstrodogVectorEnv


class Sb3VecEnv(VecEnv):
    """``num_envs`` environments of a training config's task (a path or a shipped
    config's name) as an SB3 ``VecEnv``. ``seed(s)`` then ``reset()`` seeds environment i
    with ``s + i``, as ``AstrodogVectorEnv.reset(seed=s)`` does. Each info dict carries
    ``attitude_error_deg`` (per axis, against the target) and, where an episode ended,
    SB3's ``terminal_observation`` and ``TimeLimit.truncated``."""

    def __init__(
        self,
        config: Union[str, Path] = "attitude",
        num_envs: int = 8,
        threads: Optional[int] = None,
        urdf: Optional[Union[str, Path]] = None,
    ) -> None:
        self.env = AstrodogVectorEnv(config, num_envs=num_envs, threads=threads, urdf=urdf)
        self.render_mode = None
        super().__init__(num_envs, self.env.single_observation_space, self.env.single_action_space)
        self._actions: Optional[np.ndarray] = None

    def reset(self):
        seed = self._seeds[0]
        obs, _ = self.env.reset(seed=seed)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        obs, rewards, terminated, truncated, info = self.env.step(self._actions)
        self._actions = None
        dones = terminated | truncated
        errors = info["attitude_error_deg"]
        infos: list[dict[str, Any]] = [{"attitude_error_deg": errors[i]} for i in range(self.num_envs)]
        for i in np.flatnonzero(dones):
            infos[i]["terminal_observation"] = info["final_obs"][i]
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.env.close()

    def get_attr(self, attr_name: str, indices=None) -> list:
        return [getattr(self, attr_name)] * len(self._indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        raise AttributeError(f"Sb3VecEnv has no per-environment attribute {attr_name!r} to set")

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list:
        raise AttributeError(f"Sb3VecEnv's environments live in Rust: no method {method_name!r} to call")

    def env_is_wrapped(self, wrapper_class, indices=None) -> list:
        return [False] * len(self._indices(indices))

    def _indices(self, indices) -> list:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int):
            return [indices]
        return list(indices)
