#!/usr/bin/env python3
"""Record gymnasium-robotics Fetch observations for funnel's parity test (run once by a developer).

The Python env gets the same fixed object and goal as funnel's `fetch-push` and
`fetch-pick-and-place` (object at initial gripper xy + 0.0375, goal at + 0.075, goal z = the
object's height, + 0.2 for PickAndPlace) and the same S_R procedure (mocap at initial gripper +
(dx, dy, 0.02), 10 x 20 physics steps, fingers zeroed if blocked, object placed). From each start
it steps a fixed random action sequence and records the starts, actions, observations and
success flags to crates/envs/tests/data/fetch_parity.json.

Setup (a separate venv; nothing here is used at test time):
    python3 -m venv .venv-fetch
    .venv-fetch/bin/pip install mujoco==3.17.0 gymnasium-robotics==1.4.2
    .venv-fetch/bin/python scripts/record_fetch_parity.py

gymnasium-robotics 1.4.2 with mujoco 3.17 fails in `get/set_joint_qpos/qvel` (`model.jnt_type[i]`
is an np.int32 that never equals the mjtJoint enum); the same four helpers with the type cast to
int are installed before the envs are made.
"""

import json
import os
import sys
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np

import gymnasium_robotics
from gymnasium_robotics.utils import mujoco_utils

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "crates" / "envs" / "tests" / "data" / "fetch_parity.json"

TASKS = {
    "fetch-push": ("FetchPush-v4", 0.0),
    "fetch-pick-and-place": ("FetchPickAndPlace-v4", 0.2),
}
OBJECT_OFFSET = 0.0375
GOAL_OFFSET = 0.075
SR_OFFSETS = [(0.11, -0.09), (-0.14, 0.06)]
STEPS = 50


def _joint(model, name, velocity):
    joint_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
    assert joint_id != -1, name
    kind = int(model.jnt_type[joint_id])
    free, ball = int(mujoco.mjtJoint.mjJNT_FREE), int(mujoco.mjtJoint.mjJNT_BALL)
    if velocity:
        return model.jnt_dofadr[joint_id], {free: 6, ball: 3}.get(kind, 1)
    return model.jnt_qposadr[joint_id], {free: 7, ball: 4}.get(kind, 1)


def get_joint_qpos(model, data, name):
    adr, width = _joint(model, name, False)
    return data.qpos[adr : adr + width].copy()


def get_joint_qvel(model, data, name):
    adr, width = _joint(model, name, True)
    return data.qvel[adr : adr + width].copy()


def set_joint_qpos(model, data, name, value):
    adr, width = _joint(model, name, False)
    data.qpos[adr : adr + width] = np.asarray(value, dtype=np.float64).reshape(width)


def set_joint_qvel(model, data, name, value):
    adr, width = _joint(model, name, True)
    data.qvel[adr : adr + width] = np.asarray(value, dtype=np.float64).reshape(width)


mujoco_utils.get_joint_qpos = get_joint_qpos
mujoco_utils.get_joint_qvel = get_joint_qvel
mujoco_utils.set_joint_qpos = set_joint_qpos
mujoco_utils.set_joint_qvel = set_joint_qvel
gym.register_envs(gymnasium_robotics)


def start_from_setup(u, offset):
    """Puts the env into funnel's S_0 (offset None) or its S_R start at `offset`."""
    m, d = u.model, u.data
    mujoco.mj_resetData(m, d)
    d.time = u.initial_time
    d.qpos[:] = u.initial_qpos
    d.qvel[:] = u.initial_qvel
    mujoco.mj_forward(m, d)
    if offset is not None:
        target = u.initial_gripper_xpos + np.array([offset[0], offset[1], 0.02])
        mujoco_utils.set_mocap_pos(m, d, "robot0:mocap", target)
        mujoco_utils.set_mocap_quat(m, d, "robot0:mocap", np.array([1.0, 0.0, 1.0, 0.0]))
        for _ in range(10):
            mujoco.mj_step(m, d, nstep=u.n_substeps)
        if u.block_gripper:
            set_joint_qpos(m, d, "robot0:l_gripper_finger_joint", 0.0)
            set_joint_qpos(m, d, "robot0:r_gripper_finger_joint", 0.0)
            mujoco.mj_forward(m, d)
    qpos = mujoco_utils.get_joint_qpos(m, d, "object0:joint").copy()
    qpos[:2] = u.initial_gripper_xpos[:2] + OBJECT_OFFSET
    set_joint_qpos(m, d, "object0:joint", qpos)
    mujoco.mj_forward(m, d)


def record(env_id, goal_height, seed):
    env = gym.make(env_id)
    env.reset(seed=seed)
    u = env.unwrapped
    goal = u.initial_gripper_xpos[:3] + GOAL_OFFSET
    goal[2] = u.height_offset + goal_height
    actions = np.random.default_rng(seed).uniform(-1.0, 1.0, size=(STEPS, 4))
    cases = []
    for offset in [None] + SR_OFFSETS:
        env.reset(seed=seed)
        start_from_setup(u, offset)
        u.goal = goal.copy()
        start = {"qpos": u.data.qpos.tolist(), "qvel": u.data.qvel.tolist()}
        obs = [u._get_obs()["observation"].tolist()]
        success = []
        for a in actions:
            o, _, _, _, info = env.step(a)
            obs.append(o["observation"].tolist())
            success.append(bool(info["is_success"]))
        cases.append(
            {
                "sr_offset": None if offset is None else list(offset),
                "start": start,
                "obs": obs,
                "success": success,
            }
        )
    return {
        "gym_id": env_id,
        "initial_gripper": u.initial_gripper_xpos.tolist(),
        "goal": goal.tolist(),
        "actions": actions.tolist(),
        "cases": cases,
    }


def main():
    out = {
        "about": "gymnasium-robotics %s, mujoco %s; scripts/record_fetch_parity.py"
        % (gymnasium_robotics.__version__, mujoco.__version__),
        "tasks": {name: record(gid, h, 7) for name, (gid, h) in TASKS.items()},
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    tmp = OUT.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(out, separators=(",", ":")) + "\n")
    os.replace(tmp, OUT)
    print(f"wrote {OUT.relative_to(ROOT)}", file=sys.stderr)


if __name__ == "__main__":
    main()
