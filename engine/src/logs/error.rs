//! The one error type of the log readers.

use super::LogFormat;

/// A log could not be read. Every variant says where.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// The source failed.
    #[error("read error at byte {offset}: {source}")]
    Io {
        /// Byte offset (of the decompressed stream) reached.
        offset: u64,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The input is empty.
    #[error("the log is empty")]
    Empty,
    /// No supported format starts like this.
    #[error(
        "not a supported log (ROS 2 MCAP or sqlite3 bag, ROS 1 bag v2.0, CARMEN; optionally gzip): starts with {}",
        hex(head)
    )]
    UnknownFormat {
        /// The first bytes, for the message.
        head: Vec<u8>,
    },
    /// The format needs random access: it reads from a file, not a stream.
    #[error(
        "a {0} is read from a file, not a stream: give its path (or its bag directory) to \
         `mapwright run`, or `mapwright convert` it to MCAP, which streams"
    )]
    NeedsFile(LogFormat),
    /// A directory that cannot be read as a bag: what is wrong.
    #[error("{0}")]
    BagDirectory(String),
    /// An error in one of a bag directory's storage files.
    #[error("{file}: {source}")]
    InFile {
        /// The storage file.
        file: String,
        /// Its error.
        #[source]
        source: Box<LogError>,
    },
    /// The content is malformed.
    #[error("{format}: {location}: {message}")]
    Malformed {
        /// The format being read.
        format: LogFormat,
        /// Where: `byte 1234`, `line 17`, `record 5 at byte 1234`.
        location: String,
        /// What is wrong.
        message: String,
    },
    /// The log ends in the middle of a record.
    #[error("{format}: truncated at byte {offset}: {message}")]
    Truncated {
        /// The format being read.
        format: LogFormat,
        /// Byte offset where data ran out.
        offset: u64,
        /// What was being read.
        message: String,
    },
}

/// Shorthand for results of the log readers.
pub type Result<T, E = LogError> = std::result::Result<T, E>;

fn hex(bytes: &[u8]) -> String {
    let hex: Vec<String> = bytes.iter().map(|b| format!("{b:02x}")).collect();
    hex.join(" ")
}
