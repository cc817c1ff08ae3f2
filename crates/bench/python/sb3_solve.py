"""Time to solve CartPole-v1 with Stable-Baselines3's PPO at RL Zoo's tuned settings.

`fulcrum bench solve --against sb3` runs this in a venv it builds (requirements-sb3.txt beside
this file) and reads its lines. It measures what `fulcrum bench solve` measures for fulcrum's
algorithms: the wall time, env steps and episodes until the trailing mean of the last 10 training
episodes reaches 475, counting the episodes in the order they end (within one vectorised step, by
env index), the clock starting when learning starts (the model and its envs already built, as
fulcrum's clock starts with its trainer). A run that does not solve within RL Zoo's budget of
100 000 env steps counts as unsolved.

Settings: rl-baselines3-zoo hyperparams/ppo.yml, CartPole-v1 (8 envs, n_steps 32, batch 256,
GAE lambda 0.8, gamma 0.98, 20 epochs, no entropy bonus, learning rate and clip range falling
linearly from 1e-3 and 0.2 to zero over the budget); everything else SB3's defaults (MlpPolicy:
separate 64-64 tanh networks), on the CPU.

One line per seed on stdout:
    sb3 algo=ppo seed=S solved=true|false solve_s=F|none env_steps=N|none episodes=N|none
      torch_threads=T total_s=F
"""

import argparse
import sys
import time
from collections import deque

SOLVED_MEAN = 475.0
WINDOW = 10
BUDGET = 100_000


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


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--seed-base", type=int, default=0)
    parser.add_argument(
        "--torch-threads", type=int, default=0, help="0: torch's default"
    )
    args = parser.parse_args()
    for seed in range(args.seed_base, args.seed_base + args.seeds):
        run(seed, args.torch_threads)
    return 0


if __name__ == "__main__":
    sys.exit(main())
