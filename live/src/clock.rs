//! The viewer's clocks: the wall-clock time of the stack's stamps, whether
//! the stack's clock node has come at all, and the CPU time it used.

use std::time::{Duration, Instant};

use bus::runtime::CLOCK_ROLE;
use bus::Namespace;
use config::StackConfig;

/// With no clock in the namespace yet after this long, the viewer ends.
const NEVER_CAME: Duration = Duration::from_secs(60);
/// How often it looks for the clock's node until it has come.
const ARRIVAL_CHECK: Duration = Duration::from_millis(500);

/// Wall-clock time of a CLOCK_MONOTONIC stamp, so viewers show real dates.
pub(crate) struct WallClock {
    offset_ns: i128,
}

impl WallClock {
    pub(crate) fn new() -> Self {
        let wall = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as i128);
        WallClock {
            offset_ns: wall - bus::time::now_ns() as i128,
        }
    }
    /// ns since the epoch; a 0 stamp is now.
    pub(crate) fn at(&self, mono_ns: u64) -> u64 {
        let mono = if mono_ns == 0 {
            bus::time::now_ns()
        } else {
            mono_ns
        };
        (mono as i128 + self.offset_ns).max(0) as u64
    }
}

/// Whether the clock's node has come, for a viewer started before the
/// stack; the runtime ends the viewer once that node has gone.
pub(crate) struct Arrival {
    pub(crate) namespace: Namespace,
    pub(crate) node: &'static str,
    started: Instant,
    checked_at: Instant,
    seen: bool,
}

impl Arrival {
    pub(crate) fn new(config: &StackConfig, started: Instant) -> Self {
        let half = &config.link;
        let node = if half.linked() && !half.runs(CLOCK_ROLE) {
            bus::split::LINK_ROLE
        } else {
            CLOCK_ROLE.name()
        };
        Self {
            namespace: Namespace::of(config),
            node,
            started,
            checked_at: Instant::now(),
            seen: false,
        }
    }

    /// True once the node has not come for [`NEVER_CAME`].
    pub(crate) fn never_came(&mut self) -> bool {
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

/// User + system CPU time of this process (every thread), s; 0 if unreadable.
pub(crate) fn process_cpu_s() -> f64 {
    // SAFETY: getrusage writes into the zeroed struct it is given.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: RUSAGE_SELF with a valid pointer.
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut usage) } != 0 {
        return 0.0;
    }
    let s = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    s(usage.ru_utime) + s(usage.ru_stime)
}
