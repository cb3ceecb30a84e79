# funnel: robust imitation learning from a few demonstrations.
# `just setup` fetches the native libraries; every recipe that builds depends on it.

set shell := ["bash", "-euo", "pipefail", "-c"]

# List the recipes.
default:
    @just --list

# Fetch libtorch 2.13.0, MuJoCo 3.17.0, the gymnasium-robotics assets and gymnasium's locomotion MJCF into .deps/ (idempotent).
setup:
    @python3 scripts/setup.py

# Build the binaries (release).
build: setup
    cargo build --release --workspace --bins

# fmt check + clippy -D warnings + the whole workspace test suite.
test: setup
    cargo fmt --all -- --check
    cargo clippy --workspace --all-targets -- -D warnings
    cargo test --workspace

# The slow checks: full-budget training (BMIL on point-umaze, the planner's demos, reaches >= 90% from S_0), on
# `threads` cores (torch and rayon): `just test-slow 1` leaves the other cores free.
test-slow threads=num_cpus(): setup
    RAYON_NUM_THREADS={{threads}} OMP_NUM_THREADS={{threads}} cargo test --release -p funnel-worker -- --ignored --nocapture

# Train one method on one env: `just train bmil point-umaze 0 0.05`.
train method="bmil" env="point-umaze" seed="0" budget="1.0": build
    ./target/release/funnel train --config configs/experiments/{{method}}/{{env}}.toml --seed {{seed}} --budget {{budget}}

# Resumable: run it again after a stop; `out` defaults to runs/rl/<config>-seed<seed>.
# Train an RL policy from configs/rl/<config>.toml: `just rl-train hopper-ppo 0`.
rl-train config="hopper-ppo" seed="0" out="": build
    ./target/release/funnel --threads 1 rl train --config configs/rl/{{config}}.toml --seed {{seed}} {{ if out != "" { "--out " + out } else { "" } }}

# The main job: a coordinator on loopback over runs/funnel.db, one worker per core, the sweep
# submitted and watched, then the summary table. Stops everything it started. Rerunning the
# same sweep file resumes it (finished jobs are not run again).
sweep file="configs/sweeps/default.toml" db="runs/funnel.db": build
    #!/usr/bin/env bash
    set -euo pipefail
    mkdir -p runs
    if [ -z "${FUNNEL_TOKEN:-}" ]; then
        [ -s runs/.token ] || (umask 077; head -c 24 /dev/urandom | od -An -tx1 | tr -d ' \n' > runs/.token)
        export FUNNEL_TOKEN="$(cat runs/.token)"
    fi
    addr_file=runs/.coordinator-addr; rm -f "$addr_file"
    pids=()
    cleanup() { for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null || true; done; wait 2>/dev/null || true; }
    trap cleanup EXIT
    ./target/release/coordinator serve --db "{{db}}" --listen 127.0.0.1:0 --addr-file "$addr_file" 2> runs/coordinator.log &
    pids+=($!)
    for _ in $(seq 100); do [ -s "$addr_file" ] && break; sleep 0.1; done
    [ -s "$addr_file" ] || { echo "coordinator did not start; see runs/coordinator.log"; tail runs/coordinator.log; exit 1; }
    export FUNNEL_COORDINATOR="http://$(cat "$addr_file")"
    id=$(./target/release/funnel sweep submit "{{file}}" --id-only)
    echo "sweep $id from {{file}} on $FUNNEL_COORDINATOR (store {{db}}; logs in runs/)"
    for i in $(seq "$(nproc)"); do
        ./target/release/worker run --coordinator "$FUNNEL_COORDINATOR" --threads 1 --until-drained \
            --id "local-$i" 2> "runs/worker-$i.log" &
        pids+=($!)
    done
    ./target/release/funnel sweep watch --sweep "$id"
    echo
    ./target/release/funnel report --db "{{db}}" --sweep "$id"

# The Table-1-style summary of a results store (mean and 95% CI over seeds, vs BC, the paper).
report db="runs/funnel.db": setup
    cargo run --release --quiet -p funnel -- report --db "{{db}}"

# Rewrite every generated table in docs/ and results/*/README.md from its study's store
# (`just test` fails while one differs).
docs: setup
    cargo run --release --quiet -p funnel -- report --update-docs

# Collect demos with an env's expert.
demos env="point-umaze" episodes="20" seed="0": build
    ./target/release/funnel demos --env {{env}} --episodes {{episodes}} --seed {{seed}} --out runs/demos/{{env}}-seed{{seed}}.safetensors

# Evaluate an actor (in-distribution success, robustness, heat map).
eval env="point-umaze" actor="expert" seed="0": build
    ./target/release/funnel eval --env {{env}} --actor {{actor}} --seed {{seed}}

# Env step throughput against raw mj_step (criterion + side-by-side ratio).
bench: setup
    cargo bench -p funnel-envs --bench step

# tch vs PyTorch: one policy gradient step side by side (makes .venv-bench with PyTorch, ~4 GB).
bench-python: setup
    #!/usr/bin/env bash
    set -euo pipefail
    if [ ! -x .venv-bench/bin/python ] || ! .venv-bench/bin/python -c "import torch, numpy, mujoco, gymnasium, imageio, packaging" 2>/dev/null; then
        python3 -m venv .venv-bench
        .venv-bench/bin/pip install --quiet --disable-pip-version-check torch==2.13.0 numpy mujoco==3.17.0 gymnasium==1.4.0 imageio packaging
    fi
    cargo build --release -p funnel-models --example policy_step
    .venv-bench/bin/python crates/models/benches/compare_policy_step.py target/release/examples/policy_step 5 2000

# Training cost per method (BC, BMIL, BMIL-fwd, VINS): time per policy and model step, achieved
# GFLOP/s against a 1024^3 sgemm measured in the same run, on one thread.
# `just bench-train [--env point-umaze] [--budget 0.02] [--methods bc,bmil] [--markdown]`
bench-train *args: setup
    cargo build --release -p funnel-worker --example bench_train
    ./target/release/examples/bench_train {{args}}

# Evaluation env steps/s with a policy in the loop against the Python loop of the same point
# maze (MuJoCo bindings, gymnasium vector env of 16, torch MLP), side by side (makes .venv-bench).
# `just bench-eval [rounds] [episodes] [--env=point-umaze] [--markdown]`
bench-eval *args: setup
    #!/usr/bin/env bash
    set -euo pipefail
    if [ ! -x .venv-bench/bin/python ] || ! .venv-bench/bin/python -c "import torch, numpy, mujoco, gymnasium, imageio, packaging" 2>/dev/null; then
        python3 -m venv .venv-bench
        .venv-bench/bin/pip install --quiet --disable-pip-version-check torch==2.13.0 numpy mujoco==3.17.0 gymnasium==1.4.0 imageio packaging
    fi
    cargo build --release -p funnel-worker --example bench_eval
    .venv-bench/bin/python crates/worker/benches/compare_eval.py target/release/examples/bench_eval {{args}}

# Default 100k steps (`just bench-rl --steps 1000000` for the full run); makes .venv-bench.
# funnel's PPO against Stable-Baselines3's on Hopper for the same env steps, one thread each.
bench-rl *args: setup
    #!/usr/bin/env bash
    set -euo pipefail
    if [ ! -x .venv-bench/bin/python ] || ! .venv-bench/bin/python -c "import torch, numpy, mujoco, gymnasium, imageio, packaging, stable_baselines3" 2>/dev/null; then
        python3 -m venv .venv-bench
        .venv-bench/bin/pip install --quiet --disable-pip-version-check torch==2.13.0 numpy mujoco==3.17.0 gymnasium==1.4.0 imageio packaging stable-baselines3==2.9.2
    fi
    cargo build --release -p funnel
    .venv-bench/bin/python crates/rl/benches/compare_ppo.py target/release/funnel {{args}}

# One RIME update cycle (N = 2 Hopper: rollouts, 4 discriminators, PPO) against the reference's
# PyTorch code path, side by side, one thread each (makes .venv-bench). `just bench-rime [--updates 6]`
bench-rime *args: setup
    #!/usr/bin/env bash
    set -euo pipefail
    if [ ! -x .venv-bench/bin/python ] || ! .venv-bench/bin/python -c "import torch, numpy, mujoco, gymnasium, imageio, packaging, stable_baselines3" 2>/dev/null; then
        python3 -m venv .venv-bench
        .venv-bench/bin/pip install --quiet --disable-pip-version-check torch==2.13.0 numpy mujoco==3.17.0 gymnasium==1.4.0 imageio packaging stable-baselines3==2.9.2
    fi
    cargo build --release -p funnel
    .venv-bench/bin/python crates/adversarial/benches/compare_rime.py target/release/funnel {{args}}

# SAC's gradient steps/s and GFLOP/s against a 1024^3 sgemm measured in the same run.
# `just bench-sac [--env hopper] [--updates 5] [--threads 1]`
bench-sac *args: setup
    cargo build --release -p funnel-rl --example bench_sac
    ./target/release/examples/bench_sac {{args}}

# Fetch env steps/s against the gymnasium-robotics Python env, side by side (makes .venv-fetch
# with mujoco + gymnasium-robotics; also used by scripts/record_fetch_parity.py).
bench-fetch: setup
    #!/usr/bin/env bash
    set -euo pipefail
    if [ ! -x .venv-fetch/bin/python ] || ! .venv-fetch/bin/python -c "import gymnasium_robotics, mujoco" 2>/dev/null; then
        python3 -m venv .venv-fetch
        .venv-fetch/bin/pip install --quiet --disable-pip-version-check mujoco==3.17.0 gymnasium-robotics==1.4.2
    fi
    cargo build --release -p funnel-envs --example fetch_steps
    .venv-fetch/bin/python crates/envs/benches/compare_fetch_step.py target/release/examples/fetch_steps 5 2000

# Load on one coordinator: `workers` in-process clients, each on its own connection, lease tiny
# jobs, heartbeat and report for `seconds`: leases/s, p50/p99 latency per call; fails unless
# 0 leases were lost and 0 results duplicated. `just bench-load 64 20`
bench-load workers="64" seconds="20": setup
    cargo build --release -p funnel-coordinator --bin coordinator
    cargo bench -p funnel-system-tests --bench load -- {{workers}} {{seconds}}

# deploy/slurm/workers.sbatch, unchanged, under a real single-node Slurm on this machine (needs
# root; installs slurm-wlm and munge): every job done once, a task cancelled mid-job gives its
# job back to the other. Not part of `just test` (daemons, root).
test-slurm: build
    bash scripts/test_slurm.sh

# Remove build outputs and run results (keeps .deps/).
clean:
    cargo clean
    rm -rf runs
