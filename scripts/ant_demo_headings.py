#!/usr/bin/env python3
"""Print an ant-maze demo file's torso heading and yaw rate per maze cell.

An ant maze's S_R starts put the ant in every free cell with the heading of S_0 (yaw about
0 degrees); a walker that turns towards its path shows a policy trained on its demos the
lower arm of a maze only at other headings. This reads a demo file written by `funnel demos`
for an `ant-*` maze (observation: qpos[0..15] ++ qvel[0..14] ++ [0.001 t]) with the Python
standard library only, and prints, per cell r<row>c<col> (cell = round(xy / scale) + 1 from
the start cell, as configs/envs/ant-*.toml lay them out), the number of states, the torso's
circular mean yaw and the largest deviation from it in degrees, and the mean |yaw rate|
(qvel[5], rad/s).

Usage:
    python3 scripts/ant_demo_headings.py DEMOS.safetensors --scale 8 [--start-cell 1,1]
"""

import argparse
import array
import json
import math
import struct
import sys
from collections import defaultdict


def read_tensor(blob, header, base, name, code):
    meta = header.get(name)
    if meta is None:
        raise ValueError(f"no tensor '{name}' in the file")
    begin, end = meta["data_offsets"]
    out = array.array(code)
    out.frombytes(blob[base + begin : base + end])
    return out, meta["shape"]


def yaw_degrees(w, x, y, z):
    return math.degrees(math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("demos")
    ap.add_argument("--scale", type=float, required=True, help="the maze's metres per cell")
    ap.add_argument("--start-cell", default="1,1", help="row,col of the R cell (default 1,1)")
    args = ap.parse_args()
    row0, col0 = (int(v) for v in args.start_cell.split(","))
    try:
        with open(args.demos, "rb") as f:
            blob = f.read()
        (n,) = struct.unpack("<Q", blob[:8])
        header = json.loads(blob[8 : 8 + n])
        obs, shape = read_tensor(blob, header, 8 + n, "obs", "f")
    except (OSError, ValueError, struct.error) as e:
        print(f"{args.demos}: cannot read a demo file: {e}", file=sys.stderr)
        sys.exit(2)
    meta = header.get("__metadata__", {})
    if len(shape) != 2 or shape[1] != 30:
        print(f"{args.demos}: obs is {shape}, not an ant maze's [N, 30]", file=sys.stderr)
        sys.exit(2)
    dim = shape[1]
    cells = defaultdict(lambda: [0, 0.0, 0.0, 0.0, []])
    for i in range(shape[0]):
        o = obs[i * dim : (i + 1) * dim]
        key = (round(o[1] / args.scale) + row0, round(o[0] / args.scale) + col0)
        yaw = yaw_degrees(o[3], o[4], o[5], o[6])
        c = cells[key]
        c[0] += 1
        c[1] += math.sin(math.radians(yaw))
        c[2] += math.cos(math.radians(yaw))
        c[3] += abs(o[20])
        c[4].append(yaw)
    print(f"{args.demos}: env {meta.get('env', '?')}, expert {meta.get('expert', '?')}, {shape[0]} states")
    print("cell     states  yaw mean  largest deviation  |yaw rate|")
    for (r, c), (k, s, co, w, yaws) in sorted(cells.items()):
        mean = math.degrees(math.atan2(s, co))
        dev = max(abs((y - mean + 180.0) % 360.0 - 180.0) for y in yaws)
        print(f"r{r}c{c:<5} {k:7d}  {mean:8.0f}  {dev:17.0f}  {w / k:10.2f}")


if __name__ == "__main__":
    main()
