//! Opening a topic's ports: its publish-subscribe and event services with
//! the stack's QoS ([`crate::topics`] says why each is what it is) plus this
//! half's room for the link, and the outlets, inlets and observer taps on them.

use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::prelude::*;

use crate::error::BusError;
use crate::messages::{
    CommandHeader, ReferenceHeader, SetpointMsg, StateHeader, TraceHeader, TrackingMsg,
};
use crate::namespace::Namespace;
use crate::ports::{
    SetpointInlet, SetpointOutlet, SliceInlet, SliceOutlet, SliceTap, StructOutlet, StructTap,
};
use crate::topics::{
    Topic, BUFFER, COMMAND, MAX_NODES, REFERENCE, SETPOINT, STATE, TRACE, TRACKING,
};

fn name_of(ns: &Namespace, topic: &Topic) -> Result<ServiceName, BusError> {
    let full = ns.service_name(topic);
    ServiceName::new(&full).map_err(|e| BusError::Service {
        service: full.clone(),
        reason: format!("{e:?}"),
    })
}

fn event_ports(
    node: &Node<ipc::Service>,
    ns: &Namespace,
    topic: &Topic,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, BusError> {
    let full = ns.service_name(topic);
    let extra = ns.extra_ports(topic);
    node.service_builder(&name_of(ns, topic)?)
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

fn publisher_error(ns: &Namespace, topic: &Topic, e: PublisherCreateError) -> BusError {
    let service = ns.service_name(topic);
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
        let full = $ns.service_name(&$topic);
        let extra = $ns.extra_ports(&$topic);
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
            ns: &Namespace,
            links: usize,
        ) -> Result<SliceOutlet<$header>, BusError> {
            let service = open_pubsub!(node, ns, $topic, [f64], $header)?;
            let publisher = service
                .publisher_builder()
                .initial_max_slice_len($topic.values_per_link * links)
                .max_loaned_samples(1)
                .create()
                .map_err(|e| publisher_error(ns, &$topic, e))?;
            let notifier = event_ports(node, ns, &$topic)?
                .notifier_builder()
                .create()
                .map_err(|e| BusError::Port {
                    service: ns.service_name(&$topic),
                    reason: format!("notifier: {e:?}"),
                })?;
            Ok(SliceOutlet {
                service: ns.service_name(&$topic),
                publisher,
                notifier,
            })
        }

        /// # Errors
        /// [`BusError`] naming the service.
        pub fn $inlet(
            node: &Node<ipc::Service>,
            ns: &Namespace,
        ) -> Result<SliceInlet<$header>, BusError> {
            let service = open_pubsub!(node, ns, $topic, [f64], $header)?;
            let port_err = |what: &str, e: String| BusError::Port {
                service: ns.service_name(&$topic),
                reason: format!("{what}: {e}"),
            };
            let subscriber = service
                .subscriber_builder()
                .buffer_size(BUFFER)
                .create()
                .map_err(|e| port_err("subscriber", format!("{e:?}")))?;
            let listener = event_ports(node, ns, &$topic)?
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
                service: $ns.service_name(&$topic),
                reason: format!("notifier: {e:?}"),
            })?;
        Ok(StructOutlet {
            service: $ns.service_name(&$topic),
            publisher,
            notifier,
        })
    }};
}

/// # Errors
/// [`BusError`] naming the service, or [`BusError::PublisherTaken`].
pub fn setpoint_outlet(
    node: &Node<ipc::Service>,
    ns: &Namespace,
) -> Result<SetpointOutlet, BusError> {
    struct_outlet!(node, ns, SETPOINT, SetpointMsg)
}

/// # Errors
/// [`BusError`] naming the service, or [`BusError::PublisherTaken`].
pub fn tracking_outlet(
    node: &Node<ipc::Service>,
    ns: &Namespace,
) -> Result<StructOutlet<TrackingMsg>, BusError> {
    struct_outlet!(node, ns, TRACKING, TrackingMsg)
}

/// # Errors
/// [`BusError`] naming the service.
pub fn setpoint_inlet(
    node: &Node<ipc::Service>,
    ns: &Namespace,
) -> Result<SetpointInlet, BusError> {
    let service = open_pubsub!(node, ns, SETPOINT, SetpointMsg, ())?;
    let port_err = |what: &str, e: String| BusError::Port {
        service: ns.service_name(&SETPOINT),
        reason: format!("{what}: {e}"),
    };
    let subscriber = service
        .subscriber_builder()
        .buffer_size(BUFFER)
        .create()
        .map_err(|e| port_err("subscriber", format!("{e:?}")))?;
    let listener = event_ports(node, ns, &SETPOINT)?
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
                    service: $ns.service_name(&$topic),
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
pub fn tap(node: &Node<ipc::Service>, ns: &Namespace) -> Result<Taps, BusError> {
    Ok(Taps {
        state: tap_port!(SliceTap, node, ns, STATE, [f64], StateHeader),
        setpoint: tap_port!(StructTap, node, ns, SETPOINT, SetpointMsg, ()),
        tracking: tap_port!(StructTap, node, ns, TRACKING, TrackingMsg, ()),
        reference: tap_port!(SliceTap, node, ns, REFERENCE, [f64], ReferenceHeader),
        command: tap_port!(SliceTap, node, ns, COMMAND, [f64], CommandHeader),
        trace: tap_port!(SliceTap, node, ns, TRACE, [f64], TraceHeader),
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
    ns: &Namespace,
    crossing: &[Topic],
) -> Result<CrossingPorts, BusError> {
    let has = |t: &Topic| crossing.iter().any(|c| c.path == t.path);
    // A tap on `$topic` if it crosses.
    macro_rules! tap_if {
        ($tap:ident, $topic:expr, $payload:ty, $header:ty) => {
            if has(&$topic) {
                Some(tap_port!($tap, node, ns, $topic, $payload, $header))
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
        let listener = event_ports(node, ns, topic)?
            .listener_builder()
            .create()
            .map_err(|e| BusError::Port {
                service: ns.service_name(topic),
                reason: format!("listener: {e:?}"),
            })?;
        ports.listeners.push((*topic, listener));
    }
    Ok(ports)
}
