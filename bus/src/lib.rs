//! Everything the polyarm processes share over iceoryx2: message types, topic
//! names and QoS, monotonic stamps, the node helpers and the runtime. The
//! configuration they all load is the `config` crate's.
//!
//! A process opens its ports in its [`Namespace`] ([`open`]). A stage loans
//! its output sample ([`ports::SliceOutlet::loan`]), computes
//! into it in place and sends it; receivers read each sample in place
//! ([`ports::SliceInlet::drain`]).
//!
//! This is the only crate of the control stack that touches iceoryx2
//! (`polyarm-link` bridges it to another host). It holds no control logic and
//! must never decide what the arm does; it only carries what others decided.

#[cfg(feature = "alloc-count")]
pub mod alloc_count;
pub mod error;
pub mod listener_inlet;
pub mod messages;
pub mod namespace;
pub mod node;
pub mod observer;
pub mod open;
pub mod ports;
pub mod process;
pub mod ring;
pub mod runtime;
pub mod sched;
pub mod shm_budget;
pub mod split;
pub mod stats;
pub mod time;
pub mod timer;
pub mod topics;
pub mod wait;

pub use error::BusError;
pub use iceoryx2;
pub use namespace::Namespace;
pub use shm_budget::shm_bound_bytes;
