//! `liayn plot`: runs side by side, one PNG and a markdown table, from their CSVs (a
//! trainer's `metrics.csv` or a learner's `eval.csv`).
//!
//! ```text
//! liayn plot -o fig.png runs/sam_idp:SAM runs/nogp_idp:NoGP               # return vs env steps
//! liayn plot -o c.png --y eval_c_validity --spread "" runs/a:WGAN-GP runs/b:DRAGAN
//! ```

use std::path::{Path, PathBuf};

use anyhow::Context;
use liayn_train::metrics::{plot_series, read_series, Series};

#[derive(clap::Args)]
pub struct Args {
    /// RUN[:LABEL]: a run directory (its metrics.csv, else eval.csv) or a CSV file.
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
        let points = read_series(&csv, &args.x, &args.y, spread)
            .with_context(|| format!("reading {}", csv.display()))?;
        series.push(Series { label, points });
    }
    let title = if args.title.is_empty() { format!("{} against {}", args.y, args.x) } else { args.title.clone() };
    plot_series(&args.output, &title, &args.x, &args.y, &series)?;
    // The table: each run's last and best value, and where.
    println!("| run | points | last {x} | last {y} | best {y} | at {x} |", x = args.x, y = args.y);
    println!("|---|---|---|---|---|---|");
    for s in &series {
        let last = s.points.last();
        let best = s.points.iter().max_by(|a, b| a.1.total_cmp(&b.1));
        let f = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{v:.1}"));
        println!(
            "| {} | {} | {} | {} | {} | {} |",
            s.label,
            s.points.len(),
            f(last.map(|p| p.0)),
            f(last.map(|p| p.1)),
            f(best.map(|p| p.1)),
            f(best.map(|p| p.0))
        );
    }
    eprintln!("wrote {}", args.output.display());
    Ok(())
}
