#!/usr/bin/env python3
"""Fetch env steps/s: funnel's Rust env versus the gymnasium-robotics Python env (the same
MJCF, MuJoCo 3.17, 20 substeps), measured side by side: rounds alternate between the two and
the medians are compared. Both step from the same start with the same action pattern and reset
at the 50-step horizon; one thread each.

Run through `just bench-fetch` (it makes .venv-fetch and builds the Rust example):
    python compare_fetch_step.py <path to the fetch_steps example binary> [rounds] [steps]
"""
import json
import math
import statistics
import subprocess
import sys
import time

import gymnasium as gym
import mujoco
import numpy as np

import gymnasium_robotics
from gymnasium_robotics.utils import mujoco_utils

ENVS = {"fetch-push": "FetchPush-v4", "fetch-pick-and-place": "FetchPickAndPlace-v4"}


def _width(model, name, velocity):
    # gymnasium-robotics 1.4.2 compares np.int32 joint types with enums (never equal under
    # mujoco 3.17); the same helpers with the type cast to int
    j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
    kind = int(model.jnt_type[j])
    free, ball = int(mujoco.mjtJoint.mjJNT_FREE), int(mujoco.mjtJoint.mjJNT_BALL)
    if velocity:
        return model.jnt_dofadr[j], {free: 6, ball: 3}.get(kind, 1)
    return model.jnt_qposadr[j], {free: 7, ball: 4}.get(kind, 1)


def _get(attr, velocity):
    def get(model, data, name):
        adr, w = _width(model, name, velocity)
        return getattr(data, attr)[adr : adr + w].copy()
    return get


def _set(attr, velocity):
    def set_(model, data, name, value):
        adr, w = _width(model, name, velocity)
        getattr(data, attr)[adr : adr + w] = np.asarray(value, dtype=np.float64).reshape(w)
    return set_


mujoco_utils.get_joint_qpos = _get("qpos", False)
mujoco_utils.get_joint_qvel = _get("qvel", True)
mujoco_utils.set_joint_qpos = _set("qpos", False)
mujoco_utils.set_joint_qvel = _set("qvel", True)
gym.register_envs(gymnasium_robotics)


def python_side(env_id, steps):
    # the raw env (no wrappers): the fairest Python number
    env = gym.make(ENVS[env_id]).unwrapped

    def reset():
        # funnel's S_0: the block at the initial gripper xy + 0.0375 (gymnasium-robotics
        # samples it at random)
        env.reset(seed=0)
        m, d = env.model, env.data
        q = mujoco_utils.get_joint_qpos(m, d, "object0:joint")
        q[:2] = env.initial_gripper_xpos[:2] + 0.0375
        mujoco_utils.set_joint_qpos(m, d, "object0:joint", q)
        mujoco.mj_forward(m, d)

    reset()
    t_env = 0
    acc = 0.0
    t = time.perf_counter()
    for i in range(steps):
        phase = i * 0.1
        a = np.array([math.cos(phase), math.sin(phase), 0.2 * math.sin(phase * 0.5),
                      1.0 if i % 20 < 10 else -1.0], dtype=np.float32)
        obs, _, _, _, _ = env.step(a)
        acc += obs["observation"][0]
        t_env += 1
        if t_env == 50:
            reset()
            t_env = 0
    return {"impl": "gymnasium-robotics", "steps": steps, "seconds": time.perf_counter() - t}


def main():
    if len(sys.argv) < 2:
        print(__doc__)
        return 2
    binary = sys.argv[1]
    rounds = int(sys.argv[2]) if len(sys.argv) > 2 else 5
    steps = int(sys.argv[3]) if len(sys.argv) > 3 else 2000
    for env_id in ENVS:
        ours, theirs = [], []
        for r in range(rounds):
            out = subprocess.run([binary, env_id, str(steps)], check=True, capture_output=True,
                                 text=True)
            ours.append(json.loads(out.stdout.strip().splitlines()[-1]))
            theirs.append(python_side(env_id, steps))
            print(f"{env_id} round {r + 1}/{rounds}: funnel {steps / ours[-1]['seconds']:.0f} "
                  f"steps/s, python {steps / theirs[-1]['seconds']:.0f} steps/s", flush=True)
        med = lambda runs: statistics.median(steps / x["seconds"] for x in runs)
        f, p = med(ours), med(theirs)
        print(f"\n{env_id}: {rounds} alternating rounds of {steps} env steps (20 substeps each), "
              f"median; gymnasium-robotics {gymnasium_robotics.__version__}, mujoco "
              f"{mujoco.__version__}")
        print(f"  funnel (Rust)        {f:8.0f} env steps/s")
        print(f"  gymnasium-robotics   {p:8.0f} env steps/s")
        print(f"  ratio: funnel / python = {f / p:.2f}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
