"""Type stubs of the extension module (crates/python, PyO3)."""

from os import PathLike
from typing import Any, Callable, Optional, Union

import numpy as np
import numpy.typing as npt

_Path = Union[str, PathLike[str]]

__version__: str

class AstrodogError(Exception):
    """What astrodog refused or could not do, in the CLI's one-line words."""

class Env:
    """One environment of a training config's task (astrodog_env::MdpEnv)."""

    def __init__(self, config: _Path, urdf: Optional[_Path] = None) -> None: ...
    def reset(self, seed: Optional[int] = None) -> tuple[npt.NDArray[np.float32], dict[str, Any]]:
        """Starts an episode: with `seed`, a new stream seeded as the trainer seeds its own; without, the next episode of the stream."""
    def step(
        self, action: npt.NDArray[np.float32]
    ) -> tuple[npt.NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """One decision: (observation, reward, terminated, truncated, info)."""
    @property
    def observation_len(self) -> int: ...
    @property
    def observation_layout(self) -> str: ...
    @property
    def observation_bounds(self) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]: ...
    @property
    def config_text(self) -> str: ...
    @property
    def decision_hz(self) -> float: ...
    @property
    def decimation(self) -> int: ...
    @property
    def max_steps(self) -> int: ...

class VecEnv:
    """N environments of one task stepped together on every core, the GIL released."""

    def __init__(
        self,
        config: _Path,
        num_envs: int,
        threads: Optional[int] = None,
        urdf: Optional[_Path] = None,
        autoreset: str = "same_step",
    ) -> None:
        """`autoreset`: "same_step" or "next_step" (the next call resets an ended episode's environment)."""
    def reset(self, seed: Optional[int] = None) -> tuple[npt.NDArray[np.float32], dict[str, Any]]:
        """Starts an episode in every environment (environment i seeded `seed + i`)."""
    def step(
        self, actions: npt.NDArray[np.float32]
    ) -> tuple[
        npt.NDArray[np.float32],
        npt.NDArray[np.float64],
        npt.NDArray[np.bool_],
        npt.NDArray[np.bool_],
        npt.NDArray[np.float32],
        dict[str, Any],
    ]:
        """One decision everywhere: (obs, rewards, terminated, truncated, final_obs, info); ended episodes reset in the same step."""
    def timings(self) -> dict[str, float]:
        """Where step's time went: calls, parallel_s (the environments stepping), serial_s (the rest in Rust)."""
    @property
    def num_envs(self) -> int: ...
    @property
    def threads(self) -> int: ...
    @property
    def decimation(self) -> int: ...
    @property
    def observation_len(self) -> int: ...
    @property
    def observation_bounds(self) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]: ...
    @property
    def decision_hz(self) -> float: ...

class Policy:
    """A trained policy file (safetensors), acted with astrodog's own inference."""

    def __init__(self, path: _Path) -> None: ...
    def act(self, obs: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
        """Mean actions [N, 12] for observations [N, obs_dim], raw (clip to [-1, 1])."""
    def export_onnx(self, path: _Path) -> int:
        """Writes the policy as an ONNX model (as `astrodog export --onnx`); returns its size."""
    @property
    def obs_dim(self) -> int: ...
    @property
    def act_dim(self) -> int: ...
    @property
    def metadata(self) -> dict[str, str]: ...

class Flight:
    """A scenario and a policy checked to fit it, for flying the policy in another simulator."""

    def __init__(self, scenario: _Path, policy: _Path, urdf: Optional[_Path] = None) -> None: ...
    @property
    def scenario(self) -> dict[str, Any]:
        """Start, target, tolerance, rates, gravity, the drive (kp, kd, effort_nm) and the URDF's limits."""
    @property
    def decimation(self) -> int: ...
    def decides(
        self,
        step: int,
        q: Optional[list[float]] = None,
        qd: Optional[list[float]] = None,
        quat_wxyz: Optional[list[float]] = None,
        body_rate: Optional[list[float]] = None,
    ) -> bool:
        """Whether the policy decides at control step `step` (every decimation steps, none in its landing hold).

        A policy whose hold hands over early (hold_handover_deg) needs the state: at a decision the hold may start instead."""
    def hold_targets(
        self,
        step: int,
        q: Optional[list[float]] = None,
        qd: Optional[list[float]] = None,
        quat_wxyz: Optional[list[float]] = None,
        body_rate: Optional[list[float]] = None,
    ) -> Optional[list[float]]:
        """The joint targets (rad) the landing hold commands at control step `step`, else None.

        The nominal pose at the hold's start for a policy that holds it; for a steered
        hold ("steer"), every decimation steps from its start, the steering law's targets
        for the state given (required then).
        """
    def observe(
        self,
        q: list[float],
        qd: list[float],
        quat_wxyz: list[float],
        body_rate: list[float],
        previous_action: list[float],
        t: float = 0.0,
    ) -> npt.NDArray[np.float32]:
        """The policy's observation of a state at time `t` (s) since the start, built by astrodog's own code."""
    def targets(self, action: list[float]) -> list[float]:
        """Joint targets (rad) of a normalised action."""
    def euler_deg(self, quat_wxyz: list[float]) -> list[float]: ...
    def error_deg(self, quat_wxyz: list[float]) -> list[float]:
        """Per-axis error (deg) against the scenario's target, as eval measures it."""

class Trainer:
    """The driver of a training run (astrodog's PPO, metrics, checkpoints, policy file in
    `out`, as `astrodog train` writes them) whose rollouts are collected elsewhere."""
    def __init__(
        self,
        config: _Path,
        out: _Path,
        steps: Optional[int] = None,
        resume: bool = False,
        force: bool = False,
        urdf: Optional[_Path] = None,
    ) -> None: ...
    def task(self) -> str:
        """What a RolloutWorker is built from: the config and its scenario as TOML text."""
    def learner(self) -> bytes:
        """The acting learner for the workers; marks the start of the update."""
    def plan(self, workers: int) -> list[tuple[int, int]]:
        """Each worker's environments `(first, end)`: `astrodog train`'s split over as many threads."""
    def apply(self, parts: list[dict[str, Any]]) -> dict[str, float]:
        """One PPO update from the workers' parts, in worker order; returns the metrics row."""
    def finish(self, interrupted: bool = False) -> dict[str, Any]:
        """Saves checkpoint and policy; returns steps, updates, wall_s, interrupted, policy."""
    @property
    def done(self) -> bool: ...
    @property
    def update(self) -> int: ...
    @property
    def steps(self) -> int: ...
    @property
    def total_steps(self) -> int: ...
    @property
    def num_envs(self) -> int: ...

class RolloutWorker:
    """Collects rollout parts of a run for its driver."""
    def __init__(self, task: str, urdf: Optional[_Path] = None) -> None: ...
    def collect(self, learner: bytes, update: int, worker: int, first: int, end: int) -> dict[str, Any]:
        """Worker `worker`'s part of update `update` over environments [first, end), as NumPy arrays."""

def run(
    scenario: _Path,
    policy: Optional[str] = None,
    script: Optional[_Path] = None,
    controller: Optional[Callable[[dict[str, Any]], Any]] = None,
    decimation: int = 1,
    fidelity: Optional[str] = None,
    out: Optional[_Path] = None,
    urdf: Optional[_Path] = None,
) -> tuple[dict[str, Any], dict[str, npt.NDArray[Any]]]:
    """One episode through astrodog's runner; `out` writes the trajectory JSON. Returns (summary, frames)."""

def reference_rollout(
    config: _Path, seed: int, actions: npt.NDArray[np.float32], urdf: Optional[_Path] = None
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float64], npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
    """The Rust env stepped in a Rust loop from `seed` with `actions` (the bit-for-bit yardstick)."""

def joint_names() -> list[str]:
    """The 12 joint names, in the order of every joint array."""

def source_root() -> str:
    """The repository the package was built from."""
