//! Pictures of episodes: the room, its walls and obstacles, and the robot's path, one panel
//! per episode (each episode has its own obstacle layout). PNG or SVG by the file's extension.

use std::path::Path;

use nalgebra::Point2;
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::env::world::{Circle as Obstacle, NavWorld, Segment};
use crate::env::Outcome;

/// Pixels per metre of room.
const PX_PER_M: f32 = 40.0;
/// Most panels per row.
const COLUMNS: usize = 3;

/// One episode as drawn: the scene and the path the robot took.
#[derive(Clone, Debug)]
pub struct EpisodeTrace {
    /// Room extent (m).
    pub room: (f32, f32),
    /// Every wall, the room's included.
    pub walls: Vec<Segment>,
    /// The episode's obstacles.
    pub obstacles: Vec<Obstacle>,
    /// Robot body radius (m).
    pub robot_radius: f32,
    /// Robot centre at every step, start first.
    pub path: Vec<Point2<f32>>,
    /// The goal.
    pub goal: Point2<f32>,
    /// How the episode ended ([`Outcome::Running`] if cut short by the caller).
    pub outcome: Outcome,
    /// End points of the last LiDAR scan's rays, drawn as a fan from the final pose (empty:
    /// not drawn).
    pub scan: Vec<Point2<f32>>,
    /// A line of text over the panel (drawn when a system font is available).
    pub caption: String,
}

/// Why a picture could not be written.
#[derive(Debug, thiserror::Error)]
#[error("cannot draw {path}: {message}")]
pub struct RenderError {
    path: String,
    message: String,
}

impl RenderError {
    /// An error drawing or writing `path`.
    pub fn new(path: &Path, message: String) -> Self {
        Self {
            path: path.display().to_string(),
            message,
        }
    }
}

impl EpisodeTrace {
    /// Starts a trace at the world's current (freshly reset) state.
    pub fn begin(world: &NavWorld) -> Self {
        let cfg = world.config();
        Self {
            room: (world.room().width, world.room().height),
            walls: world.walls().to_vec(),
            obstacles: world.obstacles().to_vec(),
            robot_radius: cfg.robot.radius,
            path: vec![world.pose().position],
            goal: world.goal(),
            outcome: Outcome::Running,
            scan: Vec::new(),
            caption: String::new(),
        }
    }

    /// Appends the robot's current position.
    pub fn record(&mut self, world: &NavWorld) {
        self.path.push(world.pose().position);
    }
}

fn outcome_color(o: Outcome) -> RGBColor {
    match o {
        Outcome::Goal => RGBColor(0, 140, 60),
        Outcome::Collision => RGBColor(200, 30, 30),
        Outcome::Timeout => RGBColor(230, 140, 0),
        Outcome::Running => RGBColor(60, 60, 200),
    }
}

/// Draws the traces as a grid of panels into a `.png` or `.svg` file.
pub fn draw_episodes(traces: &[EpisodeTrace], path: &Path) -> Result<(), RenderError> {
    let err = |message: String| RenderError {
        path: path.display().to_string(),
        message,
    };
    if traces.is_empty() {
        return Err(err("no episodes to draw".into()));
    }
    let (w, h) = traces[0].room;
    let cols = traces.len().min(COLUMNS);
    let rows = traces.len().div_ceil(COLUMNS);
    let panel = ((w * PX_PER_M) as u32 + 10, (h * PX_PER_M) as u32 + 10);
    let size = (panel.0 * cols as u32, panel.1 * rows as u32);
    let is_svg = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("svg"));
    let result = if is_svg {
        draw_on(
            SVGBackend::new(path, size).into_drawing_area(),
            traces,
            rows,
            cols,
        )
    } else {
        draw_on(
            BitMapBackend::new(path, size).into_drawing_area(),
            traces,
            rows,
            cols,
        )
    };
    result.map_err(err)
}

fn draw_on<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    traces: &[EpisodeTrace],
    rows: usize,
    cols: usize,
) -> Result<(), String> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    root.fill(&WHITE).map_err(e)?;
    for (area, t) in root.split_evenly((rows, cols)).iter().zip(traces) {
        let area = area.margin(5, 5, 5, 5);
        let (w, h) = t.room;
        let mut chart = ChartBuilder::on(&area)
            .build_cartesian_2d(0f32..w, 0f32..h)
            .map_err(e)?;
        let px = |m: f32| (m * PX_PER_M).round().max(1.0) as i32;
        if let Some(end) = t.path.last().filter(|_| !t.scan.is_empty()) {
            chart
                .draw_series(t.scan.iter().map(|q| {
                    PathElement::new(vec![(end.x, end.y), (q.x, q.y)], RGBColor(250, 190, 190))
                }))
                .map_err(e)?;
            chart
                .draw_series(
                    t.scan
                        .iter()
                        .map(|q| Circle::new((q.x, q.y), 1, RGBColor(220, 40, 40).filled())),
                )
                .map_err(e)?;
        }
        chart
            .draw_series(t.obstacles.iter().map(|o| {
                Circle::new(
                    (o.center.x, o.center.y),
                    px(o.radius),
                    RGBColor(120, 120, 120).filled(),
                )
            }))
            .map_err(e)?;
        chart
            .draw_series(t.walls.iter().map(|s| {
                PathElement::new(
                    vec![(s.from.x, s.from.y), (s.to.x, s.to.y)],
                    BLACK.stroke_width(3),
                )
            }))
            .map_err(e)?;
        let color = outcome_color(t.outcome);
        chart
            .draw_series(LineSeries::new(
                t.path.iter().map(|p| (p.x, p.y)),
                color.stroke_width(2),
            ))
            .map_err(e)?;
        if let (Some(start), Some(end)) = (t.path.first(), t.path.last()) {
            chart
                .draw_series([
                    Circle::new((start.x, start.y), px(t.robot_radius), BLUE.stroke_width(2)),
                    Circle::new((end.x, end.y), px(t.robot_radius), color.stroke_width(2)),
                ])
                .map_err(e)?;
        }
        chart
            .draw_series([Cross::new(
                (t.goal.x, t.goal.y),
                7,
                RGBColor(0, 140, 60).stroke_width(3),
            )])
            .map_err(e)?;
        if !t.caption.is_empty() && crate::report::plot::font_available() {
            area.draw_text(
                &t.caption,
                &("sans-serif", 16).into_text_style(&area),
                (4, 4),
            )
            .map_err(e)?;
        }
    }
    root.present().map_err(e)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::Env;

    #[test]
    fn draws_png_and_svg() {
        let mut world = NavWorld::default_world();
        let mut obs = vec![0.0; world.obs_dim()];
        let mut traces = Vec::new();
        for seed in 0..4 {
            world.reset(seed, &mut obs);
            let mut t = EpisodeTrace::begin(&world);
            for _ in 0..30 {
                let s = world.step(&[0.7, 0.3], &mut obs);
                t.record(&world);
                t.outcome = s.outcome;
                if s.done() {
                    break;
                }
            }
            traces.push(t);
        }
        let dir = std::env::temp_dir().join(format!("itd3-render-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for name in ["episodes.png", "episodes.svg"] {
            let p = dir.join(name);
            draw_episodes(&traces, &p).unwrap();
            assert!(std::fs::metadata(&p).unwrap().len() > 1000);
        }
        assert!(draw_episodes(&[], &dir.join("none.png")).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
