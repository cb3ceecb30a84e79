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
    let path = p.path(1, 1);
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
    assert_eq!(expert_names(w.as_ref()), vec![PointMazeExpert::NAME]);
    assert!(make_expert(&w, "expert").is_ok());
    assert!(make_expert(&w, "planner").is_ok());
    let err = make_expert(&w, "oracle").err().expect("unknown expert");
    assert!(err.to_string().contains("planner"), "{err}");
}
