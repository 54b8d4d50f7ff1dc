//! The `safety` process: the last stage between any IK and the arm. It turns a
//! joint reference into a joint-velocity command that satisfies every limit row,
//! through one Clarabel QP that keeps the tip on course when limits bind.
//!
//! It must never emit a command outside its rows, nor a non-finite one: on stale,
//! malformed or unsolvable input it brakes toward zero within the acceleration
//! limit. [`filter`] is the algorithm and never touches transport; [`node`] is the
//! only module that talks to the bus.

pub mod barrier;
pub mod filter;
pub mod history;
pub mod node;

pub use filter::{FilterError, FilterSettings, Outcome, SafetyFilter};
