//! A stack split over two hosts (two halves), as the bus sees it: which topics cross to
//! the other half, and the QoS a crossing topic needs. The half itself (its
//! roles, carrier and endpoints) is `config::LinkConfig`.
//!
//! `polyarm-link` relays a crossing topic with one publisher and one
//! subscriber of its own on each side (the iceoryx2 tunnel's bridge), plus a
//! notifier and a listener on the topic's event service, and taps it to
//! measure the link. So on a crossing topic every process of the half opens
//! the service with room for them ([`ExtraPorts::CROSSING`], through
//! [`crate::namespace::Namespace`]); the other topics keep the whole stack's
//! QoS, and a second publisher there is still refused. The table is left
//! out of the config hash: the two halves differ in it.

use config::LinkConfig;

use crate::topics::{Topic, ALL};

/// Node name of the link process in a half's namespace.
pub const LINK_ROLE: &str = "link";

/// The topics the link of `half` carries, both ways (none for a whole stack).
pub fn crossing(half: &LinkConfig) -> Vec<Topic> {
    if !half.linked() {
        return Vec::new();
    }
    ALL.into_iter().filter(|t| crosses(t, half)).collect()
}

/// A topic crosses when its publisher and one of its consumers are on
/// different halves.
fn crosses(topic: &Topic, half: &LinkConfig) -> bool {
    let here = half.runs(topic.publisher_role);
    topic.consumers.iter().any(|c| half.runs(*c) != here)
}

/// Ports `polyarm-link` adds to a crossing topic on each side: the tunnel
/// bridge's publisher, subscriber, notifier and listener, and the link's tap.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ExtraPorts {
    pub publishers: usize,
    pub subscribers: usize,
    pub notifiers: usize,
    pub listeners: usize,
}

impl ExtraPorts {
    /// What a crossing topic keeps room for.
    pub const CROSSING: ExtraPorts = ExtraPorts {
        publishers: 1,
        subscribers: 2,
        notifiers: 1,
        listeners: 2,
    };
}

#[cfg(test)]
mod tests {
    use super::*;
    use config::{Carrier, Role};

    fn half(roles: &[Role]) -> LinkConfig {
        LinkConfig {
            carrier: Carrier::Zenoh,
            roles: roles.to_vec(),
            connect: vec!["tcp/10.0.0.1:7447".into()],
            ..LinkConfig::default()
        }
    }

    #[test]
    fn state_and_reference_cross_between_the_arm_host_and_the_planning_host() {
        use Role::*;
        let paths = |h: &LinkConfig| crossing(h).iter().map(|t| t.path).collect::<Vec<_>>();
        let a = half(&[ArmSim, Safety]);
        let b = half(&[Planner, Ik]);
        assert_eq!(paths(&a), vec!["arm/state", "ik/reference"]);
        assert_eq!(paths(&a), paths(&b));
        // The IK alone elsewhere (a GPU box): its inputs and its output cross.
        let gpu = half(&[Ik]);
        assert_eq!(
            paths(&gpu),
            vec!["arm/state", "planner/setpoint", "ik/reference"]
        );
        assert!(crossing(&LinkConfig::default()).is_empty());
    }
}
