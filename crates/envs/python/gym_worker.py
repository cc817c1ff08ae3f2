"""fulcrum's Gymnasium worker: steps a batch of one Gymnasium env for a fulcrum actor.

The actor (crates/envs/src/gym.rs) starts it as `python -c SOURCE ID N` and talks to it over its
stdin and stdout; its stderr is the actor's (a traceback lands in the role's log).

First it makes N envs with `gymnasium.make(ID)` (Gymnasium imports `module` of a `module:EnvId`
id itself, where the user's `gymnasium.register` call lives) and writes one line of JSON: the
spaces (an unbounded side of the observation space as null) and limits, or `{"error": ...}`
naming what is missing, then exits if it failed. With
N = 0 it makes one env, describes it, and exits: the probe fulcrum runs before a run starts.

Then frames, little-endian, the actor's command first:
- `R` and N int64 seeds (-1: no seed, the env's own stream goes on) → N×D float32 observations;
- `S` and N int64 actions (a Discrete space), or `C` and N×K float32 actions (a Box of K
  components, handed to `step` as a float32 array, as Gymnasium's own tests and fulcrum's
  reference trajectories do) → N×D float32 observations after any reset, N float64 rewards, N
  `terminated` and N `truncated` bytes, N×D float32 observations before any reset (the true
  final observation where an episode ended). An env whose episode ended is reset at once with no
  seed (its own stream goes on), as fulcrum's own envs are;
- end of input: the worker exits.
A step that raises ends the worker after its traceback on stderr.
"""

import json
import sys


def finite(x):
    import math

    return float(x) if math.isfinite(x) else None


def describe(env):
    import numpy as np
    from gymnasium import spaces

    obs, act = env.observation_space, env.action_space
    if not isinstance(obs, spaces.Box):
        return {"error": f"its observation space is {obs}: fulcrum takes a Box"}
    if isinstance(act, spaces.Discrete):
        if act.start != 0:
            return {"error": f"its action space is {act}: fulcrum takes Discrete(n) from 0"}
        actions = {"n_actions": int(act.n)}
    elif isinstance(act, spaces.Box) and len(act.shape) == 1:
        actions = {
            "action_low": [finite(x) for x in np.asarray(act.low, dtype=np.float64)],
            "action_high": [finite(x) for x in np.asarray(act.high, dtype=np.float64)],
        }
    else:
        return {"error": f"its action space is {act}: fulcrum takes Discrete(n) or a 1-D Box"}
    spec = env.spec
    return {
        "id": spec.id if spec is not None else None,
        "obs_dim": int(np.prod(obs.shape)),
        # JSON has no infinity: an unbounded side is null.
        "obs_low": [finite(x) for x in np.asarray(obs.low, dtype=np.float64).ravel()],
        "obs_high": [finite(x) for x in np.asarray(obs.high, dtype=np.float64).ravel()],
        **actions,
        "max_episode_steps": spec.max_episode_steps if spec is not None else None,
        "reward_threshold": spec.reward_threshold if spec is not None else None,
    }


def read_exactly(stream, n):
    data = stream.read(n)
    if len(data) != n:
        return None
    return data


def main():
    env_id, n = sys.argv[1], int(sys.argv[2])
    out = sys.stdout.buffer
    try:
        import gymnasium
        import numpy as np
    except ImportError as e:
        print(json.dumps({"error": f"gymnasium is not installed: {e}"}), flush=True)
        return 2
    try:
        envs = [gymnasium.make(env_id) for _ in range(max(n, 1))]
    except Exception as e:  # the user's module, a missing extra, an unknown id: named
        print(json.dumps({"error": f"{type(e).__name__}: {e}"}), flush=True)
        return 2
    info = describe(envs[0])
    print(json.dumps(info), flush=True)
    if "error" in info or n == 0:
        return 0 if "error" not in info else 2
    d = info["obs_dim"]
    k = len(info.get("action_low", []))
    inp = sys.stdin.buffer
    obs = np.zeros((n, d), dtype=np.float32)
    final = np.zeros((n, d), dtype=np.float32)
    rewards = np.zeros(n, dtype=np.float64)
    terminated = np.zeros(n, dtype=np.uint8)
    truncated = np.zeros(n, dtype=np.uint8)
    while True:
        command = inp.read(1)
        if not command:
            return 0
        body = read_exactly(inp, 4 * k * n if command == b"C" else 8 * n)
        if body is None:
            return 0
        if command == b"C":
            values = np.frombuffer(body, dtype="<f4").reshape(n, k).astype(np.float32)
        else:
            values = np.frombuffer(body, dtype="<i8")
        if command == b"R":
            for i, env in enumerate(envs):
                seed = int(values[i])
                o, _ = env.reset(seed=seed if seed >= 0 else None)
                obs[i] = np.asarray(o, dtype=np.float32).ravel()
            out.write(obs.astype("<f4").tobytes())
        elif command in (b"S", b"C"):
            for i, env in enumerate(envs):
                action = values[i].copy() if command == b"C" else int(values[i])
                o, r, term, trunc, _ = env.step(action)
                final[i] = np.asarray(o, dtype=np.float32).ravel()
                rewards[i] = float(r)
                terminated[i] = bool(term)
                truncated[i] = bool(trunc)
                if term or trunc:
                    o, _ = env.reset()
                obs[i] = np.asarray(o, dtype=np.float32).ravel()
            out.write(obs.astype("<f4").tobytes())
            out.write(rewards.astype("<f8").tobytes())
            out.write(terminated.tobytes())
            out.write(truncated.tobytes())
            out.write(final.astype("<f4").tobytes())
        else:
            print(f"fulcrum gym worker: unknown command {command!r}", file=sys.stderr)
            return 2
        out.flush()


if __name__ == "__main__":
    sys.exit(main())
