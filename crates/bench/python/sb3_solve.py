"""Time to solve an env with Stable-Baselines3 at RL Zoo's tuned settings.

`fulcrum bench solve --against sb3` runs this in a venv it builds (requirements-sb3.txt beside
this file) and reads its lines. It measures what `fulcrum bench solve` measures for fulcrum's
algorithms, the clock starting when learning starts (the model and its envs already built, as
fulcrum's clock starts with its trainer):

- `--algo ppo`, CartPole-v1: the wall time, env steps and episodes until the trailing mean of the
  last 10 training episodes reaches 475, counting the episodes in the order they end (within one
  vectorised step, by env index). Unsolved within RL Zoo's budget of 100 000 env steps: unsolved.
  Settings: rl-baselines3-zoo hyperparams/ppo.yml, CartPole-v1 (8 envs, n_steps 32, batch 256,
  GAE lambda 0.8, gamma 0.98, 20 epochs, no entropy bonus, learning rate and clip range falling
  linearly from 1e-3 and 0.2 to zero over the budget); everything else SB3's defaults
  (MlpPolicy: separate 64-64 tanh networks), on the CPU.
- `--algo sac|td3`, Pendulum-v1: the wall time, env steps and episodes until a greedy validation
  (the deterministic action, 20 episodes every 10 training episodes, as fulcrum's presets
  validate; the time is when the params were taken, earlier validations counted, as fulcrum's
  evaluation line and local trainer count them) has a mean of -200 or more; then the policy at
  that point plays 100 fresh episodes (untimed): `final_mean`. Unsolved within RL Zoo's budget of
  20 000 env steps: unsolved. Settings: rl-baselines3-zoo hyperparams/sac.yml (learning rate
  1e-3) and td3.yml (gamma 0.98, 200 000 transitions, 10 000 random steps, Gaussian action noise
  0.1, networks 400-300) for Pendulum-v1; everything else SB3's defaults, on the CPU.

One line per seed on stdout:
    sb3 algo=A seed=S solved=true|false solve_s=F|none env_steps=N|none episodes=N|none
      torch_threads=T total_s=F [final_mean=F|none]
"""

import argparse
import sys
import time
from collections import deque

SOLVED_MEAN = 475.0
WINDOW = 10
BUDGET = 100_000

PENDULUM_GOAL = -200.0
PENDULUM_BUDGET = 20_000
PENDULUM_STEPS = 200
# fulcrum's Pendulum presets validate 20 greedy episodes every 10 training episodes.
VALIDATE_EVERY = 10 * PENDULUM_STEPS
VALIDATION_EPISODES = 20
FINAL_EPISODES = 100


def linear(start):
    # RL Zoo's `lin_X`: X times the fraction of the budget still to run.
    return lambda progress_remaining: progress_remaining * start


def run(seed, threads):
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    if threads > 0:
        torch.set_num_threads(threads)
    env = make_vec_env("CartPole-v1", n_envs=8, seed=seed)
    model = PPO(
        "MlpPolicy",
        env,
        n_steps=32,
        batch_size=256,
        gae_lambda=0.8,
        gamma=0.98,
        n_epochs=20,
        ent_coef=0.0,
        learning_rate=linear(1e-3),
        clip_range=linear(0.2),
        seed=seed,
        device="cpu",
        verbose=0,
    )

    class Solve(BaseCallback):
        def __init__(self):
            super().__init__()
            self.window = deque(maxlen=WINDOW)
            self.episodes = 0
            self.solved = None
            self.start = None

        def _on_training_start(self):
            self.start = time.perf_counter()

        def _on_step(self):
            # The Monitor wrapper of each env reports an episode's return in `info["episode"]`
            # on the step it ends; the infos come in env order.
            for info in self.locals["infos"]:
                episode = info.get("episode")
                if episode is None:
                    continue
                self.episodes += 1
                self.window.append(float(episode["r"]))
                if (
                    len(self.window) == WINDOW
                    and sum(self.window) / WINDOW >= SOLVED_MEAN
                ):
                    self.solved = (
                        time.perf_counter() - self.start,
                        self.num_timesteps,
                        self.episodes,
                    )
                    return False
            return True

    callback = Solve()
    begin = time.perf_counter()
    model.learn(total_timesteps=BUDGET, callback=callback)
    total = time.perf_counter() - begin
    if callback.solved is None:
        fields = "solved=false solve_s=none env_steps=none episodes=none"
    else:
        s, steps, episodes = callback.solved
        fields = f"solved=true solve_s={s:.3f} env_steps={steps} episodes={episodes}"
    print(
        f"sb3 algo=ppo seed={seed} {fields} torch_threads={torch.get_num_threads()} "
        f"total_s={total:.2f}",
        flush=True,
    )


def greedy_mean(model, env, episodes, seed):
    """The mean return of `episodes` deterministic episodes on `env`, the first reset seeded."""
    total = 0.0
    obs, _ = env.reset(seed=seed)
    for _ in range(episodes):
        done, ret = False, 0.0
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(action)
            ret += float(reward)
            done = terminated or truncated
        total += ret
        obs, _ = env.reset()
    return total / episodes


def run_pendulum(algo, seed, threads):
    import gymnasium as gym
    import numpy as np
    import torch
    from stable_baselines3 import SAC, TD3
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.noise import NormalActionNoise

    if threads > 0:
        torch.set_num_threads(threads)
    env = gym.make("Pendulum-v1")
    if algo == "sac":
        model = SAC("MlpPolicy", env, learning_rate=1e-3, seed=seed, device="cpu", verbose=0)
    else:
        model = TD3(
            "MlpPolicy",
            env,
            learning_rate=1e-3,
            gamma=0.98,
            buffer_size=200_000,
            learning_starts=10_000,
            action_noise=NormalActionNoise(mean=np.zeros(1), sigma=0.1 * np.ones(1)),
            policy_kwargs=dict(net_arch=[400, 300]),
            seed=seed,
            device="cpu",
            verbose=0,
        )
    validation = gym.make("Pendulum-v1")

    class Goal(BaseCallback):
        def __init__(self):
            super().__init__()
            self.episodes = 0
            self.solved = None
            self.start = None
            self.validations = 0

        def _on_training_start(self):
            self.start = time.perf_counter()

        def _on_step(self):
            for done in self.locals["dones"]:
                self.episodes += int(done)
            if self.num_timesteps % VALIDATE_EVERY == 0:
                # Validation episodes of a seed of their own, as fulcrum's validation set is.
                # The time is when the params were taken, as fulcrum's evaluation line says
                # (earlier validations counted, as on fulcrum's local trainer's clock).
                taken = time.perf_counter() - self.start
                first = 10_000 + 1000 * seed + self.validations
                mean = greedy_mean(self.model, validation, VALIDATION_EPISODES, first)
                self.validations += 1
                if mean >= PENDULUM_GOAL:
                    self.solved = (
                        taken,
                        self.num_timesteps,
                        self.episodes,
                    )
                    return False
            return True

    callback = Goal()
    begin = time.perf_counter()
    model.learn(total_timesteps=PENDULUM_BUDGET, callback=callback)
    total = time.perf_counter() - begin
    if callback.solved is None:
        fields = "solved=false solve_s=none env_steps=none episodes=none"
        final = "none"
    else:
        s, steps, episodes = callback.solved
        fields = f"solved=true solve_s={s:.3f} env_steps={steps} episodes={episodes}"
        final = f"{greedy_mean(model, gym.make('Pendulum-v1'), FINAL_EPISODES, 900_000 + seed):.1f}"
    print(
        f"sb3 algo={algo} seed={seed} {fields} torch_threads={torch.get_num_threads()} "
        f"total_s={total:.2f} final_mean={final}",
        flush=True,
    )


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algo", choices=["ppo", "sac", "td3"], default="ppo")
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--seed-base", type=int, default=0)
    parser.add_argument(
        "--torch-threads", type=int, default=0, help="0: torch's default"
    )
    args = parser.parse_args()
    for seed in range(args.seed_base, args.seed_base + args.seeds):
        if args.algo == "ppo":
            run(seed, args.torch_threads)
        else:
            run_pendulum(args.algo, seed, args.torch_threads)
    return 0


if __name__ == "__main__":
    sys.exit(main())
