//! The `ik` process: turns the planner's tip setpoints into joint references
//! q_ref, q̇_ref, q̈_ref, with the exact polygon inverse, the paper's neural
//! network ([`nn`]) or the pseudo-inverse baseline.
//!
//! [`solver`] is the algorithm and never touches transport; [`plugin`] is the
//! interface any IK implements ([`IkPlugin`]: reset, solve), and [`node`], the
//! only module that talks to the bus, makes a process of any plugin. The IK never commands the arm: its output goes
//! through `safety`, so a wrong or dead IK can at worst make the arm stop.

pub mod calculator;
pub mod error;
pub mod floor;
pub mod nn;
pub mod node;
pub mod plugin;
pub mod solver;
pub mod weights;

pub use calculator::Setpoint;
pub use error::IkError;
pub use nn::{Network, NnIk};
pub use plugin::IkPlugin;
pub use solver::{solve_once, PinvIk, PolygonIk, Solution};
pub use weights::NnError;
