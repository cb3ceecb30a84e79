//! The generic plots: lines over a scale and a value heat map write PNGs; bad shapes refused.

use funnel_eval::plot::{Curve, scale_curves, value_heatmap};

#[test]
fn a_heat_map_of_a_grid_is_written_and_a_grid_of_the_wrong_size_is_refused() {
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("h.png");
    let (xs, ys) = ([0.5, 1.0, 1.5], [0.5, 1.5]);
    let values = [1.0, 2.0, 3.0, 4.0, 5.0, f64::NAN];
    value_heatmap("t", "gravity", "mass", &xs, &ys, &values, &path).expect("a heat map");
    assert!(std::fs::metadata(&path).expect("png").len() > 100);
    let bad = dir.path().join("bad.png");
    assert!(value_heatmap("t", "x", "y", &xs, &ys, &values[..5], &bad).is_err());
    assert!(!bad.exists(), "nothing half-written");
}

#[test]
fn lines_over_a_scale_are_written_and_no_points_is_an_error() {
    let dir = tempfile::tempdir().expect("tmp");
    let a = [(0.5, 10.0), (1.0, 30.0)];
    let b = [(0.5, 20.0), (1.0, 5.0)];
    let curves = [
        Curve {
            label: "a",
            points: &a,
        },
        Curve {
            label: "b",
            points: &b,
        },
    ];
    let path = dir.path().join("l.png");
    scale_curves("t", "gravity scale", "return", &curves, &path).expect("lines");
    assert!(path.is_file());
    let none = [Curve {
        label: "n",
        points: &[(0.5, f64::NAN)],
    }];
    assert!(scale_curves("t", "x", "y", &none, &dir.path().join("n.png")).is_err());
}
