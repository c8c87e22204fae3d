//! `liayn bag ...`: tools on bag files.

use std::path::PathBuf;

use liayn_bag::{BagReader, ReadMode};

/// `liayn bag` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Print a bag's files, duration, topics and counts, like `ros2 bag info`.
    Info(InfoArgs),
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
    }
}
