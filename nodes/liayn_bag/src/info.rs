//! [`BagInfo`]: what `liayn bag info` prints, laid out like `ros2 bag info`.

use std::fmt;
use std::path::PathBuf;

use crate::reader::{BagReader, FileSummary, Topic, Truncation};

/// A bag's topics, counts and times.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BagInfo {
    pub path: PathBuf,
    pub files: Vec<FileSummary>,
    pub storage_identifier: String,
    /// From `metadata.yaml`; empty for a bare `.mcap`.
    pub ros_distro: String,
    pub message_count: u64,
    /// First and last log time (ns since the epoch), if there are messages.
    pub time_range: Option<(u64, u64)>,
    pub topics: Vec<Topic>,
    pub truncations: Vec<Truncation>,
    pub warnings: Vec<String>,
}

impl BagInfo {
    /// Summarises an open bag.
    pub fn of(reader: &BagReader) -> BagInfo {
        BagInfo {
            path: reader.path().to_path_buf(),
            files: reader.files(),
            storage_identifier: "mcap".into(),
            ros_distro: reader
                .metadata()
                .map(|m| m.ros_distro.clone())
                .unwrap_or_default(),
            message_count: reader.message_count(),
            time_range: reader.time_range(),
            topics: reader.topics().iter().map(|t| (**t).clone()).collect(),
            truncations: reader.truncations(),
            warnings: reader.warnings().to_vec(),
        }
    }

    /// Last minus first log time.
    pub fn duration_ns(&self) -> u64 {
        self.time_range.map(|(a, b)| b - a).unwrap_or(0)
    }

    /// Total size of the data files.
    pub fn bag_size(&self) -> u64 {
        self.files.iter().map(|f| f.size).sum()
    }
}

impl BagReader {
    /// [`BagInfo`] of this bag.
    pub fn info(&self) -> BagInfo {
        BagInfo::of(self)
    }
}

fn human_size(bytes: u64) -> String {
    const UNITS: [&str; 5] = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut value = bytes as f64;
    let mut unit = 0;
    while value >= 1024.0 && unit + 1 < UNITS.len() {
        value /= 1024.0;
        unit += 1;
    }
    if unit == 0 {
        format!("{bytes} B")
    } else {
        format!("{value:.1} {}", UNITS[unit])
    }
}

/// `seconds.nanoseconds`.
fn seconds(ns: u64) -> String {
    format!("{}.{:09}", ns / 1_000_000_000, ns % 1_000_000_000)
}

/// `(year, month 1-12, day 1-31)` of the day `days` after 1970-01-01, proleptic Gregorian
/// (H. Hinnant's `civil_from_days`). The one calendar of the crate and of the recorder's
/// bag names.
pub fn civil_date(days: i64) -> (i64, i64, i64) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    (yoe + era * 400 + i64::from(month <= 2), month, day)
}

/// `Mon DD YYYY HH:MM:SS.nnnnnnnnn (sec.nsec)` in UTC, the shape of `ros2 bag info`'s times.
fn date_time(ns: u64) -> String {
    const MONTHS: [&str; 12] = [
        "Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec",
    ];
    let secs = ns / 1_000_000_000;
    let (days, rem) = ((secs / 86_400) as i64, secs % 86_400);
    let (year, month, day) = civil_date(days);
    format!(
        "{} {:>2} {} {:02}:{:02}:{:02}.{:09} ({})",
        MONTHS[(month - 1) as usize],
        day,
        year,
        rem / 3600,
        rem % 3600 / 60,
        rem % 60,
        ns % 1_000_000_000,
        seconds(ns)
    )
}

impl fmt::Display for BagInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        const W: usize = 19; // label column, as ros2 bag info pads "Topic information: "
        let names: Vec<String> = self
            .files
            .iter()
            .map(|x| {
                x.path
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_else(|| x.path.display().to_string())
            })
            .collect();
        writeln!(f)?;
        for (i, name) in names.iter().enumerate() {
            let label = if i == 0 { "Files:" } else { "" };
            writeln!(f, "{label:<W$}{name}")?;
        }
        writeln!(f, "{:<W$}{}", "Bag size:", human_size(self.bag_size()))?;
        writeln!(f, "{:<W$}{}", "Storage id:", self.storage_identifier)?;
        if !self.ros_distro.is_empty() {
            writeln!(f, "{:<W$}{}", "ROS Distro:", self.ros_distro)?;
        }
        writeln!(f, "{:<W$}{}s", "Duration:", seconds(self.duration_ns()))?;
        if let Some((start, end)) = self.time_range {
            writeln!(f, "{:<W$}{}", "Start:", date_time(start))?;
            writeln!(f, "{:<W$}{}", "End:", date_time(end))?;
        }
        writeln!(f, "{:<W$}{}", "Messages:", self.message_count)?;
        if self.topics.is_empty() {
            writeln!(f, "{:<W$}", "Topic information:")?;
        }
        for (i, t) in self.topics.iter().enumerate() {
            let label = if i == 0 { "Topic information:" } else { "" };
            writeln!(
                f,
                "{label:<W$}Topic: {} | Type: {} | Count: {} | Serialization Format: {}",
                t.name, t.type_name, t.message_count, t.serialization_format
            )?;
        }
        writeln!(f, "{:<W$}0", "Service:")?;
        writeln!(f, "{:<W$}", "Service information:")?;
        for t in &self.truncations {
            writeln!(
                f,
                "{:<W$}{} at byte {} of {} ({} complete chunk(s) read, {} byte(s) after): {}",
                "Truncated:",
                t.file.display(),
                t.offset,
                t.file_size,
                t.complete_chunks,
                t.lost_bytes(),
                t.detail
            )?;
        }
        for w in &self.warnings {
            writeln!(f, "{:<W$}{w}", "Warning:")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn civil_dates_across_leap_days_centuries_and_the_epoch() {
        assert_eq!(civil_date(0), (1970, 1, 1));
        assert_eq!(civil_date(-1), (1969, 12, 31));
        assert_eq!(civil_date(11_016), (2000, 2, 29)); // a leap century
        assert_eq!(civil_date(11_017), (2000, 3, 1));
        assert_eq!(civil_date(47_540), (2100, 2, 28)); // 2100 is not a leap year
        assert_eq!(civil_date(47_541), (2100, 3, 1));
        assert_eq!(civil_date(20_810), (2026, 12, 23));
    }

    #[test]
    fn formats() {
        assert_eq!(human_size(512), "512 B");
        assert_eq!(human_size(16_794), "16.4 KiB");
        assert_eq!(seconds(1_990_000_000), "1.990000000");
        assert_eq!(date_time(0), "Jan  1 1970 00:00:00.000000000 (0.000000000)");
        // 2024-02-29T12:34:56.000000007Z
        assert_eq!(
            date_time(1_709_210_096_000_000_007),
            "Feb 29 2024 12:34:56.000000007 (1709210096.000000007)"
        );
    }
}
