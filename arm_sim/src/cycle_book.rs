//! Cycle accounting of the clock, with no transport: which cycle's command came
//! back on time, late or never, and the latency of each hop.

use bus::stats::latency_histogram as histogram;
pub use bus::stats::Percentiles;
use hdrhistogram::Histogram;

/// Names of the hops, as they appear in the summary. The lead path first:
/// the state the planner started from → its setpoint → the reference → the
/// command that used it (with a lead, the reference waits in safety for
/// `lead_cycles` periods). Then the sense→act path: the state the command
/// answers → safety's send → the arm. In lockstep the lead path ends at the
/// same state, and `arm_sim->safety` spans its first three hops.
pub const HOPS: [&str; 5] = [
    "arm_sim->planner",
    "planner->ik",
    "ik->safety",
    "arm_sim->safety",
    "safety->arm_sim",
];

/// Stamps of one returning command, ns on CLOCK_MONOTONIC.
#[derive(Debug, Clone, Copy, Default)]
pub struct Returned {
    pub cycle: u64,
    /// Oldest cycle the command answers for (see `CommandHeader::since_cycle`).
    pub since: u64,
    pub state_ns: u64,
    /// The state the planner started from (`state_ns` in lockstep).
    pub lead_state_ns: u64,
    pub planner_ns: u64,
    pub ik_ns: u64,
    pub safety_ns: u64,
    pub arrival_ns: u64,
}

/// How long a cycle may wait for its command before it counts as lost: 4096
/// cycles, so that a stall of a second at 1 kHz is answered, not lost.
pub const WINDOW: u64 = 4096;

/// Per-run cycle accounting of pipeline commands (stale brakes from `safety` are
/// counted apart). Each cycle is answered at most once; one not answered within
/// [`WINDOW`] cycles, or by the end, is lost. Histograms are allocated once.
pub struct CycleBook {
    pub end_to_end: Histogram<u64>,
    pub hops: [Histogram<u64>; 5],
    /// The same, corrected for coordinated omission at the cycle period: a
    /// sample k periods long also stands for the k − 1 cycles it held up.
    pub end_to_end_corrected: Histogram<u64>,
    pub hops_corrected: [Histogram<u64>; 5],
    /// Cycle period for the correction, ns (0: none).
    pub period_ns: u64,
    pub on_time: u64,
    pub late: u64,
    /// Cycles a stage dropped because a newer input came in the same wake; the
    /// command of the newer cycle answered for them.
    pub superseded: u64,
    pub lost: u64,
    answered: Vec<u64>,
    first_cycle: Option<u64>,
    /// Newest state cycle published.
    newest_state: u64,
}

impl Default for CycleBook {
    fn default() -> Self {
        Self {
            end_to_end: histogram(),
            hops: std::array::from_fn(|_| histogram()),
            end_to_end_corrected: histogram(),
            hops_corrected: std::array::from_fn(|_| histogram()),
            period_ns: 0,
            on_time: 0,
            late: 0,
            superseded: 0,
            lost: 0,
            answered: vec![u64::MAX; WINDOW as usize],
            first_cycle: None,
            newest_state: 0,
        }
    }
}

impl CycleBook {
    /// Counting starts with the state published at `cycle`.
    pub fn start_at(&mut self, cycle: u64) {
        self.first_cycle = Some(cycle);
        self.newest_state = cycle;
    }

    fn slot(cycle: u64) -> usize {
        (cycle % WINDOW) as usize
    }

    /// The state of `cycle` was published: the cycle WINDOW before it is settled.
    pub fn published(&mut self, cycle: u64) {
        let Some(first) = self.first_cycle else {
            return;
        };
        while self.newest_state < cycle {
            self.newest_state += 1;
            if let Some(old) = self.newest_state.checked_sub(WINDOW) {
                if old >= first && self.answered[Self::slot(old)] != old {
                    self.lost += 1;
                }
            }
        }
    }

    /// A pipeline command for `r.cycle` arrived while the clock was at tick `tick`:
    /// on time if no later tick had passed, else late. Repeats are not counted.
    pub fn returned(&mut self, r: &Returned, tick: u64) {
        let Some(first) = self.first_cycle else {
            return;
        };
        if r.cycle < first || r.cycle + WINDOW <= self.newest_state || r.cycle > self.newest_state {
            return;
        }
        let slot = Self::slot(r.cycle);
        if self.answered[slot] == r.cycle {
            return;
        }
        self.answered[slot] = r.cycle;
        let oldest = r
            .since
            .max(first)
            .max((self.newest_state + 1).saturating_sub(WINDOW));
        for c in oldest..r.cycle {
            let s = Self::slot(c);
            if self.answered[s] != c {
                self.answered[s] = c;
                self.superseded += 1;
            }
        }
        if tick > r.cycle {
            self.late += 1;
        } else {
            self.on_time += 1;
        }
        let period = self.period_ns;
        let rec = |h: &mut Histogram<u64>, c: &mut Histogram<u64>, later: u64, earlier: u64| {
            if later >= earlier && earlier > 0 {
                let v = (later - earlier).max(1);
                let _ = h.record(v);
                let _ = if period > 0 {
                    c.record_correct(v, period)
                } else {
                    c.record(v)
                };
            }
        };
        rec(
            &mut self.end_to_end,
            &mut self.end_to_end_corrected,
            r.arrival_ns,
            r.state_ns,
        );
        let spans = [
            (r.lead_state_ns, r.planner_ns),
            (r.planner_ns, r.ik_ns),
            (r.ik_ns, r.safety_ns),
            (r.state_ns, r.safety_ns),
            (r.safety_ns, r.arrival_ns),
        ];
        for ((h, c), (from, to)) in self
            .hops
            .iter_mut()
            .zip(&mut self.hops_corrected)
            .zip(spans)
        {
            rec(h, c, to, from);
        }
    }

    /// At the end: every cycle before `end` (the newest state, whose command may
    /// still be in flight, or the one after the cycle that carried `done`) and not
    /// yet settled that never got an answer is lost.
    pub fn close(&mut self, end: u64) {
        let Some(first) = self.first_cycle else {
            return;
        };
        let end = end.min(self.newest_state);
        let from = first.max(self.newest_state.saturating_sub(WINDOW - 1));
        for c in from..end {
            if self.answered[Self::slot(c)] != c {
                self.lost += 1;
            }
        }
        self.first_cycle = None;
    }

    /// Cycles accounted (on time + late + superseded + lost).
    pub fn cycles(&self) -> u64 {
        self.on_time + self.late + self.superseded + self.lost
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn r(cycle: u64) -> Returned {
        Returned {
            cycle,
            since: cycle,
            state_ns: 10,
            lead_state_ns: 10,
            planner_ns: 20,
            ik_ns: 30,
            safety_ns: 40,
            arrival_ns: 50,
        }
    }

    #[test]
    fn counts_on_time_late_and_lost() {
        let mut b = CycleBook::default();
        b.start_at(100);
        b.returned(&r(100), 100); // on time
        b.published(102);
        b.returned(&r(101), 102); // after tick 101 had passed: late
        b.returned(&r(101), 102); // repeat: ignored
        b.published(104);
        b.returned(&r(104), 104); // on time
        b.returned(&r(102), 104); // out of order, late but not lost
        b.returned(&r(99), 104); // before the start: ignored
        b.published(107);
        b.close(107); // 103, 105, 106 never answered; 107 may be in flight
        assert_eq!((b.on_time, b.late, b.lost), (2, 2, 3));
        assert_eq!(b.cycles(), 7);
        assert_eq!(b.end_to_end.len(), 4);
        assert_eq!(Percentiles::of(&b.hops[0]).p50, 10);
    }

    #[test]
    fn closing_at_done_ignores_cycles_after_it() {
        let mut b = CycleBook::default();
        b.start_at(0);
        for c in 0..5 {
            b.returned(&r(c), c);
            b.published(c + 1);
        }
        b.published(8); // states 6..8 went out after `done` rode on cycle 4
        b.close(5);
        assert_eq!((b.on_time, b.lost), (5, 0));
    }

    #[test]
    fn a_command_answers_for_the_cycles_it_superseded() {
        let mut b = CycleBook::default();
        b.start_at(0);
        b.returned(&r(0), 0);
        b.published(6);
        // Cycles 1..=4 were dropped upstream: 5 supersedes them.
        b.returned(&Returned { since: 1, ..r(5) }, 6);
        b.returned(&r(6), 6);
        b.close(7);
        assert_eq!((b.on_time, b.late, b.superseded, b.lost), (2, 1, 4, 0));
        assert_eq!(b.cycles(), 7);
    }

    #[test]
    fn a_cycle_unanswered_for_a_window_is_lost_once() {
        let mut b = CycleBook::default();
        b.start_at(0);
        b.published(WINDOW + 10);
        assert_eq!(b.lost, 11, "cycles 0..=10 left the window unanswered");
        b.returned(&r(5), WINDOW + 10); // too late to count
        b.close(WINDOW + 10);
        assert_eq!(b.lost, WINDOW + 10);
        assert_eq!(b.on_time + b.late, 0);
    }
}
