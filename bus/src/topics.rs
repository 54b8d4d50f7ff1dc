//! The topic table: each topic's name, publisher, consumers and QoS (the
//! shared memory they take is bounded in [`crate::shm_budget`]). Nobody else
//! spells a service name; the ports on them are opened by [`crate::open`].
//!
//! Every topic is a publish-subscribe service plus an event service of the same
//! name: the publisher notifies after each send, so subscribers block in a
//! WaitSet instead of polling.
//!
//! QoS reasons (each sized to what the pipeline needs, since iceoryx2
//! preallocates shared memory for the worst case the QoS allows):
//! - `max_publishers = 1` on every topic: one clock, one planner, one IK, one
//!   safety filter. A second one is refused at port creation.
//! - `subscriber_max_buffer_size = 128` with safe overflow: every stage answers
//!   every cycle in order, so a scheduling stall of up to 128 cycles (128 ms at
//!   1 kHz; stalls of 20–70 ms were measured on the 2-core VM this was built on)
//!   shows up as late cycles, not as lost ones. A longer one overwrites the
//!   oldest sample instead of blocking the publisher. The observers' places
//!   are no deeper: iceoryx2 sizes every place of a service at its largest
//!   queue, so seconds of history for the recorder would multiply every
//!   topic's segment; it keeps up by its scheduling instead
//!   ([`crate::sched::apply_observer`]).
//! - `history_size = 0`: a late joiner must not act on an old cycle.
//! - `max_subscribers`: the real consumers, the recorder, `polyarm top`, and
//!   one spare for another observer (the `iox2` tool or a test). Observers
//!   hold a subscriber only ([`crate::open::tap`]): they poll, so the publisher's notify
//!   never wakes them and they add no syscall to a cycle.
//! - `max_loaned_samples = 1`: each stage loans one sample per cycle,
//!   computes its payload in place ([`crate::ports::SliceOutlet::loan`]) and sends it.

use config::Role;

/// A topic's name below `polyarm/<namespace>/` and its fan-out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Topic {
    pub path: &'static str,
    /// Consumers that hold a subscriber, including one spare.
    pub max_subscribers: usize,
    /// Who publishes it.
    pub publisher_role: Role,
    /// The roles that consume it (observers aside): a topic crosses to the
    /// other half of a split stack when one of them runs there.
    pub consumers: &'static [Role],
    /// Payload values per link (the slice is this × n long; 0 for a fixed struct).
    pub values_per_link: usize,
}

/// Subscribers every topic keeps for observers: the recorder, `polyarm top`, a spare.
pub const OBSERVERS: usize = 3;

/// `arm_sim` → planner, ik, safety (+ observers).
pub const STATE: Topic = Topic {
    path: "arm/state",
    max_subscribers: 3 + OBSERVERS,
    publisher_role: Role::ArmSim,
    consumers: &[Role::Planner, Role::Ik, Role::Safety],
    values_per_link: 2,
};
/// planner → ik (+ observers).
pub const SETPOINT: Topic = Topic {
    path: "planner/setpoint",
    max_subscribers: 1 + OBSERVERS,
    publisher_role: Role::Planner,
    consumers: &[Role::Ik],
    values_per_link: 0,
};
/// ik → safety (+ observers).
pub const REFERENCE: Topic = Topic {
    path: "ik/reference",
    max_subscribers: 1 + OBSERVERS,
    publisher_role: Role::Ik,
    consumers: &[Role::Safety],
    values_per_link: 3,
};
/// safety → arm_sim (+ observers).
pub const COMMAND: Topic = Topic {
    path: "safety/command",
    max_subscribers: 1 + OBSERVERS,
    publisher_role: Role::Safety,
    consumers: &[Role::ArmSim],
    values_per_link: 1,
};
/// arm_sim → observers only: what each tick did (off the loop).
pub const TRACE: Topic = Topic {
    path: "arm/trace",
    max_subscribers: OBSERVERS,
    publisher_role: Role::ArmSim,
    consumers: &[],
    values_per_link: 4,
};

/// planner → observers only: its tip against the plan, per state (off the loop).
pub const TRACKING: Topic = Topic {
    path: "planner/tracking",
    max_subscribers: OBSERVERS,
    publisher_role: Role::Planner,
    consumers: &[],
    values_per_link: 0,
};

pub const ALL: [Topic; 6] = [STATE, SETPOINT, REFERENCE, COMMAND, TRACE, TRACKING];

pub const BUFFER: usize = 128;
pub(crate) const MAX_NODES: usize = 8;

/// Full service name, `polyarm/<namespace>/<path>`.
pub fn service_name(namespace: &str, topic: &Topic) -> String {
    format!("polyarm/{namespace}/{}", topic.path)
}
