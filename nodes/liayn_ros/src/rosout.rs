//! Every log record of a node also goes to `/rosout` (`rcl_interfaces/Log`), as rclcpp and
//! rclpy nodes do, so `ros2 topic echo /rosout`, `rqt_console` and Foxglove show liayn's
//! progress, evaluation and warning lines beside the rest of the graph's.
//!
//! The nodes log with `tracing`. [`RosoutLayer`] sits in the process's subscriber (after
//! the level filter, so `/rosout` gets what the console gets) and publishes each record of
//! a thread that runs a node on that node's `/rosout` writer, with the node's logger name
//! (`ns.node`, as rcl names loggers). A composed graph runs each node on a thread of its
//! own, so each record carries the name of the node that logged it. Records of the DDS
//! stack itself are not forwarded (publishing them could log again), nor are records of
//! threads without a node.

use std::cell::{Cell, RefCell};
use std::sync::Arc;

use ros2_client::log::Log;
use ros2_client::Publisher;
use tracing::field::{Field, Visit};
use tracing_subscriber::layer::{Context, Layer};

type Writer = Arc<Option<Publisher<Log>>>;

thread_local! {
    /// The node of this thread: its logger name and `/rosout` writer.
    static NODE: RefCell<Option<(String, Writer)>> = const { RefCell::new(None) };
    /// Set while a record is published, so nothing it logs is forwarded again.
    static PUBLISHING: Cell<bool> = const { Cell::new(false) };
}

/// rcl's logger name of a node: its fully qualified name without the leading `/`, with
/// `.` between the namespace's parts and the name (`/w0/sim` is `w0.sim`).
pub fn logger_name(fully_qualified_name: &str) -> String {
    fully_qualified_name.trim_start_matches('/').replace('/', ".")
}

/// Makes `writer` the `/rosout` of the records logged on this thread from now on.
pub(crate) fn attach(logger_name: String, writer: Writer) {
    NODE.with(|n| *n.borrow_mut() = Some((logger_name, writer)));
}

/// This thread's records go to no `/rosout` any more (its node is gone).
pub(crate) fn detach(logger_name: &str) {
    NODE.with(|n| {
        let mut n = n.borrow_mut();
        if n.as_ref().is_some_and(|(name, _)| name == logger_name) {
            *n = None;
        }
    });
}

/// The `tracing` layer that forwards records to `/rosout`; see the [module docs](self).
pub struct RosoutLayer;

/// The record's text as the console shows it: the message, then any other fields.
#[derive(Default)]
struct Text(String);

impl Visit for Text {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            self.0.insert_str(0, &format!("{value:?}"));
        } else {
            self.0.push_str(&format!(" {}={value:?}", field.name()));
        }
    }
    fn record_str(&mut self, field: &Field, value: &str) {
        if field.name() == "message" {
            self.0.insert_str(0, value);
        } else {
            self.0.push_str(&format!(" {}={value}", field.name()));
        }
    }
}

fn ros_level(level: tracing::Level) -> u8 {
    match level {
        tracing::Level::ERROR => Log::ERROR,
        tracing::Level::WARN => Log::WARN,
        tracing::Level::INFO => Log::INFO,
        _ => Log::DEBUG,
    }
}

impl<S: tracing::Subscriber> Layer<S> for RosoutLayer {
    fn on_event(&self, event: &tracing::Event<'_>, _: Context<'_, S>) {
        let meta = event.metadata();
        let target = meta.target();
        if target.starts_with("rustdds") || target.starts_with("ros2_client") || target.starts_with("log") {
            return;
        }
        if PUBLISHING.with(Cell::get) {
            return;
        }
        NODE.with(|node| {
            let node = node.borrow();
            let Some((name, writer)) = node.as_ref() else { return };
            let Some(publisher) = writer.as_ref() else { return };
            let mut text = Text::default();
            event.record(&mut text);
            PUBLISHING.with(|p| p.set(true));
            // A full /rosout is not worth a log line of its own: the console has the record.
            let _ = publisher.publish(Log {
                stamp: ros2_client::builtin_interfaces::Time::now(),
                level: ros_level(*meta.level()),
                name: name.clone(),
                msg: text.0,
                file: meta.file().unwrap_or_default().to_owned(),
                function: meta.module_path().unwrap_or_default().to_owned(),
                line: meta.line().unwrap_or(0),
            });
            PUBLISHING.with(|p| p.set(false));
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn logger_names_are_rcl_s() {
        assert_eq!(logger_name("/sim"), "sim");
        assert_eq!(logger_name("/w0/sim"), "w0.sim");
        assert_eq!(logger_name("/a/b/policy"), "a.b.policy");
    }
}
