//! The launcher of the polyarm stack: `polyarm run` prepares a run (config,
//! task, plan, every check that can fail before a process starts), starts
//! the four processes (the recorder first, and on a split stack the link to
//! the other half), supervises them (respawn policy, ordered stop that brakes
//! the arm first) and collects their reports into one summary, with the
//! footprint it measured from outside and the figures drawn from the recording.
//!
//! [`run`] is the command, in four steps: [`prepare`] (the part `polyarm
//! chaos` shares), [`start`], [`supervisor`] and [`collect`], in the run
//! [`folder`];
//! [`summary`] merges and prints what a run reports, [`figures`] draws it.
//!
//! The launcher watches the stack from outside: it must never publish or
//! subscribe on the stack's topics, sit on the sense→act path, or judge a
//! run by anything but what the processes, the recording and /proc report.

// serde_json's json! macro recurses once per key; the summary has many.
#![recursion_limit = "512"]

pub mod args;
pub mod collect;
pub mod figures;
pub mod folder;
pub mod footprint;
pub mod interrupt;
pub mod live;
pub mod prepare;
pub mod recorder;
pub mod reports;
pub mod rt_load;
pub mod run;
pub mod split_args;
pub mod start;
pub mod stop;
pub mod summary;
pub mod supervisor;

pub use args::{IkChoice, RunArgs, DEFAULT_TASK};
pub use folder::timestamp;
pub use interrupt::interrupted;
pub use prepare::{prepare, Prepared};
pub use run::run;
