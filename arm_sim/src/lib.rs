//! The `arm_sim` process: the simulated arm and the clock of the stack. Each tick
//! it applies the newest command, integrates, publishes the state, and books how
//! every cycle's command came back (on time, late, lost) and how long each hop took.
//!
//! [`sim`], [`cycle_book`], [`monitor`], [`report`] and [`tick_state`] never
//! touch transport; [`tick`] steps the clock's [`tick_state`] over the bus
//! ports it is handed, and [`node`] is the only module that opens them. The arm never moves on a stale or
//! non-finite command: it brakes to rest within the acceleration limit. It must
//! never clamp or correct a command to hide a limit violation: [`monitor`]
//! reports every one.

pub mod clearance_monitor;
pub mod cycle_book;
pub mod monitor;
pub mod node;
pub mod report;
pub mod sim;
pub mod tick;
pub mod tick_state;

pub use sim::{ArmDriver, SimArm};
