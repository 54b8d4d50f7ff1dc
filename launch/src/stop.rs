//! How a stack is stopped in order: the clock first, which brakes the arm,
//! then the stages, and the link to another half last.

use std::process::{Child, ExitStatus};
use std::time::{Duration, Instant};

/// Stopping a stack in order: arm_sim first (SIGTERM is its controlled stop:
/// it brakes the arm to rest within the limits, then exits), then safety, the
/// IK and the planner; the link to another half is [`LinkStop`]'s. On a half
/// without arm_sim the stages are signalled at once. Whoever outlasts its
/// grace is killed.
pub struct OrderedStop {
    since: Instant,
    /// arm_sim may take the braking bound plus this long before it is killed.
    clock_grace: Duration,
    others_signalled: Option<Instant>,
}

impl OrderedStop {
    pub fn begin(
        children: &[(&str, Child)],
        statuses: &[Option<ExitStatus>],
        clock: Option<usize>,
        rest_bound_s: f64,
    ) -> Self {
        if let Some(c) = clock.filter(|c| statuses[*c].is_none()) {
            signal(&children[c].1, libc::SIGTERM);
        }
        Self {
            since: Instant::now(),
            clock_grace: Duration::from_secs_f64(rest_bound_s + 3.0),
            others_signalled: None,
        }
    }

    pub fn advance(
        &mut self,
        children: &[(&str, Child)],
        statuses: &[Option<ExitStatus>],
        clock: Option<usize>,
        pgid: i32,
    ) {
        let clock_gone = clock.is_none_or(|c| statuses[c].is_some());
        if let Some(c) = clock.filter(|_| !clock_gone) {
            if self.since.elapsed() > self.clock_grace {
                signal(&children[c].1, libc::SIGKILL);
            }
        }
        let is_link = |role: &str| role == bus::split::LINK_ROLE;
        if clock_gone && self.others_signalled.is_none() {
            for (i, (role, child)) in children.iter().enumerate() {
                if Some(i) != clock && !is_link(role) && statuses[i].is_none() {
                    signal(child, libc::SIGTERM);
                }
            }
            self.others_signalled = Some(Instant::now());
        }
        if self
            .others_signalled
            .is_some_and(|t| t.elapsed() > Duration::from_secs(5))
        {
            // SAFETY: signals only the process group this launcher created.
            unsafe { libc::kill(-pgid, libc::SIGKILL) };
        }
    }
}

/// The link to the other half stops after this half's stages, whatever ended
/// them: SIGTERM 0.5 s after the last stage is gone, so that what is still in
/// flight (the state that says DONE, the last reference) crosses; SIGKILL
/// 5 s after the stages.
pub struct LinkStop {
    index: usize,
    stages_gone_at: Option<Instant>,
    signalled: [bool; 2],
}

impl LinkStop {
    /// `None` when no child is the link (a whole stack on one host).
    pub fn new(children: &[(&str, Child)]) -> Option<Self> {
        let index = children
            .iter()
            .position(|(r, _)| *r == bus::split::LINK_ROLE)?;
        Some(Self {
            index,
            stages_gone_at: None,
            signalled: [false; 2],
        })
    }

    pub fn advance(&mut self, children: &[(&str, Child)], statuses: &[Option<ExitStatus>]) {
        let stages_gone = (0..statuses.len()).all(|i| i == self.index || statuses[i].is_some());
        if !stages_gone || statuses[self.index].is_some() {
            return;
        }
        let since = self
            .stages_gone_at
            .get_or_insert_with(Instant::now)
            .elapsed();
        for (k, (after, sig)) in [(0.5, libc::SIGTERM), (5.0, libc::SIGKILL)]
            .into_iter()
            .enumerate()
        {
            if !self.signalled[k] && since > Duration::from_secs_f64(after) {
                self.signalled[k] = true;
                signal(&children[self.index].1, sig);
            }
        }
    }
}

/// Sends `sig` to one child by its PID.
fn signal(child: &Child, sig: libc::c_int) {
    // SAFETY: the PID is this launcher's own child, not yet reaped.
    unsafe { libc::kill(child.id() as i32, sig) };
}
