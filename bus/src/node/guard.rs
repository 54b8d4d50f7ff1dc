//! The checks every stage makes of what it reads, written once: a peer on
//! another configuration or task, or a floor stage beside a real arm, ends
//! the process with a one-line [`Mismatch`]; a malformed message (wrong
//! length, wrong link count, a non-finite value) is dropped and counted by
//! the stage.

use config::{Role, StackConfig};

use crate::messages::{state_flags, CommandHeader, ReferenceHeader, SetpointMsg, StateHeader};

/// A peer the stage cannot work with. The process ends on it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Mismatch {
    #[error("config mismatch: {peer} runs stack hash {theirs:016x} with {their_links} links, {role} {ours:016x} with {links}")]
    Config {
        peer: Role,
        role: Role,
        theirs: u64,
        ours: u64,
        their_links: u32,
        links: usize,
    },
    #[error("task mismatch: arm_sim started from another task than {role}'s (task hash {theirs:016x}, {role} {ours:016x})")]
    Task { role: Role, theirs: u64, ours: u64 },
    #[error("the bench's floor {role} copies its input forward, and refuses to run beside an arm_sim that is not the floor's")]
    NotFloor { role: Role },
    #[error("arm_sim is the bench's copy-forward floor: {role} refuses its states, which are not an arm's")]
    FloorArm { role: Role },
}

/// What a stage expects of its inputs.
#[derive(Debug, Clone, Copy)]
pub struct InputGuard {
    role: Role,
    config_hash: u64,
    links: usize,
    task_hash: Option<u64>,
    floor: bool,
}

impl InputGuard {
    /// The guard of `role` on `config`: the stack hash and the link count.
    pub fn new(role: Role, config: &StackConfig) -> Self {
        Self {
            role,
            config_hash: config.stack_hash(),
            links: config.links,
            task_hash: None,
            floor: false,
        }
    }

    /// Also refuses states of another task than the one hashed `task_hash`.
    pub fn task(self, task_hash: u64) -> Self {
        Self {
            task_hash: Some(task_hash),
            ..self
        }
    }

    /// A floor stage (`polyarm bench`) refuses states without
    /// [`state_flags::FLOOR`]: it copies its input forward, which only the
    /// floor's arm_sim may act on. Any other stage refuses states with it.
    pub fn floor(self, floor: bool) -> Self {
        Self { floor, ..self }
    }

    /// The stack hash this guard checks against.
    pub fn config_hash(&self) -> u64 {
        self.config_hash
    }

    fn config(&self, peer: Role, theirs: u64, their_links: u32) -> Result<(), Mismatch> {
        if theirs == self.config_hash && their_links as usize == self.links {
            return Ok(());
        }
        Err(Mismatch::Config {
            peer,
            role: self.role,
            theirs,
            ours: self.config_hash,
            their_links,
            links: self.links,
        })
    }

    /// An arm state `[q | q̇]`: whether it is well formed.
    ///
    /// # Errors
    /// Another config or task, or a non-floor arm_sim beside a floor stage.
    pub fn state(&self, h: &StateHeader, payload: &[f64]) -> Result<bool, Mismatch> {
        self.config(Role::ArmSim, h.config_hash, h.links)?;
        if let Some(ours) = self.task_hash.filter(|&t| t != h.task_hash) {
            return Err(Mismatch::Task {
                role: self.role,
                theirs: h.task_hash,
                ours,
            });
        }
        match (self.floor, h.flags & state_flags::FLOOR != 0) {
            (true, false) => return Err(Mismatch::NotFloor { role: self.role }),
            (false, true) => return Err(Mismatch::FloorArm { role: self.role }),
            _ => {}
        }
        Ok(payload.len() == 2 * self.links && payload.iter().all(|v| v.is_finite()))
    }

    /// A tip setpoint: whether every value is finite.
    ///
    /// # Errors
    /// A planner on another config.
    pub fn setpoint(&self, m: &SetpointMsg) -> Result<bool, Mismatch> {
        self.config(Role::Planner, m.config_hash, self.links as u32)?;
        Ok(m.position
            .iter()
            .chain(&m.velocity)
            .chain(&m.acceleration)
            .chain(&m.line)
            .chain(&m.bend)
            .all(|v| v.is_finite()))
    }

    /// A joint reference `[q_ref | q̇_ref | q̈_ref]`: whether it is well
    /// formed and of this config. Safety drops one that is not, and brakes
    /// if no other comes: an IK is the part a user swaps, so a bad one is
    /// input to survive, not a peer to refuse.
    pub fn reference(&self, h: &ReferenceHeader, payload: &[f64]) -> bool {
        self.config(Role::Ik, h.config_hash, h.links).is_ok()
            && payload.len() == 3 * self.links
            && payload.iter().all(|v| v.is_finite())
    }

    /// A velocity command: whether it is well formed.
    ///
    /// # Errors
    /// A safety on another config.
    pub fn command(&self, h: &CommandHeader, payload: &[f64]) -> Result<bool, Mismatch> {
        self.config(Role::Safety, h.config_hash, h.links)?;
        Ok(payload.len() == self.links && payload.iter().all(|v| v.is_finite()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(config: &StackConfig) -> (StateHeader, Vec<f64>) {
        let h = StateHeader {
            config_hash: config.stack_hash(),
            links: config.links as u32,
            task_hash: 7,
            ..Default::default()
        };
        (h, vec![0.0; 2 * config.links])
    }

    #[test]
    fn a_state_of_another_config_task_or_floor_is_refused() {
        let config = StackConfig::default();
        let guard = InputGuard::new(Role::Planner, &config).task(7);
        let (h, p) = state(&config);
        assert_eq!(guard.state(&h, &p), Ok(true));
        let other = StateHeader {
            config_hash: h.config_hash ^ 1,
            ..h
        };
        let e = guard.state(&other, &p).unwrap_err();
        assert!(
            e.to_string().starts_with("config mismatch: arm_sim runs"),
            "{e}"
        );
        let fewer = StateHeader { links: 2, ..h };
        assert!(matches!(
            guard.state(&fewer, &p),
            Err(Mismatch::Config { their_links: 2, .. })
        ));
        let task = StateHeader { task_hash: 8, ..h };
        assert!(matches!(guard.state(&task, &p), Err(Mismatch::Task { .. })));
        let floor = guard.floor(true);
        assert_eq!(
            floor.state(&h, &p),
            Err(Mismatch::NotFloor {
                role: Role::Planner
            })
        );
        let flagged = StateHeader {
            flags: state_flags::FLOOR,
            ..h
        };
        assert_eq!(floor.state(&flagged, &p), Ok(true));
        assert_eq!(
            guard.state(&flagged, &p),
            Err(Mismatch::FloorArm {
                role: Role::Planner
            })
        );
    }

    #[test]
    fn a_malformed_input_is_dropped_not_refused() {
        let config = StackConfig::default();
        let guard = InputGuard::new(Role::Safety, &config);
        let (h, mut p) = state(&config);
        p[3] = f64::NAN;
        assert_eq!(guard.state(&h, &p), Ok(false));
        assert_eq!(guard.state(&h, &p[1..]), Ok(false));
        let n = config.links;
        let r = ReferenceHeader {
            config_hash: config.stack_hash(),
            links: n as u32,
            ..Default::default()
        };
        assert!(guard.reference(&r, &vec![0.0; 3 * n]));
        assert!(!guard.reference(&r, &vec![0.0; 2 * n]));
        let other = ReferenceHeader {
            config_hash: 1,
            ..r
        };
        assert!(!guard.reference(&other, &vec![0.0; 3 * n]));
        let m = SetpointMsg {
            config_hash: config.stack_hash(),
            position: [f64::INFINITY, 0.0],
            ..Default::default()
        };
        assert_eq!(guard.setpoint(&m), Ok(false));
        let c = CommandHeader {
            config_hash: config.stack_hash(),
            links: n as u32,
            ..Default::default()
        };
        assert_eq!(guard.command(&c, &vec![0.0; n]), Ok(true));
        assert_eq!(guard.command(&c, &vec![f64::NAN; n]), Ok(false));
    }
}
