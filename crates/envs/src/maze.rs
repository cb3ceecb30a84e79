//! Maze layouts: the grid, its coordinates, walls, collision, goals and start cells.
//!
//! Grid tokens: `B` wall, `E` free, `R` the start cell (free). Row 0 is the top row as written.
//! World coordinates: `x = (col - col_R) * scale`, `y = (row - row_R) * scale`, so the centre
//! of the `R` cell is the origin and `y` grows downwards as the layout is written.

use serde::Deserialize;

/// A cell of the layout grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cell {
    Wall,
    Free,
    Start,
}

/// An axis-aligned rectangle `[x0, x1] x [y0, y1]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rect {
    pub x0: f64,
    pub x1: f64,
    pub y0: f64,
    pub y1: f64,
}

impl Rect {
    pub fn contains(&self, xy: [f64; 2]) -> bool {
        xy[0] >= self.x0 && xy[0] <= self.x1 && xy[1] >= self.y0 && xy[1] <= self.y1
    }

    /// The rectangle grown by `d` on every side.
    pub fn inflate(&self, d: f64) -> Rect {
        Rect {
            x0: self.x0 - d,
            x1: self.x1 + d,
            y0: self.y0 - d,
            y1: self.y1 + d,
        }
    }

    pub fn center(&self) -> [f64; 2] {
        [(self.x0 + self.x1) / 2.0, (self.y0 + self.y1) / 2.0]
    }
}

/// A parsed maze layout with its scale.
#[derive(Debug, Clone, PartialEq)]
pub struct Maze {
    rows: usize,
    cols: usize,
    cells: Vec<Cell>,
    scale: f64,
    start: (usize, usize),
}

/// A maze layout that cannot be used; the message names the row and column.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct LayoutError(pub String);

impl Maze {
    /// Parses rows of whitespace-separated tokens. Errors name the row and column.
    pub fn parse<S: AsRef<str>>(rows: &[S], scale: f64) -> Result<Maze, LayoutError> {
        Self::parse_rows(rows, scale).map_err(LayoutError)
    }

    fn parse_rows<S: AsRef<str>>(rows: &[S], scale: f64) -> Result<Maze, String> {
        if !(scale.is_finite() && scale > 0.0) {
            return Err(format!("scale must be a positive number, got {scale}"));
        }
        if rows.is_empty() {
            return Err("layout has no rows".into());
        }
        let mut cells = Vec::new();
        let mut cols = None;
        let mut start = None;
        for (r, line) in rows.iter().enumerate() {
            let tokens: Vec<&str> = line.as_ref().split_whitespace().collect();
            match cols {
                None => cols = Some(tokens.len()),
                Some(c) if c != tokens.len() => {
                    return Err(format!(
                        "row {r} has {} cells but row 0 has {c}; every row must be as long",
                        tokens.len()
                    ));
                }
                _ => {}
            }
            for (c, tok) in tokens.iter().enumerate() {
                let cell = match *tok {
                    "B" => Cell::Wall,
                    "E" => Cell::Free,
                    "R" => {
                        if let Some((r0, c0)) = start {
                            return Err(format!(
                                "second start cell 'R' at row {r}, column {c} (first at row {r0}, column {c0})"
                            ));
                        }
                        start = Some((r, c));
                        Cell::Start
                    }
                    other => {
                        return Err(format!(
                            "row {r}, column {c}: unknown cell '{other}' (expected B, E or R)"
                        ));
                    }
                };
                cells.push(cell);
            }
        }
        let cols = cols.unwrap_or(0);
        if cols == 0 {
            return Err("layout rows are empty".into());
        }
        let start = start.ok_or("layout has no start cell 'R'")?;
        Ok(Maze {
            rows: rows.len(),
            cols,
            cells,
            scale,
            start,
        })
    }

    pub fn rows(&self) -> usize {
        self.rows
    }

    pub fn cols(&self) -> usize {
        self.cols
    }

    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// The `R` cell `(row, col)`.
    pub fn start_cell(&self) -> (usize, usize) {
        self.start
    }

    pub fn cell(&self, row: usize, col: usize) -> Cell {
        self.cells[row * self.cols + col]
    }

    /// Whether `(row, col)` is a wall; cells outside the grid count as walls.
    pub fn is_wall(&self, row: i64, col: i64) -> bool {
        if row < 0 || col < 0 || row >= self.rows as i64 || col >= self.cols as i64 {
            return true;
        }
        self.cell(row as usize, col as usize) == Cell::Wall
    }

    /// All non-wall cells in row-major order.
    pub fn free_cells(&self) -> Vec<(usize, usize)> {
        (0..self.rows)
            .flat_map(|r| (0..self.cols).map(move |c| (r, c)))
            .filter(|&(r, c)| self.cell(r, c) != Cell::Wall)
            .collect()
    }

    /// World coordinates of the centre of a cell.
    pub fn cell_center(&self, row: usize, col: usize) -> [f64; 2] {
        [
            (col as f64 - self.start.1 as f64) * self.scale,
            (row as f64 - self.start.0 as f64) * self.scale,
        ]
    }

    /// The square a cell covers.
    pub fn cell_rect(&self, row: usize, col: usize) -> Rect {
        let [x, y] = self.cell_center(row, col);
        let h = self.scale / 2.0;
        Rect {
            x0: x - h,
            x1: x + h,
            y0: y - h,
            y1: y + h,
        }
    }

    /// The grid cell containing `xy` (signed: may lie outside the grid).
    pub fn locate(&self, xy: [f64; 2]) -> (i64, i64) {
        let col = (xy[0] / self.scale + 0.5).floor() as i64 + self.start.1 as i64;
        let row = (xy[1] / self.scale + 0.5).floor() as i64 + self.start.0 as i64;
        (row, col)
    }

    /// The cell shrunk by `margin` on each side that touches a wall (the S_R sampling box).
    pub fn shrunk_cell(&self, row: usize, col: usize, margin: f64) -> Rect {
        let mut r = self.cell_rect(row, col);
        let (ri, ci) = (row as i64, col as i64);
        if self.is_wall(ri, ci - 1) {
            r.x0 += margin;
        }
        if self.is_wall(ri, ci + 1) {
            r.x1 -= margin;
        }
        if self.is_wall(ri - 1, ci) {
            r.y0 += margin;
        }
        if self.is_wall(ri + 1, ci) {
            r.y1 -= margin;
        }
        r
    }

    /// The squares of all wall cells.
    pub fn wall_rects(&self) -> Vec<Rect> {
        (0..self.rows)
            .flat_map(|r| (0..self.cols).map(move |c| (r, c)))
            .filter(|&(r, c)| self.cell(r, c) == Cell::Wall)
            .map(|(r, c)| self.cell_rect(r, c))
            .collect()
    }

    /// The rectangle covered by the whole grid.
    pub fn bounds(&self) -> Rect {
        let a = self.cell_rect(0, 0);
        let b = self.cell_rect(self.rows - 1, self.cols - 1);
        Rect {
            x0: a.x0,
            x1: b.x1,
            y0: a.y0,
            y1: b.y1,
        }
    }

    /// Whether a disc of `radius` at `xy` overlaps a wall (walls grown by `radius` on every
    /// side, as the reference's collision detector does). Points outside the grid collide.
    pub fn collides(&self, xy: [f64; 2], radius: f64) -> bool {
        let (row, col) = self.locate(xy);
        for dr in -1..=1 {
            for dc in -1..=1 {
                let (r, c) = (row + dr, col + dc);
                if !self.is_wall(r, c) {
                    continue;
                }
                // Walls outside the grid extend it; use the same square geometry.
                let [cx, cy] = [
                    (c - self.start.1 as i64) as f64 * self.scale,
                    (r - self.start.0 as i64) as f64 * self.scale,
                ];
                let h = self.scale / 2.0 + radius;
                if (xy[0] - cx).abs() <= h && (xy[1] - cy).abs() <= h {
                    return true;
                }
            }
        }
        false
    }

    /// How far `xy` is from the nearest wall square in `collides`'s measure (the largest
    /// radius that does not collide), at most half a cell (the walls beyond the neighbouring
    /// cells are farther).
    pub fn clearance(&self, xy: [f64; 2]) -> f64 {
        let (row, col) = self.locate(xy);
        let mut gap = self.scale / 2.0;
        for dr in -1..=1 {
            for dc in -1..=1 {
                let (r, c) = (row + dr, col + dc);
                if self.is_wall(r, c) {
                    let [cx, cy] = self.square_centre(r, c);
                    let d = (xy[0] - cx).abs().max((xy[1] - cy).abs()) - self.scale / 2.0;
                    gap = gap.min(d);
                }
            }
        }
        gap
    }

    /// Whether the segment `a -> b` keeps clear of every wall square grown by `radius` (the
    /// squares `collides` tests a point against).
    pub fn segment_clear(&self, a: [f64; 2], b: [f64; 2], radius: f64) -> bool {
        let h = self.scale / 2.0 + radius;
        let (ra, ca) = self.locate(a);
        let (rb, cb) = self.locate(b);
        // cells whose grown square can meet the segment: its cells' box plus one (radius is
        // below half a cell where it matters; a larger one only widens the search)
        let reach = 1 + (radius / self.scale).ceil() as i64;
        for r in ra.min(rb) - reach..=ra.max(rb) + reach {
            for c in ca.min(cb) - reach..=ca.max(cb) + reach {
                if self.is_wall(r, c) && segment_meets_box(a, b, self.square_centre(r, c), h) {
                    return false;
                }
            }
        }
        true
    }

    /// The centre of cell `(row, col)`'s square, for cells outside the grid too.
    fn square_centre(&self, row: i64, col: i64) -> [f64; 2] {
        [
            (col - self.start.1 as i64) as f64 * self.scale,
            (row - self.start.0 as i64) as f64 * self.scale,
        ]
    }
}

/// The walls as the reference's manual collision sees them: for every wall cell and every
/// free cell beside it, the side of the wall's square grown by the agent's radius that faces
/// the free cell, as a segment (2 x (scale / 2 + radius) long, so it reaches past the
/// square's corners by the radius).
#[derive(Debug, Clone, PartialEq)]
pub struct WallLines {
    lines: Vec<[[f64; 2]; 2]>,
}

/// Where a move first meets a wall line, and the mirror image of its end in that line.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Crossing {
    point: [f64; 2],
    reflection: [f64; 2],
}

fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

fn cross(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

impl WallLines {
    /// The lines of `maze` for an agent of `radius`.
    pub fn new(maze: &Maze, radius: f64) -> Self {
        let mut lines = Vec::new();
        let free = |r: i64, c: i64| {
            r >= 0
                && c >= 0
                && (r as usize) < maze.rows
                && (c as usize) < maze.cols
                && maze.cell(r as usize, c as usize) != Cell::Wall
        };
        let h = maze.scale / 2.0 + radius;
        for row in 0..maze.rows {
            for col in 0..maze.cols {
                if maze.cell(row, col) != Cell::Wall {
                    continue;
                }
                let [x, y] = maze.cell_center(row, col);
                let (r, c) = (row as i64, col as i64);
                let (x0, x1, y0, y1) = (x - h, x + h, y - h, y + h);
                if free(r - 1, c) {
                    lines.push([[x0, y0], [x1, y0]]);
                }
                if free(r + 1, c) {
                    lines.push([[x0, y1], [x1, y1]]);
                }
                if free(r, c - 1) {
                    lines.push([[x0, y0], [x0, y1]]);
                }
                if free(r, c + 1) {
                    lines.push([[x1, y0], [x1, y1]]);
                }
            }
        }
        Self { lines }
    }

    /// The segments, each from one end to the other.
    pub fn lines(&self) -> &[[[f64; 2]; 2]] {
        &self.lines
    }

    /// The crossing of the move `from -> to` with a wall line nearest to `from` (touching
    /// counts; a move along a line does not cross it).
    fn first_crossing(&self, from: [f64; 2], to: [f64; 2]) -> Option<Crossing> {
        let d = sub(to, from);
        if d[0].hypot(d[1]) <= 1e-8 {
            return None;
        }
        let mut best: Option<(f64, Crossing)> = None;
        for &[p, q] in &self.lines {
            let e = sub(q, p);
            let straddles_line = cross(e, sub(from, p)) * cross(e, sub(to, p)) <= 0.0;
            let straddles_move = cross(d, sub(p, from)) * cross(d, sub(q, from)) <= 0.0;
            let denom = cross(d, e);
            if !(straddles_line && straddles_move) || denom == 0.0 {
                continue;
            }
            let t = cross(sub(p, from), e) / denom;
            let point = [from[0] + t * d[0], from[1] + t * d[1]];
            // the end mirrored in the line through p and q
            let s = (sub(to, p)[0] * e[0] + sub(to, p)[1] * e[1]) / (e[0] * e[0] + e[1] * e[1]);
            let foot = [p[0] + s * e[0], p[1] + s * e[1]];
            let reflection = [2.0 * foot[0] - to[0], 2.0 * foot[1] - to[1]];
            let dist = t * d[0].hypot(d[1]);
            if best.is_none_or(|(b, _)| dist < b) {
                best = Some((dist, Crossing { point, reflection }));
            }
        }
        best.map(|(_, c)| c)
    }

    /// Where an agent moving `from -> to` ends up: `to` if the move crosses no wall line;
    /// otherwise reflected at the first crossing, `point + restitution * (mirror - point)`,
    /// unless that move crosses a line too, when it stays at `from`.
    pub fn resolve(&self, from: [f64; 2], to: [f64; 2], restitution: f64) -> [f64; 2] {
        match self.first_crossing(from, to) {
            None => to,
            Some(c) => {
                let p = [
                    c.point[0] + restitution * (c.reflection[0] - c.point[0]),
                    c.point[1] + restitution * (c.reflection[1] - c.point[1]),
                ];
                if self.first_crossing(from, p).is_some() {
                    from
                } else {
                    p
                }
            }
        }
    }
}

/// The goal of a maze task.
#[derive(Debug, Clone, PartialEq)]
pub enum Goal {
    /// Success inside a (possibly unbounded) rectangle, bounds inclusive.
    Region(Rect),
    /// Success within `radius` of a point.
    Point { xy: [f64; 2], radius: f64 },
}

impl Goal {
    pub fn contains(&self, xy: [f64; 2]) -> bool {
        match self {
            Goal::Region(r) => r.contains(xy),
            Goal::Point { xy: g, radius } => {
                let (dx, dy) = (xy[0] - g[0], xy[1] - g[1]);
                (dx * dx + dy * dy).sqrt() <= *radius
            }
        }
    }
}

/// Goal as written in a config file: either `point` (+ `radius`) or region bounds.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GoalConfig {
    pub point: Option<[f64; 2]>,
    pub radius: Option<f64>,
    pub x_min: Option<f64>,
    pub x_max: Option<f64>,
    pub y_min: Option<f64>,
    pub y_max: Option<f64>,
}

impl GoalConfig {
    /// Checks the combination of fields; errors are `(field, message)`.
    pub fn build(&self) -> Result<Goal, (String, String)> {
        let bounds = [self.x_min, self.x_max, self.y_min, self.y_max];
        let any_bound = bounds.iter().any(Option::is_some);
        match (self.point, any_bound) {
            (Some(_), true) => Err((
                "goal".into(),
                "give either `point` (+ `radius`) or region bounds (x_min/x_max/y_min/y_max), not both".into(),
            )),
            (Some(xy), false) => {
                let radius = self.radius.ok_or_else(|| {
                    ("goal.radius".to_string(), "a point goal needs a radius".to_string())
                })?;
                if !(radius.is_finite() && radius > 0.0) {
                    return Err(("goal.radius".into(), format!("must be positive, got {radius}")));
                }
                Ok(Goal::Point { xy, radius })
            }
            (None, true) => {
                if self.radius.is_some() {
                    return Err(("goal.radius".into(), "only point goals have a radius".into()));
                }
                let rect = Rect {
                    x0: self.x_min.unwrap_or(f64::NEG_INFINITY),
                    x1: self.x_max.unwrap_or(f64::INFINITY),
                    y0: self.y_min.unwrap_or(f64::NEG_INFINITY),
                    y1: self.y_max.unwrap_or(f64::INFINITY),
                };
                if rect.x0 > rect.x1 || rect.y0 > rect.y1 {
                    return Err(("goal".into(), "region is empty (min > max)".into()));
                }
                Ok(Goal::Region(rect))
            }
            (None, false) => Err((
                "goal".into(),
                "missing: give `point` + `radius` or at least one of x_min/x_max/y_min/y_max".into(),
            )),
        }
    }
}

/// A maze with its goal and agent size: what planners and plots need to know.
#[derive(Debug, Clone, PartialEq)]
pub struct MazeTask {
    pub maze: Maze,
    pub goal: Goal,
    /// Collision radius of the agent.
    pub agent_radius: f64,
    /// The S_R sampling margin on wall sides.
    pub cell_margin: f64,
}

impl MazeTask {
    /// A point well inside the goal that an agent can aim for: the goal point, or for a
    /// region the centre of its overlap with the first free cell (row-major) whose
    /// margin-shrunk box overlaps it.
    pub fn goal_target(&self) -> Option<[f64; 2]> {
        match &self.goal {
            Goal::Point { xy, .. } => Some(*xy),
            Goal::Region(region) => self.maze.free_cells().into_iter().find_map(|(r, c)| {
                let cell = self.maze.shrunk_cell(r, c, self.cell_margin);
                let o = Rect {
                    x0: cell.x0.max(region.x0),
                    x1: cell.x1.min(region.x1),
                    y0: cell.y0.max(region.y0),
                    y1: cell.y1.min(region.y1),
                };
                (o.x0 < o.x1 && o.y0 < o.y1).then(|| o.center())
            }),
        }
    }
}

/// Whether segment `a -> b` meets the closed square of half-size `h` around `centre`
/// (Liang-Barsky clipping).
fn segment_meets_box(a: [f64; 2], b: [f64; 2], centre: [f64; 2], h: f64) -> bool {
    let (mut t0, mut t1) = (0.0_f64, 1.0_f64);
    for axis in 0..2 {
        let d = b[axis] - a[axis];
        let (lo, hi) = (centre[axis] - h - a[axis], centre[axis] + h - a[axis]);
        if d == 0.0 {
            if lo > 0.0 || hi < 0.0 {
                return false;
            }
            continue;
        }
        let (mut e0, mut e1) = (lo / d, hi / d);
        if e0 > e1 {
            std::mem::swap(&mut e0, &mut e1);
        }
        t0 = t0.max(e0);
        t1 = t1.min(e1);
        if t0 > t1 {
            return false;
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    fn umaze() -> Maze {
        Maze::parse(
            &[
                "B B B B B",
                "B R E E B",
                "B E E E B",
                "B B B E B",
                "B E E E B",
                "B E E E B",
                "B B B B B",
            ],
            8.0,
        )
        .expect("valid layout")
    }

    #[test]
    fn wall_lines_face_the_free_cells_and_reach_past_the_corners() {
        let m = umaze();
        let walls = WallLines::new(&m, 0.4);
        // one line per (wall, free neighbour) pair: the sides of the 13 free cells that touch
        // a wall (the free cells' perimeter: 13 * 4 sides minus twice the 16 shared ones)
        assert_eq!(walls.lines().len(), 13 * 4 - 2 * 16);
        // the wall above the start cell: its bottom side grown by 0.4, from x -4.4 to 4.4
        let want = [[-4.4, -3.6], [4.4, -3.6]];
        let near =
            |l: &[[f64; 2]; 2]| (0..2).all(|i| (0..2).all(|j| (l[i][j] - want[i][j]).abs() < 1e-9));
        assert!(walls.lines().iter().any(near), "{:?}", walls.lines());
        // a move across the bar of the U (row 3) is reflected back into the row above
        let to = walls.resolve([0.0, 11.5], [0.0, 11.7], 0.8);
        assert!((to[1] - (11.6 - 0.08)).abs() < 1e-9, "{to:?}");
        // a move that crosses nothing is taken
        assert_eq!(walls.resolve([0.0, 0.0], [0.1, 0.1], 0.8), [0.1, 0.1]);
    }

    #[test]
    fn coordinates_put_start_at_origin() {
        let m = umaze();
        assert_eq!(m.start_cell(), (1, 1));
        assert_eq!(m.cell_center(1, 1), [0.0, 0.0]);
        assert_eq!(m.cell_center(5, 1), [0.0, 32.0]);
        assert_eq!(m.cell_center(1, 3), [16.0, 0.0]);
        assert_eq!(m.locate([0.0, 32.0]), (5, 1));
        assert_eq!(m.locate([3.9, -3.9]), (1, 1));
        assert_eq!(m.free_cells().len(), 13);
    }

    #[test]
    fn shrunk_cells_only_move_wall_sides() {
        let m = umaze();
        // (1,1): walls left and top; right (1,2) and below (2,1) free.
        let r = m.shrunk_cell(1, 1, 1.0);
        assert_eq!(
            r,
            Rect {
                x0: -3.0,
                x1: 4.0,
                y0: -3.0,
                y1: 4.0
            }
        );
    }

    #[test]
    fn collision_grows_walls_by_radius() {
        let m = umaze();
        assert!(!m.collides([0.0, 0.0], 0.4));
        assert!(!m.collides([-3.5, 0.0], 0.4));
        assert!(m.collides([-3.7, 0.0], 0.4));
        assert!(m.collides([100.0, 0.0], 0.4));
    }

    #[test]
    fn layout_errors_name_the_place() {
        let e = Maze::parse(&["B B", "B X"], 1.0).expect_err("bad token");
        assert!(
            e.0.contains("row 1, column 1") && e.0.contains("'X'"),
            "{e}"
        );
        let e = Maze::parse(&["B B", "B"], 1.0).expect_err("ragged");
        assert!(e.0.contains("row 1"), "{e}");
        let e = Maze::parse(&["B E"], 1.0).expect_err("no start");
        assert!(e.0.contains("no start"), "{e}");
        let e = Maze::parse(&["R R"], 1.0).expect_err("two starts");
        assert!(e.0.contains("second start"), "{e}");
    }

    #[test]
    fn goal_config_combinations() {
        let region = GoalConfig {
            point: None,
            radius: None,
            x_min: None,
            x_max: Some(0.0),
            y_min: Some(32.0),
            y_max: None,
        };
        let g = region.build().expect("region");
        assert!(g.contains([0.0, 32.0]));
        assert!(!g.contains([0.001, 32.0]));
        let bad = GoalConfig {
            point: Some([1.0, 1.0]),
            radius: None,
            x_min: None,
            x_max: None,
            y_min: None,
            y_max: None,
        };
        assert_eq!(bad.build().expect_err("no radius").0, "goal.radius");
    }
}
