//! The maze planner: BFS distances and paths.

use funnel_envs::load_world;
use funnel_experts::maze::{GridPlanner, PointMazeExpert};
use funnel_experts::{expert_names, make_expert};

#[test]
fn bfs_distances_on_umaze() {
    let w = load_world("point-umaze", &funnel_core::paths::configs_dir()).expect("umaze");
    let task = w.maze_task().expect("maze");
    let p = GridPlanner::new(task, "point-umaze").expect("planner");
    // goal cell (5,1); the U goes (1,1)-(1,2)-(1,3)-(2,3)-(3,3)-(4,3)-(5,3)-(5,2)-(5,1)
    assert_eq!(p.distance(5, 1), Some(0));
    assert_eq!(p.distance(5, 3), Some(2));
    assert_eq!(p.distance(3, 3), Some(4));
    assert_eq!(p.distance(1, 1), Some(8));
    assert_eq!(p.distance(0, 0), None);
    let path = p.path(1, 1, [0.0, 0.0]);
    assert_eq!(path.len(), 9);
    assert_eq!(path.first(), Some(&(1, 1)));
    assert_eq!(path.last(), Some(&(5, 1)));
    for pair in path.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        assert_eq!(
            a.0.abs_diff(b.0) + a.1.abs_diff(b.1),
            1,
            "path steps to a neighbour"
        );
    }
}

#[test]
fn expert_lookup() {
    let w = load_world("point-room5x11", &funnel_core::paths::configs_dir()).expect("room");
    // the planner is the default ("expert"); a committed SAC policy may follow it as "rl"
    assert_eq!(
        expert_names(w.as_ref()).first(),
        Some(&PointMazeExpert::NAME)
    );
    assert!(make_expert(&w, "expert").is_ok());
    assert!(make_expert(&w, "planner").is_ok());
    let err = make_expert(&w, "oracle").err().expect("unknown expert");
    assert!(err.to_string().contains("planner"), "{err}");
}

#[test]
fn the_two_route_maze_sends_the_demos_down_both_routes() {
    use funnel_envs::point_maze::TieRule;
    use funnel_experts::{Acting, make_expert_acting};
    let w = load_world("point-tworoutes", &funnel_core::paths::configs_dir()).expect("maze");
    let task = w.maze_task().expect("maze");
    let first = GridPlanner::new(task, "point-tworoutes").expect("planner");
    let side = first.clone().with_ties(TieRule::Side);
    let coin = first.clone().with_ties(TieRule::Random);
    // from the start cell (4, 2) both (4, 1) and (4, 3) are 5 cells from the goal (1, 2)
    assert_eq!(first.distance(4, 1), first.distance(4, 3));
    let next = |p: &GridPlanner, x: f64| p.path(4, 2, [x, 0.0])[1];
    assert_eq!(next(&first, -0.05), next(&first, 0.05));
    assert_eq!(next(&side, -0.05), (4, 1));
    assert_eq!(next(&side, 0.05), (4, 3));
    // the random rule: the coin picks the first or the last tie wherever the agent is
    for x in [-0.05, 0.05] {
        assert_eq!(coin.path_taking(4, 2, [x, 0.0], false)[1], (4, 1));
        assert_eq!(coin.path_taking(4, 2, [x, 0.0], true)[1], (4, 3));
        // the other rules ignore the coin
        assert_eq!(first.path_taking(4, 2, [x, 0.0], true)[1], (4, 1));
    }
    // where the next cell is unique, the rules agree
    assert_eq!(
        first.path(2, 1, [-4.0, -8.0]),
        side.path(2, 1, [-4.0, -8.0])
    );
    assert_eq!(
        first.path(2, 1, [-4.0, -8.0]),
        coin.path_taking(2, 1, [-4.0, -8.0], true)
    );
    // demos with the sampling planner (a coin per episode) take both routes; the planner
    // acting by its mean takes the first
    let went_left = |acting: Acting| {
        let mut expert = make_expert_acting(&w, "expert", acting).expect("planner");
        let set = funnel_experts::demos::collect(
            w.as_ref(),
            expert.as_mut(),
            20,
            0,
            Default::default(),
            &|_| {},
        )
        .expect("demos");
        (0..20i64)
            .filter(|&e| {
                // the x of the episode's step 30: about one cell to the side
                let rows: Vec<usize> = (0..set.len()).filter(|&i| set.episode[i] == e).collect();
                set.obs[rows[30] * 7] < 0.0
            })
            .count()
    };
    let left = went_left(Acting::Sample(5));
    assert!((5..=15).contains(&left), "{left} of 20 demos went left");
    assert_eq!(
        went_left(Acting::Sample(5)),
        left,
        "the same seed, the same coins"
    );
    assert_eq!(went_left(Acting::Mean), 20);
}

#[test]
fn the_path_still_to_go_shrinks_by_each_step_taken_along_it() {
    let w = load_world("point-umaze", &funnel_core::paths::configs_dir()).expect("umaze");
    let task = w.maze_task().expect("maze");
    let p = GridPlanner::new(task, "point-umaze").expect("planner");
    let goal = task.goal_target().expect("goal");
    let (r, c) = task.maze.start_cell();
    let start = task.maze.cell_center(r, c);
    // from the start cell's centre: its grid distance in cells to the goal cell's centre,
    // then inside that cell to the goal target
    let total = p.remaining(start);
    let (gr, gc) = task.maze.locate(goal);
    let centre = task.maze.cell_center(gr as usize, gc as usize);
    let tail = ((goal[0] - centre[0]).powi(2) + (goal[1] - centre[1]).powi(2)).sqrt();
    let cells = f64::from(p.distance(r, c).expect("reachable"));
    assert!(cells >= 4.0, "the U's start is cells away from its goal");
    let centre_line = cells * task.maze.scale() + tail;
    assert!(
        (total - centre_line).abs() < 1e-9,
        "{total} from the start, not {centre_line}"
    );
    // walking towards the aim 0.1 at a time, across every cell boundary of the U
    let (mut xy, mut before, step) = (start, total, 0.1);
    let (mut steps, mut rises) = (0, 0.0);
    while before > step {
        let aim = p.aim(xy);
        let (dx, dy) = (aim[0] - xy[0], aim[1] - xy[1]);
        let n = (dx * dx + dy * dy).sqrt();
        xy = [xy[0] + step * dx / n, xy[1] + step * dy / n];
        let now = p.remaining(xy);
        // a step changes it by at most its length, but where the aim turns a corner ahead,
        // which takes it along faster than the agent goes (by a quarter of a cell at most)
        let bound = step + 0.25 * task.maze.scale();
        assert!(
            (before - now).abs() <= bound,
            "step {steps} at {xy:?}: {before} -> {now}"
        );
        rises += (now - before).max(0.0);
        before = now;
        steps += 1;
        assert!(
            steps < 10 * 1000,
            "never arrived: {now} still to go at {xy:?}"
        );
    }
    // following the aim, the path still to go falls all the way, hardly ever rising
    assert!(rises < 0.05 * total, "rose by {rises} in all");
    // cutting the corners, the aim's route is shorter than the centre line, not longer
    assert!(
        (steps as f64) * step <= total + step,
        "{steps} steps for {total}"
    );
    assert!(
        (steps as f64) * step > 0.8 * total,
        "{steps} steps for {total}"
    );
}

/// `[planner] aim = { kind = "visible", clearance }`: following the farthest point of the path
/// in sight, an agent cuts the U's corners as a taut string would: it keeps the clearance
/// from every wall and walks about three quarters of the centre line; the path still to go
/// (straight to the aim, then along the centres) is shorter than the centre line from the
/// start.
#[test]
fn the_visible_aim_cuts_the_corners_it_can_see_past() {
    use funnel_envs::point_maze::{AimRule, PlannerConfig};
    let w = load_world("point-umaze", &funnel_core::paths::configs_dir()).expect("umaze");
    let task = w.maze_task().expect("maze");
    let maze = &task.maze;
    let pursuit = GridPlanner::new(task, "point-umaze").expect("planner");
    let clearance = 1.5;
    let p = pursuit.clone().configured(&PlannerConfig {
        aim: AimRule::Visible {
            clearance,
            within: f64::INFINITY,
        },
        ..PlannerConfig::default()
    });
    let (r, c) = maze.start_cell();
    let start = maze.cell_center(r, c);
    let centre_line = pursuit.remaining(start);
    let total = p.remaining(start);
    assert!(
        total < centre_line - 0.5 * maze.scale(),
        "{total} to go from the start by sight, {centre_line} along the centres"
    );
    // from the start it sees past the first corner, down the U's right arm (x = 16)
    let aim = p.aim(start);
    assert!(aim[0] > 12.0 && aim[1] > 4.0, "aim {aim:?}");
    assert!(maze.segment_clear(start, aim, clearance * (1.0 - 1e-6)));
    assert!(
        !maze.segment_clear(start, [0.0, 32.0], 0.0),
        "not through the U's wall"
    );
    let goal = task.goal_target().expect("goal");
    let (mut xy, step, mut walked) = (start, 0.1_f64, 0.0);
    while !task.goal.contains(xy) {
        let aim = p.aim(xy);
        let (dx, dy) = (aim[0] - xy[0], aim[1] - xy[1]);
        let n = (dx * dx + dy * dy).sqrt().max(1e-12);
        let s = step.min(n);
        xy = [xy[0] + s * dx / n, xy[1] + s * dy / n];
        walked += s;
        assert!(
            maze.clearance(xy) >= clearance - 0.01,
            "{:.3} from a wall at {xy:?}",
            maze.clearance(xy)
        );
        assert!(
            walked < centre_line,
            "never arrived: at {xy:?} after {walked}"
        );
    }
    let straight = ((goal[0] - start[0]).powi(2) + (goal[1] - start[1]).powi(2)).sqrt();
    assert!(
        walked < 0.8 * centre_line && walked > straight,
        "walked {walked}: centre line {centre_line}, straight {straight}"
    );
}

/// The clearance is a distance below half a cell.
#[test]
fn a_visible_aim_without_room_is_refused() {
    let dir = tempfile::tempdir().expect("tmp");
    let configs = dir.path();
    std::fs::create_dir_all(configs.join("envs")).expect("mkdir");
    let umaze =
        std::fs::read_to_string(funnel_core::paths::configs_dir().join("envs/point-umaze.toml"))
            .expect("umaze");
    std::fs::write(
        configs.join("envs/tight.toml"),
        format!("{umaze}\n[planner]\naim = {{ kind = \"visible\", clearance = 4.0 }}\n"),
    )
    .expect("write");
    let err = load_world("tight", configs).err().expect("refused");
    let text = format!("{err:#}");
    assert!(
        text.contains("planner.aim.clearance") && text.contains("tight.toml"),
        "{text}"
    );
}
