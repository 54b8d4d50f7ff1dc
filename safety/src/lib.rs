//! The `safety` process: the last stage between any IK and the arm. It turns a
//! joint reference into a joint-velocity command that satisfies every limit row,
//! through one QP that keeps the tip on course when limits bind: solved exactly
//! through its small dual when it can be, by Clarabel otherwise.
//!
//! It must never emit a command outside its rows, nor a non-finite one, nor
//! one the certificate ([`certify`]) refuses: every command it sends keeps
//! every link d_safe from every obstacle, and every joint in its bounds, under
//! whatever the drive may do next (hold it up to H ticks, then brake). On
//! stale, malformed, unsolvable or refused input it sends the drive's brake
//! (`flags::BRAKE`), which that certificate already covers.
//!
//! [`cycle`] holds the tracking law and the filter for one cycle, shared by
//! the process and `polyarm replay`; [`filter`] orchestrates it over [`rows`]
//! (the box and the other rows), [`active_set`], [`dual`] and
//! [`clarabel_qp`], built with [`settings`]; [`barrier`] builds the barrier
//! rows from the scene, [`binding`] which of them bound. None of them touches transport. [`node`] is the only
//! module that talks to the bus; [`lead`] explains its lead misses.

pub mod active_set;
pub mod barrier;
pub mod binding;
pub mod certify;
pub mod clarabel_qp;
pub mod cycle;
pub mod dual;
pub mod filter;
pub mod lead;
pub mod node;
pub mod rows;
pub mod settings;

pub use filter::{FilterError, FilterSettings, Outcome, SafetyFilter};
