//! Graceful shutdown on SIGINT and SIGTERM.
//!
//! The first signal sets a flag that the node loops check; they then return, so the
//! node and its DDS participant are dropped and rustdds tells its peers the node left
//! (without that, peers think it is still there until its lease expires). A second
//! signal exits at once, for a node that does not stop.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::Duration;

static REQUESTED: OnceLock<Arc<AtomicBool>> = OnceLock::new();

/// A handle on the process-wide shutdown request.
#[derive(Clone)]
pub struct Shutdown {
    flag: Arc<AtomicBool>,
}

impl Shutdown {
    /// Installs the SIGINT and SIGTERM handlers (once per process) and returns a handle.
    pub fn install() -> std::io::Result<Shutdown> {
        if let Some(flag) = REQUESTED.get() {
            return Ok(Shutdown { flag: flag.clone() });
        }
        let flag = Arc::new(AtomicBool::new(false));
        for signal in [libc::SIGINT, libc::SIGTERM] {
            let flag = flag.clone();
            // SAFETY: the handler only does an atomic swap and, on a second signal,
            // `_exit`, both async-signal-safe.
            unsafe {
                signal_hook_registry::register(signal, move || {
                    if flag.swap(true, Ordering::SeqCst) {
                        libc::_exit(128 + signal);
                    }
                })?;
            }
        }
        let flag = REQUESTED.get_or_init(|| flag).clone();
        Ok(Shutdown { flag })
    }

    /// Whether a signal asked the process to stop (or [`Shutdown::request`] was called).
    pub fn requested(&self) -> bool {
        self.flag.load(Ordering::SeqCst)
    }

    /// Asks every loop holding this handle to stop, as a signal would.
    pub fn request(&self) {
        self.flag.store(true, Ordering::SeqCst);
    }

    /// Resolves once shutdown is requested (checked every 20 ms).
    pub async fn wait(&self) {
        while !self.requested() {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
}
