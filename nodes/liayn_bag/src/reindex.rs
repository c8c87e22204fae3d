//! `reindex`: makes a bag left by a killed recorder whole again, like `ros2 bag reindex`.
//!
//! A recorder killed outright leaves an `.mcap` without its summary and footer (and maybe a
//! partial chunk at the end) and a `metadata.yaml` one flush behind. This crate's lenient
//! reader reads such a bag; other readers (`mcap`, `rosbags`, `ros2 bag`) refuse it. Reindexing
//! reads every complete message in lenient mode and writes them, with their topics, schemas,
//! QoS profiles, type hashes and log and publish times, into a new file of the same name with a
//! summary and footer, and a `metadata.yaml` that counts exactly what that file holds.
//!
//! Nothing is deleted: the original file is kept next to it as `<name>.mcap.truncated` (no
//! reader of the bag looks at it, since `metadata.yaml` does not list it). The new file is
//! written in a scratch folder inside the bag and moved into place only when it is finished, so
//! an interrupted reindex leaves the bag as it was.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::metadata::METADATA_FILE;
use crate::reader::{BagReader, ReadMode};
use crate::writer::{BagWriter, TopicSpec, WriterOptions};

/// Suffix of the original file kept after a rewrite.
pub const TRUNCATED_SUFFIX: &str = ".truncated";
const SCRATCH: &str = ".reindex";

/// What [`reindex`] did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Reindexed {
    /// The bag was complete and its `metadata.yaml` agreed: nothing written.
    AlreadyIntact { messages: u64 },
    /// The `.mcap` was rewritten (or only `metadata.yaml`, when `original` is `None`).
    Rewritten {
        file: PathBuf,
        messages: u64,
        /// Bytes of the old file after its last complete record.
        lost_bytes: u64,
        /// Where the old file now is.
        original: Option<PathBuf>,
        /// What was wrong: the reader's truncation and metadata warnings.
        problems: Vec<String>,
    },
}

impl std::fmt::Display for Reindexed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Reindexed::AlreadyIntact { messages } => write!(
                f,
                "intact: {messages} messages, a summary and footer, metadata.yaml agrees; nothing to do"
            ),
            Reindexed::Rewritten {
                file,
                messages,
                lost_bytes,
                original,
                problems,
            } => {
                for p in problems {
                    writeln!(f, "found: {p}")?;
                }
                write!(f, "rewrote {} with {messages} messages", file.display())?;
                if *lost_bytes > 0 {
                    write!(f, " ({lost_bytes} bytes after the last complete chunk were unreadable)")?;
                }
                match original {
                    Some(o) => write!(f, "; the original is kept as {}", o.display()),
                    None => write!(f, "; metadata.yaml rewritten from the data"),
                }
            }
        }
    }
}

/// Reindexes the bag folder `bag` (or the folder of the `metadata.yaml` given); see the
/// [module docs](self).
pub fn reindex(bag: impl AsRef<Path>) -> Result<Reindexed> {
    let given = bag.as_ref();
    let dir = if given.file_name().is_some_and(|n| n == METADATA_FILE) {
        given.parent().map(Path::to_path_buf).unwrap_or_default()
    } else {
        given.to_path_buf()
    };
    let cannot = |detail: String| Error::CannotReindex {
        path: dir.clone(),
        detail,
    };
    if !dir.is_dir() {
        return Err(if dir.exists() {
            cannot("not a bag folder (give the folder that holds the .mcap and metadata.yaml)".into())
        } else {
            Error::NotFound { path: dir.clone() }
        });
    }
    let scratch = dir.join(SCRATCH);
    if scratch.exists() {
        return Err(cannot(format!(
            "{} is left from an interrupted reindex; remove it and run again",
            scratch.display()
        )));
    }
    let reader = BagReader::open(&dir, ReadMode::Lenient)?;
    let files = reader.files();
    let [file] = files.as_slice() else {
        return Err(cannot(format!(
            "it has {} .mcap files; reindex rewrites single-file bags",
            files.len()
        )));
    };
    let truncations = reader.truncations();
    let mut problems: Vec<String> = truncations
        .iter()
        .map(|t| format!("{} ends early at byte {}: {}", t.file.display(), t.offset, t.detail))
        .collect();
    problems.extend(reader.warnings().iter().cloned());
    if file.complete && problems.is_empty() && reader.metadata().is_some() {
        return Ok(Reindexed::AlreadyIntact {
            messages: reader.message_count(),
        });
    }
    let file_name = file
        .path
        .file_name()
        .and_then(|n| n.to_str())
        .ok_or_else(|| cannot(format!("{}: not a UTF-8 file name", file.path.display())))?
        .to_owned();
    let old = reader.metadata().cloned();
    let options = WriterOptions {
        ros_distro: old
            .as_ref()
            .map(|m| m.ros_distro.clone())
            .filter(|d| !d.is_empty())
            .unwrap_or_else(|| WriterOptions::default().ros_distro),
        custom_data: old.map(|m| m.custom_data).unwrap_or_default(),
        ..WriterOptions::default()
    };
    let messages = match copy_into(&reader, &scratch, &file_name, options) {
        Ok(n) => n,
        Err(e) => {
            let _ = std::fs::remove_dir_all(&scratch);
            return Err(e);
        }
    };
    let lost_bytes = truncations.iter().map(|t| t.lost_bytes()).sum();
    drop(reader);

    let target = dir.join(&file_name);
    let new_meta = scratch.join(METADATA_FILE);
    let meta = dir.join(METADATA_FILE);
    if file.complete {
        // The file itself is whole: only its metadata.yaml was missing or wrong. The copy's
        // metadata.yaml describes the same messages under the same file name.
        std::fs::rename(&new_meta, &meta).map_err(|e| Error::io(&meta, "replace", e))?;
        std::fs::remove_dir_all(&scratch).map_err(|e| Error::io(&scratch, "remove", e))?;
        return Ok(Reindexed::Rewritten {
            file: meta,
            messages,
            lost_bytes,
            original: None,
            problems,
        });
    }
    // Into place: the old file aside, the new file and its metadata.yaml in, the scratch gone.
    let aside = dir.join(format!("{file_name}{TRUNCATED_SUFFIX}"));
    if aside.exists() {
        let _ = std::fs::remove_dir_all(&scratch);
        return Err(cannot(format!(
            "{} exists already; move it away to reindex again",
            aside.display()
        )));
    }
    if target.exists() {
        std::fs::rename(&target, &aside).map_err(|e| Error::io(&target, "move aside", e))?;
    }
    let new_file = scratch.join(&file_name);
    std::fs::rename(&new_file, &target).map_err(|e| Error::io(&new_file, "move into the bag", e))?;
    std::fs::rename(&new_meta, &meta).map_err(|e| Error::io(&meta, "replace", e))?;
    std::fs::remove_dir_all(&scratch).map_err(|e| Error::io(&scratch, "remove", e))?;
    Ok(Reindexed::Rewritten {
        file: target,
        messages,
        lost_bytes,
        original: aside.exists().then_some(aside),
        problems,
    })
}

/// Writes every message `reader` returns into a new bag `dir/file_name`; returns how many.
fn copy_into(reader: &BagReader, dir: &Path, file_name: &str, options: WriterOptions) -> Result<u64> {
    let mut writer = BagWriter::create_named(dir, file_name, options)?;
    let mut ids = Vec::new();
    for topic in reader.topics() {
        let spec = TopicSpec {
            name: topic.name.clone(),
            type_name: topic.type_name.clone(),
            schema: topic.schema.text.clone(),
            offered_qos_profiles: topic.offered_qos_profiles.clone(),
            type_description_hash: topic.type_description_hash.clone(),
        };
        ids.push((topic.name.clone(), writer.add_topic(spec)?));
    }
    let mut n = 0u64;
    for msg in reader.messages() {
        let msg = msg?;
        let (_, id) = ids
            .iter()
            .find(|(name, _)| *name == msg.topic.name)
            .ok_or_else(|| Error::NoSuchTopic {
                path: reader.path().to_owned(),
                topic: msg.topic.name.clone(),
                known: String::new(),
            })?;
        writer.write_with_publish_time(*id, msg.log_time, msg.publish_time, &msg.data)?;
        n += 1;
    }
    writer.finish()?;
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::writer::TopicSpec;

    fn spec() -> TopicSpec {
        TopicSpec::new("/chatter", "std_msgs/msg/String", "string data\n")
    }

    fn cdr_string(s: &str) -> Vec<u8> {
        let mut v = vec![0, 1, 0, 0];
        v.extend_from_slice(&((s.len() + 1) as u32).to_le_bytes());
        v.extend_from_slice(s.as_bytes());
        v.push(0);
        v
    }

    /// A bag as a killed recorder leaves it: `flushed` messages in closed chunks, then an open
    /// chunk of `open` more, and no summary or footer.
    fn killed_bag(dir: &Path, flushed: u64, open: u64) {
        let mut w = BagWriter::create(dir, WriterOptions::default()).unwrap();
        let id = w.add_topic(spec()).unwrap();
        for i in 0..flushed {
            w.write(id, 1_000 + i, &cdr_string(&format!("m{i}"))).unwrap();
        }
        w.flush().unwrap();
        for i in flushed..flushed + open {
            w.write(id, 1_000 + i, &cdr_string(&format!("m{i}"))).unwrap();
        }
        // What a SIGKILL leaves: the file as flushed so far plus the partial chunk's bytes.
        let path = w.mcap_path().to_owned();
        std::mem::forget(w);
        assert!(std::fs::metadata(&path).unwrap().len() > 0);
    }

    #[test]
    fn a_killed_bag_is_rewritten_with_every_complete_message() {
        let tmp = tempfile::tempdir().unwrap();
        let bag = tmp.path().join("rec");
        killed_bag(&bag, 40, 5);
        assert!(BagReader::open(&bag, ReadMode::Strict).is_err());
        let done = reindex(&bag).unwrap();
        let Reindexed::Rewritten {
            messages, original, ..
        } = &done
        else {
            panic!("{done}")
        };
        assert_eq!(*messages, 40);
        assert!(original.as_ref().unwrap().ends_with("rec_0.mcap.truncated"));
        let strict = BagReader::open(&bag, ReadMode::Strict).unwrap();
        assert_eq!(strict.message_count(), 40);
        let texts: Vec<Vec<u8>> = strict.messages().map(|m| m.unwrap().data).collect();
        assert_eq!(texts[39], cdr_string("m39"));
        assert!(!bag.join(SCRATCH).exists());
        // Run again: nothing to do, and the kept original is untouched.
        assert_eq!(reindex(&bag).unwrap(), Reindexed::AlreadyIntact { messages: 40 });
    }

    #[test]
    fn a_missing_metadata_yaml_is_rebuilt() {
        let tmp = tempfile::tempdir().unwrap();
        let bag = tmp.path().join("rec");
        let mut w = BagWriter::create(&bag, WriterOptions::default()).unwrap();
        let id = w.add_topic(spec()).unwrap();
        w.write(id, 5, &cdr_string("a")).unwrap();
        w.finish().unwrap();
        std::fs::remove_file(bag.join(METADATA_FILE)).unwrap();
        let done = reindex(&bag).unwrap();
        assert!(
            matches!(done, Reindexed::Rewritten { messages: 1, original: None, .. }),
            "{done}"
        );
        assert_eq!(BagReader::open(&bag, ReadMode::Strict).unwrap().message_count(), 1);
    }

    #[test]
    fn bad_targets_are_refused_by_name() {
        let tmp = tempfile::tempdir().unwrap();
        let missing = reindex(tmp.path().join("nope")).unwrap_err().to_string();
        assert!(missing.contains("nope: no such file"), "{missing}");
        let bag = tmp.path().join("rec");
        killed_bag(&bag, 3, 0);
        std::fs::create_dir(bag.join(SCRATCH)).unwrap();
        let left = reindex(&bag).unwrap_err().to_string();
        assert!(left.contains("interrupted reindex"), "{left}");
    }
}
