"""The DQN-style update `fulcrum bench nn` measures, in PyTorch: one thread, eager, on the CPU.

`fulcrum bench nn --against torch` runs this in the venv of `bench solve --against sb3` (which
has torch) and reads its lines. For each network (two hidden layers, ReLU, 4 inputs, 2 Q values)
and batch: the target network's forward on the next observations, the online forward, the
squared TD error on the taken actions, backward, one Adam step — what fulcrum's update does —
timed as the best of three rounds.

Arguments: SECONDS then specs WIDTHxWIDTH:BATCH. One line per spec on stdout:
    torch trunk=AxB batch=N updates_per_s=F threads=1
"""

import copy
import sys
import time

import torch


def measure(widths, batch, seconds):
    torch.manual_seed(0)
    layers, n_in = [], 4
    for w in widths:
        layers += [torch.nn.Linear(n_in, w), torch.nn.ReLU()]
        n_in = w
    online = torch.nn.Sequential(*layers, torch.nn.Linear(n_in, 2))
    target = copy.deepcopy(online)
    opt = torch.optim.Adam(online.parameters(), lr=1e-3)
    obs = torch.randn(batch, 4)
    next_obs = torch.randn(batch, 4)
    actions = (torch.arange(batch) % 2).unsqueeze(1)
    rewards = torch.ones(batch)
    discounts = torch.tensor([0.0 if i % 10 == 0 else 1.0 for i in range(batch)])

    def update():
        with torch.no_grad():
            y = rewards + 0.99 * discounts * target(next_obs).max(dim=1).values
        q = online(obs).gather(1, actions).squeeze(1)
        loss = ((q - y) ** 2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    for _ in range(20):
        update()
    best = 0.0
    for _ in range(3):
        start, n = time.perf_counter(), 0
        while time.perf_counter() - start < seconds / 3:
            for _ in range(20):
                update()
            n += 20
        best = max(best, n / (time.perf_counter() - start))
    return best


def main():
    torch.set_num_threads(1)
    seconds = float(sys.argv[1])
    for spec in sys.argv[2:]:
        trunk, batch = spec.split(":")
        widths = [int(w) for w in trunk.split("x")]
        rate = measure(widths, int(batch), seconds)
        print(
            f"torch trunk={trunk} batch={batch} updates_per_s={rate:.1f} "
            f"threads={torch.get_num_threads()}",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
