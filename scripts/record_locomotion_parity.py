#!/usr/bin/env python3
"""Record gymnasium 1.4.0 locomotion steps for funnel's parity test (run once by a developer).

For each robot (Hopper-v5, Walker2d-v5 on walker2d.xml, HalfCheetah-v5, Ant-v5 without
contact forces and contact cost) and one rescaled Hopper (gravity x1.5, masses and inertias
x0.5, then mj_setConst, as funnel's `gravity_scale` / `mass_scale`), it resets with a fixed
seed, steps a fixed sequence of random actions in [-1, 1] (f32 values) until the episode ends or 60 steps
pass, and writes the start, actions, observations, rewards and termination flags to
crates/envs/tests/data/locomotion_parity.json.

Setup (a separate venv; nothing here is used at test time), e.g. the one `just bench-python`
makes:
    python3 -m venv .venv-bench
    .venv-bench/bin/pip install mujoco==3.17.0 gymnasium==1.4.0
    .venv-bench/bin/python scripts/record_locomotion_parity.py
"""

import json
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "crates" / "envs" / "tests" / "data" / "locomotion_parity.json"
STEPS = 60

# funnel env id -> (gymnasium id, kwargs, gravity scale, mass scale)
CASES = {
    "hopper": ("Hopper-v5", {}, 1.0, 1.0),
    "walker2d": ("Walker2d-v5", {"xml_file": "walker2d.xml"}, 1.0, 1.0),
    "half-cheetah": ("HalfCheetah-v5", {}, 1.0, 1.0),
    "ant": ("Ant-v5", {"include_cfrc_ext_in_observation": False, "contact_cost_weight": 0.0}, 1.0, 1.0),
    "hopper-rescaled": ("Hopper-v5", {}, 1.5, 0.5),
}


def main() -> None:
    out = {}
    for i, (name, (gym_id, kwargs, gravity, mass)) in enumerate(CASES.items()):
        env = gym.make(gym_id, **kwargs)
        u = env.unwrapped
        if gravity != 1.0 or mass != 1.0:
            u.model.opt.gravity[:] *= gravity
            u.model.body_mass[:] *= mass
            u.model.body_inertia[:] *= mass
            mujoco.mj_setConst(u.model, u.data)
        obs0, _ = env.reset(seed=100 + i)
        start = {"qpos": u.data.qpos.tolist(), "qvel": u.data.qvel.tolist()}
        rng = np.random.default_rng(7 + i)
        actions, obs, rewards, terminated = [], [], [], []
        for _ in range(STEPS):
            # f32 values (what funnel's actors produce), so both apply the same controls
            a = rng.uniform(-1.0, 1.0, size=env.action_space.shape).astype(np.float32).astype(np.float64)
            o, r, term, trunc, _ = env.step(a)
            actions.append(a.tolist())
            obs.append(o.tolist())
            rewards.append(float(r))
            terminated.append(bool(term))
            if term or trunc:
                break
        out[name] = {
            "gym_id": gym_id,
            "gravity_scale": gravity,
            "mass_scale": mass,
            "start": start,
            "obs0": obs0.tolist(),
            "actions": actions,
            "obs": obs,
            "rewards": rewards,
            "terminated": terminated,
        }
        print(f"{name}: {len(actions)} steps, return {sum(rewards):.3f}, terminated {terminated[-1]}")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(out) + "\n")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
