-- The funnel results store. Times are unix milliseconds (UTC).

-- One submitted sweep file.
CREATE TABLE sweeps (
    id          INTEGER PRIMARY KEY,
    name        TEXT    NOT NULL UNIQUE,
    source      TEXT    NOT NULL,          -- where the sweep file came from
    sweep_toml  TEXT    NOT NULL,
    sweep_hash  TEXT    NOT NULL,
    cancelled   INTEGER NOT NULL DEFAULT 0,
    created_ms  INTEGER NOT NULL
);

-- One (method, env, seed) of a sweep with its resolved config.
CREATE TABLE jobs (
    id             INTEGER PRIMARY KEY,
    sweep_id       INTEGER NOT NULL REFERENCES sweeps(id),
    method         TEXT    NOT NULL,
    env            TEXT    NOT NULL,
    seed           INTEGER NOT NULL,
    budget         REAL    NOT NULL,
    config_toml    TEXT    NOT NULL,
    config_hash    TEXT    NOT NULL,
    state          TEXT    NOT NULL DEFAULT 'queued'
                   CHECK (state IN ('queued', 'leased', 'done', 'failed', 'cancelled')),
    attempts       INTEGER NOT NULL DEFAULT 0,   -- leases handed out that counted
    max_attempts   INTEGER NOT NULL,
    lease_seconds  INTEGER NOT NULL,
    lease_id       TEXT,                          -- the current lease (state = 'leased')
    worker_id      TEXT,
    lease_deadline_ms INTEGER,
    progress       TEXT    NOT NULL DEFAULT '',
    last_error     TEXT,
    created_ms     INTEGER NOT NULL,
    updated_ms     INTEGER NOT NULL,
    UNIQUE (sweep_id, method, env, seed)
);
CREATE INDEX jobs_by_state ON jobs(state, id);
CREATE UNIQUE INDEX jobs_by_lease ON jobs(lease_id) WHERE lease_id IS NOT NULL;

-- Every lease handed out and how it ended.
CREATE TABLE leases (
    lease_id    TEXT    PRIMARY KEY,
    job_id      INTEGER NOT NULL REFERENCES jobs(id),
    attempt     INTEGER NOT NULL,
    worker_id   TEXT    NOT NULL,
    code_version TEXT   NOT NULL,
    started_ms  INTEGER NOT NULL,
    ended_ms    INTEGER,
    outcome     TEXT    CHECK (outcome IN ('done', 'failed', 'given_back', 'expired', 'cancelled')),
    error       TEXT
);
CREATE INDEX leases_by_job ON leases(job_id);

-- One finished job: the policy's and the expert's counts on the same start states.
CREATE TABLE runs (
    id                    INTEGER PRIMARY KEY,
    job_id                INTEGER NOT NULL UNIQUE REFERENCES jobs(id),
    lease_id              TEXT    NOT NULL UNIQUE REFERENCES leases(lease_id),
    worker_id             TEXT    NOT NULL,
    code_version          TEXT    NOT NULL,
    env_config_hash       TEXT    NOT NULL,
    in_dist_successes     INTEGER NOT NULL,
    in_dist_trials        INTEGER NOT NULL,
    robust_successes      INTEGER NOT NULL,
    robust_trials         INTEGER NOT NULL,
    expert_in_dist_successes INTEGER NOT NULL,
    expert_in_dist_trials    INTEGER NOT NULL,
    expert_robust_successes  INTEGER NOT NULL,
    expert_robust_trials     INTEGER NOT NULL,
    epochs                INTEGER NOT NULL,
    policy_steps          INTEGER NOT NULL,
    model_steps           INTEGER NOT NULL,
    final_policy_loss     REAL,
    train_seconds         REAL    NOT NULL,
    eval_seconds          REAL    NOT NULL,
    total_seconds         REAL    NOT NULL,
    artifacts             TEXT    NOT NULL,
    result_json           TEXT    NOT NULL,
    reported_ms           INTEGER NOT NULL
);

-- Per S_R group (maze cell or start) counts of a run, for the policy and the expert.
CREATE TABLE cells (
    run_id     INTEGER NOT NULL REFERENCES runs(id),
    actor      TEXT    NOT NULL CHECK (actor IN ('policy', 'expert')),
    grp        TEXT    NOT NULL,
    successes  INTEGER NOT NULL,
    trials     INTEGER NOT NULL,
    PRIMARY KEY (run_id, actor, grp)
);

-- One row per finished run with its rates (robustness as in the paper's Eq. 1).
CREATE VIEW run_results AS
SELECT r.id AS run_id, s.name AS sweep, j.sweep_id, j.id AS job_id, j.env, j.method, j.seed,
       j.budget, j.config_hash, r.code_version, r.worker_id,
       1.0 * r.in_dist_successes / r.in_dist_trials AS in_dist,
       1.0 * r.robust_successes / r.robust_trials AS robustness,
       1.0 * r.expert_robust_successes / r.expert_robust_trials AS expert_robustness,
       r.in_dist_successes, r.in_dist_trials, r.robust_successes, r.robust_trials,
       r.final_policy_loss, r.train_seconds, r.total_seconds, r.reported_ms
FROM runs r JOIN jobs j ON j.id = r.job_id JOIN sweeps s ON s.id = j.sweep_id;

-- Each run beside BC's run of the same sweep, env and seed (paired: same demos and starts).
CREATE VIEW relative_to_bc AS
SELECT x.sweep, x.sweep_id, x.env, x.method, x.seed, x.robustness, b.robustness AS bc_robustness,
       CASE WHEN b.robustness > 0 THEN x.robustness / b.robustness END AS ratio
FROM run_results x JOIN run_results b
  ON b.sweep_id = x.sweep_id AND b.env = x.env AND b.seed = x.seed AND b.method = 'bc';

-- Per sweep, env and method: seeds, mean robustness and in-distribution success with their
-- 95% half-widths over seeds (1.96 * s / sqrt(n); NULL with one seed), the expert's mean
-- robustness, and robustness relative to BC (mean of per-seed ratios, with its half-width).
CREATE VIEW summary AS
WITH g AS (
    SELECT sweep, sweep_id, env, method, COUNT(*) AS seeds,
           AVG(robustness) AS robustness, SUM(robustness * robustness) AS r_sq,
           AVG(in_dist) AS in_dist, SUM(in_dist * in_dist) AS i_sq,
           AVG(expert_robustness) AS expert_robustness,
           MIN(code_version) AS code_version, MAX(code_version) AS code_version_max
    FROM run_results GROUP BY sweep_id, env, method
), rel AS (
    SELECT sweep_id, env, method, COUNT(ratio) AS n, AVG(ratio) AS m, SUM(ratio * ratio) AS sq
    FROM relative_to_bc GROUP BY sweep_id, env, method
)
SELECT g.sweep, g.sweep_id, g.env, g.method, g.seeds,
       g.robustness,
       CASE WHEN g.seeds > 1 THEN 1.96 * sqrt(max(g.r_sq - g.seeds * g.robustness * g.robustness, 0.0)
                                           / (g.seeds - 1) / g.seeds) END AS robustness_ci95,
       g.in_dist,
       CASE WHEN g.seeds > 1 THEN 1.96 * sqrt(max(g.i_sq - g.seeds * g.in_dist * g.in_dist, 0.0)
                                           / (g.seeds - 1) / g.seeds) END AS in_dist_ci95,
       g.expert_robustness,
       rel.m AS vs_bc,
       CASE WHEN rel.n > 1 THEN 1.96 * sqrt(max(rel.sq - rel.n * rel.m * rel.m, 0.0)
                                         / (rel.n - 1) / rel.n) END AS vs_bc_ci95,
       g.code_version, g.code_version_max
FROM g LEFT JOIN rel ON rel.sweep_id = g.sweep_id AND rel.env = g.env AND rel.method = g.method;
