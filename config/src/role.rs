//! The four roles of a stack: each is one process, and one iceoryx2 node name.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// One process of the stack. In TOML and on the command line by its
/// [`Role::name`] (`arm_sim`, `safety`, `ik`, `planner`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "snake_case", try_from = "String")]
pub enum Role {
    /// The simulated arm, and the stack's clock.
    #[cfg_attr(feature = "clap", value(name = "arm_sim"))]
    ArmSim,
    /// The safety filter between the IK's reference and the arm.
    Safety,
    /// The inverse kinematics: setpoint to joint reference.
    Ik,
    /// The task's planner: tip setpoints and the arm's structure.
    Planner,
}

impl Role {
    /// Every role, in start order (the clock first, the planner last).
    pub const ALL: [Role; 4] = [Role::ArmSim, Role::Safety, Role::Ik, Role::Planner];

    /// The role's name: its node name, its report's file stem, its TOML spelling.
    pub const fn name(self) -> &'static str {
        match self {
            Role::ArmSim => "arm_sim",
            Role::Safety => "safety",
            Role::Ik => "ik",
            Role::Planner => "planner",
        }
    }

    /// The role called `name`, if there is one.
    pub fn from_name(name: &str) -> Option<Role> {
        Role::ALL.into_iter().find(|r| r.name() == name)
    }

    /// The names of all roles, joined by `sep`, for messages.
    pub fn names(sep: &str) -> String {
        Role::ALL.map(Role::name).join(sep)
    }
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A name that is not one of the four roles.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("'{0}' is not a role; the roles are {roles}", roles = Role::names(", "))]
pub struct UnknownRole(pub String);

/// Read from TOML through its name, so that a wrong one gets the same
/// one-line message as on the command line.
impl TryFrom<String> for Role {
    type Error = UnknownRole;
    fn try_from(s: String) -> Result<Self, Self::Error> {
        s.parse()
    }
}

impl FromStr for Role {
    type Err = UnknownRole;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Role::from_name(s).ok_or_else(|| UnknownRole(s.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_role_reads_back_from_its_name_in_text_and_in_toml() {
        for r in Role::ALL {
            assert_eq!(r.name().parse::<Role>(), Ok(r));
            let t = toml::to_string(&std::collections::BTreeMap::from([("r", r)])).unwrap();
            assert_eq!(t.trim(), format!("r = \"{}\"", r.name()));
        }
        let e = "arm".parse::<Role>().unwrap_err().to_string();
        assert_eq!(
            e,
            "'arm' is not a role; the roles are arm_sim, safety, ik, planner"
        );
    }
}
