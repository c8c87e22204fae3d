//! The `main` of every liayn executable that takes ROS arguments: one command-line split,
//! one logging set-up, one error report, one set of exit codes, one allocator.
//!
//! ```no_run
//! use std::process::ExitCode;
//!
//! liayn_ros::executable_allocator!();
//!
//! fn main() -> ExitCode {
//!     liayn_ros::entry::main("liayn-example", |own, ros| -> Result<(), String> {
//!         println!("own arguments {own:?}, ROS arguments {ros:?}");
//!         Ok(())
//!     })
//! }
//! ```
//!
//! Exit codes: 0 done, 1 the run failed (printed as `NAME: error: ...` with its causes),
//! 2 a command line that could not be split (clap's own errors exit 2 as well).

use std::fmt::Display;
use std::process::ExitCode;

use crate::ros_args::{split_ros_args, RosArgs};

#[doc(hidden)]
pub use mimalloc::MiMalloc;

/// Declares mimalloc the global allocator of the executable it is written in (once, at the
/// top level of its `main` file): measured ~25% faster training steps with candle than the
/// system allocator, and every executable runs on the same one.
#[macro_export]
macro_rules! executable_allocator {
    () => {
        #[global_allocator]
        static GLOBAL: $crate::entry::MiMalloc = $crate::entry::MiMalloc;
    };
}

/// Splits the process's arguments into its own and the ROS part (`--ros-args ... [--]`, as
/// rcl reads it), starts logging at the ROS part's `--log-level`, and runs `body` on them.
pub fn main<E: Display>(name: &str, body: impl FnOnce(Vec<String>, RosArgs) -> Result<(), E>) -> ExitCode {
    let (own, ros) = match split_ros_args(std::env::args().skip(1)) {
        Ok(split) => split,
        Err(e) => {
            eprintln!("{name}: {e}");
            return ExitCode::from(2);
        }
    };
    crate::logging::init(&ros);
    match body(own, ros) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{name}: error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// The executable's own arguments parsed by clap, named `name` in its messages.
pub fn parse<C: clap::Parser>(name: &str, own: Vec<String>) -> C {
    C::parse_from(std::iter::once(name.to_owned()).chain(own))
}
