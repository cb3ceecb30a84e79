#!/usr/bin/env python3
"""One policy gradient step of the 3 x 256 MLP policy (batch 256, tanh + MSE, Adam) in tch
(funnel, with its fused Adam and with libtorch's) versus PyTorch, measured side by side:
rounds alternate between the two, and the medians are compared. Also reports each side's achieved GFLOP/s against a 1024^3 matmul.

Run through `just bench-python` (it makes the venv with PyTorch and builds the tch binary):
    python compare_policy_step.py <path to the policy_step example binary> [rounds] [steps]
"""
import json
import statistics
import subprocess
import sys
import time

import torch

OBS, ACT, HIDDEN, BATCH = 7, 2, 256, 256


def step_flops() -> float:
    # forward multiply-adds of the four layers, x2 for flops, x3 for forward + backward
    macs = BATCH * (OBS * HIDDEN + HIDDEN * HIDDEN * 2 + HIDDEN * ACT)
    return 3 * 2 * macs


def torch_side(steps: int) -> dict:
    torch.manual_seed(0)
    net = torch.nn.Sequential(
        torch.nn.Linear(OBS, HIDDEN), torch.nn.ReLU(),
        torch.nn.Linear(HIDDEN, HIDDEN), torch.nn.ReLU(),
        torch.nn.Linear(HIDDEN, HIDDEN), torch.nn.ReLU(),
        torch.nn.Linear(HIDDEN, ACT),
    )
    opt = torch.optim.Adam(net.parameters(), lr=3e-4)
    obs = torch.rand(BATCH, OBS) * 2 - 1
    act = torch.rand(BATCH, ACT) * 2 - 1

    def step():
        loss = ((torch.tanh(net(obs)) - act) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()

    for _ in range(100):
        step()
    t = time.perf_counter()
    for _ in range(steps):
        step()
    step_s = (time.perf_counter() - t) / steps
    n = 1024
    a, b = torch.rand(n, n), torch.rand(n, n)
    a @ b
    t = time.perf_counter()
    for _ in range(20):
        c = a @ b
    float(c.sum())
    mm_s = (time.perf_counter() - t) / 20
    return {"impl": "pytorch", "step_us": step_s * 1e6, "matmul_gflops": 2 * n**3 / mm_s / 1e9,
            "threads": torch.get_num_threads()}


def main() -> int:
    if len(sys.argv) < 2:
        print(__doc__)
        return 2
    binary = sys.argv[1]
    rounds = int(sys.argv[2]) if len(sys.argv) > 2 else 5
    steps = int(sys.argv[3]) if len(sys.argv) > 3 else 2000
    tch_runs, torch_runs = [], []
    for r in range(rounds):
        out = subprocess.run([binary, str(steps), str(OBS), str(ACT)], check=True, capture_output=True, text=True)
        tch_runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
        torch_runs.append(torch_side(steps))
        print(f"round {r + 1}/{rounds}: tch {tch_runs[-1]['step_us']:.1f} us, "
              f"pytorch {torch_runs[-1]['step_us']:.1f} us", flush=True)
    med = lambda runs, k: statistics.median(x[k] for x in runs)
    t_us, p_us = med(tch_runs, "step_us"), med(torch_runs, "step_us")
    flops = step_flops()
    print(f"\npolicy gradient step, MLP {OBS}-256-256-256-{ACT}, batch {BATCH}, Adam "
          f"({rounds} alternating rounds of {steps} steps, median; threads: tch "
          f"{tch_runs[0]['threads']}, pytorch {torch_runs[0]['threads']}, torch {torch.__version__})")
    l_us = med(tch_runs, "libtorch_adam_step_us")
    for name, us, runs in (("tch (funnel)", t_us, tch_runs), ("tch, libtorch Adam", l_us, tch_runs),
                           ("pytorch", p_us, torch_runs)):
        achieved = flops / (us * 1e-6) / 1e9
        mm = med(runs, "matmul_gflops")
        print(f"  {name:<19} {us:8.1f} us/step  {1e6 / us:8.0f} steps/s  {achieved:6.1f} GFLOP/s "
              f"({100 * achieved / mm:4.1f}% of its 1024^3 matmul, {mm:.1f} GFLOP/s)")
    print(f"  ratio: pytorch time / tch time = {p_us / t_us:.2f}; "
          f"libtorch's Adam / funnel's fused Adam = {l_us / t_us:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
