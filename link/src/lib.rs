//! `polyarm-link`: the process that joins the two halves of a polyarm stack
//! split over two hosts, e.g. safety and arm_sim on the arm's controller and
//! the planner and the IK on a workstation.
//!
//! It runs the iceoryx2 tunnel (`iceoryx2-link` + `iceoryx2-link-tunnel`)
//! over a Zenoh session (`iceoryx2-integrations-zenoh-link-carrier`), as a
//! library inside a polyarm role: the allowlist comes from the stack's own
//! topic table ([`bus::half`]), the wake-ups from the stack's event services,
//! and its report says what the link took, measured on the samples it carried.
//!
//! It must never decide anything, alter a sample, or carry a topic that does
//! not cross: a topic both halves publish would have two clocks, two IKs.

pub mod measure;
pub mod node;
pub mod zenoh_config;

pub use node::{run, LinkArgs};
