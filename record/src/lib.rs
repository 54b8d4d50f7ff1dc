//! The recorder and its file: every message of every topic of a namespace,
//! plus derived channels (tip error, per-hop latency, QP activity, limit
//! margins), written to a chunked, zstd-compressed, indexed MCAP file as
//! protobuf with a schema per channel (derived by `foxglove::Encode`, which
//! Foxglove reads, live or from a file); and the reader that figures, the
//! CSV export and replay take their data from, which also reads the JSON
//! recordings made before protobuf.
//!
//! [`channels`] says what each channel holds (schemas, message encoding),
//! [`proto`] builds the schemas and decodes protobuf back, [`derive`]
//! computes the derived channels, [`writer`] owns the file, [`node`] is the
//! recorder process and [`read`] reads a recording back.
//!
//! The recorder is an observer: it holds one subscriber per topic and polls
//! it below every stage, so it never wakes on a publisher's notify and never
//! sits on the sense→act path. It must never publish on the stack's topics.

pub mod channels;
pub mod derive;
pub mod node;
pub mod proto;
pub mod read;
pub mod writer;

pub use read::{Recording, TraceRow};
pub use writer::McapSink;
