"""Plays an exported continuous-action ONNX policy in Gymnasium's own env: the first episode
reset with SEED, the next ones continuing its stream (as fulcrum's evaluation plays them), the
model's `action` output handed to `env.step` as it is. Prints {"returns", "mean"} as JSON.

Usage: python onnx_gym_pendulum.py MODEL.onnx ENV_ID SEED EPISODES"""
import json
import sys

import gymnasium as gym
import numpy as np
import onnxruntime as ort

model, env_id, seed, episodes = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
session = ort.InferenceSession(model, providers=["CPUExecutionProvider"])
env = gym.make(env_id)
returns = []
for k in range(episodes):
    obs, _ = env.reset(seed=seed) if k == 0 else env.reset()
    total = 0.0
    while True:
        (action,) = session.run(["action"], {"obs": obs.reshape(1, -1).astype(np.float32)})
        obs, reward, terminated, truncated, _ = env.step(action[0])
        total += float(reward)
        if terminated or truncated:
            break
    returns.append(total)
print(json.dumps({"returns": returns, "mean": float(np.mean(returns))}))
