//! Comparison tables across algorithms and seeds, and the README section they fill.
//!
//! `itd3-train compare` trains (or reuses) one run per algorithm and seed, summarises each with
//! [`RunSummary`], and renders the Markdown of [`results_section`]; with `--readme` it replaces
//! the part of the README between the markers of [`replace_section`], so the README's results
//! are always the output of a command, never typed by hand.

use crate::rl::eval::EvalReport;
use crate::run::Algo;

/// The paper's headline figures (ITD3 in ROS2/Gazebo, its §5): success, "collision" (which
/// counts timeouts too) and mean steps to the goal.
pub const PAPER_ITD3: (f64, f64, f64) = (0.9314, 0.0684, 12.91);

/// What one finished run contributes to a comparison.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSummary {
    /// Final held-out evaluation.
    pub report: EvalReport,
    /// Environment steps trained.
    pub steps: usize,
    /// Training wall time in seconds.
    pub wall_seconds: f64,
    /// Held-out success rate over training: `(step, rate)`.
    pub curve: Vec<(f64, f64)>,
}

/// Mean and sample standard deviation (0 for a single value; `None` for no values).
pub fn mean_sd(values: &[f64]) -> Option<(f64, f64)> {
    if values.is_empty() {
        return None;
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let sd = if values.len() > 1 {
        (values.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    } else {
        0.0
    };
    Some((mean, sd))
}

fn pct(values: &[f64]) -> String {
    mean_sd(values)
        .map(|(m, s)| format!("{:.1} ± {:.1} %", 100.0 * m, 100.0 * s))
        .unwrap_or_else(|| "–".into())
}

fn plain(values: &[f64], digits: usize) -> String {
    mean_sd(values)
        .map(|(m, s)| format!("{m:.digits$} ± {s:.digits$}"))
        .unwrap_or_else(|| "–".into())
}

/// The Markdown table of a comparison: one row per algorithm (mean ± standard deviation over
/// its seeds), then the paper's row. Mean steps to goal averages the seeds that reached the
/// goal at least once.
pub fn results_table(rows: &[(Algo, Vec<RunSummary>)]) -> String {
    let mut t = String::from(
        "| algorithm | seeds | success | collision | timeout | collision + timeout | mean steps to goal | steps | wall time per run |\n\
         |---|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for (algo, runs) in rows {
        let col = |f: fn(&RunSummary) -> f64| runs.iter().map(f).collect::<Vec<f64>>();
        let steps: Vec<f64> = runs
            .iter()
            .filter_map(|r| r.report.mean_steps_to_goal)
            .collect();
        let trained: Vec<usize> = runs.iter().map(|r| r.steps).collect();
        let trained = match (trained.iter().min(), trained.iter().max()) {
            (Some(a), Some(b)) if a == b => a.to_string(),
            (Some(a), Some(b)) => format!("{a}–{b}"),
            _ => "–".into(),
        };
        t.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} s |\n",
            algo.name(),
            runs.len(),
            pct(&col(|r| r.report.success_rate)),
            pct(&col(|r| r.report.collision_rate)),
            pct(&col(|r| r.report.timeout_rate)),
            pct(&col(|r| r.report.collision_or_timeout_rate)),
            plain(&steps, 1),
            trained,
            plain(&col(|r| r.wall_seconds), 0),
        ));
    }
    let (s, c, k) = PAPER_ITD3;
    t.push_str(&format!(
        "| paper's ITD3 (Gazebo) | – | {:.2} % | – | – | {:.2} % | {k:.2} | – | – |\n",
        100.0 * s,
        100.0 * c
    ));
    t
}

/// The section for one world: a heading line, the table, the episode counts and the plot link.
pub fn results_section(
    world: &str,
    preset: &str,
    episodes: usize,
    rows: &[(Algo, Vec<RunSummary>)],
    plot: &str,
) -> String {
    format!(
        "#### World `{world}` ({preset} preset)\n\n{}\nEach run is evaluated on {episodes} held-out \
         episodes (evaluation seeds never used in training) through `itd3-embedded`; ± is the \
         standard deviation across seeds. The plot is the runs' own validation success over \
         training (their training mix, not this room).\n\n\
         ![validation success over training]({plot})\n",
        results_table(rows)
    )
}

/// Replaces the text between `<!-- results:LABEL:begin -->` and `<!-- results:LABEL:end -->`
/// in `doc` by `body` (markers kept); appends both markers and `body` at the end when `doc`
/// has no such pair.
pub fn replace_section(doc: &str, label: &str, body: &str) -> String {
    let begin = format!("<!-- results:{label}:begin -->");
    let end = format!("<!-- results:{label}:end -->");
    if let Some(b) = doc.find(&begin) {
        if let Some(e) = doc[b..].find(&end) {
            let e = b + e;
            return format!("{}{begin}\n{body}{}", &doc[..b], &doc[e..]);
        }
    }
    let sep = if doc.ends_with('\n') || doc.is_empty() {
        ""
    } else {
        "\n"
    };
    format!("{doc}{sep}\n{begin}\n{body}{end}\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn summary(success: f64, steps_to_goal: Option<f64>) -> RunSummary {
        RunSummary {
            report: EvalReport {
                episodes: 1000,
                success_rate: success,
                collision_rate: 1.0 - success,
                timeout_rate: 0.0,
                collision_or_timeout_rate: 1.0 - success,
                mean_steps_to_goal: steps_to_goal,
                mean_return: 0.0,
            },
            steps: 1000,
            wall_seconds: 10.0,
            curve: vec![],
        }
    }

    #[test]
    fn mean_and_sample_sd() {
        assert_eq!(mean_sd(&[]), None);
        assert_eq!(mean_sd(&[2.0]), Some((2.0, 0.0)));
        let (m, s) = mean_sd(&[1.0, 2.0, 3.0]).unwrap();
        assert!((m - 2.0).abs() < 1e-12 && (s - 1.0).abs() < 1e-12);
    }

    #[test]
    fn table_rows_hold_mean_and_spread() {
        let rows = vec![(
            Algo::Itd3,
            vec![summary(0.9, Some(40.0)), summary(0.7, None)],
        )];
        let t = results_table(&rows);
        let itd3 = t.lines().nth(2).unwrap();
        assert!(
            itd3.starts_with("| itd3 | 2 | 80.0 ± 14.1 % | 20.0 ± 14.1 % |"),
            "{itd3}"
        );
        assert!(itd3.contains("| 40.0 ± 0.0 | 1000 | 10 ± 0 s |"), "{itd3}");
        assert!(t.lines().last().unwrap().contains("93.14 %"));
    }

    #[test]
    fn sections_are_replaced_in_place_or_appended() {
        let doc = "# T\n<!-- results:a:begin -->\nold\n<!-- results:a:end -->\ntail\n";
        let new = replace_section(doc, "a", "new\n");
        assert_eq!(
            new,
            "# T\n<!-- results:a:begin -->\nnew\n<!-- results:a:end -->\ntail\n"
        );
        // idempotent, and another label is appended
        assert_eq!(replace_section(&new, "a", "new\n"), new);
        let both = replace_section(&new, "b", "x\n");
        assert!(both.starts_with(&new));
        assert!(both.ends_with("<!-- results:b:begin -->\nx\n<!-- results:b:end -->\n"));
    }
}
