#!/usr/bin/env python3
"""Record gymnasium-robotics AdroitHandRelocate observations for funnel's parity test (run once by a developer).

The Python env gets the same fixed scene as funnel's `adroit-relocate` port: the env's model with
gymnasium-robotics' actuator gain/bias changes, the "Object" body at x, y = (0, 0) (z unchanged,
via model.body_pos), the "target" site at (0.1, 0.1, 0.25) (model.site_pos), then
`set_state(qpos, qvel)` (which ends in mj_forward). From three starts (S_0 = the model's initial
qpos/qvel, and two S_R starts with U(-0.1, 0.1) added to all 36 qpos, qvel zero) it steps a
fixed random action sequence (uniform in [-1, 1]^30, about a tenth of the components scaled by
1.5 so clipping is exercised; values rounded to f32) and records the starts, actions, the
39-d observations, success flags and object-target distances, plus the env's act_mean/act_rng
and actuator gainprm[:, 0]/biasprm[:, 1], to crates/envs/tests/data/adroit_parity.json.
Random actions never reach success, so "success_starts" adds one more start in the same layout:
S_0 with the object moved onto the target through its slide joints (qpos 30..32); it falls and
success goes from true to false at step 15.

Each start begins with `reset(seed=0)` (mj_resetData), so no solver warm start or ctrl carries
over from the previous start. The env observes right after mj_step (and mj_rnePostConstraint)
without another mj_forward, so the position parts of each step's observation (palm, object and
target positions) are those mj_step computed before its last integration, i.e. one physics
substep (2 ms) stale relative to the qpos part; success and distance use the same positions.

Setup (a separate venv; nothing here is used at test time):
    python3 -m venv .venv-fetch
    .venv-fetch/bin/pip install mujoco==3.17.0 gymnasium-robotics==1.4.2
    .venv-fetch/bin/python scripts/record_adroit_parity.py

Expert check (prints only; writes nothing): convert the DAPG policy outside the repository, e.g.
    python3 scripts/mjrl_to_safetensors.py ../shared/experts/relocate-v0.pickle /tmp/relocate.safetensors
    .venv-fetch/bin/python scripts/record_adroit_parity.py --check-expert /tmp/relocate.safetensors
runs 20 episodes of 200 steps from S_0 with the policy's mean action (clipped to [-1, 1]), each
ending at its first success, and prints the success rate and mean first-success step (and the
same for stochastic actions from S_0 and mean actions from S_R starts).

The env's actuator changes (gainprm[:, :3] = (kp, 0, 0), biasprm[:, :3] = (0, -kp, 0) with
kp = 10 for A_WRJ1..A_WRJ0 (actuators 6-7) and kp = 1 for A_FFJ3..A_THJ0 (8-29)) leave this XML's
values as they were; the arm actuators A_ARTx..A_ARRz (0-5) keep kp = 500, bias -200.

The gymnasium-robotics 1.4.2 + mujoco 3.17 `jnt_type` bug (see record_fetch_parity.py) is not
hit: the Relocate env never calls the mujoco_utils joint helpers, so nothing is patched here.
"""

import argparse
import json
import os
import struct
import sys
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np

import gymnasium_robotics

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "crates" / "envs" / "tests" / "data" / "adroit_parity.json"
ASSETS = Path(gymnasium_robotics.__file__).resolve().parent / "envs" / "assets"
MODEL = "adroit_hand/adroit_relocate.xml"

GYM_ID = "AdroitHandRelocate-v1"
OBJECT_XY = (0.0, 0.0)
TARGET = (0.1, 0.1, 0.25)
SUCCESS_DISTANCE = 0.1
QPOS_NOISE = 0.1
STEPS = 30
OVERSHOOT_FRACTION = 0.1
OVERSHOOT_SCALE = 1.5
# (name, qpos-noise seed or None for S_0, action seed)
STARTS = [("S_0", None, 100), ("S_R_seed1", 1, 101), ("S_R_seed2", 2, 102)]
# Random actions never reach the target, so one more start (recorded under "success_starts")
# puts the object at the target through its slide joints OBJTx/y/z (qpos 30..32): the ball
# falls, and success turns from true to false partway through.
OBJECT_AT_TARGET = ("object_at_target", 103)

gym.register_envs(gymnasium_robotics)


def make_env():
    env = gym.make(GYM_ID).unwrapped
    assert env.frame_skip == 5, env.frame_skip
    assert Path(env.fullpath).resolve() == (ASSETS / MODEL).resolve(), env.fullpath
    return env


def place(env, qpos, qvel):
    """Fresh data, the fixed object and target, then set_state(qpos, qvel) (mj_forward)."""
    env.reset(seed=0)
    env.model.body_pos[env.obj_body_id, :2] = OBJECT_XY
    env.model.site_pos[env.target_obj_site_id] = TARGET
    env.set_state(np.asarray(qpos, dtype=np.float64), np.asarray(qvel, dtype=np.float64))


def distance(env):
    obj = env.data.xpos[env.obj_body_id]
    target = env.data.site_xpos[env.target_obj_site_id]
    return float(np.linalg.norm(obj - target))


def start_state(env, noise_seed):
    qpos = env.init_qpos.copy()
    if noise_seed is not None:
        qpos = qpos + np.random.default_rng(noise_seed).uniform(-QPOS_NOISE, QPOS_NOISE, qpos.size)
    return qpos, env.init_qvel.copy()


def action_sequence(seed, nu):
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1.0, 1.0, size=(STEPS, nu))
    overshoot = rng.random((STEPS, nu)) < OVERSHOOT_FRACTION
    actions[overshoot] *= OVERSHOOT_SCALE
    return actions.astype(np.float32).astype(np.float64)


def rollout(env, name, qpos, qvel, noise_seed, action_seed):
    place(env, qpos, qvel)
    entry = {
        "name": name,
        "qpos_noise_seed": noise_seed,
        "action_seed": action_seed,
        "qpos": qpos.tolist(),
        "qvel": qvel.tolist(),
        "obs0": env._get_obs().tolist(),
        "distance0": distance(env),
    }
    actions = action_sequence(action_seed, env.model.nu)
    obs, success, dist = [], [], []
    for a in actions:
        o, _, _, _, info = env.step(a.copy())
        obs.append(o.tolist())
        success.append(bool(info["success"]))
        dist.append(distance(env))
        assert success[-1] == (dist[-1] < SUCCESS_DISTANCE)
    entry.update(actions=actions.tolist(), obs=obs, success=success, distance=dist)
    return entry


def record():
    env = make_env()
    m = env.model
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, i) for i in range(m.nu)]
    starts = []
    for name, noise_seed, action_seed in STARTS:
        qpos, qvel = start_state(env, noise_seed)
        starts.append(rollout(env, name, qpos, qvel, noise_seed, action_seed))
    qpos, qvel = start_state(env, None)
    object_z = m.body_pos[env.obj_body_id, 2]
    qpos[30:33] = (TARGET[0] - OBJECT_XY[0], TARGET[1] - OBJECT_XY[1], TARGET[2] - object_z)
    name, action_seed = OBJECT_AT_TARGET
    at_target = rollout(env, name, qpos, qvel, None, action_seed)
    assert at_target["distance0"] < 1e-9 and at_target["success"][0], at_target["distance0"]
    assert not at_target["success"][-1]
    return {
        "about": "gymnasium-robotics %s, mujoco %s; scripts/record_adroit_parity.py"
        % (gymnasium_robotics.__version__, mujoco.__version__),
        "gym_id": GYM_ID,
        "model": MODEL,
        "frame_skip": env.frame_skip,
        "timestep": float(m.opt.timestep),
        "object_xy": list(OBJECT_XY),
        "target": list(TARGET),
        "success_distance": SUCCESS_DISTANCE,
        "actuator_names": names,
        "act_mean": env.act_mean.tolist(),
        "act_rng": env.act_rng.tolist(),
        "actuator_gainprm0": m.actuator_gainprm[:, 0].tolist(),
        "actuator_biasprm1": m.actuator_biasprm[:, 1].tolist(),
        "starts": starts,
        "success_starts": [at_target],
    }


# ------------------------------------------------------------------------------------------
# Expert check


def read_safetensors(path):
    blob = Path(path).read_bytes()
    (n,) = struct.unpack("<Q", blob[:8])
    header = json.loads(blob[8 : 8 + n])
    meta = header.pop("__metadata__", {})
    data = blob[8 + n :]
    tensors = {}
    for name, info in header.items():
        assert info["dtype"] == "F32", (name, info["dtype"])
        start, end = info["data_offsets"]
        tensors[name] = np.frombuffer(data[start:end], dtype="<f4").reshape(info["shape"])
    return tensors, meta


class Policy:
    def __init__(self, path):
        t, meta = read_safetensors(path)
        assert meta.get("format") == "mjrl-gaussian-mlp", meta
        p = {k: v.astype(np.float64) for k, v in t.items()}
        self.layers = [(p[f"w{i}"], p[f"b{i}"]) for i in range(3)]
        self.in_shift, self.in_scale = p["in_shift"], p["in_scale"]
        self.out_shift, self.out_scale = p["out_shift"], p["out_scale"]
        self.std = np.exp(p["log_std"])

    def mean(self, obs):
        h = (obs - self.in_shift) / (self.in_scale + 1e-8)
        for i, (w, b) in enumerate(self.layers):
            h = w @ h + b
            if i < len(self.layers) - 1:
                h = np.tanh(h)
        return h * self.out_scale + self.out_shift


def run_episodes(env, policy, episodes, horizon, noisy_start, stochastic):
    rng = np.random.default_rng(12345)
    first = []
    for _ in range(episodes):
        qpos = env.init_qpos.copy()
        if noisy_start:
            qpos = qpos + rng.uniform(-QPOS_NOISE, QPOS_NOISE, qpos.size)
        place(env, qpos, env.init_qvel.copy())
        obs = env._get_obs()
        hit = None
        for t in range(horizon):
            a = policy.mean(obs)
            if stochastic:
                a = a + policy.std * rng.standard_normal(a.size)
            obs, _, _, _, info = env.step(np.clip(a, -1.0, 1.0))
            if info["success"]:
                hit = t + 1
                break
        first.append(hit)
    return first


def check_expert(path, episodes, horizon):
    env = make_env()
    policy = Policy(path)
    for label, noisy, stochastic in [
        ("S_0, mean actions", False, False),
        ("S_0, stochastic actions", False, True),
        ("S_R (all qpos + U(-0.1, 0.1)), mean actions", True, False),
    ]:
        first = run_episodes(env, policy, episodes, horizon, noisy, stochastic)
        hits = [s for s in first if s is not None]
        mean_step = "n/a" if not hits else "%.1f (min %d, max %d)" % (
            float(np.mean(hits)), min(hits), max(hits))
        print(f"{label}: success {len(hits)}/{episodes} = {100.0 * len(hits) / episodes:.0f}%, "
              f"first-success step {mean_step}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check-expert", metavar="PATH.safetensors",
                        help="measure the converted DAPG policy instead of recording")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--horizon", type=int, default=200)
    args = parser.parse_args()
    if args.check_expert:
        check_expert(args.check_expert, args.episodes, args.horizon)
        return
    out = record()
    OUT.parent.mkdir(parents=True, exist_ok=True)
    tmp = OUT.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(out, separators=(",", ":")) + "\n")
    os.replace(tmp, OUT)
    print(f"wrote {OUT.relative_to(ROOT)} ({OUT.stat().st_size} bytes)", file=sys.stderr)


if __name__ == "__main__":
    main()
