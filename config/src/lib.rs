//! The polyarm stack configuration: one TOML file every process loads, its
//! compiled-in defaults, `key=value` overrides, validation with one-line
//! errors, and the four [`Role`]s of a stack.
//!
//! This crate sits below every other polyarm crate. It holds data and its
//! checks only: it must never open a port, start a process, read a clock or
//! log; what a process does with a warning ([`StackConfig::warnings`]) is
//! the process's business.

mod link;
mod load;
mod role;
mod stack;
mod validate;

pub use link::{valid_name, Carrier, LinkConfig, NAME_RULE};
pub use role::{Role, UnknownRole};
pub use stack::{
    fnv1a, ms_to_cycles, ArmConfig, IkConfig, IkSolver, LimitsConfig, NodeConfig, PerJoint,
    RealtimeMode, SafetyConfig, StackConfig, DEFAULT_DEADLINE_MS, DEFAULT_LEAD_CYCLES,
    DEFAULT_LEAD_MS, MAX_DEADLINE_CYCLES, MAX_LEAD_CYCLES,
};

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Why a configuration was refused.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum ConfigError {
    #[error("cannot read config {path}: {reason}")]
    Read { path: String, reason: String },
    #[error("config {source_name}: {reason}")]
    Parse { source_name: String, reason: String },
    #[error("--set '{text}': expected key=value")]
    SetSyntax { text: String },
    #[error("config key '{key}' {reason}")]
    Invalid { key: String, reason: String },
}

/// The wait strategy of every process of a stack (`node.wait`); what each
/// does is `bus::wait`'s.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum WaitStrategy {
    /// Block in the WaitSet.
    Event,
    /// Poll with yield, for machines with a spare core per process.
    Spin,
    /// Poll only where the stage expects an input soon, for a bounded time.
    #[default]
    Hybrid,
}

impl WaitStrategy {
    pub fn name(self) -> &'static str {
        match self {
            WaitStrategy::Event => "event",
            WaitStrategy::Spin => "spin",
            WaitStrategy::Hybrid => "hybrid",
        }
    }
}
