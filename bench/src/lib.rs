//! Measurements of the whole stack from outside it: `polyarm bench` (the
//! stack's latency against a copy-forward floor pipeline and a raw two-hop
//! [`ring`]), `polyarm chaos` (stalls and kills injected into a running stack
//! at random moments, each trial judged from what the run reports) and
//! `polyarm claims` (the paper's claims for its network, measured against the
//! exact inverse and the pseudo-inverse).
//!
//! [`latency`] is the bench, [`report`] its tables, [`ring_floor`] its second
//! floor; [`chaos`] the fault matrix; [`claims`] the paper's claims.
//!
//! A bench starts the stack only through the `launch` crate's public API or
//! the `polyarm` binary, as a user would: it must never reach into a running
//! process, or judge a run by a looser rule than `polyarm run` does.

// serde_json's json! macro recurses once per key; the reports have many.
#![recursion_limit = "512"]

pub mod chaos;
pub mod claims;
pub mod latency;
pub mod report;
pub mod ring;
pub mod ring_floor;
