#!/usr/bin/env python3
"""Evaluation with a policy in the loop: funnel against the Python loop a user would write,
side by side. Rounds alternate between the two, one thread each, and the medians are compared.

The Python side is the same point maze: the MJCF funnel compiles, loaded with MuJoCo's Python
bindings; the same kinematics (the move and turn set on qpos, velocities clipped, one physics
step, a move into a wall undone, the heading wrapped), the same goal and S_R starts, as a
gymnasium env in a `SyncVectorEnv` of 16; the same MLP (7-256-256-256-2, ReLU, tanh) in torch,
called once per vector step. Both policies are freshly initialised, so episodes run to the
horizon and the two sides do the same work.

Run through `just bench-eval` (it makes the venv and builds the binary):
    python compare_eval.py <bench_eval binary> [rounds] [episodes] [--env=point-umaze] [--markdown]
"""
import json
import math
import statistics
import subprocess
import sys
import tempfile
import time

import gymnasium as gym
import mujoco
import numpy as np
import torch

N_ENVS = 16


class PointMaze(gym.Env):
    """One point-maze episode, as funnel's `PointMazeEnv` steps it."""

    def __init__(self, d: dict, starts: list):
        self.model = mujoco.MjModel.from_xml_string(d["mjcf"])
        self.data = mujoco.MjData(self.model)
        m, a = d["maze"], d["agent"]
        self.rows, self.cols, self.scale = m["rows"], m["cols"], m["scale"]
        self.start_cell = tuple(m["start_cell"])
        self.walls = {tuple(w) for w in m["walls"]}
        self.radius, self.fwd, self.turn = a["radius"], a["forward_step"], a["turn_step"]
        self.vmax = a["velocity_limit"]
        self.goal, self.horizon = d["goal"], d["horizon"]
        self.starts, self.next_start = starts, 0
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (7,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.steps = 0
        self.t = 0

    def is_wall(self, r: int, c: int) -> bool:
        if r < 0 or c < 0 or r >= self.rows or c >= self.cols:
            return True
        return (r, c) in self.walls

    def collides(self, x: float, y: float) -> bool:
        col = math.floor(x / self.scale + 0.5) + self.start_cell[1]
        row = math.floor(y / self.scale + 0.5) + self.start_cell[0]
        h = self.scale / 2 + self.radius
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                r, c = row + dr, col + dc
                if self.is_wall(r, c):
                    cx = (c - self.start_cell[1]) * self.scale
                    cy = (r - self.start_cell[0]) * self.scale
                    if abs(x - cx) <= h and abs(y - cy) <= h:
                        return True
        return False

    def success(self) -> bool:
        x, y = self.data.qpos[0], self.data.qpos[1]
        g = self.goal
        if "point" in g:
            return math.hypot(x - g["point"][0], y - g["point"][1]) <= g["radius"]
        inside = lambda v, lo, hi: (lo is None or v >= lo) and (hi is None or v <= hi)
        return inside(x, g["x0"], g["x1"]) and inside(y, g["y0"], g["y1"])

    def observe(self) -> np.ndarray:
        q, v = self.data.qpos, self.data.qvel
        return np.array([q[0], q[1], q[2], v[0], v[1], v[2], 0.001 * self.t], dtype=np.float32)

    def reset(self, seed=None, options=None):
        s = self.starts[self.next_start % len(self.starts)]
        self.next_start += 1
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = s["qpos"]
        self.data.qvel[:] = s["qvel"]
        mujoco.mj_forward(self.model, self.data)
        self.t = 0
        return self.observe(), {}

    def step(self, action):
        a0, a1 = np.clip(action, -1.0, 1.0)
        q = self.data.qpos
        old = (q[0], q[1])
        heading = wrap(q[2] + self.turn * a1)
        q[2] = heading
        q[0] += self.fwd * a0 * math.cos(heading)
        q[1] += self.fwd * a0 * math.sin(heading)
        np.clip(self.data.qvel, -self.vmax, self.vmax, out=self.data.qvel)
        mujoco.mj_step(self.model, self.data)
        if self.collides(q[0], q[1]):
            q[0], q[1] = old
        q[2] = wrap(q[2])
        self.t += 1
        self.steps += 1
        success = self.success()
        return self.observe(), 0.0, success, self.t >= self.horizon, {}


def wrap(a: float) -> float:
    if a < -math.pi:
        return a + 2 * math.pi
    if a > math.pi:
        return a - 2 * math.pi
    return a


def python_side(d: dict, episodes: int) -> dict:
    torch.set_num_threads(1)
    torch.manual_seed(0)
    starts = d["starts"]
    shares = [starts[i::N_ENVS] for i in range(N_ENVS)]
    envs = gym.vector.SyncVectorEnv([lambda s=s: PointMaze(d, s) for s in shares])
    net = torch.nn.Sequential(
        torch.nn.Linear(7, 256), torch.nn.ReLU(),
        torch.nn.Linear(256, 256), torch.nn.ReLU(),
        torch.nn.Linear(256, 256), torch.nn.ReLU(),
        torch.nn.Linear(256, 2), torch.nn.Tanh(),
    )
    obs, _ = envs.reset()
    finished = 0
    t = time.perf_counter()
    while finished < episodes:
        with torch.inference_mode():
            act = net(torch.from_numpy(obs)).numpy()
        obs, _, term, trunc, _ = envs.step(act)
        finished += int(np.sum(term | trunc))
    seconds = time.perf_counter() - t
    steps = sum(e.steps for e in envs.envs)
    envs.close()
    return {"impl": "python", "episodes": finished, "steps": steps, "seconds": seconds,
            "steps_per_s": steps / seconds}


def main() -> None:
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    markdown = "--markdown" in sys.argv
    env = next((a.split("=", 1)[1] for a in sys.argv if a.startswith("--env=")), "point-umaze")
    binary = [args[0], "--env", env]
    rounds = int(args[1]) if len(args) > 1 else 5
    episodes = int(args[2]) if len(args) > 2 else 256
    with tempfile.NamedTemporaryFile(suffix=".json") as f:
        subprocess.run(binary + ["--episodes", str(episodes), "--dump", f.name], check=True)
        with open(f.name) as g:
            d = json.load(g)
    rates = {"funnel": [], "python": []}
    floors = []
    for r in range(rounds):
        out = subprocess.run(binary + ["--episodes", str(episodes)], check=True,
                             capture_output=True, text=True).stdout
        ours = json.loads(out.strip().splitlines()[-1])
        theirs = python_side(d, episodes)
        floors.append(ours["physics_us_per_step"] + ours["policy_us_per_row"])
        for side in (ours, theirs):
            rates[side["impl"]].append(side["steps_per_s"])
        print(f"round {r + 1}/{rounds}: funnel {ours['steps_per_s']:,.0f} steps/s, "
              f"python {theirs['steps_per_s']:,.0f} steps/s", file=sys.stderr)
    ours, theirs = statistics.median(rates["funnel"]), statistics.median(rates["python"])
    floor = statistics.median(floors)
    # both sides pay the same physics and the same MLP arithmetic: at best a step costs that
    ceiling = (1e6 / theirs) / floor
    rows = [("funnel (Rust, run_episodes)", ours), ("Python loop (gymnasium SyncVectorEnv of 16 + torch)", theirs)]
    print(f"\n{d['env']}: {episodes} episodes from S_R starts per round, {rounds} alternating rounds, "
          f"one thread each, median env steps/s with the 7-256-256-256-2 policy in the loop\n")
    if markdown:
        print("| | env steps/s |\n|---|---|")
        for name, rate in rows:
            print(f"| {name} | {rate:,.0f} |")
        print(f"| ratio | {ours / theirs:.1f}x |")
        print(f"| ceiling: Python's step time over a raw `mj_step` + one policy row "
              f"({floor:.1f} µs, both paid alike) | {ceiling:.1f}x |")
    else:
        for name, rate in rows:
            print(f"  {name:<55} {rate:>10,.0f}")
        print(f"  {'ratio':<55} {ours / theirs:>9.1f}x")
        print(f"  {'ceiling (raw mj_step + one policy row: %.1f us)' % floor:<55} {ceiling:>9.1f}x")


if __name__ == "__main__":
    main()
