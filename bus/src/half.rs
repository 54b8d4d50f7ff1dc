//! A stack split over two hosts: which roles run here, which topics cross to
//! the other half, and the QoS a crossing topic needs.
//!
//! `polyarm-link` relays a crossing topic with one publisher and one
//! subscriber of its own on each side (the iceoryx2 tunnel's bridge), plus a
//! notifier and a listener on the topic's event service, and taps it to
//! measure the link. So on a crossing topic every process of the half opens
//! the service with room for them ([`extra_ports`]); the other topics keep
//! the whole stack's QoS, and a second publisher there is still refused.
//! The table is left out of the config hash: the two halves differ in it.

use std::sync::OnceLock;

use serde::{Deserialize, Serialize};

use crate::config::ConfigError;
use crate::topics::{Topic, ALL};

/// The four roles of a stack, in start order.
pub const ROLES: [&str; 4] = ["arm_sim", "safety", "ik", "planner"];

/// Node name of the link process in a half's namespace.
pub const LINK_ROLE: &str = "link";

/// How a half reaches the other one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Carrier {
    /// No other half: the whole stack runs here.
    #[default]
    None,
    /// The iceoryx2 tunnel over a Zenoh session.
    Zenoh,
}

/// `[link]`: the half of the stack this host runs, and how it reaches the other.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkConfig {
    pub carrier: Carrier,
    /// The roles this host runs; all four without a carrier.
    pub roles: Vec<String>,
    /// Zenoh endpoints to listen on, e.g. `tcp/10.0.0.1:7447`.
    pub listen: Vec<String>,
    /// Zenoh endpoints of the other half to connect to.
    pub connect: Vec<String>,
    /// A Zenoh config file (JSON5) for everything else, e.g. TLS; the
    /// endpoints above are set on top of it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub zenoh_config: Option<String>,
    /// With the other half gone this long (no Zenoh peer), the link exits and
    /// the half stops: safety brakes the arm, or the planner and IK exit, s.
    pub peer_timeout_s: f64,
    /// The iceoryx2 domain of this half: its files are `iox2_<domain>_…`
    /// instead of `iox2_<namespace>_…`. Unset: the namespace. Two halves on
    /// one machine with different domains share no file: only the link joins
    /// them (the services keep the namespace's names).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub domain: Option<String>,
}

impl Default for LinkConfig {
    fn default() -> Self {
        Self {
            carrier: Carrier::None,
            roles: ROLES.iter().map(|r| r.to_string()).collect(),
            listen: Vec::new(),
            connect: Vec::new(),
            zenoh_config: None,
            peer_timeout_s: 3.0,
            domain: None,
        }
    }
}

impl LinkConfig {
    /// Whether `role` runs on this host.
    pub fn runs(&self, role: &str) -> bool {
        self.roles.iter().any(|r| r == role)
    }

    /// Whether the stack is split and this half reaches the other over a carrier.
    pub fn linked(&self) -> bool {
        self.carrier != Carrier::None
    }

    /// The topics the link carries, both ways.
    pub fn crossing(&self) -> Vec<Topic> {
        if !self.linked() {
            return Vec::new();
        }
        ALL.into_iter().filter(|t| crosses(t, self)).collect()
    }

    /// # Errors
    /// [`ConfigError::Invalid`] naming the `link.*` key at fault.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |key: &str, reason: String| {
            Err(ConfigError::Invalid {
                key: format!("link.{key}"),
                reason,
            })
        };
        if let Some(r) = self.roles.iter().find(|r| !ROLES.contains(&r.as_str())) {
            return bad(
                "roles",
                format!("has '{r}'; the roles are {}", ROLES.join(", ")),
            );
        }
        for (i, r) in self.roles.iter().enumerate() {
            if self.roles[..i].contains(r) {
                return bad("roles", format!("names '{r}' twice"));
            }
        }
        if let Some(d) = self.domain.as_deref().filter(|d| !valid_name(d)) {
            return bad("domain", format!("'{d}' must be {NAME_RULE}"));
        }
        match self.carrier {
            Carrier::None if self.roles.len() != ROLES.len() => bad(
                "roles",
                format!(
                    "= [{}] leaves out roles, which only a linked half may do (carrier = \"zenoh\")",
                    self.roles.join(", ")
                ),
            ),
            Carrier::Zenoh if self.roles.is_empty() || self.roles.len() == ROLES.len() => bad(
                "roles",
                "must name some of the four roles, not none or all, on a linked half".into(),
            ),
            Carrier::Zenoh if self.listen.is_empty() && self.connect.is_empty() => bad(
                "listen",
                "and link.connect are both empty: a linked half needs an endpoint".into(),
            ),
            Carrier::Zenoh if self.runs("arm_sim") != self.runs("safety") => bad(
                "roles",
                "must keep arm_sim and safety on one host: the sense→act path (state → safety → command) must not cross a network".into(),
            ),
            _ => {
                let endpoints = self.listen.iter().chain(&self.connect);
                if let Some(e) = endpoints.clone().find(|e| !valid_endpoint(e)) {
                    return bad(
                        "listen",
                        format!("or link.connect has '{e}', not a Zenoh endpoint like tcp/10.0.0.1:7447"),
                    );
                }
                if !(self.peer_timeout_s.is_finite() && self.peer_timeout_s > 0.0) {
                    return bad("peer_timeout_s", format!("= {} must be > 0", self.peer_timeout_s));
                }
                Ok(())
            }
        }
    }
}

/// What [`valid_name`] accepts, for messages.
pub const NAME_RULE: &str = "1-32 characters of A-Z a-z 0-9 _ -";

/// A namespace or domain: 1–32 characters of `[A-Za-z0-9_-]`, so that it
/// makes a valid file prefix and service name.
pub fn valid_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= 32
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
}

/// `proto/host:port` (Zenoh's locator), e.g. `tcp/10.0.0.1:7447`.
fn valid_endpoint(e: &str) -> bool {
    e.split_once('/').is_some_and(|(proto, addr)| {
        !proto.is_empty()
            && proto.chars().all(|c| c.is_ascii_alphanumeric() || c == '-')
            && !addr.is_empty()
            && !addr.contains(char::is_whitespace)
    })
}

/// A topic crosses when its publisher and one of its consumers are on
/// different halves.
fn crosses(topic: &Topic, half: &LinkConfig) -> bool {
    let here = half.runs(topic.publisher_role);
    topic.consumers.iter().any(|c| half.runs(c) != here)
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

static CROSSING: OnceLock<Vec<&'static str>> = OnceLock::new();
static DOMAIN: OnceLock<Option<String>> = OnceLock::new();

/// Sets, once per process, which topics of this half cross (every process of
/// a half must open them with the same QoS) and the half's iceoryx2 domain.
/// Called by [`crate::node::CommonArgs::load_config`]; a later call is ignored.
pub fn set_half(half: &LinkConfig) {
    let _ = CROSSING.set(half.crossing().iter().map(|t| t.path).collect());
    let _ = DOMAIN.set(half.domain.clone());
}

/// This process's iceoryx2 domain (`link.domain`), if [`set_half`] set one.
pub fn domain() -> Option<&'static str> {
    DOMAIN.get().and_then(|d| d.as_deref())
}

/// Room a topic's services keep for the link's ports (none unless it crosses).
pub fn extra_ports(topic: &Topic) -> ExtraPorts {
    let crossing = CROSSING.get().is_some_and(|c| c.contains(&topic.path));
    if crossing {
        ExtraPorts {
            publishers: 1,
            subscribers: 2,
            notifiers: 1,
            listeners: 2,
        }
    } else {
        ExtraPorts::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn half(roles: &[&str]) -> LinkConfig {
        LinkConfig {
            carrier: Carrier::Zenoh,
            roles: roles.iter().map(|r| r.to_string()).collect(),
            connect: vec!["tcp/10.0.0.1:7447".into()],
            ..LinkConfig::default()
        }
    }

    #[test]
    fn state_and_reference_cross_between_the_arm_host_and_the_planning_host() {
        let paths = |h: &LinkConfig| h.crossing().iter().map(|t| t.path).collect::<Vec<_>>();
        let a = half(&["arm_sim", "safety"]);
        let b = half(&["planner", "ik"]);
        assert_eq!(paths(&a), vec!["arm/state", "ik/reference"]);
        assert_eq!(paths(&a), paths(&b));
        // The IK alone elsewhere (a GPU box): its inputs and its output cross.
        let gpu = half(&["ik"]);
        assert_eq!(
            paths(&gpu),
            vec!["arm/state", "planner/setpoint", "ik/reference"]
        );
        assert!(LinkConfig::default().crossing().is_empty());
    }

    #[test]
    fn a_half_needs_a_carrier_some_roles_and_an_endpoint() {
        assert!(half(&["arm_sim", "safety"]).validate().is_ok());
        assert!(LinkConfig::default().validate().is_ok());
        let mut h = half(&["arm_sim", "safety"]);
        h.connect.clear();
        assert!(h
            .validate()
            .unwrap_err()
            .to_string()
            .contains("link.listen"));
        assert!(half(&ROLES).validate().is_err());
        assert!(half(&["arm_sim", "arm"]).validate().is_err());
        assert!(half(&["ik", "ik"]).validate().is_err());
        let mut h = half(&["ik"]);
        h.connect = vec!["10.0.0.1:7447".into()];
        assert!(h.validate().is_err());
        let e = half(&["arm_sim", "planner"]).validate().unwrap_err();
        assert!(e.to_string().contains("sense→act"), "{e}");
        let split = LinkConfig {
            roles: vec!["ik".into()],
            ..LinkConfig::default()
        };
        assert!(split.validate().is_err());
    }

    #[test]
    fn a_domain_is_a_file_prefix_or_refused() {
        let mut h = half(&["ik", "planner"]);
        h.domain = Some("host-b_2".into());
        assert!(h.validate().is_ok());
        for bad in ["", "a/b", "dot.ted", &"x".repeat(33)] {
            h.domain = Some(bad.into());
            let e = h.validate().unwrap_err().to_string();
            assert!(e.starts_with("config key 'link.domain'"), "{bad:?}: {e}");
        }
    }
}
