//! `[link]`: a stack split over two hosts, the roles this half runs and how it
//! reaches the other half. Which topics then cross is the bus's business
//! (`bus::half`); this is only the configuration and its checks.

use serde::{Deserialize, Serialize};

use crate::{ConfigError, Role};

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
    pub roles: Vec<Role>,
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
            roles: Role::ALL.to_vec(),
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
    pub fn runs(&self, role: Role) -> bool {
        self.roles.contains(&role)
    }

    /// Whether the stack is split and this half reaches the other over a carrier.
    pub fn linked(&self) -> bool {
        self.carrier != Carrier::None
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
        for (i, r) in self.roles.iter().enumerate() {
            if self.roles[..i].contains(r) {
                return bad("roles", format!("names '{r}' twice"));
            }
        }
        if let Some(d) = self.domain.as_deref().filter(|d| !valid_name(d)) {
            return bad("domain", format!("'{d}' must be {NAME_RULE}"));
        }
        match self.carrier {
            Carrier::None if self.roles.len() != Role::ALL.len() => bad(
                "roles",
                format!(
                    "= [{}] leaves out roles, which only a linked half may do (carrier = \"zenoh\")",
                    self.roles.iter().map(|r| r.name()).collect::<Vec<_>>().join(", ")
                ),
            ),
            Carrier::Zenoh if self.roles.is_empty() || self.roles.len() == Role::ALL.len() => bad(
                "roles",
                "must name some of the four roles, not none or all, on a linked half".into(),
            ),
            Carrier::Zenoh if self.listen.is_empty() && self.connect.is_empty() => bad(
                "listen",
                "and link.connect are both empty: a linked half needs an endpoint".into(),
            ),
            Carrier::Zenoh if self.runs(Role::ArmSim) != self.runs(Role::Safety) => bad(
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

#[cfg(test)]
mod tests {
    use super::*;

    fn half(roles: &[Role]) -> LinkConfig {
        LinkConfig {
            carrier: Carrier::Zenoh,
            roles: roles.to_vec(),
            connect: vec!["tcp/10.0.0.1:7447".into()],
            ..LinkConfig::default()
        }
    }

    #[test]
    fn a_half_needs_a_carrier_some_roles_and_an_endpoint() {
        use Role::*;
        assert!(half(&[ArmSim, Safety]).validate().is_ok());
        assert!(LinkConfig::default().validate().is_ok());
        let mut h = half(&[ArmSim, Safety]);
        h.connect.clear();
        assert!(h
            .validate()
            .unwrap_err()
            .to_string()
            .contains("link.listen"));
        assert!(half(&Role::ALL).validate().is_err());
        assert!(half(&[Ik, Ik]).validate().is_err());
        let mut h = half(&[Ik]);
        h.connect = vec!["10.0.0.1:7447".into()];
        assert!(h.validate().is_err());
        let e = half(&[ArmSim, Planner]).validate().unwrap_err();
        assert!(e.to_string().contains("sense→act"), "{e}");
        let split = LinkConfig {
            roles: vec![Ik],
            ..LinkConfig::default()
        };
        assert!(split.validate().is_err());
    }

    #[test]
    fn a_role_that_is_not_one_is_refused_when_read() {
        let e = toml::from_str::<LinkConfig>("roles = [\"arm_sim\", \"arm\"]").unwrap_err();
        assert!(
            e.to_string()
                .contains("'arm' is not a role; the roles are arm_sim, safety, ik, planner"),
            "{e}"
        );
    }

    #[test]
    fn a_domain_is_a_file_prefix_or_refused() {
        let mut h = half(&[Role::Ik, Role::Planner]);
        h.domain = Some("host-b_2".into());
        assert!(h.validate().is_ok());
        for bad in ["", "a/b", "dot.ted", &"x".repeat(33)] {
            h.domain = Some(bad.into());
            let e = h.validate().unwrap_err().to_string();
            assert!(e.starts_with("config key 'link.domain'"), "{bad:?}: {e}");
        }
    }
}
