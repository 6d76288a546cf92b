"""Stable-Baselines3's PPO on astrodog's vector environment.

    pip install -r python/requirements-sb3.txt ./python
    python python/examples/sb3_ppo.py                     # the learning test's small pitch task
    python python/examples/sb3_ppo.py --config pitch --steps 20000000 --envs 50

The settings follow the config's own recipe where SB3 has the same knob (learning rate,
gamma, GAE lambda, clip range, epochs, minibatch, networks, initial log-std, entropy,
gradient clip; observations normalised by a running mean and variance, as astrodog's PPO
does with VecNormalize). Prints the success rate of the deterministic policy on
episodes it never trained on, beside the zero policy's, and saves the model and the
normaliser statistics.
"""

from __future__ import annotations

import argparse
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.logger import HumanOutputFormat, Logger
from stable_baselines3.common.vec_env import VecNormalize

import astrodog
from astrodog.sb3 import Sb3VecEnv

SMALL = astrodog.source_root() / "tests/train/pitch30.train.toml"


def evaluate(venv: VecNormalize, act, episodes: int, seed: int, tolerance_deg: float) -> tuple[float, float]:
    """Success rate (every axis within the tolerance at the end) and mean final worst-axis
    error (deg) of `act(normalised_obs)` over `episodes` episodes from `seed` on."""
    venv.training = False
    venv.seed(seed)
    obs = venv.reset()
    finals: list[float] = []
    while len(finals) < episodes:
        obs, _, dones, infos = venv.step(act(obs))
        for done, info in zip(dones, infos):
            if done:
                finals.append(float(np.max(np.abs(info["attitude_error_deg"]))))
    finals = finals[:episodes]
    return float(np.mean([e <= tolerance_deg for e in finals])), float(np.mean(finals))


def train(config: Path, steps: int | None = None, envs: int | None = None, seed: int = 0, out: Path | None = None,
          verbose: int = 0) -> dict:
    """Trains SB3's PPO on the config's task; returns what it measured."""
    recipe = tomllib.loads(Path(config).read_text())
    ppo, run = recipe.get("ppo", {}), recipe["run"]
    envs = envs or run["envs"]
    steps = steps or run["total_steps"]
    n_steps = run["batch_steps"] // envs // recipe["task"].get("decimation", 1)
    gamma = ppo.get("gamma", 0.999)
    torch.manual_seed(seed)
    venv = VecNormalize(Sb3VecEnv(config, num_envs=envs), norm_obs=True, norm_reward=True, gamma=gamma,
                        clip_obs=10.0)
    venv.seed(seed)
    model = PPO(
        "MlpPolicy",
        venv,
        learning_rate=ppo.get("learning_rate", 3e-4),
        n_steps=n_steps,
        batch_size=ppo.get("minibatch_size", 12_000),
        n_epochs=ppo.get("epochs", 5),
        gamma=gamma,
        gae_lambda=ppo.get("gae_lambda", 0.95),
        clip_range=ppo.get("clip_range", 0.2),
        ent_coef=ppo.get("entropy_coef", 0.02),
        vf_coef=ppo.get("value_coef", 0.5),
        max_grad_norm=ppo.get("max_grad_norm", 1.0),
        policy_kwargs=dict(
            net_arch=dict(pi=ppo.get("actor_hidden", [128, 128, 128]), vf=ppo.get("critic_hidden", [128, 128])),
            activation_fn=torch.nn.Tanh,
            log_std_init=ppo.get("log_std_init", -0.5),
        ),
        seed=seed,
        device="cpu",
        verbose=verbose,
    )
    # SB3's default logger makes an empty folder in the temporary directory on every
    # learn(): log to the standard output alone (or nowhere), as verbose asks
    model.set_logger(Logger(None, [HumanOutputFormat(sys.stdout)] if verbose else []))
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    wall_s = time.perf_counter() - t0
    tolerance = run.get("success_tolerance_deg", 10.0)
    trained = evaluate(venv, lambda o: model.predict(o, deterministic=True)[0], 2 * envs, seed + 1_000_000, tolerance)
    zero = evaluate(venv, lambda o: np.zeros((envs, 12), np.float32), 2 * envs, seed + 1_000_000, tolerance)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        model.save(out / "sb3_ppo.zip")
        venv.save(out / "vecnormalize.pkl")
    return {
        "steps": model.num_timesteps,
        "wall_s": wall_s,
        "steps_per_s": model.num_timesteps / wall_s,
        "success": trained[0],
        "final_error_deg": trained[1],
        "zero_success": zero[0],
        "zero_final_error_deg": zero[1],
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", default=str(SMALL), help="training config or a shipped one's name")
    p.add_argument("--steps", type=int, help="environment steps (default: the config's total_steps)")
    p.add_argument("--envs", type=int, help="environments (default: the config's run.envs)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, help="save the model and the normaliser here")
    a = p.parse_args()
    r = train(astrodog.resolve_config(a.config), a.steps, a.envs, a.seed, a.out, verbose=1)
    print(
        f"SB3 PPO: {r['steps']} steps in {r['wall_s']:.1f} s ({r['steps_per_s']:.0f} steps/s); "
        f"success {100 * r['success']:.0f} % (final error {r['final_error_deg']:.1f} deg) on unseen episodes; "
        f"zero policy {100 * r['zero_success']:.0f} % ({r['zero_final_error_deg']:.1f} deg)"
    )


if __name__ == "__main__":
    main()
