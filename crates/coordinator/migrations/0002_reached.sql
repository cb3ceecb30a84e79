-- Fetch judges success at the last step; its results also count the S_R trials that reached
-- the goal at any step (result.json: policy.reached.robustness). The views gain that rate.

DROP VIEW summary;
DROP VIEW relative_to_bc;
DROP VIEW run_results;

-- One row per finished run with its rates (robustness as in the paper's Eq. 1; `reached`:
-- the S_R goal at any step, NULL for envs with first-hit success).
CREATE VIEW run_results AS
SELECT r.id AS run_id, s.name AS sweep, j.sweep_id, j.id AS job_id, j.env, j.method, j.seed,
       j.budget, j.config_hash, r.code_version, r.worker_id,
       1.0 * r.in_dist_successes / r.in_dist_trials AS in_dist,
       1.0 * r.robust_successes / r.robust_trials AS robustness,
       1.0 * r.expert_robust_successes / r.expert_robust_trials AS expert_robustness,
       r.in_dist_successes, r.in_dist_trials, r.robust_successes, r.robust_trials,
       r.final_policy_loss, r.train_seconds, r.total_seconds, r.reported_ms,
       CASE WHEN json_valid(r.result_json)
            THEN json_extract(r.result_json, '$.policy.reached.robustness.rate') END AS reached
FROM runs r JOIN jobs j ON j.id = r.job_id JOIN sweeps s ON s.id = j.sweep_id;

-- Each run beside BC's run of the same sweep, env and seed (paired: same demos and starts).
CREATE VIEW relative_to_bc AS
SELECT x.sweep, x.sweep_id, x.env, x.method, x.seed, x.robustness, b.robustness AS bc_robustness,
       CASE WHEN b.robustness > 0 THEN x.robustness / b.robustness END AS ratio
FROM run_results x JOIN run_results b
  ON b.sweep_id = x.sweep_id AND b.env = x.env AND b.seed = x.seed AND b.method = 'bc';

-- Per sweep, env and method: seeds, mean robustness and in-distribution success with their
-- 95% half-widths over seeds (1.96 * s / sqrt(n); NULL with one seed), the expert's mean
-- robustness, robustness relative to BC (mean of per-seed ratios, with its half-width), and
-- the mean `reached` with its half-width when every seed has it.
CREATE VIEW summary AS
WITH g AS (
    SELECT sweep, sweep_id, env, method, COUNT(*) AS seeds,
           AVG(robustness) AS robustness, SUM(robustness * robustness) AS r_sq,
           AVG(in_dist) AS in_dist, SUM(in_dist * in_dist) AS i_sq,
           AVG(expert_robustness) AS expert_robustness,
           COUNT(reached) AS n_reached, AVG(reached) AS reached, SUM(reached * reached) AS x_sq,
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
       g.code_version, g.code_version_max,
       CASE WHEN g.n_reached = g.seeds THEN g.reached END AS reached,
       CASE WHEN g.n_reached = g.seeds AND g.seeds > 1
            THEN 1.96 * sqrt(max(g.x_sq - g.seeds * g.reached * g.reached, 0.0)
                             / (g.seeds - 1) / g.seeds) END AS reached_ci95
FROM g LEFT JOIN rel ON rel.sweep_id = g.sweep_id AND rel.env = g.env AND rel.method = g.method;
