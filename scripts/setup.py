#!/usr/bin/env python3
"""Fetch the native libraries and field assets funnel builds against into `.deps/`.

Everything comes from PyPI wheels (no system packages, no other hosts):
  torch 2.13.0                -> .deps/libtorch/{lib,include}   (CPU libraries only)
  nvidia-cuda-runtime/-cupti  -> .deps/libtorch/lib             (libtorch_cpu links them)
  mujoco 3.17.0               -> .deps/mujoco/{lib,include}
  gymnasium-robotics 1.4.2    -> .deps/assets/gymnasium_robotics (Fetch/Adroit MJCF + meshes)
  gymnasium 1.4.0             -> .deps/assets/gymnasium/envs/mujoco/assets (locomotion MJCF)

Idempotent: each part (libtorch, mujoco, assets) carries a stamp of the wheels it was made
from; a part whose stamp matches and whose files exist is left alone, so the script does
nothing when everything is in place, and a new wheel only rebuilds its own part. Each part is
unpacked into a temporary directory and renamed into place, so an interrupted run never
leaves a half-written part.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEPS = ROOT / ".deps"

WHEELS = {
    "torch": "torch==2.13.0",
    "cudart": "nvidia-cuda-runtime==13.0.96",
    "cupti": "nvidia-cuda-cupti==13.0.85",
    "mujoco": "mujoco==3.17.0",
    "gymrob": "gymnasium-robotics==1.4.2",
    "gym": "gymnasium==1.4.0",
}

# part of .deps -> the wheels it is made from
PARTS = {
    "libtorch": ["torch", "cudart", "cupti"],
    "mujoco": ["mujoco"],
    "assets": ["gymrob", "gym"],
}
PART_STAMP = ".part-stamp"

TORCH_LIBS = ["libc10.so", "libtorch_cpu.so", "libgomp.so.1", "libtorch_global_deps.so"]


def part_manifest(part: str) -> str:
    wheels = {k: WHEELS[k] for k in PARTS[part]}
    extra = TORCH_LIBS if part == "libtorch" else []
    text = json.dumps({"wheels": wheels, "extra": extra, "layout": 3}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


REQUIRED = [
    "libtorch/lib/libtorch_cpu.so",
    "libtorch/lib/libtorch.so",
    "libtorch/lib/libc10.so",
    "libtorch/lib/libcudart.so.13",
    "libtorch/lib/libcupti.so.13",
    "libtorch/include/torch/csrc/api/include/torch/torch.h",
    "libtorch/build-version",
    "mujoco/lib/libmujoco.so",
    "mujoco/lib/libmujoco.so.3.17.0",
    "mujoco/include/mujoco/mujoco.h",
    "assets/gymnasium_robotics/envs/assets/fetch/push.xml",
    "assets/gymnasium/envs/mujoco/assets/hopper.xml",
    "assets/gymnasium/envs/mujoco/assets/walker2d.xml",
    "assets/gymnasium/envs/mujoco/assets/half_cheetah.xml",
    "assets/gymnasium/envs/mujoco/assets/ant.xml",
]


def part_ok(part: str) -> bool:
    stamp = DEPS / part / PART_STAMP
    if not stamp.is_file() or stamp.read_text().strip() != part_manifest(part):
        return False
    return all((DEPS / p).exists() for p in REQUIRED if p.startswith(part + "/"))


def log(msg: str) -> None:
    print(f"[setup] {msg}", flush=True)


def find_wheels(wheel_dir: Path) -> dict[str, Path]:
    found: dict[str, Path] = {}
    for key, req in WHEELS.items():
        name, version = req.split("==")
        hits = sorted(wheel_dir.glob(f"{name.replace('-', '_')}-{version}-*.whl"))
        if hits:
            found[key] = hits[0]
    return found


def download(wheel_dir: Path, keys: list[str]) -> dict[str, Path]:
    wheel_dir.mkdir(parents=True, exist_ok=True)
    found = find_wheels(wheel_dir)
    missing = [WHEELS[key] for key in keys if key not in found]
    if missing:
        log("downloading wheels: " + ", ".join(missing))
        cmd = [sys.executable, "-m", "pip", "download", "--no-deps", "--quiet",
               "--disable-pip-version-check", "-d", str(wheel_dir), *missing]
        subprocess.run(cmd, check=True)
        found = find_wheels(wheel_dir)
    missing = [WHEELS[key] for key in keys if key not in found]
    if missing:
        raise SystemExit(f"[setup] error: no wheel for {', '.join(missing)} in {wheel_dir} after pip download")
    return found


def extract(whl: Path, pick, dest_root: Path) -> int:
    """Copy members of `whl` for which pick(name) returns a relative destination path."""
    n = 0
    with zipfile.ZipFile(whl) as z:
        for info in z.infolist():
            if info.is_dir():
                continue
            rel = pick(info.filename)
            if rel is None:
                continue
            out = dest_root / rel
            out.parent.mkdir(parents=True, exist_ok=True)
            with z.open(info) as src, open(out, "wb") as dst:
                shutil.copyfileobj(src, dst, 1 << 20)
            mode = (info.external_attr >> 16) & 0o777
            if mode:
                os.chmod(out, mode)
            n += 1
    return n


def install_part(name: str, build) -> None:
    """Build one part of .deps in a temp dir next to it, stamp it and rename it into place."""
    final = DEPS / name
    tmp = Path(tempfile.mkdtemp(prefix=f".{name}-", dir=DEPS))
    os.chmod(tmp, 0o755)
    try:
        build(tmp)
        (tmp / PART_STAMP).write_text(part_manifest(name) + "\n")
        if final.exists():
            shutil.rmtree(final)
        tmp.rename(final)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)


def build_libtorch(w: dict[str, Path]):
    def build(out: Path) -> None:
        def pick_torch(m: str):
            if m.startswith("torch/include/"):
                return "include/" + m[len("torch/include/"):]
            if m.startswith("torch/lib/") and m[len("torch/lib/"):] in TORCH_LIBS:
                return "lib/" + m[len("torch/lib/"):]
            return None
        log("unpacking libtorch (CPU libraries and headers)")
        extract(w["torch"], pick_torch, out)
        for key, so in (("cudart", "libcudart.so.13"), ("cupti", "libcupti.so.13")):
            extract(w[key], lambda m, so=so: "lib/" + so if m.endswith("/lib/" + so) else None, out)
        # The wheel's libtorch.so is an empty shim whose only job is to pull in
        # libtorch_cuda.so (470 MB). tch links `-ltorch`, so we provide a CPU-only shim
        # with the same name that pulls in libtorch_cpu.so and nothing else.
        shim_src = out / "shim.c"
        shim_src.write_text("/* CPU-only stand-in for the wheel's libtorch.so */\n")
        subprocess.run(["cc", "-shared", "-fPIC", "-o", str(out / "lib" / "libtorch.so"), str(shim_src),
                        "-Wl,-soname,libtorch.so", "-Wl,--no-as-needed",
                        "-L" + str(out / "lib"), "-ltorch_cpu", "-lc10"], check=True)
        shim_src.unlink()
        (out / "build-version").write_text("2.13.0\n")
    return build


def build_mujoco(w: dict[str, Path]):
    def build(out: Path) -> None:
        def pick(m: str):
            if m.startswith("mujoco/include/"):
                return "include/" + m[len("mujoco/include/"):]
            if m == "mujoco/libmujoco.so.3.17.0":
                return "lib/libmujoco.so.3.17.0"
            return None
        log("unpacking MuJoCo 3.17.0")
        extract(w["mujoco"], pick, out)
        os.symlink("libmujoco.so.3.17.0", out / "lib" / "libmujoco.so")
    return build


def build_assets(w: dict[str, Path]):
    def build(out: Path) -> None:
        def pick(m: str):
            if m.startswith("gymnasium_robotics/envs/assets/"):
                return m
            return None
        log("unpacking gymnasium-robotics assets")
        extract(w["gymrob"], pick, out)

        def pick_gym(m: str):
            if m.startswith("gymnasium/envs/mujoco/assets/") and m.endswith(".xml"):
                return m
            return None
        log("unpacking gymnasium's MuJoCo assets")
        extract(w["gym"], pick_gym, out)
    return build


def main() -> int:
    todo = [part for part in PARTS if not part_ok(part)]
    if not todo:
        return 0
    DEPS.mkdir(exist_ok=True)
    (DEPS / ".complete").unlink(missing_ok=True)  # the stamp of an older layout
    wheel_dir = DEPS / "wheels"
    w = download(wheel_dir, [k for part in todo for k in PARTS[part]])
    builders = {"libtorch": build_libtorch, "mujoco": build_mujoco, "assets": build_assets}
    for part in todo:
        install_part(part, builders[part](w))
    missing = [p for p in REQUIRED if not (DEPS / p).exists()]
    if missing:
        log("error: after unpacking these are still missing: " + ", ".join(missing))
        return 1
    shutil.rmtree(wheel_dir, ignore_errors=True)
    log(f"done: {DEPS} ({', '.join(todo)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
