"""Reference trajectories of Gymnasium's envs with a Box action space: Pendulum-v1 and
MountainCarContinuous-v0, in the layout of tests/data/classic_control.FORMAT.md (its section on
Box actions).

Usage: python gen_box_reference.py ENV_ID OUT.jsonl

Line 1 is {"kind": "meta", ...}; every other line is one episode. Floats are written with Python's
repr (the shortest string that round-trips the binary64 exactly); float32 values as the exact
binary64 of the float32 (parse as f64, cast to f32: exact). Each step's "a" is the float32 action
handed to env.step, inside or outside the bounds: the env clips it itself.

The episodes: uniform-random actions drawn from a range wider than the bounds (so the clipping is
exercised), then controllers that reach the states random actions do not (Pendulum: pumping energy
until it spins through the top; MountainCarContinuous: pushing with the velocity, saturating now
and then, until the car reaches the flag), then one episode of edge actions (the bounds exactly,
-0.0, a huge torque).
"""
import json
import sys

import numpy as np
import gymnasium as gym


def f64(a):
    return [float(v) for v in np.asarray(a, dtype=np.float64)]


def f32(a):
    a = np.asarray(a)
    assert a.dtype == np.float32, a.dtype
    return [float(v) for v in a]


def episode(env, seed, policy, act):
    obs, _ = env.reset(seed=seed)
    base = env.unwrapped
    s = np.array(base.state, dtype=np.float64).copy()
    ep = {"kind": "episode", "seed": seed, "policy": policy,
          "reset_state64": f64(s), "reset_obs32": f32(obs), "steps": []}
    t = 0
    while True:
        a = np.asarray(act(t, obs), dtype=np.float32).reshape(1)
        obs2, r, term, trunc, _ = env.step(a)
        s2 = np.array(base.state, dtype=np.float64).copy()
        ep["steps"].append({"t": t, "s": f64(s), "s32": f32(obs), "a": f32(a), "r": float(r),
                            "s2": f64(s2), "s2_32": f32(obs2),
                            "term": bool(term), "trunc": bool(trunc)})
        t += 1
        s, obs = s2, obs2
        if term or trunc:
            break
    ep["length"] = len(ep["steps"])
    ep["return"] = float(sum(st["r"] for st in ep["steps"]))
    ep["end_reason"] = "terminated" if ep["steps"][-1]["term"] else "time_limit"
    return ep


def pendulum_pump(t, obs):
    # Torque with the angular velocity, 1.4 times the bound: the pendulum swings up, spins
    # through the top (θ wraps) and reaches the speed limit.
    cos_th, _, thdot = obs
    return 2.8 * np.sign(thdot) if thdot != 0 else 2.8 * (1 if cos_th > 0 else -1)


def car_pump(rng):
    def act(t, obs):
        # Push with the velocity, now within the bounds (a float32 force), now beyond them (the
        # env's clip gives a Python float).
        push = rng.uniform(0.3, 1.6)
        return push if obs[1] >= 0 else -push
    return act


def edge_actions(low, high):
    edges = [low, high, -0.0, 0.0, low * 1.0000001, high * 1.0000001, 1e3, -1e3, high / 3]

    def act(t, obs):
        return edges[t % len(edges)]
    return act


def main():
    env_id, out = sys.argv[1], sys.argv[2]
    env = gym.make(env_id)
    base = env.unwrapped
    low = float(env.action_space.low[0])
    high = float(env.action_space.high[0])
    meta = {"kind": "meta", "env_id": env_id, "gymnasium_version": gym.__version__,
            "numpy_version": np.__version__, "max_episode_steps": env.spec.max_episode_steps,
            "reward_threshold": env.spec.reward_threshold,
            "action_low": f32(env.action_space.low), "action_high": f32(env.action_space.high),
            "obs_dim": int(env.observation_space.shape[0])}
    env.reset(seed=0)
    meta["internal_state_dim"] = int(np.asarray(base.state).shape[0])
    rng = np.random.default_rng(2026)
    wide = 1.5 * max(abs(low), abs(high))
    pendulum = env_id.startswith("Pendulum")
    n_random = 6 if pendulum else 3
    eps = []
    for seed in range(n_random):
        acts = rng.uniform(-wide, wide, size=1000).astype(np.float32)
        eps.append(episode(env, seed, f"uniform-random actions in ±{wide}",
                           lambda t, o, acts=acts: acts[t]))
    for seed in (500, 501, 502):
        if pendulum:
            eps.append(episode(env, seed, "energy-pumping controller", pendulum_pump))
        else:
            eps.append(episode(env, seed, "push with the velocity", car_pump(rng)))
    eps.append(episode(env, 900, "edge actions", edge_actions(low, high)))
    with open(out, "w") as f:
        f.write(json.dumps(meta, allow_nan=False, separators=(",", ":")) + "\n")
        for i, ep in enumerate(eps):
            ep["episode_id"] = i
            f.write(json.dumps(ep, allow_nan=False, separators=(",", ":")) + "\n")
    print(env_id, out, len(eps), "episodes", sum(e["length"] for e in eps), "steps",
          [(e["end_reason"], e["length"]) for e in eps])


if __name__ == "__main__":
    main()
