//! `liayn card`: the benchmark card, rebuilt from the evaluation CSVs of its runs.
//!
//! ```text
//! liayn card import runs/card/hopper/seed0 --env Hopper --seed 0     # -> docs/results/card/Hopper/seed0.csv
//! liayn card build                                                  # -> docs/results/card.md
//! ```
//!
//! The card's setup (per environment: the expert's return, the budget, the seeds asked
//! for) is `docs/results/card/card.yaml`; each run's evaluations are
//! `docs/results/card/<ENV>/seed<k>.csv` (`env_steps,wall_clock_s,eval_return_mean,
//! eval_c_validity`), and a second topology of the same env (the node suite, say) is
//! `<ENV>/<variant>/seed<k>.csv`. Each run is read up to its budget (evaluations after it
//! are left out). Per environment and variant, over its seeds:
//! - env steps and wall clock to the first evaluation at 90% of the expert's return (median
//!   and range over the seeds that got there, and how many did);
//! - the mean of the last 5 evaluations per seed, and as a fraction of the expert's;
//! - collapses: after the first evaluation at 90%, a stretch of at least 10k env steps (from
//!   its first to its last evaluation) in which every evaluation is below 50% of the expert's
//!   return; those that start in the second half of the budget are counted apart;
//! - the soft C-validity indicator, mean of the last 5 evaluations.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use serde::Deserialize;

/// The columns a card CSV holds, in order.
pub const CARD_COLUMNS: [&str; 4] = ["env_steps", "wall_clock_s", "eval_return_mean", "eval_c_validity"];
/// A collapse lasts at least this many env steps.
pub const COLLAPSE_MIN_STEPS: f64 = 10_000.0;

#[derive(clap::Subcommand)]
pub enum Command {
    /// Copy a run's evaluations (its metrics.csv, else eval.csv) into the card's CSV for
    /// ENV and SEED.
    Import {
        /// The run directory.
        run: PathBuf,
        #[arg(long)]
        env: String,
        #[arg(long)]
        seed: u64,
        /// A second topology of the same env (e.g. `node_suite`): its own sub-folder.
        #[arg(long)]
        variant: Option<String>,
        /// The card's folder.
        #[arg(long, default_value = "docs/results/card")]
        dir: PathBuf,
    },
    /// Rebuild the card (markdown) from the CSVs.
    Build {
        /// The card's folder.
        #[arg(long, default_value = "docs/results/card")]
        dir: PathBuf,
        /// The markdown to write.
        #[arg(short, long, default_value = "docs/results/card.md")]
        output: PathBuf,
    },
}

/// `card.yaml`.
#[derive(Debug, Deserialize)]
pub struct CardSetup {
    /// What the card's runs are: shown under the title.
    pub protocol: String,
    /// The other methods' budgets, shown beside the card.
    #[serde(default)]
    pub anchors: Vec<String>,
    /// In the card's order.
    pub envs: Vec<EnvSetup>,
}

#[derive(Debug, Deserialize)]
pub struct EnvSetup {
    /// The environment (`liayn envs`), also the folder of its CSVs.
    pub env: String,
    /// The expert's return: the mean of the demonstrations the runs imitate.
    pub expert_return: f64,
    /// Env steps of each run.
    pub budget: f64,
    /// Seeds the card asks for.
    pub seeds: usize,
    /// Seeds asked of a second topology (its folder name, e.g. `node_suite`), where it
    /// asks fewer or more than `seeds`.
    #[serde(default)]
    pub variant_seeds: std::collections::BTreeMap<String, usize>,
    /// Env steps of each run of a second topology, where it differs from `budget` (the
    /// online runs on a robot: 20 minutes of its time).
    #[serde(default)]
    pub variant_budgets: std::collections::BTreeMap<String, f64>,
}

/// One evaluation row of a card CSV.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Eval {
    pub env_steps: f64,
    pub wall_clock_s: f64,
    pub ret: f64,
    pub c_validity: f64,
}

/// What one seed's run shows.
#[derive(Clone, Debug, PartialEq)]
pub struct SeedResult {
    pub seed: u64,
    pub last_env_steps: f64,
    /// `(env steps, wall clock s)` of the first evaluation at 90% of the expert.
    pub first_90: Option<(f64, f64)>,
    pub last5_mean: f64,
    /// `(start env steps, end env steps)` of each collapse.
    pub collapses: Vec<(f64, f64)>,
    pub c_validity_last5: f64,
}

pub fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Import { run, env, seed, variant, dir } => {
            let csv = if run.join("metrics.csv").is_file() { run.join("metrics.csv") } else { run.join("eval.csv") };
            let rows = read_columns(&csv, &CARD_COLUMNS[..3], &CARD_COLUMNS[3..])?;
            let mut folder = dir.join(&env);
            if let Some(v) = &variant {
                folder = folder.join(v);
            }
            std::fs::create_dir_all(&folder).with_context(|| format!("creating {}", folder.display()))?;
            let out = folder.join(format!("seed{seed}.csv"));
            std::fs::write(&out, to_csv(&rows)).with_context(|| format!("writing {}", out.display()))?;
            eprintln!("{}: {} evaluations from {}", out.display(), rows.len(), csv.display());
            Ok(())
        }
        Command::Build { dir, output } => {
            let setup_path = dir.join("card.yaml");
            let text = std::fs::read_to_string(&setup_path).with_context(|| format!("reading {}", setup_path.display()))?;
            let setup: CardSetup =
                serde_yaml_ng::from_str(&text).with_context(|| format!("parsing {}", setup_path.display()))?;
            let md = build(&setup, &dir)?;
            std::fs::write(&output, md).with_context(|| format!("writing {}", output.display()))?;
            eprintln!("wrote {}", output.display());
            Ok(())
        }
    }
}

/// The rows of `names` (required) and `optional` columns (NaN when absent) of a CSV whose
/// `names[0]` and `names[2]` cells are numbers. An optional `eval_x` is also found as `x`,
/// the name the node suite's `eval.csv` gives it (`c_validity`).
fn read_columns(path: &Path, names: &[&str], optional: &[&str]) -> anyhow::Result<Vec<Eval>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let at = |name: &str| header.iter().position(|c| *c == name);
    let mut idx = Vec::new();
    for n in names {
        match at(n) {
            Some(i) => idx.push(Some(i)),
            None => bail!("{}: no column `{n}`; it has {}", path.display(), header.join(", ")),
        }
    }
    idx.extend(optional.iter().map(|n| at(n).or_else(|| n.strip_prefix("eval_").and_then(at))));
    let mut rows = Vec::new();
    for (k, line) in lines.enumerate() {
        let cells: Vec<&str> = line.split(',').collect();
        let get = |i: Option<usize>| {
            i.and_then(|i| cells.get(i)).and_then(|c| c.parse::<f64>().ok()).unwrap_or(f64::NAN)
        };
        let v: Vec<f64> = idx.iter().map(|&i| get(i)).collect();
        if !(v[0].is_finite() && v[2].is_finite()) {
            bail!("{}: row {} has no env_steps or eval_return_mean", path.display(), k + 2);
        }
        rows.push(Eval { env_steps: v[0], wall_clock_s: v[1], ret: v[2], c_validity: v[3] });
    }
    Ok(rows)
}

fn to_csv(rows: &[Eval]) -> String {
    let mut s = CARD_COLUMNS.join(",") + "\n";
    for r in rows {
        let cell = |x: f64| if x.is_finite() { format!("{x}") } else { String::new() };
        let _ = writeln!(s, "{},{},{},{}", cell(r.env_steps), cell(r.wall_clock_s), cell(r.ret), cell(r.c_validity));
    }
    s
}

fn mean(v: &[f64]) -> f64 {
    let v: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// A run's evaluations up to the card's budget: a seed that ran on past it (before the
/// budget was lowered, say) is judged on the same span as the others. A last evaluation a
/// few steps past it still counts (the online robot's run ends at 150001 of 150000).
pub fn up_to_budget(mut evals: Vec<Eval>, budget: f64) -> Vec<Eval> {
    evals.retain(|e| e.env_steps <= budget * 1.001);
    evals
}

/// The statistics of one seed's evaluations (see the module docs).
pub fn seed_result(seed: u64, evals: &[Eval], expert: f64) -> SeedResult {
    let first = evals.iter().position(|e| e.ret >= 0.9 * expert);
    let mut collapses = Vec::new();
    if let Some(f) = first {
        let mut start: Option<usize> = None;
        for i in f..=evals.len() {
            let low = i < evals.len() && evals[i].ret < 0.5 * expert;
            match (low, start) {
                (true, None) => start = Some(i),
                (false, Some(s)) => {
                    let (a, b) = (evals[s].env_steps, evals[i - 1].env_steps);
                    if b - a >= COLLAPSE_MIN_STEPS {
                        collapses.push((a, b));
                    }
                    start = None;
                }
                _ => {}
            }
        }
    }
    let tail = &evals[evals.len().saturating_sub(5)..];
    SeedResult {
        seed,
        last_env_steps: evals.last().map_or(0.0, |e| e.env_steps),
        first_90: first.map(|i| (evals[i].env_steps, evals[i].wall_clock_s)),
        last5_mean: mean(&tail.iter().map(|e| e.ret).collect::<Vec<_>>()),
        collapses,
        c_validity_last5: mean(&tail.iter().map(|e| e.c_validity).collect::<Vec<_>>()),
    }
}

fn median_range(mut v: Vec<f64>) -> Option<(f64, f64, f64)> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let med = if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) };
    Some((med, v[0], v[n - 1]))
}

/// `k` as 123k.
fn ksteps(x: f64) -> String {
    format!("{:.0}k", x / 1000.0)
}

fn minutes(s: f64) -> String {
    if s.is_finite() && s < 60.0 {
        // On-policy GAIL gets there in seconds on this machine.
        format!("{s:.0} s")
    } else if s.is_finite() {
        format!("{:.0} min", s / 60.0)
    } else {
        "-".into()
    }
}

/// The seeds of one folder: `seed<k>.csv`, in seed order.
fn seeds_in(folder: &Path) -> anyhow::Result<Vec<(u64, PathBuf)>> {
    let mut out = Vec::new();
    if !folder.is_dir() {
        return Ok(out);
    }
    for entry in std::fs::read_dir(folder).with_context(|| format!("listing {}", folder.display()))? {
        let p = entry?.path();
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or_default().to_owned();
        if let Some(k) = name.strip_prefix("seed").and_then(|n| n.strip_suffix(".csv")) {
            if let Ok(k) = k.parse::<u64>() {
                out.push((k, p));
            }
        }
    }
    out.sort();
    Ok(out)
}

/// The card's markdown.
pub fn build(setup: &CardSetup, dir: &Path) -> anyhow::Result<String> {
    let mut md = String::new();
    let _ = writeln!(md, "# Benchmark card\n");
    let _ = writeln!(md, "{}\n", setup.protocol.trim());
    let _ = writeln!(
        md,
        "Rebuilt by `liayn card build` from the CSVs under `{}` (one per run). A collapse: after the first \
         evaluation at 90% of the expert's return, a stretch of at least {}k env steps in which every \
         evaluation is below 50% of it. Times are wall clock on this project's 2-core machine, usually \
         with two runs sharing it. A fixed seed's numbers repeat to the bit with the same build on the \
         same kind of CPU. InvertedDoublePendulum seed 0's first evaluation, 124.72 here, is 140.27 when \
         its own commit (e155e4d) is built and run on the project's machine of 2026-12-24 (AMD EPYC, \
         AVX2 + FMA), as it is from main: the host of the earlier runs differed in a way nobody \
         recorded (the SIMD paths chosen at run time are the likely cause). Since then a run \
         directory's `hosts.log` names its host.\n",
        dir.display(),
        COLLAPSE_MIN_STEPS / 1000.0
    );
    let _ = writeln!(
        md,
        "| env | topology | expert | seeds run of asked | reached 90% | env steps to 90%: median (range) | wall clock to 90%: median (range) | mean of last 5, per seed | mean of last 5 / expert | collapses (in 2nd half) | C-validity, last 5 |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|");
    let mut details = String::new();
    for s in &setup.envs {
        let env = &s.env;
        let mut variants = vec![("single process".to_owned(), dir.join(env))];
        if let Ok(rd) = std::fs::read_dir(dir.join(env)) {
            let mut subs: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.is_dir()).collect();
            subs.sort();
            variants.extend(subs.into_iter().map(|p| (p.file_name().unwrap().to_string_lossy().replace('_', " "), p)));
        }
        for (variant, folder) in variants {
            let name = folder.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            let (asked, budget) = if variant == "single process" {
                (s.seeds, s.budget)
            } else {
                (
                    s.variant_seeds.get(&name).copied().unwrap_or(s.seeds),
                    s.variant_budgets.get(&name).copied().unwrap_or(s.budget),
                )
            };
            let seeds = seeds_in(&folder)?;
            if seeds.is_empty() && variant != "single process" {
                continue;
            }
            let results: Vec<SeedResult> = seeds
                .iter()
                .map(|(k, p)| {
                    read_columns(p, &CARD_COLUMNS[..3], &CARD_COLUMNS[3..])
                        .map(|e| seed_result(*k, &up_to_budget(e, budget), s.expert_return))
                })
                .collect::<anyhow::Result<_>>()?;
            let reached: Vec<&SeedResult> = results.iter().filter(|r| r.first_90.is_some()).collect();
            let steps = median_range(reached.iter().map(|r| r.first_90.unwrap().0).collect());
            let wall = median_range(reached.iter().map(|r| r.first_90.unwrap().1).collect());
            let fmt_range = |m: Option<(f64, f64, f64)>, f: &dyn Fn(f64) -> String| {
                m.map_or("-".to_owned(), |(a, b, c)| format!("{} ({}-{})", f(a), f(b), f(c)))
            };
            let last5: Vec<String> = results.iter().map(|r| format!("{:.0}", r.last5_mean)).collect();
            let frac = mean(&results.iter().map(|r| r.last5_mean / s.expert_return).collect::<Vec<_>>());
            let collapses: usize = results.iter().map(|r| r.collapses.len()).sum();
            let late: usize =
                results.iter().map(|r| r.collapses.iter().filter(|c| c.0 >= 0.5 * budget).count()).sum();
            let short = results.iter().filter(|r| r.last_env_steps < 0.98 * budget).count();
            let _ = writeln!(
                md,
                "| {env} | {variant} | {:.0} | {} of {}{} | {}/{} | {} | {} | {} | {} | {} ({}) | {} |",
                s.expert_return,
                results.len(),
                asked,
                if short > 0 { format!(" ({short} not yet at {})", ksteps(budget)) } else { String::new() },
                reached.len(),
                results.len(),
                fmt_range(steps, &ksteps),
                fmt_range(wall, &minutes),
                if last5.is_empty() { "-".into() } else { last5.join(", ") },
                if frac.is_finite() { format!("{:.2}", frac) } else { "-".into() },
                collapses,
                late,
                {
                    // None for a method without a discriminator (behaviour cloning).
                    let c = mean(&results.iter().map(|r| r.c_validity_last5).collect::<Vec<_>>());
                    if c.is_finite() { format!("{c:.3}") } else { "-".into() }
                },
            );
            for r in &results {
                let _ = writeln!(
                    details,
                    "| {env} | {variant} | {} | {} | {} | {:.0} | {} |",
                    r.seed,
                    ksteps(r.last_env_steps),
                    r.first_90.map_or("never".to_owned(), |(a, w)| format!("{} ({})", ksteps(a), minutes(w))),
                    r.last5_mean,
                    if r.collapses.is_empty() {
                        "none".to_owned()
                    } else {
                        r.collapses.iter().map(|(a, b)| format!("{}-{}", ksteps(*a), ksteps(*b))).collect::<Vec<_>>().join(", ")
                    },
                );
            }
        }
    }
    let curves: Vec<&EnvSetup> = setup.envs.iter().filter(|s| dir.join(format!("{}.png", s.env)).is_file()).collect();
    if !curves.is_empty() {
        let _ = writeln!(md, "\n## Learning curves (every seed)\n");
        for s in curves {
            let rel = dir.file_name().map_or(String::new(), |d| d.to_string_lossy().into_owned());
            let _ = writeln!(md, "![{}]({rel}/{}.png)\n", s.env, s.env);
        }
    }
    let _ = writeln!(md, "\n## Per seed\n");
    let _ = writeln!(md, "| env | topology | seed | env steps read (to the budget) | first at 90% (wall clock) | mean of last 5 | collapses |");
    let _ = writeln!(md, "|---|---|---|---|---|---|---|");
    md.push_str(&details);
    if !setup.anchors.is_empty() {
        let _ = writeln!(md, "\n## Anchors\n");
        for a in &setup.anchors {
            let _ = writeln!(md, "- {}", a.trim());
        }
    }
    Ok(md)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn evals(returns: &[f64]) -> Vec<Eval> {
        returns
            .iter()
            .enumerate()
            .map(|(i, &r)| Eval { env_steps: 2000.0 * (i + 1) as f64, wall_clock_s: 10.0 * (i + 1) as f64, ret: r, c_validity: 1.0 })
            .collect()
    }

    #[test]
    fn first_90_last5_and_collapses_follow_the_definitions() {
        // 90% of 100 at the 3rd evaluation (6k); then 6 evaluations below 50 (14k-24k: a
        // 10k stretch, a collapse), back up, then 5 below 50 (8k: too short).
        let mut r = vec![10.0, 50.0, 95.0, 99.0, 80.0];
        r.extend([3.0; 6]);
        r.extend([92.0, 93.0]);
        r.extend([4.0; 5]);
        r.extend([90.0, 91.0, 92.0, 93.0, 94.0]);
        let s = seed_result(0, &evals(&r), 100.0);
        assert_eq!(s.first_90, Some((6000.0, 30.0)));
        assert_eq!(s.collapses, vec![(12000.0, 22000.0)]);
        assert!((s.last5_mean - 92.0).abs() < 1e-12);
        // Low before ever reaching 90% is no collapse; a collapse running to the end counts.
        let mut r2 = vec![1.0; 8];
        r2.extend([95.0]);
        r2.extend([2.0; 7]);
        let s2 = seed_result(1, &evals(&r2), 100.0);
        assert_eq!(s2.collapses, vec![(20000.0, 32000.0)]);
        assert_eq!(seed_result(2, &evals(&[1.0; 20]), 100.0).first_90, None);
    }

    #[test]
    fn import_keeps_the_card_columns_and_build_reads_them_back() {
        let dir = std::env::temp_dir().join(format!("liayn_card_{}", std::process::id()));
        let rd = dir.join("run");
        std::fs::create_dir_all(&rd).unwrap();
        std::fs::write(
            rd.join("metrics.csv"),
            "iteration,env_steps,eval_return_mean,wall_clock_s,eval_c_validity\n1,2000,50,10,0.9\n2,4000,95,20,\n",
        )
        .unwrap();
        let card = dir.join("card");
        run_import(&rd, &card);
        let back = std::fs::read_to_string(card.join("Hopper/seed3.csv")).unwrap();
        assert_eq!(back, "env_steps,wall_clock_s,eval_return_mean,eval_c_validity\n2000,10,50,0.9\n4000,20,95,\n");
        let setup: CardSetup = serde_yaml_ng::from_str(
            "protocol: test\nenvs:\n  - {env: Hopper, expert_return: 100.0, budget: 4000, seeds: 5}\n",
        )
        .unwrap();
        let md = build(&setup, &card).unwrap();
        assert!(md.contains("| Hopper | single process | 100 | 1 of 5 | 1/1 | 4k (4k-4k) |"), "{md}");
        // A budget lowered below a run's end: the card reads the run up to it (here the
        // evaluation at 2k alone: 90% never reached, last 5 = 50).
        let lowered: CardSetup = serde_yaml_ng::from_str(
            "protocol: test\nenvs:\n  - {env: Hopper, expert_return: 100.0, budget: 2000, seeds: 5}\n",
        )
        .unwrap();
        let md = build(&lowered, &card).unwrap();
        assert!(md.contains("| Hopper | single process | 100 | 1 of 5 | 0/1 | - | - | 50 |"), "{md}");
        // The node suite's eval.csv names the indicator `c_validity`.
        let suite = dir.join("suite");
        std::fs::create_dir_all(&suite).unwrap();
        std::fs::write(
            suite.join("eval.csv"),
            "iteration,env_steps,wall_clock_s,eval_return_mean,eval_return_std,eval_length_mean,c_validity,actor_version\n1000,2000,12.8,159.9,285.0,142.9,0.998,101\n",
        )
        .unwrap();
        run(Command::Import { run: suite, env: "Hopper".into(), seed: 0, variant: Some("node_suite".into()), dir: card.clone() })
            .unwrap();
        let back = std::fs::read_to_string(card.join("Hopper/node_suite/seed0.csv")).unwrap();
        assert_eq!(back, "env_steps,wall_clock_s,eval_return_mean,eval_c_validity\n2000,12.8,159.9,0.998\n");
        // The node suite asks its own number of seeds where the card names one, else the env's.
        let md = build(&setup, &card).unwrap();
        assert!(md.contains("| Hopper | node suite | 100 | 1 of 5 (1 not yet at 4k) |"), "{md}");
        let setup: CardSetup = serde_yaml_ng::from_str(
            "protocol: test\nenvs:\n  - {env: Hopper, expert_return: 100.0, budget: 4000, seeds: 5, variant_seeds: {node_suite: 3}}\n",
        )
        .unwrap();
        let md = build(&setup, &card).unwrap();
        assert!(md.contains("| Hopper | single process | 100 | 1 of 5 |"), "{md}");
        assert!(md.contains("| Hopper | node suite | 100 | 1 of 3 (1 not yet at 4k) |"), "{md}");
        // A CSV without the returns is refused with its columns named.
        std::fs::write(rd.join("metrics.csv"), "iteration,env_steps\n1,2\n").unwrap();
        let e = run(Command::Import { run: rd.clone(), env: "Hopper".into(), seed: 0, variant: None, dir: card.clone() })
            .unwrap_err();
        assert!(format!("{e:#}").contains("no column `wall_clock_s`"), "{e:#}");
        std::fs::remove_dir_all(&dir).ok();
    }

    fn run_import(run_dir: &Path, card: &Path) {
        run(Command::Import { run: run_dir.to_owned(), env: "Hopper".into(), seed: 3, variant: None, dir: card.to_owned() })
            .unwrap();
    }
}
