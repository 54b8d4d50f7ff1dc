//! The recording file: an MCAP writer (the `mcap` crate's, zstd-compressed
//! chunks) with one protobuf channel per channel of [`Channel::FILE`], the
//! stack's config and task attached, and a size limit.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::channels::{Channel, MESSAGE_ENCODING, SCHEMA_ENCODING};

/// Chunk size before compression: about 0.8 s of a 6-link stack at 1 kHz;
/// a chunk is compressed whole when it is full, on the recorder's writer thread.
const CHUNK_BYTES: u64 = 1 << 20;
/// zstd's default level.
const ZSTD_LEVEL: u32 = 3;

/// Why a recording could not be written.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("cannot create {path}: {reason}")]
    Create { path: PathBuf, reason: String },
    #[error("writing {path}: {reason}")]
    Write { path: PathBuf, reason: String },
    #[error("the recorder's writer thread panicked; the file may not be closed")]
    WriterPanicked,
}

/// What the sink wrote, for the recorder's report.
#[derive(Debug, Clone, Default, Serialize)]
pub struct SinkCounts {
    /// Messages written per MCAP topic.
    pub messages: BTreeMap<String, u64>,
    /// Messages not written because the size limit was reached.
    pub over_limit: u64,
    /// The messages' bytes before compression, with their record headers
    /// (what the limit bounds).
    pub message_bytes: u64,
    /// The file's size once closed.
    pub bytes: u64,
}

/// An open recording.
pub struct McapSink {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    channel_ids: BTreeMap<Channel, u16>,
    sequence: u32,
    limit_bytes: u64,
    buffer: Vec<u8>,
    pub counts: SinkCounts,
}

impl McapSink {
    /// Creates `path`, chunked, zstd-compressed and indexed; every channel
    /// and its schema go in before the first message. Stops writing messages once about
    /// `limit_bytes` of them (before compression) are written, and counts
    /// the ones it skips.
    ///
    /// # Errors
    /// [`RecordError::Create`] when the file or a record cannot be written.
    pub fn create(path: &Path, limit_bytes: u64) -> Result<Self, RecordError> {
        let err = |e: String| RecordError::Create {
            path: path.to_path_buf(),
            reason: e,
        };
        let file = File::create(path).map_err(|e| err(e.to_string()))?;
        let writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(ZSTD_LEVEL)
            // One thread, the recorder's: it must not take the stages' CPUs.
            .compression_threads(0)
            .chunk_size(Some(CHUNK_BYTES))
            .profile("")
            .library(format!("polyarm {}", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(|e| err(e.to_string()))?;
        Ok(McapSink {
            path: path.to_path_buf(),
            writer,
            channel_ids: BTreeMap::new(),
            sequence: 0,
            limit_bytes,
            buffer: Vec::with_capacity(4096),
            counts: SinkCounts::default(),
        })
    }

    /// Every channel and its schema, on the first message (or at the
    /// finish): written before, they would open a chunk that the metadata
    /// and attachments (which MCAP keeps outside chunks) close again with no
    /// message in it, and a chunk index without messages has a start time
    /// of 0, which viewers take for the file's start (1970).
    fn register_channels(&mut self) -> Result<(), RecordError> {
        if !self.channel_ids.is_empty() {
            return Ok(());
        }
        for &c in Channel::FILE {
            let schema = c.schema();
            let sid = self
                .writer
                .add_schema(&c.schema_name(), SCHEMA_ENCODING, &schema)
                .map_err(|e| self.write_err(e))?;
            let cid = self
                .writer
                .add_channel(sid, c.topic(), MESSAGE_ENCODING, &BTreeMap::new())
                .map_err(|e| self.write_err(e))?;
            self.channel_ids.insert(c, cid);
        }
        Ok(())
    }

    fn write_err(&self, e: impl std::fmt::Display) -> RecordError {
        RecordError::Write {
            path: self.path.clone(),
            reason: e.to_string(),
        }
    }

    /// Attaches a file (the stack's config, the task) under `name`.
    ///
    /// # Errors
    /// [`RecordError::Write`].
    pub fn attach(
        &mut self,
        name: &str,
        media_type: &str,
        data: &[u8],
        time_ns: u64,
    ) -> Result<(), RecordError> {
        self.writer
            .attach(&mcap::Attachment {
                log_time: time_ns,
                create_time: time_ns,
                name: name.to_string(),
                media_type: media_type.to_string(),
                data: std::borrow::Cow::Borrowed(data),
            })
            .map_err(|e| self.write_err(e))
    }

    /// Writes a metadata record (key-value strings).
    ///
    /// # Errors
    /// [`RecordError::Write`].
    pub fn metadata(
        &mut self,
        name: &str,
        values: BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        self.writer
            .write_metadata(&mcap::records::Metadata {
                name: name.to_string(),
                metadata: values,
            })
            .map_err(|e| self.write_err(e))
    }

    /// Writes one message in its protobuf encoding, stamped `time_ns` (log
    /// and publish time).
    ///
    /// # Errors
    /// [`RecordError::Write`] when the message cannot be encoded or
    /// written, or its channel is not one a recording has (the viewer's own).
    pub fn write<T: foxglove::Encode>(
        &mut self,
        channel: Channel,
        time_ns: u64,
        message: &T,
    ) -> Result<(), RecordError> {
        if self.counts.message_bytes >= self.limit_bytes {
            self.counts.over_limit += 1;
            return Ok(());
        }
        self.register_channels()?;
        self.buffer.clear();
        message
            .encode(&mut self.buffer)
            .map_err(|e| self.write_err(e))?;
        let Some(&channel_id) = self.channel_ids.get(&channel) else {
            return Err(self.write_err(format!(
                "{} is not a channel of a recording",
                channel.topic()
            )));
        };
        self.sequence = self.sequence.wrapping_add(1);
        self.writer
            .write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id,
                    sequence: self.sequence,
                    log_time: time_ns,
                    publish_time: time_ns,
                },
                &self.buffer,
            )
            .map_err(|e| self.write_err(e))?;
        // Record overhead: opcode, length, header fields.
        self.counts.message_bytes += self.buffer.len() as u64 + 31;
        *self
            .counts
            .messages
            .entry(channel.topic().to_string())
            .or_default() += 1;
        Ok(())
    }

    /// Writes the summary and the indexes, and closes the file.
    ///
    /// # Errors
    /// [`RecordError::Write`].
    pub fn finish(mut self) -> Result<SinkCounts, RecordError> {
        self.register_channels()?;
        self.writer.finish().map_err(|e| self.write_err(e))?;
        let Self {
            path,
            writer,
            mut counts,
            ..
        } = self;
        let mut file = writer.into_inner();
        std::io::Write::flush(&mut file).map_err(|e| RecordError::Write {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        counts.bytes = std::fs::metadata(&path).map_or(0, |m| m.len());
        Ok(counts)
    }
}
