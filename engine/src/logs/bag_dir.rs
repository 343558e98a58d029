//! ROS 2 bag directories, as `ros2 bag record` writes them: `metadata.yaml`
//! beside one or more storage files (`NAME_0.mcap`, `NAME_1.mcap`, … or
//! `.db3`), split when the bag reached its size or duration limit. The
//! storage files are read one after the other as one log, their streams
//! merged by topic and type.
//!
//! The files are found by their extensions, not by `metadata.yaml`'s list,
//! so a bag whose files were renamed still reads; they are ordered by the
//! number rosbag2 appends to their names.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use super::{LogError, LogFormat, LogReader, Message, Result, StreamInfo};

const STORAGE_EXTENSIONS: &[&str] = &["mcap", "db3"];

fn bag_error(message: impl Into<String>) -> LogError {
    LogError::BagDirectory(message.into())
}

/// The storage files of the bag in `dir`, in recording order.
pub fn storage_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let entries = std::fs::read_dir(dir).map_err(|e| bag_error(e.to_string()))?;
    let mut files = Vec::new();
    let mut compressed = false;
    for entry in entries {
        let path = entry.map_err(|e| bag_error(e.to_string()))?.path();
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned());
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
        if STORAGE_EXTENSIONS.contains(&ext) && path.is_file() {
            files.push(path);
        } else if name.is_some_and(|n| n.ends_with(".mcap.zstd") || n.ends_with(".db3.zstd")) {
            compressed = true;
        }
    }
    if files.is_empty() {
        return Err(bag_error(if compressed {
            "its storage files are compressed whole (rosbag2's file compression); \
                 decompress them first (`ros2 bag decompress`)"
        } else {
            "not a ROS 2 bag directory: no .mcap or .db3 file in it"
        }));
    }
    files.sort_by_key(|p| (split_index(p), p.clone()));
    Ok(files)
}

/// The `N` of `NAME_N.ext`; files without one sort first.
fn split_index(path: &Path) -> Option<u64> {
    let stem = path.file_stem()?.to_str()?;
    stem.rsplit_once('_')?.1.parse().ok()
}

/// One log read from several files in turn, their streams merged by topic
/// and message type.
pub struct ChainReader {
    files: Vec<PathBuf>,
    open: fn(&Path) -> Result<Box<dyn LogReader>>,
    /// The file being read, its index in `files`, and its streams' indices
    /// in `streams`.
    current: Option<(usize, Box<dyn LogReader>, Vec<usize>)>,
    streams: Vec<StreamInfo>,
    by_key: HashMap<(String, String), usize>,
    /// The first file's format (rosbag2 writes every file of a bag alike).
    format: LogFormat,
    /// Bytes of the files already read.
    done_bytes: u64,
}

impl ChainReader {
    /// Reads `files` in order, each opened by `open` when its turn comes.
    pub fn new(files: Vec<PathBuf>, open: fn(&Path) -> Result<Box<dyn LogReader>>) -> Result<Self> {
        let mut chain = Self {
            files,
            open,
            current: None,
            streams: Vec::new(),
            by_key: HashMap::new(),
            format: LogFormat::Mcap,
            done_bytes: 0,
        };
        chain.open_file(0)?;
        if let Some((_, reader, _)) = &chain.current {
            chain.format = reader.format();
        }
        Ok(chain)
    }

    fn open_file(&mut self, index: usize) -> Result<()> {
        self.current = match self.files.get(index) {
            Some(path) => {
                let reader = (self.open)(path).map_err(|e| in_file(path, e))?;
                Some((index, reader, Vec::new()))
            }
            None => None,
        };
        self.map_streams();
        Ok(())
    }

    /// Gives every stream the current file has announced a merged index.
    fn map_streams(&mut self) {
        let Some((_, reader, local)) = &mut self.current else {
            return;
        };
        for info in &reader.streams()[local.len()..] {
            let key = (info.topic.clone(), info.message_type.clone());
            let next = self.streams.len();
            let id = *self.by_key.entry(key).or_insert(next);
            if id == next {
                self.streams.push(StreamInfo { id, ..info.clone() });
            }
            local.push(id);
        }
    }
}

/// An error of one storage file, naming it.
fn in_file(path: &Path, e: LogError) -> LogError {
    LogError::InFile {
        file: path.display().to_string(),
        source: Box::new(e),
    }
}

impl LogReader for ChainReader {
    fn format(&self) -> LogFormat {
        self.format
    }

    fn streams(&self) -> &[StreamInfo] {
        &self.streams
    }

    fn next_message(&mut self) -> Result<Option<Message>> {
        while let Some((index, reader, _)) = &mut self.current {
            let index = *index;
            match reader.next_message() {
                Ok(Some(mut msg)) => {
                    self.map_streams();
                    if let Some((_, _, local)) = &self.current {
                        msg.stream = local[msg.stream];
                    }
                    return Ok(Some(msg));
                }
                Ok(None) => {
                    self.done_bytes += reader.bytes_read();
                    self.open_file(index + 1)?;
                }
                Err(e) => return Err(in_file(&self.files[index], e)),
            }
        }
        Ok(None)
    }

    fn bytes_read(&self) -> u64 {
        self.done_bytes
            + self
                .current
                .as_ref()
                .map_or(0, |(_, reader, _)| reader.bytes_read())
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::logs::{MessageData, open_path};

    #[test]
    fn split_files_read_in_order_as_one_log() {
        let dir = tempfile::tempdir().unwrap();
        // CARMEN text stands in for storage files here: the chain reads
        // whatever `open` gives it. Index 10 sorts after 2.
        let file = |name: &str, stamps: &[f64]| {
            let lines: String = stamps
                .iter()
                .map(|t| format!("ODOM {t} 0 0 0 0 0 {t} host 0\n"))
                .collect();
            std::fs::write(dir.path().join(name), lines).unwrap();
            dir.path().join(name)
        };
        let files = [
            file("b_10.mcap", &[5.0]),
            file("b_0.mcap", &[1.0, 2.0]),
            file("b_2.mcap", &[3.0, 4.0]),
        ];
        std::fs::write(dir.path().join("metadata.yaml"), "").unwrap();
        let listed = storage_files(dir.path()).unwrap();
        assert_eq!(
            listed,
            [files[1].clone(), files[2].clone(), files[0].clone()]
        );
        let mut r = ChainReader::new(listed, |p| {
            crate::logs::open(std::fs::File::open(p).map_err(|e| LogError::Io {
                offset: 0,
                source: e,
            })?)
        })
        .unwrap();
        let mut times = Vec::new();
        while let Some(m) = r.next_message().unwrap() {
            assert_eq!(m.stream, 0, "one ODOM stream across the files");
            assert!(matches!(m.data, MessageData::Odometry(_)));
            times.push(m.time_ns / 1_000_000_000);
        }
        assert_eq!(times, [1, 2, 3, 4, 5]);
        assert_eq!(r.streams().len(), 1);
        assert_eq!(r.format(), LogFormat::Carmen);
        let total: u64 = files.iter().map(|f| f.metadata().unwrap().len()).sum();
        assert_eq!(r.bytes_read(), total);
    }

    #[test]
    fn bad_bag_directories_are_clear_errors() {
        let dir = tempfile::tempdir().unwrap();
        let e = open_path(dir.path()).err().unwrap().to_string();
        assert!(e.contains("no .mcap or .db3 file"), "{e}");
        std::fs::write(dir.path().join("b_0.mcap.zstd"), b"x").unwrap();
        let e = open_path(dir.path()).err().unwrap().to_string();
        assert!(e.contains("ros2 bag decompress"), "{e}");
        // A storage file that is none names itself.
        std::fs::write(dir.path().join("b_0.mcap"), b"\x89MCAP0\r\n\x01").unwrap();
        let mut r = open_path(dir.path()).unwrap();
        let e = r.next_message().err().unwrap().to_string();
        assert!(e.contains("b_0.mcap: ROS 2 MCAP: truncated"), "{e}");
    }
}
