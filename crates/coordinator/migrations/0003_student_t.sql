-- Intervals over seeds use Student's t (t_{0.975, n-1} * s / sqrt(n)), not the normal 1.96;
-- "relative to BC" is the ratio of mean robustness to BC's over the same seeds, with the
-- paired t statistic of the per-seed differences and whether it is significant at 5%.
-- (`funnel report` adds the paired bootstrap interval of the ratio and the exact p-value.)

-- t_{0.975, df} for df 1..100 (statrs' StudentsT inverse CDF; a test checks them); larger
-- df use 1.96.
CREATE TABLE t_quantiles (df INTEGER PRIMARY KEY, t975 REAL NOT NULL);
INSERT INTO t_quantiles (df, t975) VALUES
    (1, 12.706204736174691), (2, 4.302652729749467), (3, 3.182446305283705), (4, 2.776445105197795),
    (5, 2.570581835636314), (6, 2.446911851144965), (7, 2.364624251592785), (8, 2.306004135204171),
    (9, 2.262157162798205), (10, 2.228138851986273), (11, 2.200985160091634), (12, 2.178812829667205),
    (13, 2.160368656462810), (14, 2.144786687917790), (15, 2.131449545559734), (16, 2.119905299221240),
    (17, 2.109815577833272), (18, 2.100922040240957), (19, 2.093024054408242), (20, 2.085963447265795),
    (21, 2.079613844727544), (22, 2.073873067903877), (23, 2.068657610418929), (24, 2.063898561627860),
    (25, 2.059538552753143), (26, 2.055529438642655), (27, 2.051830516480091), (28, 2.048407141795102),
    (29, 2.045229642132390), (30, 2.042272456301077), (31, 2.039513446396162), (32, 2.036933343459848),
    (33, 2.034515297449029), (34, 2.032244509317422), (35, 2.030107928250125), (36, 2.028094000980153),
    (37, 2.026192463028787), (38, 2.024394163911708), (39, 2.022690920036388), (40, 2.021075390305952),
    (41, 2.019540970441052), (42, 2.018081702818092), (43, 2.016692199227509), (44, 2.015367574443378),
    (45, 2.014103388880577), (46, 2.012895598919057), (47, 2.011740513729350), (48, 2.010634757623934),
    (49, 2.009575237128780), (50, 2.008559112100460), (51, 2.007583770315455), (52, 2.006646805061305),
    (53, 2.005745995317469), (54, 2.004879288187744), (55, 2.004044783288712), (56, 2.003240718847454),
    (57, 2.002465459290593), (58, 2.001717484144878), (59, 2.000995378087846), (60, 2.000297822013847),
    (61, 1.999623584994537), (62, 1.998971517033010), (63, 1.998340542520219), (64, 1.997729654317294),
    (65, 1.997137908391672), (66, 1.996564418951833), (67, 1.996008354024939), (68, 1.995468931429269),
    (69, 1.994945415106842), (70, 1.994437111770819), (71, 1.993943367845205), (72, 1.993463566661433),
    (73, 1.992997125889377), (74, 1.992543495180556), (75, 1.992102154001764), (76, 1.991672609644223),
    (77, 1.991254395387994), (78, 1.990847068811216), (79, 1.990450210229703), (80, 1.990063421253937),
    (81, 1.989686323456460), (82, 1.989318557136158), (83, 1.988959780174764), (84, 1.988609666975174),
    (85, 1.988267907476867), (86, 1.987934206238571), (87, 1.987608281588515), (88, 1.987289864830782),
    (89, 1.986978699505827), (90, 1.986674540703307), (91, 1.986377154418079), (92, 1.986086316950751),
    (93, 1.985801814345330), (94, 1.985523441866164), (95, 1.985251003505033), (96, 1.984984311521972),
    (97, 1.984723186013532), (98, 1.984467454508117), (99, 1.984216951585909), (100, 1.983971518523001);

DROP VIEW summary;

-- Per sweep, env and method: seeds, mean robustness and in-distribution success with their
-- 95% half-widths over seeds (Student's t; NULL with one seed), the expert's mean
-- robustness, robustness relative to BC (mean robustness over BC's on the seeds both ran),
-- the paired t statistic of method - BC with `vs_bc_significant` (|t| >= t_{0.975, n-1}),
-- and the mean `reached` with its half-width when every seed has it.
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
    SELECT sweep_id, env, method, COUNT(*) AS n, AVG(robustness) AS m, AVG(bc_robustness) AS b,
           AVG(robustness - bc_robustness) AS d,
           SUM((robustness - bc_robustness) * (robustness - bc_robustness)) AS d_sq
    FROM relative_to_bc GROUP BY sweep_id, env, method
), t AS (
    SELECT g.sweep_id, g.env, g.method,
           COALESCE((SELECT t975 FROM t_quantiles WHERE df = g.seeds - 1), 1.959963984540054)
               AS t_seeds,
           COALESCE((SELECT t975 FROM t_quantiles WHERE df = rel.n - 1), 1.959963984540054)
               AS t_pairs,
           CASE WHEN rel.n > 1 THEN sqrt(max(rel.d_sq - rel.n * rel.d * rel.d, 0.0) / (rel.n - 1))
                END AS d_sd
    FROM g LEFT JOIN rel ON rel.sweep_id = g.sweep_id AND rel.env = g.env AND rel.method = g.method
)
SELECT g.sweep, g.sweep_id, g.env, g.method, g.seeds,
       g.robustness,
       CASE WHEN g.seeds > 1 THEN t.t_seeds * sqrt(max(g.r_sq - g.seeds * g.robustness * g.robustness, 0.0)
                                               / (g.seeds - 1) / g.seeds) END AS robustness_ci95,
       g.in_dist,
       CASE WHEN g.seeds > 1 THEN t.t_seeds * sqrt(max(g.i_sq - g.seeds * g.in_dist * g.in_dist, 0.0)
                                               / (g.seeds - 1) / g.seeds) END AS in_dist_ci95,
       g.expert_robustness,
       CASE WHEN rel.b > 0 THEN rel.m / rel.b END AS vs_bc,
       CASE WHEN t.d_sd > 0 THEN rel.d / (t.d_sd / sqrt(rel.n)) END AS vs_bc_t,
       CASE WHEN rel.n > 1 THEN
            CASE WHEN t.d_sd > 0 THEN abs(rel.d / (t.d_sd / sqrt(rel.n))) >= t.t_pairs
                 ELSE rel.d <> 0 END END AS vs_bc_significant,
       g.code_version, g.code_version_max,
       CASE WHEN g.n_reached = g.seeds THEN g.reached END AS reached,
       CASE WHEN g.n_reached = g.seeds AND g.seeds > 1
            THEN t.t_seeds * sqrt(max(g.x_sq - g.seeds * g.reached * g.reached, 0.0)
                                  / (g.seeds - 1) / g.seeds) END AS reached_ci95
FROM g
LEFT JOIN rel ON rel.sweep_id = g.sweep_id AND rel.env = g.env AND rel.method = g.method
LEFT JOIN t ON t.sweep_id = g.sweep_id AND t.env = g.env AND t.method = g.method;
