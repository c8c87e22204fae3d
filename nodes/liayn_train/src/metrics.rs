//! What a run shows: the metrics CSV (one row per evaluation), the log line, the learning
//! curve PNG and the progress bar.

use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

use plotters::prelude::*;

use crate::error::{io_err, Result, TrainError};

/// The CSV's columns, in order. Every column but [`TIMING_COLUMNS`] is a function of the
/// configuration and seed alone. Columns are only ever appended (a run written by an older
/// trainer resumes: its header is a prefix of this one, see [`CsvLog::open`]).
///
/// The Lipschitz diagnostics of each evaluation (`eval_*` after the timing columns; see
/// [`crate::diagnostics`]): `eval_c_validity` (mean) and `_min`, `eval_grad_d_norm_*`
/// (`||grad_{s,a} D||`), `eval_d_expert` / `eval_d_agent` (D on the demonstrations / the
/// evaluation pairs), `eval_reward_lipschitz_max` (`delta`), `eval_g_*` (G, with the forward
/// model), `eval_actor_jacobian_*` (M), `eval_h_*` (H), `eval_q_grad_norm_*`
/// (`||grad_{s,a} Q_1||`), `eval_gamma_sq_c`, `eval_premise_holds` (1/0),
/// `eval_q_lipschitz_bound` (Corollary 1 as printed) and `_corrected`, `eval_kappa_*`
/// (PURPLE's kappa at the evaluation pairs). Training: `fm_loss` (the forward model's MSE),
/// `kappa_mean` / `kappa_min` (PURPLE's kappa on the critic's rewards), `purple_sigma`
/// (`sigma_on`). The values a collapse moves (`crate::trainer::ValueProbe`):
/// `eval_reward_mean` / `eval_q1_mean` (r_phi and Q_1 at the evaluation pairs),
/// `eval_d_absorbing` / `eval_reward_absorbing` (D and r_phi at `(s_abs, 0)`),
/// `eval_q1_absorbing` / `eval_q2_absorbing` (`Q_i(s_abs, 0)`),
/// `eval_q_target_absorbing_zero` / `_policy` (`min Q'(s_abs, 0)` and
/// `min Q'(s_abs, mu'(s_abs))`), `replay_absorbing_fraction`. `actor_bc_loss`: the actor's
/// behaviour-cloning term (`actor.bc_weight`).
pub const COLUMNS: &[&str] = &[
    "iteration",
    "env_steps",
    "eval_return_mean",
    "eval_return_std",
    "eval_length_mean",
    "eval_c_validity",
    "train_return_mean",
    "train_length_mean",
    "train_episodes",
    "critic_loss",
    "q1_mean",
    "td_target_mean",
    "critic_grad_norm",
    "actor_loss",
    "actor_grad_norm",
    "composite_cos",
    "d_loss",
    "d_expert_loss",
    "d_agent_loss",
    "d_entropy",
    "d_expert_accuracy",
    "d_agent_accuracy",
    "d_expert",
    "d_agent",
    "penalty",
    "penalty_grad_norm",
    "reward_mean",
    "param_noise_std",
    "param_noise_distance",
    "wall_clock_s",
    "env_steps_per_s",
    "eval_c_validity_min",
    "eval_grad_d_norm_mean",
    "eval_grad_d_norm_max",
    "eval_d_expert",
    "eval_d_agent",
    "eval_reward_lipschitz_max",
    "eval_g_mean",
    "eval_g_p90",
    "eval_g_max",
    "eval_actor_jacobian_mean",
    "eval_actor_jacobian_max",
    "eval_h_mean",
    "eval_h_p90",
    "eval_h_max",
    "eval_q_grad_norm_mean",
    "eval_q_grad_norm_max",
    "eval_gamma_sq_c",
    "eval_premise_holds",
    "eval_q_lipschitz_bound",
    "eval_q_lipschitz_bound_corrected",
    "eval_kappa_mean",
    "eval_kappa_min",
    "fm_loss",
    "kappa_mean",
    "kappa_min",
    "purple_sigma",
    "eval_reward_mean",
    "eval_q1_mean",
    "eval_d_absorbing",
    "eval_reward_absorbing",
    "eval_q1_absorbing",
    "eval_q2_absorbing",
    "eval_q_target_absorbing_zero",
    "eval_q_target_absorbing_policy",
    "replay_absorbing_fraction",
    "actor_bc_loss",
];

/// The columns of the first format (before the diagnostics), a prefix of [`COLUMNS`].
pub const COLUMNS_V1: usize = 31;

/// The columns that depend on the machine's speed.
pub const TIMING_COLUMNS: &[&str] = &["wall_clock_s", "env_steps_per_s"];

/// Running means of the training metrics between two rows.
#[derive(Clone, Debug, Default)]
pub struct Accumulator {
    sums: Vec<(f64, u64)>,
}

impl Accumulator {
    pub fn new() -> Self {
        Accumulator {
            sums: vec![(0.0, 0); COLUMNS.len()],
        }
    }

    fn index(name: &str) -> usize {
        COLUMNS
            .iter()
            .position(|c| *c == name)
            .unwrap_or_else(|| panic!("no metrics column {name}"))
    }

    /// Adds one value to the mean of column `name`.
    pub fn add(&mut self, name: &str, value: f64) {
        let e = &mut self.sums[Self::index(name)];
        e.0 += value;
        e.1 += 1;
    }

    /// Keeps the smallest value of column `name` since the last row.
    pub fn min(&mut self, name: &str, value: f64) {
        let e = &mut self.sums[Self::index(name)];
        if e.1 == 0 || value < e.0 {
            *e = (value, 1);
        }
    }

    /// The current value of column `name` (NaN where nothing was added), without a reset.
    pub fn peek(&self, name: &str) -> f64 {
        match self.sums[Self::index(name)] {
            (_, 0) => f64::NAN,
            (s, n) => s / n as f64,
        }
    }

    /// Sets column `name` (a value that is not averaged).
    pub fn set(&mut self, name: &str, value: f64) {
        self.sums[Self::index(name)] = (value, 1);
    }

    /// The sums and counts (checkpoints).
    pub fn state(&self) -> &[(f64, u64)] {
        &self.sums
    }

    /// Restores [`Accumulator::state`]; a state of an older trainer (a prefix of the columns,
    /// at least [`COLUMNS_V1`]) gets empty new columns.
    pub fn from_state(mut sums: Vec<(f64, u64)>) -> Option<Self> {
        if sums.len() < COLUMNS_V1 || sums.len() > COLUMNS.len() {
            return None;
        }
        sums.resize(COLUMNS.len(), (0.0, 0));
        Some(Accumulator { sums })
    }

    /// The row (means; NaN where nothing was added), and a reset.
    pub fn take(&mut self) -> Vec<f64> {
        let row = self
            .sums
            .iter()
            .map(|&(s, n)| if n == 0 { f64::NAN } else { s / n as f64 })
            .collect();
        *self = Accumulator::new();
        row
    }
}

/// One CSV cell: shortest round-trip decimal, empty for NaN.
pub fn cell(x: f64) -> String {
    if x.is_nan() {
        String::new()
    } else if x.fract() == 0.0 && x.abs() < 1e15 {
        format!("{}", x as i64)
    } else {
        format!("{x:?}")
    }
}

/// The columns of a node's `eval.csv` (the learner node's): one row per evaluation.
pub const EVAL_COLUMNS: &[&str] = &[
    "iteration",
    "env_steps",
    "wall_clock_s",
    "eval_return_mean",
    "eval_return_std",
    "eval_length_mean",
    "c_validity",
    "actor_version",
];

/// The columns of the evaluator node's `eval.csv`.
pub const EVALUATOR_COLUMNS: &[&str] = &[
    "iteration",
    "env_steps",
    "eval_return_mean",
    "eval_return_std",
    "eval_length_mean",
    "actor_version",
];

/// Which rows of an existing CSV a resumed run keeps; the later ones were written after the
/// checkpoint it resumes from, by a run that was then lost.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Keep {
    /// None: a fresh file with its header.
    Nothing,
    /// The first `n` rows (the checkpoint's count); fewer is an error.
    FirstRows(u64),
    /// The rows whose first column (the iteration) is at most this; a missing file is a
    /// fresh one.
    UpToIteration(u64),
}

/// A run's CSV of fixed columns, appended a row at a time and flushed: the one writer of
/// the single process's `metrics.csv` ([`COLUMNS`]) and the nodes' `eval.csv`
/// ([`EVAL_COLUMNS`], [`EVALUATOR_COLUMNS`]).
pub struct CsvLog {
    path: PathBuf,
    file: File,
    /// Rows in the file (the header not counted).
    pub rows: u64,
}

impl CsvLog {
    /// The metrics CSV ([`COLUMNS`]): created with its header, or (resuming) with its
    /// header and first `rows` rows kept and any later ones dropped. A file of an older
    /// trainer (its header a prefix of [`COLUMNS`]) gets the new header, its rows empty
    /// cells in the new columns.
    pub fn open(path: &Path, resume_rows: Option<u64>) -> Result<Self> {
        let keep = resume_rows.map_or(Keep::Nothing, Keep::FirstRows);
        Self::open_with(path, COLUMNS, COLUMNS_V1, keep)
    }

    /// A CSV of `columns`, keeping what `keep` says of an existing file. An existing
    /// header may be a prefix of `columns` of at least `min_columns`: its rows get empty
    /// cells in the columns it lacks.
    pub fn open_with(path: &Path, columns: &[&str], min_columns: usize, keep: Keep) -> Result<Self> {
        let header = columns.join(",");
        let lines: Vec<String> = match keep {
            Keep::Nothing => Vec::new(),
            Keep::FirstRows(_) | Keep::UpToIteration(_) => match File::open(path) {
                Ok(f) => BufReader::new(f)
                    .lines()
                    .collect::<std::io::Result<_>>()
                    .map_err(io_err(path))?,
                Err(e) if e.kind() == std::io::ErrorKind::NotFound && matches!(keep, Keep::UpToIteration(_)) => {
                    Vec::new()
                }
                Err(e) => return Err(io_err(path)(e)),
            },
        };
        let kept = if lines.is_empty() {
            if let Keep::FirstRows(n @ 1..) = keep {
                return Err(bad_csv(path, format!("it is empty, the checkpoint expects {n} rows")));
            }
            Vec::new()
        } else {
            let old_cols: Vec<&str> = lines[0].split(',').collect();
            let prefix = old_cols.len() >= min_columns
                && old_cols.len() <= columns.len()
                && old_cols[..] == columns[..old_cols.len()];
            if !prefix {
                return Err(bad_csv(path, format!("its header is not {header}")));
            }
            let pad = ",".repeat(columns.len() - old_cols.len());
            let rows = &lines[1..];
            let n = match keep {
                Keep::FirstRows(n) if (rows.len() as u64) < n => {
                    return Err(bad_csv(
                        path,
                        format!("it has {} rows, the checkpoint expects {n}", rows.len()),
                    ))
                }
                Keep::FirstRows(n) => n as usize,
                Keep::UpToIteration(it) => {
                    let mut n = 0;
                    for (k, line) in rows.iter().enumerate() {
                        let first = line.split(',').next().and_then(|v| v.parse::<f64>().ok()).ok_or_else(|| {
                            bad_csv(path, format!("line {}: its iteration is not a number: {line:?}", k + 2))
                        })?;
                        if first > it as f64 {
                            break;
                        }
                        n += 1;
                    }
                    n
                }
                Keep::Nothing => 0,
            };
            rows[..n].iter().map(|l| format!("{l}{pad}")).collect()
        };
        let text: String = std::iter::once(&header).chain(&kept).map(|l| format!("{l}\n")).collect();
        std::fs::write(path, text).map_err(io_err(path))?;
        let file = OpenOptions::new()
            .append(true)
            .open(path)
            .map_err(io_err(path))?;
        Ok(CsvLog {
            path: path.to_owned(),
            file,
            rows: kept.len() as u64,
        })
    }

    pub fn write(&mut self, row: &[f64]) -> Result<()> {
        let line: Vec<String> = row.iter().map(|&x| cell(x)).collect();
        writeln!(self.file, "{}", line.join(",")).map_err(io_err(&self.path))?;
        self.file.flush().map_err(io_err(&self.path))?;
        self.rows += 1;
        Ok(())
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// A CSV a resume cannot go on with.
fn bad_csv(path: &Path, problem: String) -> TrainError {
    TrainError::Checkpoint {
        path: path.to_owned(),
        problem: format!("the CSV cannot be resumed: {problem}"),
    }
}

/// `(env_steps, eval_return_mean, eval_return_std)` of every row of a metrics CSV that has
/// an evaluation.
pub fn read_curve(path: &Path) -> Result<Vec<(f64, f64, f64)>> {
    let f = File::open(path).map_err(io_err(path))?;
    let mut lines = BufReader::new(f).lines();
    let header = lines
        .next()
        .transpose()
        .map_err(io_err(path))?
        .unwrap_or_default();
    let cols: Vec<&str> = header.split(',').collect();
    let at = |name: &str| cols.iter().position(|c| *c == name);
    let (Some(s), Some(m), Some(d)) = (
        at("env_steps"),
        at("eval_return_mean"),
        at("eval_return_std"),
    ) else {
        return Ok(Vec::new());
    };
    let mut out = Vec::new();
    for line in lines {
        let line = line.map_err(io_err(path))?;
        let v: Vec<&str> = line.split(',').collect();
        let get = |i: usize| v.get(i).and_then(|x| x.parse::<f64>().ok());
        if let (Some(s), Some(m)) = (get(s), get(m)) {
            out.push((s, m, get(d).unwrap_or(0.0)));
        }
    }
    Ok(out)
}

/// Evaluations beyond which the learning curve is drawn smoothed.
pub const SMOOTH_FROM: usize = 30;

/// Draws return against env steps into a PNG, with TrueType text (DejaVu through
/// fontconfig). Up to [`SMOOTH_FROM`] evaluations: their means, with a band of +- half a std
/// over the episodes (as the paper's plots). Beyond, the curve of many noisy evaluations would
/// be a band of noise: each evaluation's mean is drawn as it is, and over it the mean of a
/// trailing window of `n / 30` evaluations with a band of +- their std ([`smooth`]).
pub fn plot_curve(path: &Path, title: &str, curve: &[(f64, f64, f64)]) -> Result<()> {
    if curve.len() <= SMOOTH_FROM {
        let series = Series {
            label: "mean +- std/2 over the evaluation episodes".into(),
            points: curve.to_vec(),
        };
        return plot_series(path, title, "env steps", "evaluation return", &[series]);
    }
    let window = curve.len() / SMOOTH_FROM;
    let series = [
        Series {
            label: "each evaluation (mean over its episodes)".into(),
            points: curve.iter().map(|p| (p.0, p.1, 0.0)).collect(),
        },
        Series {
            label: format!("mean of the last {window} evaluations +- their std"),
            points: smooth(curve, window),
        },
    ];
    plot_series(path, title, "env steps", "evaluation return", &series)
}

/// The trailing mean of `window` points' `y` at each point (fewer at the start), with twice
/// their standard deviation as the spread (so that [`plot_series`]'s band is +- one std).
pub fn smooth(points: &[(f64, f64, f64)], window: usize) -> Vec<(f64, f64, f64)> {
    let window = window.max(1);
    (0..points.len())
        .map(|i| {
            let ys: Vec<f64> = points[(i + 1).saturating_sub(window)..=i].iter().map(|p| p.1).collect();
            let n = ys.len() as f64;
            let mean = ys.iter().sum::<f64>() / n;
            let var = ys.iter().map(|y| (y - mean).powi(2)).sum::<f64>() / n;
            (points[i].0, mean, 2.0 * var.sqrt())
        })
        .collect()
}

/// One curve of a comparison plot: `(x, y, spread)` points and its label.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64, f64)>,
}

/// The `(x, y, spread)` of every row of a CSV (a run's `metrics.csv`, or a learner's
/// `eval.csv`) where `x` and `y` are numbers; `spread` is 0 without a column for it. A
/// missing column is an error naming the columns there are.
pub fn read_series(path: &Path, x: &str, y: &str, spread: Option<&str>) -> Result<Vec<(f64, f64, f64)>> {
    let f = File::open(path).map_err(io_err(path))?;
    let mut lines = BufReader::new(f).lines();
    let header = lines.next().transpose().map_err(io_err(path))?.unwrap_or_default();
    let cols: Vec<&str> = header.split(',').collect();
    let at = |name: &str| {
        cols.iter().position(|c| *c == name).ok_or_else(|| TrainError::Plot {
            path: path.to_owned(),
            problem: format!("no column `{name}`; the columns are {}", cols.join(", ")),
        })
    };
    let (xi, yi) = (at(x)?, at(y)?);
    let si = spread.map(at).transpose()?;
    let mut out = Vec::new();
    for line in lines {
        let line = line.map_err(io_err(path))?;
        let v: Vec<&str> = line.split(',').collect();
        let get = |i: usize| v.get(i).and_then(|c| c.parse::<f64>().ok()).filter(|c| c.is_finite());
        if let (Some(a), Some(b)) = (get(xi), get(yi)) {
            out.push((a, b, si.and_then(get).unwrap_or(0.0)));
        }
    }
    Ok(out)
}

/// Runs of the same label (the seeds of one variant) merged into one curve: at each `x`
/// of the first seed that every seed reports, the mean over seeds, with a spread of twice
/// their standard deviation (so the band is mean +- std). A label with one run is left as it
/// is. A seed "reports" `x` if it has a point within a quarter of the first seed's smallest
/// step: the node suite's evaluations land a transition or two apart from seed to seed
/// (100001 and 100000), and an exact match would drop most of them.
pub fn merge_seeds(series: &[Series]) -> Vec<(Series, usize)> {
    let mut labels: Vec<&str> = Vec::new();
    for s in series {
        if !labels.contains(&s.label.as_str()) {
            labels.push(&s.label);
        }
    }
    labels
        .into_iter()
        .map(|label| {
            let runs: Vec<&Series> = series.iter().filter(|s| s.label == label).collect();
            if runs.len() == 1 {
                return (Series { label: label.to_owned(), points: runs[0].points.clone() }, 1);
            }
            let step = runs[0]
                .points
                .windows(2)
                .map(|w| w[1].0 - w[0].0)
                .filter(|d| *d > 0.0)
                .fold(f64::INFINITY, f64::min);
            let tolerance = if step.is_finite() { 0.25 * step } else { 0.0 };
            let at = |run: &Series, x: f64| {
                run.points
                    .iter()
                    .filter(|p| (p.0 - x).abs() <= tolerance)
                    .min_by(|a, b| (a.0 - x).abs().total_cmp(&(b.0 - x).abs()))
                    .map(|p| p.1)
            };
            let points = runs[0]
                .points
                .iter()
                .filter_map(|p| {
                    let ys: Option<Vec<f64>> = runs.iter().map(|r| at(r, p.0)).collect();
                    let ys = ys?;
                    let n = ys.len() as f64;
                    let mean = ys.iter().sum::<f64>() / n;
                    let var = ys.iter().map(|y| (y - mean).powi(2)).sum::<f64>() / n;
                    Some((p.0, mean, 2.0 * var.sqrt()))
                })
                .collect();
            (Series { label: format!("{label} ({} seeds)", runs.len()), points }, runs.len())
        })
        .collect()
}

/// Several curves on one chart (a band of +- half the spread around each), into a PNG. An x
/// axis of counts (env steps, up from 0) starts at 0; one of small values (a perturbation's
/// scale, say) spans them, with decimals.
pub fn plot_series(path: &Path, title: &str, x_desc: &str, y_desc: &str, series: &[Series]) -> Result<()> {
    let err = |e: String| TrainError::Plot {
        path: path.to_owned(),
        problem: e,
    };
    let all = || series.iter().flat_map(|s| s.points.iter());
    let x_max = all().map(|p| p.0).fold(1.0, f64::max);
    let x_min_seen = all().map(|p| p.0).fold(f64::INFINITY, f64::min);
    let small_values = x_max <= 100.0;
    let (x_min, x_max) = if small_values && x_min_seen < x_max {
        let pad = (x_max - x_min_seen) * 0.03;
        (x_min_seen - pad, x_max + pad)
    } else {
        (0.0, x_max)
    };
    let (lo, hi) = all().fold((f64::MAX, f64::MIN), |(l, h), p| (l.min(p.1 - 0.5 * p.2), h.max(p.1 + 0.5 * p.2)));
    let (lo, hi) = if lo > hi { (0.0, 1.0) } else { (lo, hi) };
    let pad = ((hi - lo) * 0.05).max(1e-3);
    let root = BitMapBackend::new(path, (1100, 650)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let mut chart = ChartBuilder::on(&root)
        // A long title (an experiment's, with its budget) in a smaller font, to fit.
        .caption(title, ("sans-serif", if title.chars().count() > 90 { 15 } else { 22 }))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(80)
        .build_cartesian_2d(x_min..x_max, (lo - pad)..(hi + pad))
        .map_err(|e| err(e.to_string()))?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .x_label_formatter(&|x| match *x {
            x if x >= 1e6 => format!("{:.2}M", x / 1e6),
            x if x >= 1e4 => format!("{:.0}k", x / 1e3),
            x if small_values => format!("{x:.2}"),
            x => format!("{x:.0}"),
        })
        .label_style(("sans-serif", 16))
        .draw()
        .map_err(|e| err(e.to_string()))?;
    for (k, s) in series.iter().enumerate() {
        let color = Palette99::pick(k).to_rgba();
        let band: Vec<(f64, f64)> = s
            .points
            .iter()
            .map(|p| (p.0, p.1 + 0.5 * p.2))
            .chain(s.points.iter().rev().map(|p| (p.0, p.1 - 0.5 * p.2)))
            .collect();
        chart
            .draw_series(std::iter::once(Polygon::new(band, color.mix(0.15))))
            .map_err(|e| err(e.to_string()))?;
        chart
            .draw_series(LineSeries::new(s.points.iter().map(|p| (p.0, p.1)), color.stroke_width(2)))
            .map_err(|e| err(e.to_string()))?
            .label(s.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .position(SeriesLabelPosition::LowerRight)
        .draw()
        .map_err(|e| err(e.to_string()))?;
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_long_curve_is_smoothed_by_a_trailing_window_and_still_drawn() {
        let pts = [(1.0, 2.0, 9.0), (2.0, 4.0, 9.0), (3.0, 0.0, 9.0), (4.0, 6.0, 9.0)];
        let s = smooth(&pts, 2);
        assert_eq!(s[0], (1.0, 2.0, 0.0));
        assert_eq!(s[1], (2.0, 3.0, 2.0));
        assert_eq!(s[3], (4.0, 3.0, 6.0));
        let dir = std::env::temp_dir().join(format!("liayn_smooth_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let long: Vec<(f64, f64, f64)> = (0..300).map(|i| (i as f64 * 2000.0, (i % 7) as f64 * 100.0, 5.0)).collect();
        plot_curve(&dir.join("c.png"), "long", &long).unwrap();
        assert!(std::fs::metadata(dir.join("c.png")).unwrap().len() > 1000);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn series_are_read_by_column_name_and_plotted_together() {
        let dir = std::env::temp_dir().join(format!("liayn_series_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let csv = dir.join("m.csv");
        std::fs::write(&csv, "env_steps,ret,sd\n10,1.5,0.5\n20,,1\n30,2.5,\n").unwrap();
        let s = read_series(&csv, "env_steps", "ret", Some("sd")).unwrap();
        assert_eq!(s, vec![(10.0, 1.5, 0.5), (30.0, 2.5, 0.0)]);
        let e = read_series(&csv, "env_steps", "return", None).unwrap_err().to_string();
        assert!(e.contains("no column `return`") && e.contains("env_steps, ret, sd"), "{e}");
        let png = dir.join("p.png");
        let series = [
            Series { label: "a".into(), points: s.clone() },
            Series { label: "b".into(), points: vec![(5.0, 0.0, 0.0), (25.0, 3.0, 1.0)] },
        ];
        plot_series(&png, "t", "env steps", "return", &series).unwrap();
        assert!(std::fs::metadata(&png).unwrap().len() > 1000);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn seeds_of_one_label_merge_on_their_common_steps() {
        let run = |label: &str, points: Vec<(f64, f64, f64)>| Series { label: label.into(), points };
        let merged = merge_seeds(&[
            run("GP", vec![(10.0, 1.0, 9.0), (20.0, 3.0, 9.0), (30.0, 5.0, 9.0)]),
            run("NoGP", vec![(10.0, 7.0, 0.5)]),
            run("GP", vec![(10.0, 3.0, 9.0), (20.0, 7.0, 9.0)]),
        ]);
        assert_eq!(merged.len(), 2);
        let (gp, n) = &merged[0];
        assert_eq!((gp.label.as_str(), *n), ("GP (2 seeds)", 2));
        // Mean and twice the (population) std of {1, 3} and {3, 7}; step 30 is not common.
        assert_eq!(gp.points, vec![(10.0, 2.0, 2.0), (20.0, 5.0, 4.0)]);
        let (nogp, n) = &merged[1];
        assert_eq!((nogp.label.as_str(), *n, nogp.points.clone()), ("NoGP", 1, vec![(10.0, 7.0, 0.5)]));
    }

    #[test]
    fn seeds_whose_steps_differ_by_a_transition_still_merge_at_each_evaluation() {
        let run = |points: Vec<(f64, f64, f64)>| Series { label: "suite".into(), points };
        let merged = merge_seeds(&[
            run(vec![(2000.0, 1.0, 0.0), (4001.0, 3.0, 0.0), (6000.0, 5.0, 0.0)]),
            // 4000 is nearer to 4001 than 4002; 6900 is too far from 6000 to count.
            run(vec![(2001.0, 3.0, 0.0), (4000.0, 5.0, 0.0), (4002.0, 100.0, 0.0), (6900.0, 9.0, 0.0)]),
        ]);
        assert_eq!(merged[0].0.points, vec![(2000.0, 2.0, 2.0), (4001.0, 4.0, 2.0)]);
    }

    #[test]
    fn cells_round_trip_and_nan_is_empty() {
        for x in [0.1, 1.0 / 3.0, -2.5e-9, 1e20, 12.0, -0.0] {
            assert_eq!(cell(x).parse::<f64>().unwrap(), x);
        }
        assert_eq!(cell(f64::NAN), "");
        assert_eq!(cell(12.0), "12");
    }

    #[test]
    fn a_csv_of_the_first_format_resumes_with_the_new_columns() {
        let dir = std::env::temp_dir().join(format!("liayn_train_csv_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("metrics.csv");
        let old = COLUMNS[..COLUMNS_V1].join(",");
        let row = vec!["1"; COLUMNS_V1].join(",");
        std::fs::write(&p, format!("{old}\n{row}\n{row}\n{row}\n")).unwrap();
        let mut log = CsvLog::open(&p, Some(2)).unwrap();
        log.write(&vec![2.0; COLUMNS.len()]).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 4);
        assert_eq!(lines[0], COLUMNS.join(","));
        assert!(lines[1..]
            .iter()
            .all(|l| l.split(',').count() == COLUMNS.len()));
        assert!(lines[1].ends_with(",,") && lines[3].ends_with(",2"));
        // Another header does not resume.
        std::fs::write(&p, "a,b\n1,2\n").unwrap();
        assert!(CsvLog::open(&p, Some(1)).is_err());
        // The accumulator of the first format too.
        let a = Accumulator::from_state(vec![(1.0, 1); COLUMNS_V1]).unwrap();
        assert_eq!(a.state().len(), COLUMNS.len());
        assert!(Accumulator::from_state(vec![(1.0, 1); 3]).is_none());
        assert_eq!(COLUMNS[COLUMNS_V1 - 1], "env_steps_per_s");
    }

    #[test]
    fn an_eval_csv_resumes_up_to_its_checkpoints_iteration() {
        let dir = std::env::temp_dir().join(format!("liayn_eval_csv_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("eval.csv");
        let _ = std::fs::remove_file(&p);
        // A missing file resumes as a fresh one.
        let mut log = CsvLog::open_with(&p, EVAL_COLUMNS, EVAL_COLUMNS.len(), Keep::UpToIteration(20)).unwrap();
        for it in [10.0, 20.0, 30.0] {
            log.write(&[it, it * 2.0, 1.5, -3.25, 0.5, 100.0, f64::NAN, 7.0]).unwrap();
        }
        assert_eq!(log.rows, 3);
        let text = std::fs::read_to_string(&p).unwrap();
        assert_eq!(text.lines().nth(1), Some("10,20,1.5,-3.25,0.5,100,,7"));
        // Iteration 30 came after the checkpoint at 20: dropped.
        let log = CsvLog::open_with(&p, EVAL_COLUMNS, EVAL_COLUMNS.len(), Keep::UpToIteration(20)).unwrap();
        assert_eq!(log.rows, 2);
        assert_eq!(read_curve(&p).unwrap(), vec![(20.0, -3.25, 0.5), (40.0, -3.25, 0.5)]);
        // A fresh run starts a fresh file; another file's header is refused.
        assert_eq!(CsvLog::open_with(&p, EVAL_COLUMNS, 8, Keep::Nothing).unwrap().rows, 0);
        std::fs::write(&p, "a,b\n1,2\n").unwrap();
        let e = CsvLog::open_with(&p, EVAL_COLUMNS, 8, Keep::UpToIteration(5)).err().unwrap().to_string();
        assert!(e.contains("header"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn accumulator_min_and_peek() {
        let mut a = Accumulator::new();
        assert!(a.peek("kappa_min").is_nan());
        for k in [0.9, 0.75, 0.8] {
            a.min("kappa_min", k);
            a.add("kappa_mean", k);
        }
        assert_eq!(a.peek("kappa_min"), 0.75);
        assert!((a.peek("kappa_mean") - 0.8166666666666667).abs() < 1e-12);
        let row = a.take();
        assert_eq!(row[Accumulator::index("kappa_min")], 0.75);
    }

    #[test]
    fn accumulator_means_and_resets() {
        let mut a = Accumulator::new();
        a.add("critic_loss", 1.0);
        a.add("critic_loss", 2.0);
        a.set("iteration", 7.0);
        let row = a.take();
        assert_eq!(row[Accumulator::index("critic_loss")], 1.5);
        assert_eq!(row[0], 7.0);
        assert!(row[Accumulator::index("d_loss")].is_nan());
        assert!(a.take()[0].is_nan());
    }
}
