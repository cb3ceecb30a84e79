#!/usr/bin/env python3
"""One RIME update cycle (N = 2 Hopper): funnel against the reference's PyTorch code path,
side by side in one run (`just bench-rime`).

The cycle, as RIME's code (JongseongChae/RIME, on pytorch-a2c-ppo-acktr-gail) runs it per PPO
update, for N = 2 sampled dynamics (Hopper at 1.0x and 1.5x gravity):
  rollout   2048 steps in each env, one process per env, the 2x64 tanh Gaussian policy and
            value acting on each env's observation at every step
  discriminators  N x N = 4 networks (14 -> 100 -> 100 -> 1, tanh), 5 epochs of 16 minibatches
            of 128 policy and 128 demo rows each, BCE + gradient penalty 10 (autograd.grad
            with create_graph), Adam 1e-3; then the reward of every rollout row
  PPO       GAE, 4 epochs of 32 minibatches (64 rows of each env), Adam 3e-4, clip 0.2

funnel runs `funnel adversarial train` on that config (its warm-up off, so that every update is
this cycle) and reports the mean seconds per update from its curve (the first update left
out). The PyTorch side times the same cycle on gymnasium 1.4's Hopper-v5 (its gravity scaled
in the MuJoCo model), written after the reference's code path with torch CPU tensors; the demo
rows are random tensors of the demos' shape (the cost does not depend on their values). One
thread each. Prints seconds per update, env steps/s and the ratio.

Usage: compare_rime.py <funnel binary> [--updates N] [--seed S]
"""

import argparse
import json
import subprocess
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]

CONFIG = """
method = "rime"
envs = ["hopper", "hopper-gravity1.5"]
steps_per_env = {steps}
[demos]
episodes = 50
[discriminator]
warmup_updates = 0
[eval]
env = "hopper"
episodes = 1
"""


def run_funnel(binary: str, updates: int, seed: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        cfg = Path(tmp) / "rime.toml"
        cfg.write_text(CONFIG.format(steps=updates * 2048))
        out = Path(tmp) / "run"
        cmd = [binary, "--threads", "1", "adversarial", "train", "--config", str(cfg),
               "--seed", str(seed), "--out", str(out)]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                       cwd=ROOT)
        log = json.loads((out / "train_log.json").read_text())
    lines = log["curve"][1:]
    secs = sum(line["seconds"] for line in lines) / len(lines)
    roll = sum(line["rollout_seconds"] for line in lines) / len(lines)
    return {"impl": "funnel", "seconds": secs, "rollout": roll}


def run_torch(updates: int, seed: int) -> dict:
    import gymnasium as gym
    import numpy as np
    import torch
    from torch import autograd, nn

    torch.set_num_threads(1)
    torch.manual_seed(seed)
    envs = []
    for g in (1.0, 1.5):
        e = gym.make("Hopper-v5")
        e.unwrapped.model.opt.gravity[:] = e.unwrapped.model.opt.gravity * g
        e.reset(seed=seed)
        envs.append(e)
    od = envs[0].observation_space.shape[0]
    ad = envs[0].action_space.shape[0]

    def mlp(i, o, h, act):
        return nn.Sequential(nn.Linear(i, h), act(), nn.Linear(h, h), act(), nn.Linear(h, o))

    actor, critic = mlp(od, ad, 64, nn.Tanh), mlp(od, 1, 64, nn.Tanh)
    log_std = nn.Parameter(torch.zeros(ad))
    ppo_opt = torch.optim.Adam([*actor.parameters(), *critic.parameters(), log_std], lr=3e-4,
                               eps=1e-5)
    discs = [mlp(od + ad, 1, 100, nn.Tanh) for _ in range(4)]
    disc_opts = [torch.optim.Adam(d.parameters(), lr=1e-3) for d in discs]
    experts = [torch.randn(50_000, od + ad) for _ in range(2)]
    obs = [torch.as_tensor(e.reset(seed=seed)[0], dtype=torch.float32) for e in envs]
    times, rolls = [], []
    for _ in range(updates):
        t0 = time.perf_counter()
        # rollout: 2048 steps of each env, the policy acting on each env's observation
        data = []
        for i, e in enumerate(envs):
            S, A, LP, V, D = [], [], [], [], []
            for _ in range(2048):
                with torch.no_grad():
                    mean = actor(obs[i])
                    a = mean + log_std.exp() * torch.randn(ad)
                    lp = torch.distributions.Normal(mean, log_std.exp()).log_prob(a).sum()
                    v = critic(obs[i])
                o, _, term, trunc, _ = e.step(a.numpy())
                S.append(obs[i]); A.append(a); LP.append(lp); V.append(v); D.append(term or trunc)
                if term or trunc:
                    o, _ = e.reset()
                obs[i] = torch.as_tensor(o, dtype=torch.float32)
            data.append((torch.stack(S), torch.stack(A), torch.stack(LP), torch.cat(V),
                         torch.tensor(D, dtype=torch.float32)))
        t1 = time.perf_counter()
        # discriminators D_ij: env i's rows against expert j's, 5 epochs of 16 minibatches
        for k, (d, opt) in enumerate(zip(discs, disc_opts)):
            s, a = data[k // 2][0], data[k // 2][1]
            pol = torch.cat([s, a], 1)
            exp = experts[k % 2]
            for _ in range(5):
                perm = torch.randperm(2048)
                eperm = torch.randperm(exp.shape[0])
                for b in range(16):
                    p = pol[perm[b * 128:(b + 1) * 128]]
                    x = exp[eperm[b * 128:(b + 1) * 128]]
                    loss = (nn.functional.binary_cross_entropy_with_logits(d(x), torch.ones(128, 1))
                            + nn.functional.binary_cross_entropy_with_logits(d(p), torch.zeros(128, 1)))
                    u = torch.rand(128, 1)
                    mix = (u * x + (1 - u) * p).requires_grad_(True)
                    out = d(mix)
                    g = autograd.grad(out, mix, torch.ones_like(out), create_graph=True,
                                      retain_graph=True, only_inputs=True)[0]
                    loss = loss + 10 * (g.norm(2, dim=1) - 1).pow(2).mean()
                    opt.zero_grad(); loss.backward(); opt.step()
        # rewards: the min over j of each D_ij's reward, then GAE per env
        batches = []
        for i in range(2):
            s, a, lp, v, done = data[i]
            with torch.no_grad():
                x = torch.cat([s, a], 1)
                r = torch.min(torch.stack(
                    [-(1 - torch.sigmoid(discs[i * 2 + j](x)) + 1e-8).log().squeeze(1)
                     for j in range(2)]), 0).values
            adv = torch.zeros(2048)
            last = 0.0
            for t in reversed(range(2048)):
                nv = v[t + 1] if t + 1 < 2048 else v[t]
                nd = 1.0 - done[t]
                delta = r[t] + 0.99 * nv * nd - v[t]
                last = delta + 0.99 * 0.95 * nd * last
                adv[t] = last
            batches.append((s, a, lp, v, adv, adv + v))
        # PPO: 4 epochs of 32 minibatches, 64 rows of each env
        for _ in range(4):
            perms = [torch.randperm(2048) for _ in range(2)]
            for b in range(32):
                parts = [tuple(t[p[b * 64:(b + 1) * 64]] for t in batch)
                         for batch, p in zip(batches, perms)]
                s, a, lp, v, adv, ret = (torch.cat(x) for x in zip(*parts))
                adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                mean = actor(s)
                dist = torch.distributions.Normal(mean, log_std.exp())
                ratio = (dist.log_prob(a).sum(1) - lp).exp()
                pg = torch.max(-adv * ratio, -adv * ratio.clamp(0.8, 1.2)).mean()
                nv = critic(s).squeeze(1)
                vc = v + (nv - v).clamp(-0.2, 0.2)
                vl = 0.5 * torch.max((nv - ret) ** 2, (vc - ret) ** 2).mean()
                ppo_opt.zero_grad(); (pg + 0.5 * vl).backward()
                nn.utils.clip_grad_norm_([*actor.parameters(), *critic.parameters(), log_std], 0.5)
                ppo_opt.step()
        times.append(time.perf_counter() - t0)
        rolls.append(t1 - t0)
    return {"impl": "PyTorch (the reference's code path)", "seconds": float(np.mean(times[1:])),
            "rollout": float(np.mean(rolls[1:]))}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("funnel")
    ap.add_argument("--updates", type=int, default=6)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rows = [run_funnel(args.funnel, args.updates, args.seed), run_torch(args.updates, args.seed)]
    steps = 2 * 2048
    print(f"one RIME update cycle, N = 2 Hopper ({steps} env steps), mean of updates 2..{args.updates}, one thread")
    print(f"{'implementation':38} {'s/update':>9} {'of which rollout':>17} {'env steps/s':>12}")
    for r in rows:
        print(f"{r['impl']:38} {r['seconds']:9.2f} {r['rollout']:17.2f} {steps / r['seconds']:12.0f}")
    print(f"funnel is {rows[1]['seconds'] / rows[0]['seconds']:.1f}x faster per update")


if __name__ == "__main__":
    main()
