-- Adversarial jobs (RIME and its baselines): one policy trained across several dynamics and
-- evaluated over a grid of dynamics of a nominal env. `jobs.kind` tells them from the
-- experiment jobs; their results go to grid_runs and grid_cells (runs and cells hold the
-- experiments' S_0 / S_R counts). `jobs.env` of an adversarial job is its study's name.

ALTER TABLE jobs ADD COLUMN kind TEXT NOT NULL DEFAULT 'experiment'
    CHECK (kind IN ('experiment', 'adversarial'));

-- One finished adversarial job: its policy's mean and minimum over the grid's cells of each
-- cell's mean return.
CREATE TABLE grid_runs (
    id              INTEGER PRIMARY KEY,
    job_id          INTEGER NOT NULL UNIQUE REFERENCES jobs(id),
    lease_id        TEXT    NOT NULL UNIQUE REFERENCES leases(lease_id),
    worker_id       TEXT    NOT NULL,
    code_version    TEXT    NOT NULL,
    env_config_hash TEXT    NOT NULL,   -- the nominal env's config, as evaluated
    eval_env        TEXT    NOT NULL,   -- the nominal env the grid scales
    parameters      TEXT    NOT NULL,   -- 'gravity', 'mass' or 'gravity,mass'
    grid_mean       REAL    NOT NULL,
    grid_min        REAL    NOT NULL,
    env_steps       INTEGER NOT NULL,
    updates         INTEGER NOT NULL,
    train_seconds   REAL    NOT NULL,
    eval_seconds    REAL    NOT NULL,
    total_seconds   REAL    NOT NULL,
    artifacts       TEXT    NOT NULL,
    result_json     TEXT    NOT NULL,
    reported_ms     INTEGER NOT NULL
);

-- One cell of a grid run: the scales (NULL: not scaled) and the returns of its episodes.
CREATE TABLE grid_cells (
    run_id        INTEGER NOT NULL REFERENCES grid_runs(id),
    cell          INTEGER NOT NULL,      -- 0.. in the grid's order
    gravity_scale REAL,
    mass_scale    REAL,
    episodes      INTEGER NOT NULL,
    return_mean   REAL    NOT NULL,
    return_std    REAL    NOT NULL,
    return_min    REAL    NOT NULL,
    return_max    REAL    NOT NULL,
    length_mean   REAL    NOT NULL,
    PRIMARY KEY (run_id, cell)
);

-- One row per finished adversarial run.
CREATE VIEW grid_results AS
SELECT g.id AS run_id, s.name AS sweep, j.sweep_id, j.id AS job_id, j.env AS study, j.method,
       j.seed, j.budget, j.config_hash, g.code_version, g.worker_id, g.eval_env, g.parameters,
       g.grid_mean, g.grid_min, g.env_steps, g.updates, g.train_seconds, g.total_seconds,
       g.reported_ms
FROM grid_runs g JOIN jobs j ON j.id = g.job_id JOIN sweeps s ON s.id = j.sweep_id;

-- Per sweep, study and method: seeds, the mean over seeds of the grid mean and of the grid
-- minimum, each with its 95% half-width over seeds (Student's t; NULL with one seed).
CREATE VIEW grid_summary AS
WITH g AS (
    SELECT sweep, sweep_id, study, method, eval_env, parameters, COUNT(*) AS seeds,
           AVG(grid_mean) AS grid_mean, SUM(grid_mean * grid_mean) AS m_sq,
           AVG(grid_min) AS grid_min, SUM(grid_min * grid_min) AS n_sq,
           MIN(code_version) AS code_version, MAX(code_version) AS code_version_max
    FROM grid_results GROUP BY sweep_id, study, method
)
SELECT g.sweep, g.sweep_id, g.study, g.method, g.eval_env, g.parameters, g.seeds,
       g.grid_mean,
       CASE WHEN g.seeds > 1 THEN
            COALESCE((SELECT t975 FROM t_quantiles WHERE df = g.seeds - 1), 1.959963984540054)
            * sqrt(max(g.m_sq - g.seeds * g.grid_mean * g.grid_mean, 0.0) / (g.seeds - 1) / g.seeds)
            END AS grid_mean_ci95,
       g.grid_min,
       CASE WHEN g.seeds > 1 THEN
            COALESCE((SELECT t975 FROM t_quantiles WHERE df = g.seeds - 1), 1.959963984540054)
            * sqrt(max(g.n_sq - g.seeds * g.grid_min * g.grid_min, 0.0) / (g.seeds - 1) / g.seeds)
            END AS grid_min_ci95,
       g.code_version, g.code_version_max
FROM g;
