//! Lead misses and their causes. With a lead, the reference of task cycle r
//! must be in safety's ring when the state of r comes: it was planned from
//! the state `lead` cycles earlier, sent by the planner, solved by the IK and
//! published before that state. A miss is put down to the first step of that
//! chain that finished after the state it was needed for:
//! - `late_setpoint`: the planner sent the setpoint after it (the planner's
//!   wake or work, or the state it planned from came late); a copy the
//!   planner sent again (`flags::REPEAT`) is not judged by its stamp, since
//!   the first copy went out before;
//! - `ik_started_late`: the setpoint was out in time, but the IK began to
//!   solve it after the state: the IK was not running (scheduling, or it was
//!   still solving earlier setpoints of the same wake);
//! - `ik_work`: the IK began in time and finished after the state (its
//!   start is `ik_ns − compute_ns`: an IK that reports no `compute_ns`, and
//!   every reference the IK sends again unsolved, count as starting late);
//! - `late_delivery`: the IK published it before the state, yet safety did
//!   not have it when it took the state;
//! - `no_reference`: no reference of that task cycle came before the run
//!   ended, or before 16 later task cycles missed theirs too (a stopped or
//!   dead IK, a setpoint it could not solve).
//!
//! Every miss gets exactly one cause: the causes sum to the misses.
//!
//! Apart from its cause, a miss is also counted as `after_clock_stall` when
//! the clock itself stalled within the reference's lead window before it: a
//! state came a period or more after the tick its predecessor announced.
//! arm_sim runs at the highest priority, so a stalled clock is the machine's
//! own stall (the VM's), which stops every process alike.
//! Pure bookkeeping over timestamps; no transport, no allocation.

use bus::messages::{flags, ReferenceHeader};
use serde::Serialize;

/// Lead misses by cause (see the module's text); they sum to the misses.
#[derive(Debug, Default, Serialize, Clone, Copy, PartialEq, Eq)]
pub struct MissCauses {
    pub late_setpoint: u64,
    pub ik_started_late: u64,
    pub ik_work: u64,
    pub late_delivery: u64,
    pub no_reference: u64,
}

impl MissCauses {
    pub fn total(&self) -> u64 {
        self.late_setpoint
            + self.ik_started_late
            + self.ik_work
            + self.late_delivery
            + self.no_reference
    }
}

/// The step of the chain a reference finished last in time for a state
/// published at `state_ns`: the first of planner, IK start and IK end that
/// came after it; `late_delivery` when all three came before it. A repeat
/// (`flags::REPEAT`) carries the planner's stamp of the copy, not of the
/// first send, which went out before task time stood still: the planner is
/// not judged by it.
fn cause_of(state_ns: u64, reference: &ReferenceHeader) -> Cause {
    let ik_done = reference.stamps.ik_ns;
    let ik_began = ik_done.saturating_sub(reference.compute_ns);
    let repeat = reference.flags & flags::REPEAT != 0;
    if !repeat && reference.stamps.planner_ns > state_ns {
        Cause::LateSetpoint
    } else if ik_began > state_ns {
        Cause::IkStartedLate
    } else if ik_done > state_ns {
        Cause::IkWork
    } else {
        Cause::LateDelivery
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Cause {
    LateSetpoint,
    IkStartedLate,
    IkWork,
    LateDelivery,
    NoReference,
}

/// Misses whose reference has not come yet, all of one task cycle (while the
/// arm brakes, task time stands still and each state misses the same one).
#[derive(Debug, Clone, Copy)]
struct Waiting {
    run_cycle: i64,
    /// When the first of these states was published.
    state_ns: u64,
    misses: u64,
}

/// Task cycles whose misses wait for their reference at once. Task time
/// advances only on a command built from the reference of the state's own
/// task cycle, so more than one waits only in rare orders (an older state
/// answered against a newer one); the oldest is written off first.
const WAITING: usize = 16;

/// Counts lead misses by cause as states and references come.
#[derive(Debug, Default)]
pub struct LeadMisses {
    causes: MissCauses,
    waiting: [Option<Waiting>; WAITING],
    /// How long before a miss a clock stall counts: the lead and one period.
    window_ns: u64,
    /// When the newest state that came after a clock stall was published.
    stall_ns: Option<u64>,
    after_clock_stall: u64,
}

impl LeadMisses {
    /// For a lead of `lead` periods of `period_ns`.
    pub fn new(lead: u32, period_ns: u64) -> Self {
        Self {
            window_ns: (u64::from(lead) + 1).saturating_mul(period_ns),
            ..Self::default()
        }
    }

    /// A state published at `state_ns` came a period or more after the tick
    /// the one before it announced: the clock stalled.
    pub fn clock_stalled(&mut self, state_ns: u64) {
        self.stall_ns = Some(state_ns);
    }

    /// Misses within the lead window after a clock stall (the machine's own).
    pub fn after_clock_stall(&self) -> u64 {
        self.after_clock_stall
    }

    fn note_stall(&mut self, state_ns: u64) {
        let after = self
            .stall_ns
            .is_some_and(|s| state_ns >= s && state_ns - s <= self.window_ns);
        self.after_clock_stall += u64::from(after);
    }

    /// A state of task cycle `run_cycle`, published at `state_ns`, came
    /// before its reference: the cause is known when the reference comes.
    pub fn missing(&mut self, run_cycle: i64, state_ns: u64) {
        self.note_stall(state_ns);
        if let Some(w) = self
            .waiting
            .iter_mut()
            .flatten()
            .find(|w| w.run_cycle == run_cycle)
        {
            w.misses += 1;
            return;
        }
        let slot = match self.waiting.iter().position(Option::is_none) {
            Some(free) => free,
            None => {
                // Full: the oldest task cycle is written off.
                let oldest = (0..WAITING)
                    .min_by_key(|&i| self.waiting[i].map_or(i64::MAX, |w| w.run_cycle))
                    .unwrap_or(0);
                if let Some(w) = self.waiting[oldest].take() {
                    self.add(Cause::NoReference, w.misses);
                }
                oldest
            }
        };
        self.waiting[slot] = Some(Waiting {
            run_cycle,
            state_ns,
            misses: 1,
        });
    }

    /// A reference came: if states of its task cycle missed it, their cause.
    pub fn arrived(&mut self, reference: &ReferenceHeader) {
        let found = self
            .waiting
            .iter_mut()
            .find(|w| w.is_some_and(|w| w.run_cycle == reference.run_cycle));
        if let Some(slot) = found {
            if let Some(w) = slot.take() {
                self.add(cause_of(w.state_ns, reference), w.misses);
            }
        }
    }

    /// A state published at `state_ns` is answered by a reference that was
    /// there when it was taken, but was published after it.
    pub fn answered_late(&mut self, state_ns: u64, reference: &ReferenceHeader) {
        self.note_stall(state_ns);
        self.add(cause_of(state_ns, reference), 1);
    }

    /// The causes so far; misses still waiting for their reference count as
    /// `no_reference` (at the run's end, none will come).
    pub fn causes(&self) -> MissCauses {
        let mut c = self.causes;
        c.no_reference += self.waiting.iter().flatten().map(|w| w.misses).sum::<u64>();
        c
    }

    fn add(&mut self, cause: Cause, misses: u64) {
        let c = &mut self.causes;
        *match cause {
            Cause::LateSetpoint => &mut c.late_setpoint,
            Cause::IkStartedLate => &mut c.ik_started_late,
            Cause::IkWork => &mut c.ik_work,
            Cause::LateDelivery => &mut c.late_delivery,
            Cause::NoReference => &mut c.no_reference,
        } += misses;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reference(run_cycle: i64, planner_ns: u64, ik_ns: u64, compute_ns: u64) -> ReferenceHeader {
        let mut h = ReferenceHeader {
            run_cycle,
            compute_ns,
            ..Default::default()
        };
        h.stamps.planner_ns = planner_ns;
        h.stamps.ik_ns = ik_ns;
        h
    }

    #[test]
    fn each_miss_goes_to_the_first_step_that_finished_after_its_state() {
        let mut m = LeadMisses::new(2, 100);
        // The state of r = 10 at t = 1000.
        m.missing(10, 1000);
        m.arrived(&reference(10, 1200, 1500, 100));
        m.missing(11, 2000);
        m.arrived(&reference(11, 1500, 2500, 100));
        m.missing(12, 3000);
        m.arrived(&reference(12, 2500, 3050, 100));
        m.missing(13, 4000);
        m.arrived(&reference(13, 3500, 3900, 100));
        // A repeat of the window, stamped by the planner after the state:
        // the first copy went out before, so the IK began late.
        let mut repeat = reference(14, 5200, 5500, 100);
        repeat.flags = flags::REPEAT;
        m.missing(14, 5000);
        m.arrived(&repeat);
        assert_eq!(
            m.causes(),
            MissCauses {
                late_setpoint: 1,
                ik_started_late: 2,
                ik_work: 1,
                late_delivery: 1,
                no_reference: 0,
            }
        );
    }

    #[test]
    fn misses_that_never_get_their_reference_count_as_none_came() {
        let mut m = LeadMisses::new(2, 100);
        // Braking: three states of the same task cycle, then the IK answers
        // another cycle; r = 5 never comes.
        m.missing(5, 100);
        m.missing(5, 200);
        m.missing(5, 300);
        m.arrived(&reference(4, 0, 50, 10));
        assert_eq!(m.causes().total(), 3);
        assert_eq!(m.causes().no_reference, 3, "still waiting at the end");
        m.missing(6, 400);
        m.arrived(&reference(6, 410, 420, 5));
        let c = m.causes();
        assert_eq!((c.no_reference, c.late_setpoint, c.total()), (3, 1, 4));
        m.answered_late(500, &reference(7, 450, 520, 30));
        assert_eq!(m.causes().ik_work, 1);
        assert_eq!(m.causes().total(), 5);
        // r = 5 comes at last, after r = 6 and 7: its three misses get a cause.
        m.arrived(&reference(5, 50, 700, 100));
        let c = m.causes();
        assert_eq!((c.no_reference, c.ik_started_late, c.total()), (0, 3, 5));
    }

    #[test]
    fn more_waiting_cycles_than_room_write_the_oldest_off() {
        let mut m = LeadMisses::new(2, 100);
        for r in 0..(WAITING as i64 + 3) {
            m.missing(r, 1000 + r as u64);
        }
        // The three oldest were written off; the rest still wait.
        m.arrived(&reference(0, 0, 5000, 1));
        m.arrived(&reference(3, 0, 5000, 1));
        let c = m.causes();
        assert_eq!(c.total(), WAITING as u64 + 3);
        assert_eq!((c.ik_started_late, c.no_reference), (1, WAITING as u64 + 2));
    }

    #[test]
    fn misses_within_the_lead_after_a_clock_stall_are_the_machines() {
        // A lead of 2 periods of 100 ns: a stall counts for 300 ns after it.
        let mut m = LeadMisses::new(2, 100);
        m.missing(1, 1000);
        assert_eq!(m.after_clock_stall(), 0, "no stall yet");
        m.clock_stalled(5000);
        m.missing(2, 5000);
        m.missing(3, 5300);
        m.answered_late(5250, &reference(4, 5260, 5270, 1));
        m.missing(5, 5301);
        assert_eq!(m.after_clock_stall(), 3);
        assert_eq!(m.causes().total(), 5, "a stall changes no cause");
    }
}
