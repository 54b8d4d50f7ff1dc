//! The recorder and its file: every message of every topic of a namespace,
//! the derived channels (per-hop latency, QP activity, limit margins, joint
//! velocity against its limit) and the 3D scene the live view shows, written
//! to a chunked, zstd-compressed, indexed MCAP file as protobuf with a
//! schema per channel; and the reader that figures, the CSV export and
//! replay take their data from, which also reads the JSON recordings made
//! before protobuf.
//!
//! What each channel is (topic, schema, form) and how the scene is drawn
//! are the `observe` crate's, shared with the live viewer, so a file shows
//! what a live session shows; it is re-exported here as [`channels`],
//! [`derive`] and [`proto`]. [`writer`] owns the file, [`node`] is the
//! recorder process (its tap thread), [`spool`] the history between that
//! thread and the writer thread of [`tape`], and [`read`] reads a recording
//! back.
//!
//! The recorder is an observer: it holds one subscriber per topic and polls
//! it below every stage, so it never wakes on a publisher's notify and never
//! sits on the sense→act path. It must never publish on the stack's topics.

pub use observe::{channels, derive, proto};

pub mod node;
pub mod read;
pub mod spool;
pub mod tape;
pub mod writer;

pub use read::{FileChannel, Recording, TraceRow};
pub use writer::McapSink;
