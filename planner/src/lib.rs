//! The `planner` process: turns a task into stages (rotate, extend, structure
//! change, tip paths) and publishes the tip setpoint for the next cycle, with the
//! shape hint the polygon IK needs.
//!
//! [`task`] and [`plan`] are the algorithm and never touch transport; [`node`] is
//! the only module that talks to the bus. The planner checks its plan before
//! anything moves and never publishes a setpoint it has not sampled from it.

pub mod node;
pub mod plan;
pub mod search;
pub mod task;

pub use plan::{Plan, PlanError, PlanSample, Stage};
pub use search::{SearchError, SearchReport};
pub use task::{ProfileName, SearchSpec, StageSpec, TaskError, TaskSpec};
