//! The recorder and its file: every message of every topic of a namespace,
//! plus derived channels (tip error, per-hop latency, QP activity, limit
//! margins), written to a chunked, indexed MCAP file as JSON with a JSON
//! Schema per channel, which Foxglove plots without plugins; and the reader
//! that figures, the CSV export and replay take their data from.
//!
//! [`channels`] says what each channel holds (schemas, message encoding),
//! [`derive`] computes the derived channels, [`writer`] owns the file,
//! [`node`] is the recorder process and [`read`] reads a recording back.
//!
//! The recorder is an observer: it holds one subscriber per topic and polls
//! it at a low priority, so it never wakes on a publisher's notify and never
//! sits on the sense→act path. It must never publish on the stack's topics.

pub mod channels;
pub mod derive;
pub mod node;
pub mod read;
pub mod writer;

pub use read::{Recording, TraceRow};
pub use writer::McapSink;
