//! What an observer process (the recorder, the live viewer) needs of the
//! stack's clock: the wall-clock time of its stamps, and whether the clock's
//! node has come at all (the runtime ends an observer once that node has
//! gone, but not before it ever came).

use std::time::{Duration, Instant};

use config::StackConfig;

use crate::namespace::Namespace;
use crate::process::CLOCK_ROLE;

/// With no clock in the namespace yet after this long, an observer ends.
pub const NEVER_CAME: Duration = Duration::from_secs(60);
/// How often an observer looks for the clock's node until it has come.
const ARRIVAL_CHECK: Duration = Duration::from_millis(500);

/// The node whose presence means the clock is there: arm_sim, or on the half
/// of a split stack without it, the link to the half that has it.
pub fn clock_node(config: &StackConfig) -> &'static str {
    let half = &config.link;
    if half.linked() && !half.runs(CLOCK_ROLE) {
        crate::split::LINK_ROLE
    } else {
        CLOCK_ROLE.name()
    }
}

/// Wall-clock time of a CLOCK_MONOTONIC stamp, so viewers show real dates.
#[derive(Debug, Clone, Copy)]
pub struct WallClock {
    offset_ns: i128,
}

impl WallClock {
    /// The offset between the two clocks, now.
    pub fn new() -> Self {
        let wall = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as i128);
        WallClock {
            offset_ns: wall - crate::time::now_ns() as i128,
        }
    }

    /// ns since the epoch of the monotonic stamp `mono_ns`; a 0 stamp is now.
    pub fn at(&self, mono_ns: u64) -> u64 {
        let mono = if mono_ns == 0 {
            crate::time::now_ns()
        } else {
            mono_ns
        };
        (mono as i128 + self.offset_ns).max(0) as u64
    }
}

impl Default for WallClock {
    fn default() -> Self {
        Self::new()
    }
}

/// Whether the clock's node ([`clock_node`]) has come, for an observer
/// started before the stack.
#[derive(Debug)]
pub struct ClockArrival {
    pub namespace: Namespace,
    pub node: &'static str,
    started: Instant,
    checked_at: Instant,
    seen: bool,
}

impl ClockArrival {
    /// Waiting for the clock of `config`'s namespace since `started`.
    pub fn new(config: &StackConfig, started: Instant) -> Self {
        Self {
            namespace: Namespace::of(config),
            node: clock_node(config),
            started,
            checked_at: Instant::now(),
            seen: false,
        }
    }

    /// Looks every half second until the node is seen (an unreadable node
    /// list counts as seen); true once it has not come for [`NEVER_CAME`].
    pub fn never_came(&mut self) -> bool {
        if self.seen {
            return false;
        }
        if self.checked_at.elapsed() > ARRIVAL_CHECK {
            self.checked_at = Instant::now();
            self.seen = self.namespace.find_node(self.node) != Some(false);
        }
        !self.seen && self.started.elapsed() > NEVER_CAME
    }
}
