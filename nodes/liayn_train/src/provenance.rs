//! `hosts.log` in a run directory: one line for each start (fresh or resumed) saying what
//! ran it, so that a result can be compared with one made elsewhere.
//!
//! A fixed-seed run is the same to the last bit only on the same kind of CPU: candle's
//! matrix kernels and MuJoCo pick their SIMD paths at run time (AVX-512 or AVX2 + FMA), and
//! a different rounding in one step moves every later number. The card's CSVs of
//! 2026-12-16 do not reproduce on this 2-core AMD EPYC (AVX2, FMA, no AVX-512): the code of
//! that day, built again, gives the numbers of today's main, not the card's.

use std::io::Write;
use std::path::Path;

use crate::error::{io_err, Result};

/// The file's name in the run directory.
pub const HOSTS_LOG: &str = "hosts.log";

/// What this process runs on, in one line.
pub fn host_line() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_owned())
        })
        .unwrap_or_else(|| "unknown".into());
    let simd = simd_features();
    let mj = liayn_env::mujoco_library_version();
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let rayon = std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "unset".into());
    format!(
        "liayn {} | cpu {cpu}, {cores} cores | simd {simd} | mujoco {}.{}.{} | kernel threads {}, RAYON_NUM_THREADS {rayon}",
        env!("CARGO_PKG_VERSION"),
        mj / 1_000_000,
        (mj / 1000) % 1000,
        mj % 1000,
        liayn_core::ops::num_threads(),
    )
}

#[cfg(target_arch = "x86_64")]
fn simd_features() -> String {
    let mut have = Vec::new();
    if std::arch::is_x86_feature_detected!("avx512f") {
        have.push("avx512f");
    }
    if std::arch::is_x86_feature_detected!("avx2") {
        have.push("avx2");
    }
    if std::arch::is_x86_feature_detected!("fma") {
        have.push("fma");
    }
    if have.is_empty() {
        "sse only".into()
    } else {
        have.join(" ")
    }
}

#[cfg(not(target_arch = "x86_64"))]
fn simd_features() -> String {
    std::env::consts::ARCH.to_owned()
}

/// Appends `<UTC date and time> <what> | <host line>` to the run directory's `hosts.log`.
pub fn record_start(run_dir: &Path, what: &str) -> Result<()> {
    let path = run_dir.join(HOSTS_LOG);
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let (y, m, d) = liayn_bag::info::civil_date((now / 86_400) as i64);
    let s = now % 86_400;
    let line = format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z {what} | {}\n",
        s / 3600,
        (s / 60) % 60,
        s % 60,
        host_line()
    );
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .map_err(io_err(&path))?;
    f.write_all(line.as_bytes()).map_err(io_err(&path))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_start_appends_a_line_naming_the_host() {
        let dir = std::env::temp_dir().join(format!("liayn_hosts_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        record_start(&dir, "fresh").unwrap();
        record_start(&dir, "resumed at iteration 7").unwrap();
        let text = std::fs::read_to_string(dir.join(HOSTS_LOG)).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 2, "{text}");
        assert!(lines[0].contains(" fresh | liayn ") && lines[1].contains(" resumed at iteration 7 | "), "{text}");
        for l in lines {
            assert!(l.contains("| simd ") && l.contains("| mujoco 3.") && l.contains("cores"), "{l}");
        }
        std::fs::remove_dir_all(dir).unwrap();
    }
}
