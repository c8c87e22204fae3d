//! `liayn plot`: runs side by side, one PNG and a markdown table, from their CSVs (a
//! trainer's `metrics.csv` or a learner's `eval.csv`).
//!
//! ```text
//! liayn plot -o fig.png runs/sam_idp:SAM runs/nogp_idp:NoGP               # return vs env steps
//! liayn plot -o c.png --y eval_c_validity --spread "" runs/a:WGAN-GP runs/b:DRAGAN
//! liayn plot -o fig.png runs/gp_s0:GP runs/gp_s1:GP runs/nogp_s0:NoGP      # GP: two seeds, mean +- std
//! ```

use std::path::{Path, PathBuf};

use anyhow::Context;
use liayn_train::metrics::{merge_seeds, plot_series, read_series, Series};

#[derive(clap::Args)]
pub struct Args {
    /// RUN[:LABEL]: a run directory (its metrics.csv, else eval.csv) or a CSV file; runs
    /// given the same label are seeds of one variant, drawn as their mean +- std.
    #[arg(required = true)]
    runs: Vec<String>,
    /// The PNG to write.
    #[arg(short, long)]
    output: PathBuf,
    /// The column on the x axis.
    #[arg(long, default_value = "env_steps")]
    x: String,
    /// The column on the y axis.
    #[arg(long, default_value = "eval_return_mean")]
    y: String,
    /// The column of the band's width (empty: none).
    #[arg(long, default_value = "eval_return_std")]
    spread: String,
    /// Leave out the points beyond this x (a run that went on past the figure's budget).
    #[arg(long)]
    until: Option<f64>,
    /// The chart's title.
    #[arg(long, default_value = "")]
    title: String,
}

fn csv_of(run: &Path) -> PathBuf {
    if run.is_file() {
        return run.to_owned();
    }
    let metrics = run.join("metrics.csv");
    if metrics.is_file() {
        metrics
    } else {
        run.join("eval.csv")
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let spread = (!args.spread.is_empty()).then_some(args.spread.as_str());
    let mut series = Vec::new();
    for spec in &args.runs {
        let (path, label) = match spec.rsplit_once(':') {
            Some((p, l)) if !l.is_empty() => (p, l.to_owned()),
            _ => (spec.as_str(), spec.clone()),
        };
        let csv = csv_of(Path::new(path));
        let mut points = read_series(&csv, &args.x, &args.y, spread)
            .with_context(|| format!("reading {}", csv.display()))?;
        if let Some(until) = args.until {
            points.retain(|p| p.0 <= until);
        }
        series.push(Series { label, points });
    }
    let title = if args.title.is_empty() { format!("{} against {}", args.y, args.x) } else { args.title.clone() };
    // Runs given the same label are the seeds of one variant: one curve, mean +- std.
    let merged = merge_seeds(&series);
    let curves: Vec<Series> = merged.iter().map(|(s, _)| Series { label: s.label.clone(), points: s.points.clone() }).collect();
    plot_series(&args.output, &title, &args.x, &args.y, &curves)?;
    // The table: per variant the last value, the mean of the last five (an evaluation is
    // noisy), the mean over the run, and the best value and where it was.
    println!(
        "| run | seeds | points | last {x} | last {y} | {y}, mean of last 5 | {y}, mean over run | best {y} | at {x} |",
        x = args.x,
        y = args.y
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for (s, seeds) in &merged {
        let ys: Vec<f64> = s.points.iter().map(|p| p.1).collect();
        let mean = |v: &[f64]| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
        let last = s.points.last();
        let best = s.points.iter().max_by(|a, b| a.1.total_cmp(&b.1));
        let f = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{v:.3}"));
        println!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            s.label,
            seeds,
            s.points.len(),
            last.map_or("-".to_owned(), |p| format!("{:.0}", p.0)),
            f(last.map(|p| p.1)),
            f(mean(&ys[ys.len().saturating_sub(5)..])),
            f(mean(&ys)),
            f(best.map(|p| p.1)),
            best.map_or("-".to_owned(), |p| format!("{:.0}", p.0)),
        );
    }
    eprintln!("wrote {}", args.output.display());
    Ok(())
}
