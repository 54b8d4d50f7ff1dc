//! The safety stage's inputs, drained each wake: arm states kept by cycle
//! (the newest becomes the arm's state) and references kept by task cycle.

use bus::messages::{ReferenceHeader, StateHeader};
use bus::runtime::Wake;
use bus::time::now_ns;

use super::law::CommandLaw;
use super::{SafetyStage, SeenState};

impl<L: CommandLaw> SafetyStage<'_, L> {
    /// Drains the states: valid ones are kept by cycle and the newest becomes
    /// the arm's state; malformed ones are counted and change nothing.
    pub(super) fn take_states(&mut self, wake: Wake) -> anyhow::Result<Option<SeenState>> {
        let mut latest = None;
        let mut mismatch = None;
        let wake_count = self.wakes;
        let (guard, states, bad) = (&self.guard, &mut self.states, &mut self.report.bad_states);
        // Each state against the tick the one before it announced: a clock
        // stall shows on the state after it, however many come in one wake.
        let (mut announced, period_ns) = (self.tick_before_ns, self.period_ns);
        let mut stalled_at = None;
        wake.drain(self.state, |h: &StateHeader, payload: &[f64]| {
            match guard.state(h, payload) {
                Ok(true) => {}
                Ok(false) => {
                    *bad += 1;
                    return;
                }
                Err(e) => {
                    mismatch = Some(e);
                    return;
                }
            }
            if announced > 0 && h.stamps.state_ns >= announced.saturating_add(period_ns) {
                stalled_at = Some(h.stamps.state_ns);
            }
            announced = h.next_tick_ns;
            let seen = SeenState {
                header: *h,
                wake: wake_count,
            };
            states.insert(h.cycle as i64, seen, payload);
            latest = Some(seen);
        });
        self.tick_before_ns = announced;
        if let Some(t) = stalled_at {
            self.misses.clock_stalled(t);
        }
        if let Some(e) = mismatch {
            return Err(e.into());
        }
        if let Some(s) = latest {
            if self.announced_tick_ns > 0 && s.header.stamps.state_ns > self.announced_tick_ns {
                let late = s.header.stamps.state_ns - self.announced_tick_ns;
                self.tick_lateness_ns = (self.tick_lateness_ns + 1000).min(late);
            }
            self.announced_tick_ns = s.header.next_tick_ns;
            // When the next state is due, fixed once per state: the clock says
            // when its next tick is (a clock that does not: a period after this
            // state), and its state follows by the lateness seen.
            let due_ns = match s.header.next_tick_ns {
                0 => s.header.stamps.state_ns + self.period_ns,
                t => t + self.tick_lateness_ns,
            };
            self.next_due = std::time::Instant::now().checked_add(std::time::Duration::from_nanos(
                due_ns.saturating_sub(now_ns()),
            ));
            self.newest_state = Some(s);
        }
        Ok(latest)
    }

    /// Drains the references into the ring by task cycle; malformed ones are
    /// counted and never kept.
    pub(super) fn take_references(&mut self, wake: Wake) {
        let passed = self.newest_state.map(|s| s.header.run_cycle);
        let (guard, references, report, misses) = (
            &self.guard,
            &mut self.references,
            &mut self.report,
            &mut self.misses,
        );
        wake.drain(
            self.reference_inlet,
            |h: &ReferenceHeader, payload: &[f64]| {
                if !guard.reference(h, payload) {
                    report.bad_input_cycles += 1;
                    tracing::debug!(
                        run_cycle = h.run_cycle,
                        "dropped invalid reference (NaN, wrong n or config)"
                    );
                    return;
                }
                if passed.is_some_and(|r| h.run_cycle < r) {
                    report.stale_references += 1;
                }
                misses.arrived(h);
                references.insert(h.run_cycle, *h, payload);
            },
        );
    }
}
