//! Everything the polyarm processes share: message types, topic names and QoS,
//! the stack configuration, monotonic stamps, and the node helpers.
//!
//! A stage loans its output sample ([`ports::SliceOutlet::loan`]), computes
//! into it in place and sends it; receivers read each sample in place
//! ([`ports::SliceInlet::drain`]).
//!
//! This is the only crate of the control stack that touches iceoryx2
//! (`polyarm-link` bridges it to another host). It holds no control logic and
//! must never decide what the arm does; it only carries what others decided.

#[cfg(feature = "alloc-count")]
pub mod alloc_count;
pub mod config;
pub mod half;
pub mod messages;
pub mod node;
pub mod ports;
pub mod ring;
pub mod runtime;
pub mod sched;
pub mod stats;
pub mod time;
pub mod timer;
pub mod topics;
pub mod wait;

pub use config::{ConfigError, IkSolver, StackConfig};
pub use iceoryx2;
pub use topics::BusError;
