//! `liayn bag ...`: tools on bag files.

use std::path::PathBuf;

use liayn_bag::{BagReader, ReadMode};

/// `liayn bag` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Print a bag's files, duration, topics and counts, like `ros2 bag info`.
    Info(InfoArgs),
    /// Make a bag left by a killed recorder whole for every reader (mcap, rosbags, ros2 bag),
    /// like `ros2 bag reindex`: every complete message is rewritten into a file with a summary
    /// and footer, and metadata.yaml is rebuilt. The original file is kept as
    /// `<name>.mcap.truncated`.
    Reindex(ReindexArgs),
}

#[derive(Debug, clap::Args)]
pub struct ReindexArgs {
    /// The bag folder (or its metadata.yaml).
    pub bag: PathBuf,
}

#[derive(Debug, clap::Args)]
pub struct InfoArgs {
    /// A bag folder, its metadata.yaml, or an .mcap file.
    pub bag: PathBuf,
    /// Read a truncated bag's complete chunks (a killed recording) instead of refusing it.
    #[arg(long)]
    pub recover: bool,
}

/// Runs a `liayn bag` subcommand; returns what it prints.
pub fn run(command: Command) -> crate::Result<String> {
    match command {
        Command::Info(args) => {
            let mode = if args.recover {
                ReadMode::Lenient
            } else {
                ReadMode::Strict
            };
            Ok(BagReader::open(&args.bag, mode)?.info().to_string())
        }
        Command::Reindex(args) => Ok(format!("{}\n", liayn_bag::reindex::reindex(&args.bag)?)),
    }
}
