"""A user's own Gymnasium env, registered by its module, as `--env gym:fulcrum_test_envs:Corridor-v0`
names it (Gymnasium imports the module, whose `register` call defines the id).

Corridor-v0: five cells in a row, the agent starting in one of the first three; action 1 steps
right, 0 left (never past the wall); reaching the last cell ends the episode with +1, every other
step costs 0.1; 50 steps at most. The best policy (always right) returns 0.8 to 0.6.
Failing-v0: the same, but each instance's step raises after 300 steps.
"""

import gymnasium as gym
import numpy as np
from gymnasium import spaces

LAST = 4


class Corridor(gym.Env):
    def __init__(self):
        self.observation_space = spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float32)
        self.action_space = spaces.Discrete(2)
        self.pos = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos = int(self.np_random.integers(0, 3))
        return self._obs(), {}

    def step(self, action):
        self.pos = max(0, self.pos + (1 if int(action) == 1 else -1))
        terminated = self.pos >= LAST
        reward = 1.0 if terminated else -0.1
        return self._obs(), reward, terminated, False, {}

    def _obs(self):
        return np.array([self.pos / LAST, 1.0], dtype=np.float32)


gym.register(id="Corridor-v0", entry_point=Corridor, max_episode_steps=50, reward_threshold=0.6)


class Failing(Corridor):
    """Corridor-v0 whose step raises after 300 steps of an instance: a user's env that breaks
    mid-run."""

    steps = 0

    def step(self, action):
        self.steps += 1
        if self.steps > 300:
            raise RuntimeError("the simulator lost its licence")
        return super().step(action)


gym.register(id="Failing-v0", entry_point=Failing, max_episode_steps=50, reward_threshold=0.6)
