//! `liayn envs`: the environments and their sizes: the six built-in ones, and task files.

use std::path::{Path, PathBuf};

use serde::Serialize;

#[derive(clap::Args)]
pub struct Args {
    /// Task files to list too, or folders to search for them (`*.yaml` with a `model:`
    /// key), e.g. `liayn envs tasks/`.
    paths: Vec<PathBuf>,
    /// Print `[{"name", "obs_dim", "act_dim", "horizon", ...}, ...]` as JSON instead of a table.
    #[arg(long)]
    json: bool,
    /// Print the MJCF model of each task file instead (for a URDF, the model liayn compiled
    /// from it: what MuJoCo simulates).
    #[arg(long, conflicts_with = "json")]
    mjcf: bool,
}

#[derive(Serialize)]
struct Row {
    name: String,
    obs_dim: usize,
    act_dim: usize,
    horizon: usize,
    /// Seconds per env step.
    dt: f64,
    /// The task file; absent for a built-in env.
    #[serde(skip_serializing_if = "Option::is_none")]
    task_file: Option<PathBuf>,
    #[serde(skip_serializing_if = "Option::is_none")]
    model: Option<PathBuf>,
    #[serde(skip_serializing_if = "Option::is_none")]
    command_interface: Option<&'static str>,
    /// `control.action: delta`: the action is a step, within this bound, from the measured
    /// positions.
    #[serde(skip_serializing_if = "Option::is_none")]
    max_delta: Option<f64>,
    /// What compiling the model left out (a URDF's unreadable visual meshes, say).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    notes: Vec<String>,
}

/// The task files among `paths` (folders searched one level deep, sorted by name).
fn task_files(paths: &[PathBuf]) -> anyhow::Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    for p in paths {
        if p.is_dir() {
            let mut found: Vec<PathBuf> = std::fs::read_dir(p)?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| is_task_file(f))
                .collect();
            found.sort();
            files.extend(found);
        } else {
            files.push(p.clone());
        }
    }
    Ok(files)
}

/// A YAML file with a top-level `model:` key (so params files in the same folder are skipped).
fn is_task_file(path: &Path) -> bool {
    let yaml = matches!(path.extension().and_then(|e| e.to_str()), Some("yaml" | "yml"));
    yaml && std::fs::read_to_string(path).is_ok_and(|t| t.lines().any(|l| l.starts_with("model:")))
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut rows: Vec<Row> = liayn_env::builtin_specs()
        .iter()
        .map(|s| Row {
            name: s.name.to_string(),
            obs_dim: s.obs_dim,
            act_dim: s.act_dim,
            horizon: s.horizon,
            dt: s.dt(),
            task_file: None,
            model: None,
            command_interface: None,
            max_delta: None,
            notes: Vec::new(),
        })
        .collect();
    for file in task_files(&args.paths)? {
        let name = file.to_string_lossy();
        // A task file that does not load is an error: saying why is the point of listing it.
        let task = liayn_env::TaskHandle::open(&name)?;
        let spec = task.spec();
        if args.mjcf {
            print!("{}", task.model_xml());
            continue;
        }
        let info = task.task_file_info().expect("a task file has task-file info");
        rows.push(Row {
            name: spec.name.to_string(),
            obs_dim: spec.obs_dim,
            act_dim: spec.act_dim,
            horizon: spec.horizon,
            dt: spec.dt(),
            task_file: Some(file.clone()),
            model: Some(info.model),
            command_interface: Some(info.command_interface.as_str()),
            max_delta: info.max_delta,
            notes: info.notes,
        });
    }
    if args.mjcf {
        return Ok(());
    }
    if args.json {
        println!("{}", serde_json::to_string(&rows)?);
        return Ok(());
    }
    println!(
        "{:<24} {:>7} {:>7} {:>7} {:>8}  task file (command interface)",
        "name", "obs_dim", "act_dim", "horizon", "dt (s)"
    );
    for r in rows {
        let source = match (&r.task_file, r.command_interface, r.max_delta) {
            (Some(f), Some(c), Some(d)) => format!("{} ({c}; the action a step of at most {d} from the measured positions)", f.display()),
            (Some(f), Some(c), None) => format!("{} ({c})", f.display()),
            _ => "built in".to_string(),
        };
        println!(
            "{:<24} {:>7} {:>7} {:>7} {:>8.4}  {source}",
            r.name, r.obs_dim, r.act_dim, r.horizon, r.dt
        );
        for note in &r.notes {
            println!("  note: {note}");
        }
    }
    Ok(())
}
