//! Reading a recording back: its messages per channel, decoded; its
//! attachments; its index. Figures, the CSV export and replay read through here.
//! A message decodes by its channel's encoding: protobuf with the schema in
//! the file, or the JSON of recordings made before protobuf.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context};
use serde::de::DeserializeOwned;

use crate::channels::{Channel, TraceJson, JSON_ENCODING, MESSAGE_ENCODING};
use crate::proto::Decoder;

/// One `/arm/trace` row: a running tick of the arm.
pub type TraceRow = TraceJson;

/// One channel of a file, as it declares itself.
pub type FileChannel = crate::channels::DeclaredChannel;

/// A recording, read whole into memory.
pub struct Recording {
    path: PathBuf,
    bytes: Vec<u8>,
}

impl Recording {
    /// # Errors
    /// A file that cannot be read, or that is not an MCAP file with a summary
    /// (a recording the recorder did not close).
    pub fn open(path: &Path) -> anyhow::Result<Self> {
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        let r = Recording {
            path: path.to_path_buf(),
            bytes,
        };
        r.summary()?;
        Ok(r)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn summary(&self) -> anyhow::Result<mcap::Summary> {
        mcap::Summary::read(&self.bytes)
            .map_err(|e| anyhow!("{}: not a readable MCAP file: {e}", self.path.display()))?
            .ok_or_else(|| {
                anyhow!(
                    "{}: no summary section (the recorder did not close it)",
                    self.path.display()
                )
            })
    }

    /// Messages per topic, from the file's statistics record.
    ///
    /// # Errors
    /// A file without statistics.
    pub fn counts(&self) -> anyhow::Result<BTreeMap<String, u64>> {
        let summary = self.summary()?;
        let stats = summary
            .stats
            .ok_or_else(|| anyhow!("{}: no statistics record", self.path.display()))?;
        Ok(summary
            .channels
            .iter()
            .map(|(id, c)| {
                (
                    c.topic.clone(),
                    stats.channel_message_counts.get(id).copied().unwrap_or(0),
                )
            })
            .collect())
    }

    /// Every channel of the file with its schema, in channel-id order.
    ///
    /// # Errors
    /// As [`Recording::open`].
    pub fn channels(&self) -> anyhow::Result<Vec<FileChannel>> {
        let summary = self.summary()?;
        Ok(summary
            .channels
            .values()
            .map(|c| FileChannel {
                topic: c.topic.clone(),
                message_encoding: c.message_encoding.clone(),
                schema_name: c
                    .schema
                    .as_ref()
                    .map_or_else(String::new, |s| s.name.clone()),
                schema_encoding: c
                    .schema
                    .as_ref()
                    .map_or_else(String::new, |s| s.encoding.clone()),
                schema: c.schema.as_ref().map_or_else(Vec::new, |s| s.data.to_vec()),
            })
            .collect())
    }

    /// Whether the file's chunks are indexed (a chunk index per chunk).
    pub fn chunk_indexes(&self) -> usize {
        self.summary().map_or(0, |s| s.chunk_indexes.len())
    }

    /// An attached file's bytes.
    ///
    /// # Errors
    /// No attachment of that name.
    pub fn attachment(&self, name: &str) -> anyhow::Result<Vec<u8>> {
        let summary = self.summary()?;
        let index = summary
            .attachment_indexes
            .iter()
            .find(|a| a.name == name)
            .ok_or_else(|| {
                anyhow!(
                    "{}: no attachment {name} (polyarm run attaches it; give polyarm record --config and --task)",
                    self.path.display()
                )
            })?;
        let a = mcap::read::attachment(&self.bytes, index)
            .map_err(|e| anyhow!("{}: attachment {name}: {e}", self.path.display()))?;
        Ok(a.data.into_owned())
    }

    /// Every message of `channel`, decoded, in log-time order, with its log time (ns).
    ///
    /// # Errors
    /// A damaged file or a message that does not decode as `T`.
    pub fn decode<T: DeserializeOwned>(&self, channel: Channel) -> anyhow::Result<Vec<(u64, T)>> {
        let mut out = Vec::new();
        let mut decoders = BTreeMap::new();
        let stream = mcap::MessageStream::new(&self.bytes)
            .map_err(|e| anyhow!("{}: {e}", self.path.display()))?;
        for message in stream {
            let m = message.map_err(|e| anyhow!("{}: {e}", self.path.display()))?;
            if m.channel.topic != channel.topic() {
                continue;
            }
            let v: T = decode_one(&m, &mut decoders).with_context(|| {
                format!(
                    "{}: a {} message does not decode",
                    self.path.display(),
                    channel.topic()
                )
            })?;
            out.push((m.log_time, v));
        }
        out.sort_by_key(|(t, _)| *t);
        Ok(out)
    }

    /// Every message of `channel`, decoded, in log-time order.
    ///
    /// # Errors
    /// As [`Recording::decode`].
    pub fn messages<T: DeserializeOwned>(&self, channel: Channel) -> anyhow::Result<Vec<T>> {
        Ok(self.decode(channel)?.into_iter().map(|(_, m)| m).collect())
    }

    /// The `/arm/trace` rows in cycle order.
    ///
    /// # Errors
    /// As [`Recording::decode`]; a recording without a running tick.
    pub fn traces(&self) -> anyhow::Result<Vec<TraceRow>> {
        let mut rows: Vec<TraceRow> = self.messages(Channel::Trace)?;
        rows.sort_by_key(|r| r.cycle);
        if rows.is_empty() {
            anyhow::bail!("{} holds no running tick", self.path.display());
        }
        Ok(rows)
    }
}

/// One message by its channel's encoding; a channel's protobuf decoder is
/// made once, from the schema the file holds.
fn decode_one<T: DeserializeOwned>(
    m: &mcap::Message<'_>,
    decoders: &mut BTreeMap<u16, Decoder>,
) -> anyhow::Result<T> {
    match m.channel.message_encoding.as_str() {
        MESSAGE_ENCODING => {
            let decoder = match decoders.entry(m.channel.id) {
                std::collections::btree_map::Entry::Occupied(e) => e.into_mut(),
                std::collections::btree_map::Entry::Vacant(e) => {
                    let schema = m
                        .channel
                        .schema
                        .as_ref()
                        .ok_or_else(|| anyhow!("a protobuf channel without a schema"))?;
                    e.insert(Decoder::new(&schema.data, &schema.name)?)
                }
            };
            Ok(serde_json::from_value(decoder.to_value(&m.data)?)?)
        }
        JSON_ENCODING => Ok(serde_json::from_slice(&m.data)?),
        other => bail!(
            "message encoding '{other}' (polyarm reads {MESSAGE_ENCODING}, and {JSON_ENCODING} from older recordings)"
        ),
    }
}

/// Writes the traces as the CSV of `polyarm export --csv`: t, q, q̇, q̈, tip,
/// the command applied, clearances, end-to-end latency and command age.
///
/// # Errors
/// The file cannot be written.
pub fn write_csv(rows: &[TraceRow], path: &Path) -> anyhow::Result<u64> {
    use std::io::Write;
    let n = rows.first().map_or(0, |r| r.q.len());
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut out = std::io::BufWriter::new(file);
    let mut header = String::from("t_s");
    for prefix in ["q", "qd", "qdd"] {
        for i in 1..=n {
            header.push_str(&format!(",{prefix}{i}"));
        }
    }
    header.push_str(",tip_x,tip_y");
    for i in 1..=n {
        header.push_str(&format!(",cmd{i}"));
    }
    header.push_str(",clearance_m,self_clearance_m,end_to_end_ns,command_age");
    writeln!(out, "{header}")?;
    let opt = |v: Option<f64>| v.map_or_else(|| "NaN".to_string(), |v| format!("{v:.6e}"));
    for r in rows {
        write!(out, "{:.6}", r.t_s)?;
        for v in r.q.iter().chain(&r.qd).chain(&r.qdd) {
            write!(out, ",{v:.6e}")?;
        }
        write!(out, ",{:.6e},{:.6e}", r.tip.x, r.tip.y)?;
        for v in &r.qd_applied {
            write!(out, ",{v:.6e}")?;
        }
        writeln!(
            out,
            ",{},{},{},{}",
            opt(r.clearance_m),
            opt(r.self_clearance_m),
            r.end_to_end_ns,
            r.command_age
        )?;
    }
    out.flush()?;
    Ok(rows.len() as u64)
}
