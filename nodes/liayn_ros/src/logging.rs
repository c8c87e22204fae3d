//! Log output: tracing to stderr, with the levels of `--log-level` and `RUST_LOG`.

use tracing_subscriber::EnvFilter;

use crate::ros_args::RosArgs;

/// What is shown when neither `RUST_LOG` nor `--log-level` says otherwise: liayn at info,
/// the DDS stack only when something is wrong.
const DEFAULT_FILTER: &str = "info,rustdds=warn,ros2_client=warn";

/// The filter for `ros`: `RUST_LOG` (or the default), then `--log-level LEVEL` for all
/// targets, then each `--log-level target:=LEVEL`.
pub fn filter(ros: &RosArgs) -> String {
    let mut directives = match ros.log_level {
        Some(level) => level.as_tracing_filter().to_owned(),
        None => std::env::var("RUST_LOG")
            .ok()
            .filter(|s| !s.trim().is_empty())
            .unwrap_or_else(|| DEFAULT_FILTER.to_owned()),
    };
    for (target, level) in &ros.logger_levels {
        directives.push_str(&format!(",{target}={}", level.as_tracing_filter()));
    }
    directives
}

/// Installs the subscriber for the process (once; later calls are no-ops). rustdds and
/// ros2-client log through the `log` crate, which tracing-subscriber also collects.
pub fn init(ros: &RosArgs) {
    let filter = EnvFilter::try_new(filter(ros)).unwrap_or_else(|_| EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .try_init();
}
