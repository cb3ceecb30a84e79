//! Region-of-attraction pictures. Mazes: a heat map, the maze drawn as written, each free cell
//! coloured by the success rate of the starts drawn from it (the paper's Figure 4), the start
//! cell and the goal marked. Fetch: a scatter of every start (gripper xy) coloured by success,
//! with the start, object and goal marked (the paper's Figure 3). Labels need a TrueType font: `$FUNNEL_FONT`, else DejaVu Sans from the usual
//! system locations; without one the map is drawn without text.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use funnel_envs::maze::{Cell, Goal, MazeTask};
use funnel_envs::{Landmark, World};
use plotters::prelude::*;
use plotters::style::FontStyle;

use crate::goals::GoalReport;
use crate::report::{EvalReport, GroupCounts};

/// Why a plot could not be written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("cannot draw {path}: {message}")]
    Draw { path: PathBuf, message: String },
    #[error("cannot write {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

const FONT: &str = "funnel-sans";
const FONT_CANDIDATES: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
];

/// Registers a font once; returns whether text can be drawn.
fn font_available() -> bool {
    static READY: OnceLock<bool> = OnceLock::new();
    *READY.get_or_init(|| {
        let env = std::env::var_os("FUNNEL_FONT").map(PathBuf::from);
        let candidates = env
            .into_iter()
            .chain(FONT_CANDIDATES.iter().map(PathBuf::from));
        for path in candidates {
            if let Ok(bytes) = std::fs::read(&path) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font(FONT, FontStyle::Normal, bytes).is_ok() {
                    return true;
                }
            }
        }
        false
    })
}

/// Red (0) -> yellow (0.5) -> green (1).
pub fn rate_color(rate: f64) -> RGBColor {
    let t = rate.clamp(0.0, 1.0);
    let lerp = |a: f64, b: f64, u: f64| (a + (b - a) * u).round() as u8;
    let (red, yellow, green) = (
        (215.0, 48.0, 39.0),
        (254.0, 224.0, 139.0),
        (26.0, 152.0, 80.0),
    );
    let (a, b, u) = if t < 0.5 {
        (red, yellow, t * 2.0)
    } else {
        (yellow, green, (t - 0.5) * 2.0)
    };
    RGBColor(lerp(a.0, b.0, u), lerp(a.1, b.1, u), lerp(a.2, b.2, u))
}

/// Writes the per-cell heat map of `report` (an evaluation on the maze `task`) to `path` (PNG),
/// through a temporary file renamed into place.
pub fn maze_heatmap(task: &MazeTask, report: &EvalReport, path: &Path) -> Result<(), PlotError> {
    let sub = format!(
        "per-cell success % ({} trials/cell, eval seed {}); blue frame: start cell, black: goal",
        report.groups.first().map_or(0, |g| g.counts.trials),
        report.eval_seed
    );
    let cells = Cells {
        groups: &report.groups,
        title: report_title(report),
        sub,
        mark_goal: true,
    };
    write_png(path, |tmp| draw(task, &cells, tmp))
}

/// Writes a per-cell heat map of `groups` (counts per S_R cell, e.g. pooled over the seeds of
/// a results store's runs) on the maze `task` to `path` (PNG), with a title and a caption of
/// the caller's.
pub fn cells_heatmap(
    task: &MazeTask,
    groups: &[GroupCounts],
    title: &str,
    caption: &str,
    path: &Path,
) -> Result<(), PlotError> {
    let cells = Cells {
        groups,
        title: title.to_string(),
        sub: caption.to_string(),
        mark_goal: true,
    };
    write_png(path, |tmp| draw(task, &cells, tmp))
}

/// Writes the multi-goal picture of `report` (an evaluation towards every goal cell of the
/// maze `task`) to `path` (PNG): each goal cell coloured by the share of its trials that
/// reached it.
pub fn goal_heatmap(task: &MazeTask, report: &GoalReport, path: &Path) -> Result<(), PlotError> {
    let c = &report.success;
    let cells = Cells {
        groups: &report.goals,
        title: format!(
            "{} / {}: goals reached {:.1}% [{:.1}, {:.1}]",
            report.env,
            report.actor,
            100.0 * c.rate,
            100.0 * c.ci_low,
            100.0 * c.ci_high
        ),
        sub: format!(
            "success % per goal cell ({} trials from S_0, within {} of its centre); blue frame: start",
            report.trials_per_goal, report.radius
        ),
        mark_goal: false,
    };
    write_png(path, |tmp| draw(task, &cells, tmp))
}

/// What a maze picture shows: a rate per cell, a title and a subtitle, the env's goal or not.
struct Cells<'a> {
    groups: &'a [GroupCounts],
    title: String,
    sub: String,
    mark_goal: bool,
}

/// Writes the start scatter of `report` (the paper's Figure 3): every S_R trial's start point
/// coloured by success, with the world's landmarks (start, object, goal) marked. Needs the
/// report's `points` (worlds with `World::start_point`).
pub fn start_scatter(
    landmarks: &[Landmark],
    caption: &str,
    report: &EvalReport,
    path: &Path,
) -> Result<(), PlotError> {
    if report.points.is_empty() {
        return Err(PlotError::Draw {
            path: path.to_path_buf(),
            message: "the report has no trial start points to scatter".into(),
        });
    }
    write_png(path, |tmp| draw_scatter(landmarks, caption, report, tmp))
}

/// The region-of-attraction picture of `report` for `world`, written into `dir` as
/// `heatmap{suffix}.png` (mazes) or `scatter{suffix}.png` (worlds with start points); returns
/// the path, or `None` when the world has neither.
pub fn region_plot(
    world: &dyn World,
    report: &EvalReport,
    dir: &Path,
    suffix: &str,
) -> Result<Option<PathBuf>, PlotError> {
    if let Some(task) = world.maze_task() {
        let path = dir.join(format!("heatmap{suffix}.png"));
        maze_heatmap(task, report, &path)?;
        return Ok(Some(path));
    }
    if !report.points.is_empty() {
        let path = dir.join(format!("scatter{suffix}.png"));
        start_scatter(
            &world.landmarks(),
            world.start_point_caption(),
            report,
            &path,
        )?;
        return Ok(Some(path));
    }
    Ok(None)
}

/// Draws into a temporary file next to `path`, then renames it into place.
fn write_png(path: &Path, draw: impl FnOnce(&Path) -> Result<(), String>) -> Result<(), PlotError> {
    let io = |source| PlotError::Io {
        path: path.to_path_buf(),
        source,
    };
    // (dropped on an error, the temporary file is removed)
    let tmp = funnel_core::fs::temp_beside(path, ".tmp.png").map_err(io)?;
    draw(tmp.path()).map_err(|message| PlotError::Draw {
        path: path.to_path_buf(),
        message,
    })?;
    tmp.persist(path).map_err(|e| io(e.error))?;
    Ok(())
}

fn draw_scatter(
    landmarks: &[Landmark],
    caption: &str,
    report: &EvalReport,
    file: &Path,
) -> Result<(), String> {
    let (left, top, plot_px) = (70, 64, 560);
    let (width, height) = ((left + plot_px + 150) as u32, (top + plot_px + 60) as u32);
    let text = font_available();
    let root = BitMapBackend::new(file, (width, height)).into_drawing_area();
    let e = |x: DrawingAreaErrorKind<_>| x.to_string();
    root.fill(&WHITE).map_err(e)?;
    let font = |size: f64| (FONT, size).into_font();
    // a square window around every point and landmark, with a margin
    let xs = report
        .points
        .iter()
        .map(|p| p.xy)
        .chain(landmarks.iter().map(|l| l.xy));
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for [x, y] in xs {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    let span = (x1 - x0).max(y1 - y0).max(1e-6) * 1.08;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let (x0, y0) = (cx - span / 2.0, cy - span / 2.0);
    // y up, as seen from above the table
    let to_px = |x: f64, y: f64| {
        (
            left + ((x - x0) / span * plot_px as f64).round() as i32,
            top + plot_px - ((y - y0) / span * plot_px as f64).round() as i32,
        )
    };
    root.draw(&Rectangle::new(
        [(left, top), (left + plot_px, top + plot_px)],
        BLACK.stroke_width(1),
    ))
    .map_err(e)?;
    let (fail, ok) = (rate_color(0.0), rate_color(1.0));
    // in trial order (random positions): neither colour is drawn on top of the other
    for p in &report.points {
        let c = if p.success { ok } else { fail };
        root.draw(&Circle::new(to_px(p.xy[0], p.xy[1]), 2, c.filled()))
            .map_err(e)?;
    }
    let marker_colors = [BLUE, BLACK, MAGENTA, CYAN];
    for (i, l) in landmarks.iter().enumerate() {
        let c = marker_colors[i % marker_colors.len()];
        let p = to_px(l.xy[0], l.xy[1]);
        root.draw(&Circle::new(p, 8, WHITE.filled())).map_err(e)?;
        root.draw(&Circle::new(p, 8, c.stroke_width(3)))
            .map_err(e)?;
        root.draw(&Cross::new(p, 4, c.stroke_width(2))).map_err(e)?;
    }
    if text {
        // ticks every 5 cm
        let step = 0.05;
        let mut t = (x0 / step).ceil() * step;
        while t <= x0 + span {
            let (px, _) = to_px(t, y0);
            root.draw(&Text::new(
                format!("{t:.2}"),
                (px, top + plot_px + 16),
                font(12.0).color(&BLACK).pos(text_anchor(true)),
            ))
            .map_err(e)?;
            t += step;
        }
        let mut t = (y0 / step).ceil() * step;
        while t <= y0 + span {
            let (_, py) = to_px(x0, t);
            root.draw(&Text::new(
                format!("{t:.2}"),
                (left - 36, py),
                font(12.0).color(&BLACK).pos(text_anchor_left()),
            ))
            .map_err(e)?;
            t += step;
        }
        root.draw(&Text::new(
            "y (m)",
            (left - 60, top - 12),
            font(14.0).color(&BLACK).pos(text_anchor_left()),
        ))
        .map_err(e)?;
        root.draw(&Text::new(
            "x (m)",
            (left + plot_px / 2, top + plot_px + 40),
            font(14.0).color(&BLACK).pos(text_anchor(true)),
        ))
        .map_err(e)?;
        let legend_x = left + plot_px + 20;
        let mut y = top + 10;
        for (label, c) in [("success", ok), ("failure", fail)] {
            root.draw(&Circle::new((legend_x + 6, y), 5, c.filled()))
                .map_err(e)?;
            root.draw(&Text::new(
                label,
                (legend_x + 18, y),
                font(14.0).color(&BLACK).pos(text_anchor_left()),
            ))
            .map_err(e)?;
            y += 24;
        }
        for (i, l) in landmarks.iter().enumerate() {
            let c = marker_colors[i % marker_colors.len()];
            root.draw(&Circle::new((legend_x + 6, y), 6, c.stroke_width(3)))
                .map_err(e)?;
            root.draw(&Text::new(
                l.label.clone(),
                (legend_x + 18, y),
                font(14.0).color(&BLACK).pos(text_anchor_left()),
            ))
            .map_err(e)?;
            y += 24;
        }
        let sub = format!(
            "{caption} of {} S_R trials (eval seed {}), seen from above",
            report.points.len(),
            report.eval_seed
        );
        draw_header(&root, &report_title(report), &sub, left)?;
    }
    root.present().map_err(e)?;
    Ok(())
}

fn draw(task: &MazeTask, cells: &Cells, file: &Path) -> Result<(), String> {
    let maze = &task.maze;
    let cell_px: i32 = if maze.rows().max(maze.cols()) > 9 {
        56
    } else {
        72
    };
    let (left, top, bar_w, gap) = (20, 64, 24, 36);
    let grid_w = cell_px * maze.cols() as i32;
    let grid_h = cell_px * maze.rows() as i32;
    let width = ((left + grid_w + gap + bar_w + 64) as u32).max(620);
    let height = (top + grid_h + 24).max(top + 240) as u32;
    let text = font_available();
    let root = BitMapBackend::new(file, (width, height)).into_drawing_area();
    let e = |x: DrawingAreaErrorKind<_>| x.to_string();
    root.fill(&WHITE).map_err(e)?;
    let font = |size: f64| (FONT, size).into_font();

    let rate_of = |r: usize, c: usize| {
        cells
            .groups
            .iter()
            .find(|g| g.cell == Some((r, c)))
            .map(|g| g.counts.rate)
    };
    let b = maze.bounds();
    let to_px = |x: f64, y: f64| {
        (
            left + ((x - b.x0) / maze.scale() * cell_px as f64).round() as i32,
            top + ((y - b.y0) / maze.scale() * cell_px as f64).round() as i32,
        )
    };
    for r in 0..maze.rows() {
        for c in 0..maze.cols() {
            let (x0, y0) = (left + c as i32 * cell_px, top + r as i32 * cell_px);
            let corners = [(x0, y0), (x0 + cell_px, y0 + cell_px)];
            let fill = match (maze.cell(r, c), rate_of(r, c)) {
                (Cell::Wall, _) => RGBColor(70, 70, 70),
                (_, Some(rate)) => rate_color(rate),
                (_, None) => RGBColor(230, 230, 230),
            };
            root.draw(&Rectangle::new(corners, fill.filled()))
                .map_err(e)?;
            root.draw(&Rectangle::new(
                corners,
                RGBColor(255, 255, 255).stroke_width(1),
            ))
            .map_err(e)?;
            if let (true, Cell::Free | Cell::Start, Some(rate)) =
                (text, maze.cell(r, c), rate_of(r, c))
            {
                let label = format!("{:.0}", 100.0 * rate);
                let style = font(cell_px as f64 * 0.3)
                    .color(&BLACK)
                    .pos(text_anchor(true));
                // keep clear of the goal marker in the goal's cells
                let goal_here = cells.mark_goal
                    && match &task.goal {
                        Goal::Point { xy, .. } => maze.locate(*xy) == (r as i64, c as i64),
                        Goal::Region(g) => {
                            let cell = maze.cell_rect(r, c);
                            cell.x0.max(g.x0) < cell.x1.min(g.x1)
                                && cell.y0.max(g.y0) < cell.y1.min(g.y1)
                        }
                    };
                let ly = if goal_here {
                    y0 + cell_px / 4
                } else {
                    y0 + cell_px / 2
                };
                root.draw(&Text::new(label, (x0 + cell_px / 2, ly), style))
                    .map_err(e)?;
            }
        }
    }
    // start cell: a blue frame; goal: a circle of its radius, or its overlap with free cells
    let (sr, sc) = maze.start_cell();
    let (sx, sy) = (left + sc as i32 * cell_px, top + sr as i32 * cell_px);
    root.draw(&Rectangle::new(
        [(sx + 3, sy + 3), (sx + cell_px - 3, sy + cell_px - 3)],
        BLUE.stroke_width(4),
    ))
    .map_err(e)?;
    if cells.mark_goal {
        match &task.goal {
            Goal::Point { xy, radius } => {
                let p = to_px(xy[0], xy[1]);
                let rad = ((radius / maze.scale()) * cell_px as f64).round().max(5.0) as i32;
                root.draw(&Circle::new(p, rad, BLACK.stroke_width(3)))
                    .map_err(e)?;
                root.draw(&Cross::new(p, 5, BLACK.stroke_width(2)))
                    .map_err(e)?;
            }
            Goal::Region(region) => {
                for (r, c) in maze.free_cells() {
                    let cell = maze.cell_rect(r, c);
                    let (x0, x1) = (cell.x0.max(region.x0), cell.x1.min(region.x1));
                    let (y0, y1) = (cell.y0.max(region.y0), cell.y1.min(region.y1));
                    if x0 < x1 && y0 < y1 {
                        root.draw(&Rectangle::new(
                            [to_px(x0, y0), to_px(x1, y1)],
                            BLACK.stroke_width(3),
                        ))
                        .map_err(e)?;
                    }
                }
            }
        }
    }
    // colour bar
    let bx = left + grid_w + gap;
    let (by0, by1) = (top, top + 200);
    for i in 0..200 {
        let rate = 1.0 - i as f64 / 199.0;
        root.draw(&Rectangle::new(
            [(bx, by0 + i), (bx + bar_w, by0 + i + 1)],
            rate_color(rate).filled(),
        ))
        .map_err(e)?;
    }
    root.draw(&Rectangle::new(
        [(bx, by0), (bx + bar_w, by1)],
        BLACK.stroke_width(1),
    ))
    .map_err(e)?;
    if text {
        for (frac, label) in [(0.0, "100%"), (0.5, "50%"), (1.0, "0%")] {
            let y = by0 + (frac * 200.0) as i32;
            root.draw(&Text::new(
                label,
                (bx + bar_w + 6, y),
                font(14.0).color(&BLACK).pos(text_anchor_left()),
            ))
            .map_err(e)?;
        }
        draw_header(&root, &cells.title, &cells.sub, left)?;
    }
    root.present().map_err(e)?;
    Ok(())
}

/// The title (env, actor, robustness with its interval, in-distribution success) and a subtitle.
/// The title of an evaluation's picture: env, actor, robustness with its interval,
/// in-distribution success.
fn report_title(report: &EvalReport) -> String {
    format!(
        "{} / {}: robustness {:.1}% [{:.1}, {:.1}], in-dist {:.1}%",
        report.env,
        report.actor,
        100.0 * report.robustness.rate,
        100.0 * report.robustness.ci_low,
        100.0 * report.robustness.ci_high,
        100.0 * report.in_distribution.rate
    )
}

/// A picture's title and subtitle.
fn draw_header(
    root: &DrawingArea<BitMapBackend, plotters::coord::Shift>,
    title: &str,
    sub: &str,
    left: i32,
) -> Result<(), String> {
    let e = |x: DrawingAreaErrorKind<_>| x.to_string();
    let font = |size: f64| (FONT, size).into_font();
    root.draw(&Text::new(
        title.to_string(),
        (left, 14),
        font(18.0).color(&BLACK),
    ))
    .map_err(e)?;
    root.draw(&Text::new(
        sub.to_string(),
        (left, 38),
        font(13.0).color(&RGBColor(60, 60, 60)),
    ))
    .map_err(e)
}

fn text_anchor(centre: bool) -> plotters::style::text_anchor::Pos {
    use plotters::style::text_anchor::{HPos, Pos, VPos};
    if centre {
        Pos::new(HPos::Center, VPos::Center)
    } else {
        Pos::new(HPos::Left, VPos::Center)
    }
}

fn text_anchor_left() -> plotters::style::text_anchor::Pos {
    text_anchor(false)
}

/// One line of a learning curve: `(x, y)` points, e.g. (env steps, mean episode return).
pub struct Curve<'a> {
    pub label: &'a str,
    pub points: &'a [(f64, f64)],
}

/// Writes a learning curve (return against env steps) to `path` (PNG); with several curves
/// the first is drawn thin and light (raw values under a smoothed one).
pub fn learning_curve(
    title: &str,
    x_label: &str,
    y_label: &str,
    curves: &[Curve],
    path: &Path,
) -> Result<(), PlotError> {
    curves_png(title, x_label, y_label, curves, Lines::Learning, path)
}

/// Writes lines of a value against a scale (return against a dynamics scale, one line per
/// run) to `path` (PNG): every line drawn alike, with markers, the scale labelled to two
/// decimals.
pub fn scale_curves(
    title: &str,
    x_label: &str,
    y_label: &str,
    curves: &[Curve],
    path: &Path,
) -> Result<(), PlotError> {
    curves_png(title, x_label, y_label, curves, Lines::Scale, path)
}

fn curves_png(
    title: &str,
    x_label: &str,
    y_label: &str,
    curves: &[Curve],
    lines: Lines,
    path: &Path,
) -> Result<(), PlotError> {
    let all: Vec<(f64, f64)> = curves
        .iter()
        .flat_map(|c| c.points.iter().copied())
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .collect();
    if all.is_empty() {
        return Err(PlotError::Draw {
            path: path.to_path_buf(),
            message: "no finite points to draw".into(),
        });
    }
    write_png(path, |tmp| {
        draw_curves(title, x_label, y_label, curves, &all, lines, tmp)
    })
}

/// Writes a heat map of `values` over a 2-D grid to `path` (PNG): cell (i, j) at `xs[i]`,
/// `ys[j]` holds `values[j * xs.len() + i]`, coloured from red (the lowest value) to green
/// (the highest) and labelled with its value.
pub fn value_heatmap(
    title: &str,
    x_label: &str,
    y_label: &str,
    xs: &[f64],
    ys: &[f64],
    values: &[f64],
    path: &Path,
) -> Result<(), PlotError> {
    if xs.is_empty() || ys.is_empty() || values.len() != xs.len() * ys.len() {
        return Err(PlotError::Draw {
            path: path.to_path_buf(),
            message: format!(
                "{} values for a grid of {} x {}",
                values.len(),
                xs.len(),
                ys.len()
            ),
        });
    }
    write_png(path, |file| {
        let e = |x: DrawingAreaErrorKind<_>| x.to_string();
        let cell = 70i32;
        let (left, top) = (90i32, 50i32);
        // wide enough for the title
        let (w, h) = (
            ((left + cell * xs.len() as i32 + 20) as u32).max(9 * title.len() as u32 + 20),
            (top + cell * ys.len() as i32 + 60) as u32,
        );
        let root = BitMapBackend::new(file, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(e)?;
        let finite: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
        let lo = finite.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = finite.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let text = font_available();
        for (j, _) in ys.iter().enumerate() {
            for (i, _) in xs.iter().enumerate() {
                let v = values[j * xs.len() + i];
                let t = if hi > lo { (v - lo) / (hi - lo) } else { 1.0 };
                // the first y at the bottom
                let (x0, y0) = (
                    left + cell * i as i32,
                    top + cell * (ys.len() - 1 - j) as i32,
                );
                root.draw(&Rectangle::new(
                    [(x0, y0), (x0 + cell, y0 + cell)],
                    rate_color(t).filled(),
                ))
                .map_err(e)?;
                if text {
                    root.draw(&Text::new(
                        format!("{v:.0}"),
                        (x0 + 8, y0 + cell / 2 - 7),
                        (FONT, 14.0).into_font(),
                    ))
                    .map_err(e)?;
                }
            }
        }
        if text {
            root.draw(&Text::new(title, (10, 10), (FONT, 18.0).into_font()))
                .map_err(e)?;
            for (i, x) in xs.iter().enumerate() {
                let px = left + cell * i as i32 + cell / 3;
                let py = top + cell * ys.len() as i32 + 8;
                root.draw(&Text::new(
                    format!("{x:.2}"),
                    (px, py),
                    (FONT, 13.0).into_font(),
                ))
                .map_err(e)?;
            }
            for (j, y) in ys.iter().enumerate() {
                let py = top + cell * (ys.len() - 1 - j) as i32 + cell / 2 - 7;
                root.draw(&Text::new(
                    format!("{y:.2}"),
                    (left - 45, py),
                    (FONT, 13.0).into_font(),
                ))
                .map_err(e)?;
            }
            let bottom = top + cell * ys.len() as i32 + 32;
            root.draw(&Text::new(
                x_label,
                (left, bottom),
                (FONT, 14.0).into_font(),
            ))
            .map_err(e)?;
            root.draw(&Text::new(
                y_label,
                (10, top - 20),
                (FONT, 14.0).into_font(),
            ))
            .map_err(e)?;
        }
        root.present().map_err(e)
    })
}

/// How [`draw_curves`] draws: a learning curve (env steps in thousands, the first of several
/// lines light) or lines over a scale (two decimals, all alike, markers).
#[derive(Clone, Copy, PartialEq)]
enum Lines {
    Learning,
    Scale,
}

fn draw_curves(
    title: &str,
    x_label: &str,
    y_label: &str,
    curves: &[Curve],
    all: &[(f64, f64)],
    lines: Lines,
    file: &Path,
) -> Result<(), String> {
    let e = |x: DrawingAreaErrorKind<_>| x.to_string();
    let root = BitMapBackend::new(file, (800, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(e)?;
    let (x0, x1) = all
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.0), b.max(p.0)));
    let (y0, y1) = all
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.1), b.max(p.1)));
    let pad = ((y1 - y0) * 0.05).max(1e-6);
    let text = font_available();
    let mut builder = ChartBuilder::on(&root);
    builder.margin(20);
    if text {
        builder
            .caption(title, (FONT, 20.0).into_font())
            .x_label_area_size(45)
            .y_label_area_size(70);
    }
    let mut chart = builder
        .build_cartesian_2d(x0..x1.max(x0 + 1e-9), (y0 - pad)..(y1 + pad))
        .map_err(|x| x.to_string())?;
    if text {
        let thousands = |x: &f64| {
            if x.abs() >= 1e6 {
                format!("{:.1}M", x / 1e6)
            } else if x.abs() >= 1e3 {
                format!("{:.0}k", x / 1e3)
            } else {
                format!("{x:.0}")
            }
        };
        let scale = |x: &f64| format!("{x:.2}");
        let x_fmt: &dyn Fn(&f64) -> String = match lines {
            Lines::Learning => &thousands,
            Lines::Scale => &scale,
        };
        chart
            .configure_mesh()
            .x_label_formatter(&x_fmt)
            .y_label_formatter(&|y| format!("{y:.0}"))
            .x_desc(x_label)
            .y_desc(y_label)
            .label_style((FONT, 14.0).into_font())
            .draw()
            .map_err(|x| x.to_string())?;
    }
    let palette = [
        RGBColor(160, 190, 220),
        RGBColor(214, 39, 40),
        RGBColor(44, 160, 44),
        RGBColor(148, 103, 189),
        RGBColor(255, 127, 14),
        RGBColor(23, 190, 207),
        RGBColor(140, 86, 75),
        RGBColor(0, 0, 0),
    ];
    let palette: &[RGBColor] = match lines {
        Lines::Learning => &palette,
        Lines::Scale => &palette[1..],
    };
    for (i, c) in curves.iter().enumerate() {
        let color = palette[i % palette.len()];
        let width = if lines == Lines::Learning && i == 0 && curves.len() > 1 {
            1
        } else {
            2
        };
        if lines == Lines::Scale {
            chart
                .draw_series(
                    c.points
                        .iter()
                        .filter(|(x, y)| x.is_finite() && y.is_finite())
                        .map(|&p| Circle::new(p, 3, color.filled())),
                )
                .map_err(|x| x.to_string())?;
        }
        let series = chart
            .draw_series(LineSeries::new(
                c.points
                    .iter()
                    .copied()
                    .filter(|(x, y)| x.is_finite() && y.is_finite()),
                color.stroke_width(width),
            ))
            .map_err(|x| x.to_string())?;
        if text {
            series
                .label(c.label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        }
    }
    if text && curves.len() > 1 {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font((FONT, 14.0).into_font())
            .draw()
            .map_err(|x| x.to_string())?;
    }
    root.present().map_err(e)
}
