//! `liayn evaluate`: how much of its return a policy keeps under model error. The
//! trainer's evaluation protocol on the nominal model, then with one quantity perturbed at
//! a time (`liayn_train::robustness`); a markdown table, a CSV and a plot per quantity.
//!
//! ```text
//! liayn evaluate runs/go2/checkpoints/latest:nominal runs/go2_dr/checkpoints/latest:randomised \
//!     --perturb mass=0.8:1.2:5 --perturb friction=0.7:1.3:4 --perturb latency=0:2 -o runs/go2_gap
//! ```

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use liayn_train::metrics::{plot_series, Series};
use liayn_train::policy::Policy;
use liayn_train::robustness::{sweep, Perturbation, SweepRow};

#[derive(clap::Args)]
pub struct Args {
    /// POLICY[:LABEL]: an exported policy (its file or folder) or a checkpoint (or a run
    /// directory, its latest checkpoint); several are compared on the same episodes.
    #[arg(required = true)]
    policies: Vec<String>,
    /// The task to evaluate on (a built-in env or a task file); default: the first policy's.
    #[arg(long)]
    task: Option<String>,
    /// NAME=VALUES, repeatable: mass=0.8:1.2:5 (5 values), friction=0.7,1.0,1.3 (a list),
    /// latency=0:2 (whole steps); names: mass, friction, damping, armature, gain, latency, obs_noise.
    #[arg(long = "perturb", required = true)]
    perturbations: Vec<Perturbation>,
    /// Episodes per value (the same seeded episodes for every value and policy).
    #[arg(long, default_value_t = 10)]
    episodes: usize,
    /// The evaluation protocol's seed (episode j starts as the trainer's evaluation 0, episode j).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The return that counts as keeping nothing (doing nothing's: the robot holding still
    /// on a reach whose return is minus a distance); the share kept is `(R - floor) /
    /// (nominal - floor)`.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    floor: f64,
    /// A folder for robustness.csv and return_vs_<name>.png (made; an existing robustness.csv is
    /// not overwritten).
    #[arg(short, long)]
    output: PathBuf,
    /// Evaluate a policy trained on another task whose sizes agree (with a warning).
    #[arg(long)]
    force: bool,
}

struct Evaluated {
    source: String,
    label: String,
    nominal: SweepRow,
    rows: Vec<SweepRow>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let csv = args.output.join("robustness.csv");
    anyhow::ensure!(
        !csv.exists(),
        "{} exists: remove it or give another --output; a measurement is not overwritten",
        csv.display()
    );
    let mut results = Vec::new();
    let mut task = args.task.clone();
    for spec in &args.policies {
        let (source, label) = match spec.rsplit_once(':') {
            Some((p, l)) if !l.is_empty() && !l.contains('/') => (p.to_string(), l.to_string()),
            _ => (spec.clone(), spec.clone()),
        };
        let policy = Policy::load(Path::new(&source)).with_context(|| format!("policy {source}"))?;
        let task_name = task.get_or_insert_with(|| policy.env.clone()).clone();
        let handle = liayn_env::TaskHandle::open(&task_name)?;
        check_task(&policy, &source, handle.spec(), args.force)?;
        let mut env = liayn_env::Env::with_task(&handle, args.seed)?;
        let started = std::time::Instant::now();
        let (nominal, rows) = sweep(&policy, &mut env, &args.perturbations, args.episodes, args.seed, args.floor)?;
        eprintln!(
            "evaluate: {label}: {} values x {} episodes in {:.1} s",
            rows.len() + 1,
            args.episodes,
            started.elapsed().as_secs_f64()
        );
        results.push(Evaluated {
            source,
            label,
            nominal,
            rows,
        });
    }
    std::fs::create_dir_all(&args.output).with_context(|| format!("making {}", args.output.display()))?;
    write_csv(&csv, &results)?;
    let task = task.expect("at least one policy");
    for p in &args.perturbations {
        let name = p.quantity.name();
        let series: Vec<Series> = results
            .iter()
            .map(|r| Series {
                label: r.label.clone(),
                points: r
                    .rows
                    .iter()
                    .filter(|row| row.quantity == p.quantity)
                    .map(|row| (row.value, row.return_mean, row.return_std))
                    .collect(),
            })
            .collect();
        let png = args.output.join(format!("return_vs_{name}.png"));
        let title = format!("{task}: return against {name} ({} episodes each, mean +- std)", args.episodes);
        plot_series(&png, &title, name, "return", &series)?;
    }
    print!("{}", table(&results));
    eprintln!("evaluate: wrote {} and a plot per perturbation", csv.display());
    Ok(())
}

/// The policy must be for this task: equal sizes, and the same task unless forced.
fn check_task(policy: &Policy, source: &str, task: &liayn_env::EnvSpec, force: bool) -> anyhow::Result<()> {
    if let Some(what) = policy.mismatch_with(source, task).map_err(anyhow::Error::msg)? {
        anyhow::ensure!(force, "{what}; refused (--force evaluates it anyway)");
        eprintln!("evaluate: WARN {what}; evaluating it because of --force");
    }
    Ok(())
}

fn write_csv(path: &Path, results: &[Evaluated]) -> anyhow::Result<()> {
    let mut text = String::from("policy,label,quantity,value,return_mean,return_std,length_mean,kept\n");
    for r in results {
        let nominal = std::iter::once(("nominal", &r.nominal));
        let rows = r.rows.iter().map(|row| (row.quantity.name(), row));
        for (quantity, row) in nominal.chain(rows) {
            let _ = writeln!(
                text,
                "{},{},{quantity},{},{},{},{},{}",
                r.source, r.label, row.value, row.return_mean, row.return_std, row.length_mean, row.kept
            );
        }
    }
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

/// One row per perturbed value, a column per policy: `return (share of its nominal)`.
fn table(results: &[Evaluated]) -> String {
    let mut text = String::from("| perturbation |");
    for r in results {
        let _ = write!(text, " {} |", r.label);
    }
    text.push_str("\n|---|");
    text.push_str(&"---|".repeat(results.len()));
    text.push_str("\n| nominal |");
    for r in results {
        let _ = write!(text, " {:.1} +- {:.1} |", r.nominal.return_mean, r.nominal.return_std);
    }
    text.push('\n');
    for (k, row) in results[0].rows.iter().enumerate() {
        let _ = write!(text, "| {} {} |", row.quantity.name(), row.value);
        for r in results {
            let cell = &r.rows[k];
            let _ = write!(text, " {:.1} ({:.2}) |", cell.return_mean, cell.kept);
        }
        text.push('\n');
    }
    text
}
