"""RLlib's PPO (new API stack) on astrodog's vector environment.

    pip install -r python/requirements-torch.txt ./python
    python python/examples/rllib_ppo.py                     # the learning test's small pitch task
    python python/examples/rllib_ppo.py --config pitch --steps 20000000 --runners 4 --address auto

Each RLlib env runner (a Ray actor) holds one ``AstrodogVectorEnv`` of ``--envs``
environments, stepped in Rust in one call per decision, with next-step autoreset (what
RLlib's env runners expect). The settings follow the config's own recipe where RLlib has
the same knob; observations are normalised by RLlib's MeanStdFilter. Prints, per
training iteration, the sampled steps, the mean episode return and the throughput, and
at the end the share of the last iteration's episodes that ended within the tolerance.
For astrodog's own PPO on Ray, see ``python -m astrodog.distributed``.
"""

from __future__ import annotations

import argparse
import time
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import ray
from gymnasium.vector import AutoresetMode
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.callbacks.callbacks import RLlibCallback
from ray.rllib.connectors.env_to_module import MeanStdFilter
from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
from ray.tune.registry import register_env

import astrodog

SMALL = astrodog.source_root() / "tests/train/pitch30.train.toml"


def make_env(ctx: dict[str, Any]):
    """RLlib's env creator: the vector env when RLlib asks for ``num_envs`` of them."""
    if "num_envs" in ctx:
        return astrodog.AstrodogVectorEnv(
            ctx["config"], num_envs=ctx["num_envs"], threads=1, autoreset_mode=AutoresetMode.NEXT_STEP
        )
    return astrodog.AstrodogEnv(ctx["config"])


class FinalError(RLlibCallback):
    """Logs each episode's final worst-axis attitude error (deg) and whether it is within
    the tolerance, as astrodog's trainer counts a success."""

    def __init__(self, tolerance_deg: float = 10.0):
        super().__init__()
        self.tolerance_deg = tolerance_deg

    def on_episode_end(self, *, episode, metrics_logger, **kwargs):
        err = float(np.max(np.abs(episode.get_infos(-1)["attitude_error_deg"])))
        metrics_logger.log_value("final_error_deg", err, reduce="mean", window=1000)
        metrics_logger.log_value("success", float(err <= self.tolerance_deg), reduce="mean", window=1000)


def build(config: Path, envs: int | None = None, runners: int = 1, seed: int = 0):
    """An RLlib PPO algorithm on the config's task, following its recipe."""
    recipe = tomllib.loads(Path(config).read_text())
    ppo, run = recipe.get("ppo", {}), recipe["run"]
    envs = envs or max(1, run["envs"] // runners)
    decimation = recipe["task"].get("decimation", 1)
    batch = run["batch_steps"] // decimation
    tolerance = run.get("success_tolerance_deg", 10.0)
    register_env("astrodog", make_env)
    return (
        PPOConfig()
        .environment(env="astrodog", env_config={"config": str(config)})
        .env_runners(
            num_env_runners=runners,
            num_envs_per_env_runner=envs,
            gym_env_vectorize_mode="vector_entry_point",
            rollout_fragment_length=max(1, batch // (envs * max(1, runners))),
            env_to_module_connector=lambda env, spaces=None, device=None: MeanStdFilter(),
        )
        .training(
            lr=ppo.get("learning_rate", 3e-4),
            gamma=ppo.get("gamma", 0.999),
            lambda_=ppo.get("gae_lambda", 0.95),
            clip_param=ppo.get("clip_range", 0.2),
            num_epochs=ppo.get("epochs", 5),
            minibatch_size=ppo.get("minibatch_size", 12_000),
            train_batch_size_per_learner=batch,
            entropy_coeff=ppo.get("entropy_coef", 0.02),
            vf_loss_coeff=ppo.get("value_coef", 0.5),
            grad_clip=ppo.get("max_grad_norm", 1.0),
        )
        .rl_module(
            model_config=DefaultModelConfig(
                fcnet_hiddens=ppo.get("actor_hidden", [128, 128, 128]),
                fcnet_activation="tanh",
                vf_share_layers=False,
            )
        )
        .callbacks(lambda: FinalError(tolerance))
        .debugging(seed=seed)
        .build_algo()
    )


def train(config: Path, steps: int, envs: int | None = None, runners: int = 1, seed: int = 0, log=print) -> dict:
    """Trains for at least `steps` environment steps; returns what the last iteration measured."""
    algo = build(config, envs, runners, seed)
    t0 = time.perf_counter()
    sampled, result = 0, {}
    try:
        while sampled < steps:
            result = algo.train()
            r = result["env_runners"]
            sampled = int(r["num_env_steps_sampled_lifetime"])
            if log:
                log(
                    f"iteration {result['training_iteration']:>4}  steps {sampled:>9}  "
                    f"return {r.get('episode_return_mean', float('nan')):8.3f}  "
                    f"success {100 * r.get('success', float('nan')):5.1f} %  "
                    f"{sampled / (time.perf_counter() - t0):7.0f} steps/s"
                )
    finally:
        algo.stop()
    wall_s = time.perf_counter() - t0
    r = result.get("env_runners", {})
    return {
        "steps": sampled,
        "wall_s": wall_s,
        "steps_per_s": sampled / wall_s,
        "episodes": int(r.get("num_episodes_lifetime", 0)),
        "episode_len_mean": float(r.get("episode_len_mean", float("nan"))),
        "return_mean": float(r.get("episode_return_mean", float("nan"))),
        "success": float(r.get("success", float("nan"))),
        "final_error_deg": float(r.get("final_error_deg", float("nan"))),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", default=str(SMALL), help="training config or a shipped one's name")
    p.add_argument("--steps", type=int, help="environment steps (default: the config's total_steps)")
    p.add_argument("--envs", type=int, help="environments per env runner (default: run.envs / runners)")
    p.add_argument("--runners", type=int, default=1, help="RLlib env runners (Ray actors)")
    p.add_argument("--address", help="Ray cluster address (default: a local Ray)")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    config = astrodog.resolve_config(a.config)
    steps = a.steps or tomllib.loads(config.read_text())["run"]["total_steps"]
    ray.init(address=a.address, include_dashboard=False, logging_level="warning")
    r = train(config, steps, a.envs, a.runners, a.seed)
    print(
        f"RLlib PPO: {r['steps']} steps in {r['wall_s']:.1f} s ({r['steps_per_s']:.0f} steps/s); "
        f"last iteration: {100 * r['success']:.0f} % of episodes within the tolerance "
        f"(final error {r['final_error_deg']:.1f} deg)"
    )


if __name__ == "__main__":
    main()
