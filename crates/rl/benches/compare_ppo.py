#!/usr/bin/env python3
"""funnel's PPO against Stable-Baselines3's on Hopper, side by side in one run (`just bench-rl`).

Both train for the same number of env steps with CleanRL's ppo_continuous_action.py settings
(2048 steps per update, 10 epochs of 32 minibatches, lr 3e-4 annealed to 0, gamma 0.99,
GAE 0.95, clip 0.2 for the policy and the value, entropy 0, value 0.5, grad norm 0.5, Adam
eps 1e-5, 2x64 tanh nets with orthogonal init, log std 0, observations and rewards
normalised and clipped at 10) on one env and one thread: funnel on its `hopper` env
(gymnasium Hopper-v5's rules, checked step by step by funnel's parity test), SB3 on
gymnasium 1.4's Hopper-v5. It prints wall-clock seconds, env steps/s, the mean return of
the last 10 training episodes and of 10 episodes of the mean action, and the ratio.

Usage: compare_ppo.py <funnel binary> [--steps N] [--seed S] [--markdown]
"""

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[3]


def run_funnel(binary: str, steps: int, seed: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        cmd = [binary, "rl", "train", "--config", str(ROOT / "configs/rl/hopper-ppo.toml"),
               "--steps", str(steps), "--seed", str(seed), "--threads", "1", "--out", str(out)]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        log = json.loads((out / "train_log.json").read_text())
    # the last 10 training episodes: the curve holds per-update means and counts
    rets, n = [], 0
    for line in reversed(log["curve"]):
        if line["return_mean"] is not None and line["episodes"] > 0:
            take = min(line["episodes"], 10 - n)
            rets.append((line["return_mean"], take))
            n += take
        if n >= 10:
            break
    train_ret = sum(r * k for r, k in rets) / max(1, sum(k for _, k in rets))
    return {"impl": "funnel PPO", "steps": log["steps"], "seconds": log["seconds"],
            "train_return": train_ret, "eval_return": log["eval"]["return_mean"]}


def run_sb3(steps: int, seed: int) -> dict:
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    torch.set_num_threads(1)
    env = VecNormalize(make_vec_env("Hopper-v5", n_envs=1, seed=seed), norm_obs=True,
                       norm_reward=True, clip_obs=10.0, clip_reward=10.0, gamma=0.99)
    model = PPO(
        "MlpPolicy", env, n_steps=2048, batch_size=64, n_epochs=10,
        learning_rate=lambda progress: 3e-4 * progress, gamma=0.99, gae_lambda=0.95,
        clip_range=0.2, clip_range_vf=0.2, ent_coef=0.0, vf_coef=0.5, max_grad_norm=0.5,
        policy_kwargs=dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=torch.nn.Tanh,
                           log_std_init=0.0, ortho_init=True, optimizer_kwargs=dict(eps=1e-5)),
        seed=seed, device="cpu", verbose=0)
    t = time.perf_counter()
    model.learn(total_timesteps=steps)
    seconds = time.perf_counter() - t
    train = [e["r"] for e in list(model.ep_info_buffer)[-10:]]
    env.training = False
    env.norm_reward = False
    rets = []
    for i in range(10):
        e = gym.make("Hopper-v5")
        obs, _ = e.reset(seed=10_000 + seed * 100 + i)
        total, done = 0.0, False
        while not done:
            a, _ = model.predict(env.normalize_obs(obs[None, :]), deterministic=True)
            obs, r, term, trunc, _ = e.step(a[0])
            total += r
            done = term or trunc
        rets.append(total)
    return {"impl": "Stable-Baselines3 2.9 PPO", "steps": model.num_timesteps, "seconds": seconds,
            "train_return": float(np.mean(train)) if train else float("nan"),
            "eval_return": float(np.mean(rets))}


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("binary")
    p.add_argument("--steps", type=int, default=100_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--markdown", action="store_true")
    a = p.parse_args()
    rows = [run_funnel(a.binary, a.steps, a.seed), run_sb3(a.steps, a.seed)]
    base = rows[1]["seconds"]
    if a.markdown:
        print("| implementation | env steps | seconds | env steps/s | return, last 10 training episodes | return, 10 mean-action episodes | speed vs SB3 |")
        print("|---|---|---|---|---|---|---|")
    else:
        print(f"PPO on Hopper-v5 rules, {a.steps} env steps, seed {a.seed}, one thread each")
    for r in rows:
        cells = [r["impl"], f"{r['steps']}", f"{r['seconds']:.0f}", f"{r['steps'] / r['seconds']:.0f}",
                 f"{r['train_return']:.0f}", f"{r['eval_return']:.0f}", f"{base / r['seconds']:.1f}x"]
        if a.markdown:
            print("| " + " | ".join(cells) + " |")
        else:
            print("  {:<28} {:>9} steps {:>7} s {:>7} steps/s  train {:>6}  eval {:>6}  {:>6}".format(*cells))
    return 0


if __name__ == "__main__":
    sys.exit(main())
