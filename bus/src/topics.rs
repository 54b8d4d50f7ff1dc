//! Topics, their QoS, and the port helpers. Nobody else spells a service name.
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
//!   oldest sample instead of blocking the publisher.
//! - `history_size = 0`: a late joiner must not act on an old cycle.
//! - `max_subscribers`: the real consumers, the recorder, `polyarm top`, and
//!   one spare for another observer (the `iox2` tool or a test). Observers
//!   hold a subscriber only ([`tap`]): they poll, so the publisher's notify
//!   never wakes them and they add no syscall to a cycle.
//! - `max_loaned_samples = 1`: each stage loans one sample per cycle,
//!   computes its payload in place ([`SliceOutlet::loan`]) and sends it.

use iceoryx2::node::NodeView;
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::prelude::*;
use thiserror::Error;

use crate::messages::{
    CommandHeader, ReferenceHeader, SetpointMsg, StateHeader, TraceHeader, TrackingMsg,
};
pub use crate::ports::{
    Inlet, SetpointInlet, SetpointOutlet, SliceInlet, SliceLoan, SliceOutlet, SliceTap,
    StructOutlet, StructTap,
};

/// A topic's name below `polyarm/<namespace>/` and its fan-out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Topic {
    pub path: &'static str,
    /// Consumers that hold a subscriber, including one spare.
    pub max_subscribers: usize,
    /// Who publishes it, for error messages.
    pub publisher_role: &'static str,
    /// The roles that consume it (observers aside): a topic crosses to the
    /// other half of a split stack when one of them runs there.
    pub consumers: &'static [&'static str],
    /// Payload values per link (the slice is this × n long; 0 for a fixed struct).
    pub values_per_link: usize,
}

/// Subscribers every topic keeps for observers: the recorder, `polyarm top`, a spare.
pub const OBSERVERS: usize = 3;

/// `arm_sim` → planner, ik, safety (+ observers).
pub const STATE: Topic = Topic {
    path: "arm/state",
    max_subscribers: 3 + OBSERVERS,
    publisher_role: "arm_sim",
    consumers: &["planner", "ik", "safety"],
    values_per_link: 2,
};
/// planner → ik (+ observers).
pub const SETPOINT: Topic = Topic {
    path: "planner/setpoint",
    max_subscribers: 1 + OBSERVERS,
    publisher_role: "planner",
    consumers: &["ik"],
    values_per_link: 0,
};
/// ik → safety (+ observers).
pub const REFERENCE: Topic = Topic {
    path: "ik/reference",
    max_subscribers: 1 + OBSERVERS,
    publisher_role: "ik",
    consumers: &["safety"],
    values_per_link: 3,
};
/// safety → arm_sim (+ observers).
pub const COMMAND: Topic = Topic {
    path: "safety/command",
    max_subscribers: 1 + OBSERVERS,
    publisher_role: "safety",
    consumers: &["arm_sim"],
    values_per_link: 1,
};
/// arm_sim → observers only: what each tick did (off the loop).
pub const TRACE: Topic = Topic {
    path: "arm/trace",
    max_subscribers: OBSERVERS,
    publisher_role: "arm_sim",
    consumers: &[],
    values_per_link: 4,
};

/// planner → observers only: its tip against the plan, per state (off the loop).
pub const TRACKING: Topic = Topic {
    path: "planner/tracking",
    max_subscribers: OBSERVERS,
    publisher_role: "planner",
    consumers: &[],
    values_per_link: 0,
};

pub const ALL: [Topic; 6] = [STATE, SETPOINT, REFERENCE, COMMAND, TRACE, TRACKING];

pub const BUFFER: usize = 128;
const MAX_NODES: usize = 8;

/// Per-sample bookkeeping iceoryx2 adds, with alignment, as an upper bound, bytes.
const SAMPLE_OVERHEAD_BOUND: u64 = 256;
/// Management segments of the namespace (nodes, services, events, connections),
/// an upper bound of the ~0.2 MiB measured with 4 nodes, bytes.
const MANAGEMENT_BOUND: u64 = 1 << 20;

/// Upper bound of the /dev/shm bytes a stack of `links` links holds: each
/// publisher's data segment holds every sample its subscribers may buffer or
/// borrow, plus its own loans, each sample a header, the slice and overhead.
/// Measured apparent sizes (README) stay below it: 0.32 MiB against 1.54 MiB
/// at n = 6, 16.4 MiB against 17.8 MiB at n = 1024.
pub fn shm_bound_bytes(links: usize) -> u64 {
    let header = |t: &Topic| -> usize {
        match t.path {
            p if p == STATE.path => std::mem::size_of::<StateHeader>(),
            p if p == SETPOINT.path => std::mem::size_of::<SetpointMsg>(),
            p if p == REFERENCE.path => std::mem::size_of::<ReferenceHeader>(),
            p if p == TRACE.path => std::mem::size_of::<TraceHeader>(),
            p if p == TRACKING.path => std::mem::size_of::<TrackingMsg>(),
            _ => std::mem::size_of::<CommandHeader>(),
        }
    };
    let data: u64 = ALL
        .iter()
        .map(|t| {
            let extra = crate::half::extra_ports(t);
            let subscribers = t.max_subscribers + extra.subscribers;
            let publishers = (1 + extra.publishers) as u64;
            let samples = publishers * (subscribers * (BUFFER + 2) + 2) as u64;
            let payload = (header(t) + t.values_per_link * links * 8) as u64;
            samples * (payload + SAMPLE_OVERHEAD_BOUND)
        })
        .sum();
    data + MANAGEMENT_BOUND
}

/// Why a bus resource could not be set up.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[non_exhaustive]
pub enum BusError {
    #[error("cannot create iceoryx2 node '{role}': {reason}")]
    Node { role: String, reason: String },
    #[error("cannot open service {service}: {reason}")]
    Service { service: String, reason: String },
    #[error("{service} already has its one publisher (max_publishers = 1): another {role} is running in this namespace")]
    PublisherTaken { service: String, role: String },
    #[error("cannot create a port on {service}: {reason}")]
    Port { service: String, reason: String },
    #[error("send on {service} failed: {reason}")]
    Send { service: String, reason: String },
}

/// Full service name, `polyarm/<namespace>/<path>`.
pub fn service_name(namespace: &str, topic: &Topic) -> String {
    format!("polyarm/{namespace}/{}", topic.path)
}

/// File prefix of everything this namespace puts in /dev/shm and /tmp/iceoryx2:
/// `iox2_<namespace>_`, or `iox2_<domain>_` in a half with `link.domain`
/// ([`crate::half::domain`]).
pub fn file_prefix(namespace: &str) -> String {
    format!("iox2_{}_", crate::half::domain().unwrap_or(namespace))
}

/// The iceoryx2 configuration of a namespace: defaults with the namespace's file prefix.
///
/// # Errors
/// [`BusError::Node`] if the prefix is not a valid file name.
pub fn namespace_config(namespace: &str) -> Result<Config, BusError> {
    let mut config = Config::default();
    config.global.prefix =
        FileName::new(file_prefix(namespace).as_bytes()).map_err(|e| BusError::Node {
            role: namespace.to_string(),
            reason: format!("namespace is not a valid file prefix: {e:?}"),
        })?;
    Ok(config)
}

/// What [`clean_namespace`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Cleanup {
    /// Nodes still running in the namespace (nothing shared is removed then).
    pub alive: usize,
    /// Dead nodes whose stale files were removed.
    pub dead_removed: usize,
    /// Whether the namespace's global management segment was removed.
    pub segment_removed: bool,
    /// Static service configs left without an owner (a process that died
    /// while it created the service), removed once no node was alive.
    pub orphaned_services: usize,
}

/// Removes what dead processes of `namespace` left behind and, when no node of the
/// namespace is alive, its global management segment, so that a finished stack
/// leaves no file in /dev/shm or /tmp/iceoryx2.
///
/// # Errors
/// [`BusError::Node`] if the node list cannot be read.
pub fn clean_namespace(namespace: &str) -> Result<Cleanup, BusError> {
    let config = namespace_config(namespace)?;
    let mut cleanup = Cleanup::default();
    let mut dead = Vec::new();
    Node::<ipc::Service>::list(&config, |state| {
        match state {
            NodeState::Alive(_) => cleanup.alive += 1,
            NodeState::Dead(view) => dead.push(view),
            _ => {}
        }
        CallbackProgression::Continue
    })
    .map_err(|e| BusError::Node {
        role: namespace.to_string(),
        reason: format!("listing nodes: {e:?}"),
    })?;
    for view in dead {
        if view
            .blocking_remove_stale_resources(std::time::Duration::from_secs(1))
            .is_ok()
        {
            cleanup.dead_removed += 1;
        }
    }
    if cleanup.alive == 0 {
        // A process killed while it created a service leaves its static
        // config, which no dead node's files name; the next process to open
        // the service then waits on it forever (`HangsInCreation`). With no
        // node alive, no service of the namespace is in use or in creation.
        cleanup.orphaned_services = remove_service_configs(&config);
        // SAFETY: no node of this namespace is alive, and the namespace's prefix
        // is used by polyarm alone, so no process uses the segment.
        cleanup.segment_removed =
            unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&config) }
                .unwrap_or(false);
    }
    Ok(cleanup)
}

/// Removes the namespace's static service configs; how many.
fn remove_service_configs(config: &Config) -> usize {
    let dir = std::path::PathBuf::from(config.global.service_dir().to_string());
    let prefix = config.global.prefix.to_string();
    let suffix = config
        .global
        .service
        .static_config_storage_suffix
        .to_string();
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return 0;
    };
    entries
        .flatten()
        .filter(|e| {
            let name = e.file_name();
            let name = name.to_string_lossy();
            name.starts_with(&prefix) && name.ends_with(&suffix)
        })
        .filter(|e| std::fs::remove_file(e.path()).is_ok())
        .count()
}

/// Whether a node named `role` of `namespace` is alive. A stopped (SIGSTOP)
/// process is alive; a killed one is not. Unreadable lists count as alive, so
/// that a transient error never ends a stage.
pub fn node_alive(namespace: &str, role: &str) -> bool {
    find_node(namespace, role).unwrap_or(true)
}

/// Whether a node named `role` of `namespace` is listed alive; `None` when
/// the node list cannot be read.
pub fn find_node(namespace: &str, role: &str) -> Option<bool> {
    let config = namespace_config(namespace).ok()?;
    let mut alive = false;
    Node::<ipc::Service>::list(&config, |state| {
        if let NodeState::Alive(view) = &state {
            if view
                .details()
                .as_ref()
                .is_some_and(|d| d.name().as_str() == role)
            {
                alive = true;
                return CallbackProgression::Stop;
            }
        }
        CallbackProgression::Continue
    })
    .ok()?;
    Some(alive)
}

/// The alive nodes of `namespace`: name and PID (0 when iceoryx2 cannot tell).
pub fn alive_nodes(namespace: &str) -> Vec<(String, i32)> {
    let Ok(config) = namespace_config(namespace) else {
        return Vec::new();
    };
    let mut nodes = Vec::new();
    let _ = Node::<ipc::Service>::list(&config, |state| {
        if let NodeState::Alive(view) = &state {
            let name = view
                .details()
                .as_ref()
                .map_or_else(String::new, |d| d.name().as_str().to_string());
            let pid = view.id().pid::<ipc::Service>().map_or(0, |p| p.value());
            nodes.push((name, pid));
        }
        CallbackProgression::Continue
    });
    nodes
}

/// Creates this process's node, with files under the namespace's prefix.
///
/// # Errors
/// [`BusError::Node`] with iceoryx2's reason.
pub fn create_node(role: &str, namespace: &str) -> Result<Node<ipc::Service>, BusError> {
    let err = |reason: String| BusError::Node {
        role: role.to_string(),
        reason,
    };
    let config = namespace_config(namespace)?;
    let name = NodeName::new(role).map_err(|e| err(format!("{e:?}")))?;
    NodeBuilder::new()
        .config(&config)
        .name(&name)
        .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
        .create::<ipc::Service>()
        .map_err(|e| err(format!("{e:?}")))
}

fn name_of(namespace: &str, topic: &Topic) -> Result<ServiceName, BusError> {
    let full = service_name(namespace, topic);
    ServiceName::new(&full).map_err(|e| BusError::Service {
        service: full.clone(),
        reason: format!("{e:?}"),
    })
}

fn event_ports(
    node: &Node<ipc::Service>,
    namespace: &str,
    topic: &Topic,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, BusError> {
    let full = service_name(namespace, topic);
    let extra = crate::half::extra_ports(topic);
    node.service_builder(&name_of(namespace, topic)?)
        .event()
        // One publisher per topic, so one notifier: a second is refused
        // (but for the link's, on a topic that crosses to another host).
        .max_notifiers(1 + extra.notifiers)
        .max_listeners(topic.max_subscribers + extra.listeners)
        .max_nodes(MAX_NODES)
        .open_or_create()
        .map_err(|e| BusError::Service {
            service: full,
            reason: format!("event service: {e:?}"),
        })
}

fn publisher_error(namespace: &str, topic: &Topic, e: PublisherCreateError) -> BusError {
    let service = service_name(namespace, topic);
    match e {
        PublisherCreateError::ExceedsMaxSupportedPublishers => BusError::PublisherTaken {
            service,
            role: topic.publisher_role.to_string(),
        },
        other => BusError::Port {
            service,
            reason: format!("{other:?}"),
        },
    }
}

macro_rules! open_pubsub {
    ($node:expr, $ns:expr, $topic:expr, $payload:ty, $header:ty) => {{
        let full = service_name($ns, &$topic);
        let extra = crate::half::extra_ports(&$topic);
        $node
            .service_builder(&name_of($ns, &$topic)?)
            .publish_subscribe::<$payload>()
            .user_header::<$header>()
            .max_publishers(1 + extra.publishers)
            .max_subscribers($topic.max_subscribers + extra.subscribers)
            .max_nodes(MAX_NODES)
            .history_size(0)
            .subscriber_max_buffer_size(BUFFER)
            .subscriber_max_borrowed_samples(1)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(|e| BusError::Service {
                service: full,
                reason: format!(
                    "{e:?} (a process built from another polyarm version, or other QoS?)"
                ),
            })
    }};
}

macro_rules! slice_topic {
    ($outlet:ident, $inlet:ident, $topic:expr, $header:ty) => {
        /// # Errors
        /// [`BusError`] naming the service, or [`BusError::PublisherTaken`].
        pub fn $outlet(
            node: &Node<ipc::Service>,
            namespace: &str,
            links: usize,
        ) -> Result<SliceOutlet<$header>, BusError> {
            let service = open_pubsub!(node, namespace, $topic, [f64], $header)?;
            let publisher = service
                .publisher_builder()
                .initial_max_slice_len($topic.values_per_link * links)
                .max_loaned_samples(1)
                .create()
                .map_err(|e| publisher_error(namespace, &$topic, e))?;
            let notifier = event_ports(node, namespace, &$topic)?
                .notifier_builder()
                .create()
                .map_err(|e| BusError::Port {
                    service: service_name(namespace, &$topic),
                    reason: format!("notifier: {e:?}"),
                })?;
            Ok(SliceOutlet {
                service: service_name(namespace, &$topic),
                publisher,
                notifier,
            })
        }

        /// # Errors
        /// [`BusError`] naming the service.
        pub fn $inlet(
            node: &Node<ipc::Service>,
            namespace: &str,
        ) -> Result<SliceInlet<$header>, BusError> {
            let service = open_pubsub!(node, namespace, $topic, [f64], $header)?;
            let port_err = |what: &str, e: String| BusError::Port {
                service: service_name(namespace, &$topic),
                reason: format!("{what}: {e}"),
            };
            let subscriber = service
                .subscriber_builder()
                .buffer_size(BUFFER)
                .create()
                .map_err(|e| port_err("subscriber", format!("{e:?}")))?;
            let listener = event_ports(node, namespace, &$topic)?
                .listener_builder()
                .create()
                .map_err(|e| port_err("listener", format!("{e:?}")))?;
            Ok(SliceInlet {
                listener,
                subscriber,
            })
        }
    };
}

slice_topic!(state_outlet, state_inlet, STATE, StateHeader);
slice_topic!(
    reference_outlet,
    reference_inlet,
    REFERENCE,
    ReferenceHeader
);
slice_topic!(command_outlet, command_inlet, COMMAND, CommandHeader);
slice_topic!(trace_outlet, trace_inlet, TRACE, TraceHeader);

macro_rules! struct_outlet {
    ($node:expr, $ns:expr, $topic:expr, $payload:ty) => {{
        let service = open_pubsub!($node, $ns, $topic, $payload, ())?;
        let publisher = service
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(|e| publisher_error($ns, &$topic, e))?;
        let notifier = event_ports($node, $ns, &$topic)?
            .notifier_builder()
            .create()
            .map_err(|e| BusError::Port {
                service: service_name($ns, &$topic),
                reason: format!("notifier: {e:?}"),
            })?;
        Ok(StructOutlet {
            service: service_name($ns, &$topic),
            publisher,
            notifier,
        })
    }};
}

/// # Errors
/// [`BusError`] naming the service, or [`BusError::PublisherTaken`].
pub fn setpoint_outlet(
    node: &Node<ipc::Service>,
    namespace: &str,
) -> Result<SetpointOutlet, BusError> {
    struct_outlet!(node, namespace, SETPOINT, SetpointMsg)
}

/// # Errors
/// [`BusError`] naming the service, or [`BusError::PublisherTaken`].
pub fn tracking_outlet(
    node: &Node<ipc::Service>,
    namespace: &str,
) -> Result<StructOutlet<TrackingMsg>, BusError> {
    struct_outlet!(node, namespace, TRACKING, TrackingMsg)
}

/// # Errors
/// [`BusError`] naming the service.
pub fn setpoint_inlet(
    node: &Node<ipc::Service>,
    namespace: &str,
) -> Result<SetpointInlet, BusError> {
    let service = open_pubsub!(node, namespace, SETPOINT, SetpointMsg, ())?;
    let port_err = |what: &str, e: String| BusError::Port {
        service: service_name(namespace, &SETPOINT),
        reason: format!("{what}: {e}"),
    };
    let subscriber = service
        .subscriber_builder()
        .buffer_size(BUFFER)
        .create()
        .map_err(|e| port_err("subscriber", format!("{e:?}")))?;
    let listener = event_ports(node, namespace, &SETPOINT)?
        .listener_builder()
        .create()
        .map_err(|e| port_err("listener", format!("{e:?}")))?;
    Ok(SetpointInlet {
        listener,
        subscriber,
    })
}

/// The subscribers of an observer (the recorder, `polyarm top`): one per
/// topic, without listeners, read by polling.
pub struct Taps {
    pub state: SliceTap<StateHeader>,
    pub setpoint: StructTap<SetpointMsg>,
    pub tracking: StructTap<TrackingMsg>,
    pub reference: SliceTap<ReferenceHeader>,
    pub command: SliceTap<CommandHeader>,
    pub trace: SliceTap<TraceHeader>,
}

/// An observer's subscriber: `$tap { subscriber }` on `$topic`, no listener.
macro_rules! tap_port {
    ($tap:ident, $node:expr, $ns:expr, $topic:expr, $payload:ty, $header:ty) => {{
        let service = open_pubsub!($node, $ns, $topic, $payload, $header)?;
        $tap {
            subscriber: service
                .subscriber_builder()
                .buffer_size(BUFFER)
                .create()
                .map_err(|e| BusError::Port {
                    service: service_name($ns, &$topic),
                    reason: format!("subscriber: {e:?} (every observer place taken?)"),
                })?,
        }
    }};
}

/// Subscribes an observer to every topic of `namespace`. It takes one of the
/// [`OBSERVERS`] places of each topic, and never wakes on a publisher's notify.
///
/// # Errors
/// [`BusError`] naming the service, e.g. when every observer place is taken.
pub fn tap(node: &Node<ipc::Service>, namespace: &str) -> Result<Taps, BusError> {
    Ok(Taps {
        state: tap_port!(SliceTap, node, namespace, STATE, [f64], StateHeader),
        setpoint: tap_port!(StructTap, node, namespace, SETPOINT, SetpointMsg, ()),
        tracking: tap_port!(StructTap, node, namespace, TRACKING, TrackingMsg, ()),
        reference: tap_port!(SliceTap, node, namespace, REFERENCE, [f64], ReferenceHeader),
        command: tap_port!(SliceTap, node, namespace, COMMAND, [f64], CommandHeader),
        trace: tap_port!(SliceTap, node, namespace, TRACE, [f64], TraceHeader),
    })
}

/// `polyarm-link`'s hold on the topics that cross: a tap on each (the link's
/// measure of what came across) and a listener on each event service (the
/// wake for what a local publisher sent). Opening them first, with this
/// half's QoS, makes every crossing service local before the tunnel looks:
/// it then never mirrors one with iceoryx2's defaults, which the stages'
/// QoS (buffer 128, …) would not fit.
pub struct CrossingPorts {
    pub state: Option<SliceTap<StateHeader>>,
    pub setpoint: Option<StructTap<SetpointMsg>>,
    pub reference: Option<SliceTap<ReferenceHeader>>,
    pub command: Option<SliceTap<CommandHeader>>,
    /// One per crossing topic, in the order of `crossing`.
    pub listeners: Vec<(Topic, iceoryx2::port::listener::Listener<ipc::Service>)>,
}

/// Opens [`CrossingPorts`] for `crossing` (observer-only topics never cross).
///
/// # Errors
/// [`BusError`] naming the service.
pub fn crossing_ports(
    node: &Node<ipc::Service>,
    namespace: &str,
    crossing: &[Topic],
) -> Result<CrossingPorts, BusError> {
    let has = |t: &Topic| crossing.iter().any(|c| c.path == t.path);
    // A tap on `$topic` if it crosses.
    macro_rules! tap_if {
        ($tap:ident, $topic:expr, $payload:ty, $header:ty) => {
            if has(&$topic) {
                Some(tap_port!($tap, node, namespace, $topic, $payload, $header))
            } else {
                None
            }
        };
    }
    let mut ports = CrossingPorts {
        state: tap_if!(SliceTap, STATE, [f64], StateHeader),
        setpoint: tap_if!(StructTap, SETPOINT, SetpointMsg, ()),
        reference: tap_if!(SliceTap, REFERENCE, [f64], ReferenceHeader),
        command: tap_if!(SliceTap, COMMAND, [f64], CommandHeader),
        listeners: Vec::with_capacity(crossing.len()),
    };
    for topic in crossing {
        let listener = event_ports(node, namespace, topic)?
            .listener_builder()
            .create()
            .map_err(|e| BusError::Port {
                service: service_name(namespace, topic),
                reason: format!("listener: {e:?}"),
            })?;
        ports.listeners.push((*topic, listener));
    }
    Ok(ports)
}
