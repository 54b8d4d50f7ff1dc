//! Which process of the stack this is, and how it asks to be scheduled:
//! the table [`crate::node::run_node`] and [`crate::runtime`] read.

use config::Role;

/// Role name of the process that owns the clock.
pub const CLOCK_ROLE: Role = Role::ArmSim;

/// Which process this is: one of the stack's four stages, or an observer
/// beside them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Process {
    /// `arm_sim`, `safety`, `ik` or `planner`: the arm waits on each.
    Stage(Role),
    /// The recorder: it taps every topic, and the stack never waits on it.
    Recorder,
    /// The live viewer (`polyarm run --live`, `polyarm view`): it taps every
    /// topic and serves it to Foxglove clients; the stack never waits on it.
    Viewer,
    /// The link of a half of a split stack to the other half.
    Link,
}

/// How a process asks to be scheduled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scheduling {
    /// SCHED_FIFO at this priority, pinned to CPU `slot % cpus`, where
    /// `node.realtime` and the machine permit it.
    Realtime { slot: usize, priority: i32 },
    /// Below every stage: the normal scheduler where the stages run
    /// SCHED_FIFO, else SCHED_IDLE (nice 19 where that is refused)
    /// ([`crate::sched::apply_observer`]).
    Observer,
    /// As it was started.
    Inherited,
}

impl Process {
    /// The node's name in the namespace (and the log prefix).
    pub fn name(self) -> &'static str {
        match self {
            Process::Stage(role) => role.name(),
            Process::Recorder => "recorder",
            Process::Viewer => "viewer",
            Process::Link => crate::split::LINK_ROLE,
        }
    }

    /// The priorities follow the sense→act path: arm_sim 90 on CPU 0,
    /// safety 85 on CPU 1 (it shares its CPU with the planner, and FIFO
    /// never preempts an equal priority), planner 80 on CPU 1, the IK 80 on
    /// CPU 0.
    pub fn scheduling(self) -> Scheduling {
        match self {
            Process::Stage(Role::ArmSim) => Scheduling::Realtime {
                slot: 0,
                priority: 90,
            },
            Process::Stage(Role::Safety) => Scheduling::Realtime {
                slot: 1,
                priority: 85,
            },
            Process::Stage(Role::Planner) => Scheduling::Realtime {
                slot: 1,
                priority: 80,
            },
            Process::Stage(Role::Ik) => Scheduling::Realtime {
                slot: 0,
                priority: 80,
            },
            Process::Recorder => Scheduling::Observer,
            Process::Viewer => Scheduling::Observer,
            Process::Link => Scheduling::Inherited,
        }
    }

    /// Whether it is one of the stack's four stages (the arm waits on it),
    /// not an observer beside them. Only a stage polls (`node.wait`) and
    /// checks for stranded input (`bus::runtime::stranded_check`); an
    /// observer blocks until a notification or its timer.
    pub fn is_stage(self) -> bool {
        matches!(self, Process::Stage(_))
    }

    /// Whether its loop ends once the clock's node is gone: every process
    /// but the clock itself and the link (which ends on a termination
    /// request, or when the other half has gone for good).
    pub fn watches_clock(self) -> bool {
        !matches!(self, Process::Stage(Role::ArmSim) | Process::Link)
    }
}
