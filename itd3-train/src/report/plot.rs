//! Training curves as PNG (the paper's figures 1-4), with a band across seeds when several
//! runs are given. Text needs a TrueType font: the first of a few common system fonts is
//! registered; without one the charts are written as SVG instead.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::prelude::*;

use crate::rl::train::MetricsRow;

const FONT_PATHS: [&str; 3] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
];

/// Registers a system font for plotters once; false if none was found.
pub(crate) fn font_available() -> bool {
    static FOUND: OnceLock<bool> = OnceLock::new();
    *FOUND.get_or_init(|| {
        for p in FONT_PATHS {
            if let Ok(bytes) = std::fs::read(p) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return true;
                }
            }
        }
        false
    })
}

/// One curve to draw: a name and, per seed, `(step, value)` points.
pub struct Curve<'a> {
    /// Legend label.
    pub label: &'a str,
    /// Points of each seed's run.
    pub runs: Vec<Vec<(f64, f64)>>,
}

/// One per-run figure: file stem, title, and the metric it plots.
pub type Figure = (&'static str, &'static str, fn(&MetricsRow) -> f64);

/// The metrics plotted per run.
pub const FIGURES: [Figure; 5] = [
    ("eval_return", "Validation return", |r| r.eval.mean_return),
    ("eval_success", "Validation success rate", |r| {
        r.eval.success_rate
    }),
    ("critic_loss", "Critic loss", |r| r.critic_loss),
    ("q_value", "Q and target Q", |r| r.q_mean),
    ("q_max", "Q max", |r| r.q_max),
];

/// Draws curves (mean over seeds, min-max band) to `dir/<stem>.png` (or `.svg` without a font);
/// returns the file written.
pub fn draw_curves(
    dir: &Path,
    stem: &str,
    title: &str,
    curves: &[Curve<'_>],
) -> Result<PathBuf, String> {
    let png = font_available();
    let path = dir.join(format!("{stem}.{}", if png { "png" } else { "svg" }));
    let size = (800, 500);
    let r = if png {
        draw_on(
            BitMapBackend::new(&path, size).into_drawing_area(),
            title,
            curves,
        )
    } else {
        draw_on(
            SVGBackend::new(&path, size).into_drawing_area(),
            title,
            curves,
        )
    };
    r.map(|_| path)
}

fn draw_on<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    curves: &[Curve<'_>],
) -> Result<(), String> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    root.fill(&WHITE).map_err(e)?;
    let pts = curves.iter().flat_map(|c| c.runs.iter().flatten());
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for &(x, y) in pts {
        if y.is_finite() {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    if !(x0.is_finite() && y0.is_finite()) {
        return Err("nothing to plot".into());
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    if y1 <= y0 {
        y1 = y0 + 1.0;
    }
    let pad = 0.05 * (y1 - y0);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc("environment steps")
        .draw()
        .map_err(e)?;
    for (k, c) in curves.iter().enumerate() {
        let color = Palette99::pick(k).to_rgba();
        // mean and band across seeds, on the first run's steps
        let n = c.runs.iter().map(Vec::len).min().unwrap_or(0);
        let stats: Vec<(f64, f64, f64, f64)> = (0..n)
            .map(|i| {
                let vals: Vec<f64> = c.runs.iter().map(|r| r[i].1).collect();
                let mean = vals.iter().sum::<f64>() / vals.len() as f64;
                let lo = vals.iter().cloned().fold(f64::INFINITY, f64::min);
                let hi = vals.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                (c.runs[0][i].0, mean, lo, hi)
            })
            .collect();
        if c.runs.len() > 1 {
            let band: Vec<(f64, f64)> = stats
                .iter()
                .map(|s| (s.0, s.3))
                .chain(stats.iter().rev().map(|s| (s.0, s.2)))
                .collect();
            chart
                .draw_series([Polygon::new(band, color.mix(0.2).filled())])
                .map_err(e)?;
        }
        chart
            .draw_series(LineSeries::new(
                stats.iter().map(|s| (s.0, s.1)),
                color.stroke_width(2),
            ))
            .map_err(e)?
            .label(c.label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(e)?;
    root.present().map_err(e)?;
    Ok(())
}

/// The per-run figures: evaluation return, success, critic loss, Q with target Q, Q max.
pub fn draw_run(dir: &Path, rows: &[MetricsRow]) -> Result<Vec<PathBuf>, String> {
    let mut out = Vec::new();
    for (stem, title, f) in FIGURES {
        let mut curves = vec![Curve {
            label: title,
            runs: vec![rows.iter().map(|r| (r.step as f64, f(r))).collect()],
        }];
        if stem == "q_value" {
            curves[0].label = "Q";
            curves.push(Curve {
                label: "target Q",
                runs: vec![rows
                    .iter()
                    .map(|r| (r.step as f64, r.target_q_mean))
                    .collect()],
            });
        }
        out.push(draw_curves(dir, stem, title, &curves)?);
    }
    Ok(out)
}
