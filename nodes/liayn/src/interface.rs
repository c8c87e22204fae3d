//! `liayn interface`: the message types liayn speaks, as `ros2 interface` shows them.
//!
//! `list` names every type (with `--hashes`, each with the REP 2011 type hash its endpoints
//! announce in discovery, the types of the ROS 2 node machinery included); `show TYPE`
//! prints a type's definition with the definitions it depends on (the `ros2msg` text bags
//! store).

use anyhow::{bail, Result};

#[derive(clap::Subcommand)]
pub enum Command {
    /// Every message type liayn mirrors (`pkg/msg/Type`).
    List {
        /// Also the type hash (`RIHS01_...`) of each, and the types of the node machinery
        /// (`/rosout`, `/parameter_events`, the parameter services) with theirs.
        #[arg(long)]
        hashes: bool,
    },
    /// The definition of TYPE (`pkg/msg/Type` or `pkg/Type`), its dependencies after it.
    Show { type_name: String },
}

pub fn run(command: Command) -> Result<String> {
    match command {
        Command::List { hashes: false } => Ok(liayn_msgs::all_messages()
            .iter()
            .map(|m| format!("{}\n", m.type_name))
            .collect()),
        Command::List { hashes: true } => Ok(liayn_ros::type_hashes::all()
            .iter()
            .map(|(name, hash)| format!("{name} {hash}\n"))
            .collect()),
        Command::Show { type_name } => {
            let full = match type_name.split('/').collect::<Vec<_>>().as_slice() {
                [pkg, ty] => format!("{pkg}/msg/{ty}"),
                _ => type_name.clone(),
            };
            match liayn_msgs::find_message(&full) {
                Some(spec) => Ok((spec.schema_text)()),
                None => bail!(
                    "liayn has no message type `{type_name}` (`liayn interface list` names those it has)"
                ),
            }
        }
    }
}
