//! `liayn envs`: the environments and their sizes.

use serde::Serialize;

#[derive(clap::Args)]
pub struct Args {
    /// Print `[{"name", "obs_dim", "act_dim", "horizon"}, ...]` as JSON instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct Row {
    name: &'static str,
    obs_dim: usize,
    act_dim: usize,
    horizon: usize,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let rows: Vec<Row> = liayn_env::all_specs()
        .iter()
        .map(|s| Row {
            name: s.name,
            obs_dim: s.obs_dim,
            act_dim: s.act_dim,
            horizon: s.horizon,
        })
        .collect();
    if args.json {
        println!("{}", serde_json::to_string(&rows)?);
        return Ok(());
    }
    println!(
        "{:<24} {:>7} {:>7} {:>7}",
        "name", "obs_dim", "act_dim", "horizon"
    );
    for r in rows {
        println!(
            "{:<24} {:>7} {:>7} {:>7}",
            r.name, r.obs_dim, r.act_dim, r.horizon
        );
    }
    Ok(())
}
