//! The safety stage's per-cycle work: on each wake, the newest state
//! answered with its reference filtered into a command, or braked on when
//! no reference came for the deadline; and, before the next state, the
//! command's sample loaned and the cycle to come rehearsed.

use bus::messages::{flags, phase, CommandHeader, Stamps, StateHeader};
use bus::runtime::{Due, Flow, Stage, Wake};
use bus::time::now_ns;
use bus::topics;

use crate::filter::Outcome;

use super::law::CommandLaw;
use super::SafetyStage;

impl<L: CommandLaw> Stage for SafetyStage<'_, L> {
    /// Run without a timer, a wake is always an input.
    fn process(&mut self, wake: Wake) -> anyhow::Result<Flow> {
        self.wakes += 1;
        let newest = self.take_states(wake)?;
        self.take_references(wake);
        let Some(newest) = newest.or(self.newest_state) else {
            return Ok(Flow::Continue);
        };
        if newest.header.phase == phase::DONE {
            return Ok(Flow::Stop);
        }
        let k = newest.header.cycle;
        if self.answered.is_some_and(|a| a >= k) {
            return Ok(Flow::Continue);
        }
        let have = self.references.get(newest.header.run_cycle).is_some();
        let running = newest.header.phase == phase::RUNNING;
        if self.lead > 0 && running && !have && newest.wake == self.wakes && self.missed != Some(k)
        {
            self.report.lead_misses += 1;
            self.misses
                .missing(newest.header.run_cycle, newest.header.stamps.state_ns);
            self.missed = Some(k);
        }
        if let Some(s) = self.answerable(k) {
            return self.answer(s);
        }
        let fresh = self.answered.is_some_and(|a| a + self.deadline_cycles >= k);
        if !fresh && self.braked != Some(k) {
            self.brake(&newest.header)?;
        }
        Ok(Flow::Continue)
    }

    /// With a lead, the next state is due one period after the newest, and
    /// the command is sent on it: poll from shortly before. After a miss the
    /// late reference wakes safety. In lockstep the reference comes three
    /// hops after the state, and polling would hold a core the pipeline needs.
    fn due(&self) -> Due {
        let Some(newest) = self.newest_state else {
            return Due::Idle;
        };
        let answered = self.answered.is_some_and(|a| a >= newest.header.cycle);
        if self.lead == 0 || !answered {
            return Due::Idle;
        }
        self.next_due.map_or(Due::Idle, Due::At)
    }

    /// Before the next state: the command's sample is loaned (1–2 µs off the
    /// sense→act path on the VM this was built on), and the rehearsal filter
    /// runs the cycle to come on the newest state and the next reference, so
    /// that the filter's code is in the caches when the state comes (a cold
    /// cycle took about twice a warm one there). The rehearsal is a filter of
    /// its own: nothing the stage sends or counts depends on it.
    fn warm(&mut self) {
        let n = self.links;
        self.command.loan_ahead(&mut self.loaned, n);
        // Only after a cheap cycle (no dual, no refusal): the rehearsal
        // cannot be cut short, so it must be as short as the cycle it warms.
        if !self.last_cheap || self.last_filter_ns > self.rehearse_below_ns {
            return;
        }
        let Some(newest) = self.newest_state else {
            return;
        };
        let Some((_, arm_now)) = self.states.get(newest.header.cycle as i64) else {
            return;
        };
        let reference = newest
            .header
            .run_cycle
            .checked_add(1)
            .and_then(|next| self.references.get(next))
            .or_else(|| self.references.get(newest.header.run_cycle));
        let Some((_, r)) = reference else {
            return;
        };
        // Only where it ends well before the state is due.
        let now = std::time::Instant::now();
        let room = self.next_due.map_or(std::time::Duration::ZERO, |due| {
            due.saturating_duration_since(now)
        });
        if room.as_nanos() < 4 * u128::from(self.last_rehearsal_ns.max(self.last_filter_ns)) {
            // One slow rehearsal (a preemption) must not end them for good.
            self.last_rehearsal_ns /= 2;
            return;
        }
        let (q, qd) = (&arm_now[..n], &arm_now[n..2 * n]);
        if self.rehearsal.rehearse(r, q, qd, &mut self.work) {
            self.last_rehearsal_ns = now.elapsed().as_nanos() as u64;
            self.report.rehearsals += 1;
        }
    }
}

impl<L: CommandLaw> SafetyStage<'_, L> {
    /// The newest unanswered state whose reference is here: normally the
    /// newest state; in lockstep under load an older one (answered late).
    fn answerable(&self, newest: u64) -> Option<u64> {
        let oldest = self.answered.map_or(0, |a| a + 1);
        let depth = (topics::BUFFER as u64).min(newest + 1 - oldest.min(newest + 1));
        (0..depth).map(|d| newest - d).find(|&c| {
            self.states
                .get(c as i64)
                .is_some_and(|(s, _)| self.references.get(s.header.run_cycle).is_some())
        })
    }

    /// Brakes in step with the clock: no command came for the deadline.
    fn brake(&mut self, h: &StateHeader) -> anyhow::Result<()> {
        if !self.stale && self.started {
            tracing::warn!(cycle = h.cycle, "no fresh joint reference: braking to rest");
            self.report.stale_stops += 1;
        }
        self.stale |= self.started;
        self.report.stale_cycles += u64::from(self.started);
        self.braked = Some(h.cycle);
        let n = self.links;
        let Some((_, arm_now)) = self.states.get(h.cycle as i64) else {
            return Ok(());
        };
        let mut loan = self.command.held_or_loan(&mut self.loaned, n)?;
        self.filter.brake_into(&arm_now[n..], loan.payload_mut());
        let stamps = Stamps {
            state_ns: h.stamps.state_ns,
            safety_ns: now_ns(),
            ..Stamps::default()
        };
        let brake = flags::STALE | flags::BRAKE;
        loan.send(self.command_header(h.cycle, h.cycle, h.run_cycle, stamps, brake, 0))?;
        Ok(())
    }

    /// Filters the reference of state `s`'s task cycle into its command.
    fn answer(&mut self, s: u64) -> anyhow::Result<Flow> {
        let n = self.links;
        let started = now_ns();
        let (seen, q_own) = match self.states.get(s as i64) {
            Some((seen, values)) => (*seen, &values[..n]),
            None => return Ok(Flow::Continue),
        };
        let Some((h, r)) = self.references.get(seen.header.run_cycle) else {
            return Ok(Flow::Continue);
        };
        let h = *h;
        if self.stale {
            tracing::info!(cycle = s, "fresh joint reference again: resuming");
            self.stale = false;
        }
        if self.lead > 0 && seen.header.phase == phase::RUNNING && seen.wake == self.wakes {
            let margin = seen.header.stamps.state_ns as i64 - h.stamps.ik_ns as i64;
            let lm = &mut self.report.lead_margin_ns;
            lm.min = Some(lm.min.map_or(margin, |m| m.min(margin)));
            if margin >= 0 {
                let _ = self.margins.record((margin as u64).max(1));
            } else if self.missed != Some(s) {
                self.report.lead_misses += 1;
                self.misses.answered_late(seen.header.stamps.state_ns, &h);
                self.missed = Some(s);
            }
        }
        let since = self.answered.map_or(s, |a| (a + 1).min(s));
        self.report.superseded_states += s - since;
        self.answered = Some(s);
        self.started = true;
        // Every limit row: against the newest state, the one the command acts on.
        let newest = self.newest_state.map_or(s, |n| n.header.cycle);
        let Some((_, arm_now)) = self.states.get(newest as i64) else {
            return Ok(Flow::Continue);
        };
        let (q_arm, qd_arm) = (&arm_now[..n], &arm_now[n..]);
        // The command is computed in place, in the loaned sample.
        let mut loan = self.command.held_or_loan(&mut self.loaned, n)?;
        let out = loan.payload_mut();
        let outcome = self.filter.command(r, q_own, q_arm, qd_arm, out);
        let cmd_flags = (h.flags & flags::DONE) | self.count_outcome(outcome, s);
        let compute_ns = now_ns().saturating_sub(started);
        self.last_filter_ns = compute_ns;
        self.last_cheap = matches!(outcome, Outcome::FastPath | Outcome::BoxActiveSet);
        let _ = self.hist.record(compute_ns.max(1));
        let stamps = Stamps {
            state_ns: seen.header.stamps.state_ns,
            lead_state_ns: h.stamps.state_ns,
            safety_ns: now_ns(),
            ..h.stamps
        };
        let mut header = self.command_header(s, since, h.run_cycle, stamps, cmd_flags, compute_ns);
        if let Some(b) = self.filter.binding() {
            header.binding_rows = b.rows();
            header.binding_links = *b.links();
        }
        loan.send(header)?;
        self.report.cycles += 1;
        Ok(if h.flags & flags::DONE != 0 {
            Flow::Stop
        } else {
            Flow::Continue
        })
    }

    /// Counts the cycle of state `s` by its outcome; the command flags the
    /// outcome sets.
    fn count_outcome(&mut self, outcome: Outcome, s: u64) -> u32 {
        let mut cmd_flags = 0;
        let report = &mut self.report;
        match outcome {
            Outcome::FastPath => {
                report.fast_path_cycles += 1;
                self.fallback_episode = false;
            }
            Outcome::Qp | Outcome::BoxActiveSet | Outcome::RowDual => {
                report.qp_active_cycles += 1;
                report.box_active_set_cycles += u64::from(outcome == Outcome::BoxActiveSet);
                report.row_dual_cycles += u64::from(outcome == Outcome::RowDual);
                cmd_flags |= flags::QP_ACTIVE;
                self.fallback_episode = false;
            }
            Outcome::Blended => {
                report.qp_active_cycles += 1;
                report.blended_cycles += 1;
                cmd_flags |= flags::QP_ACTIVE;
                self.fallback_episode = false;
            }
            Outcome::Refused => {
                report.refused_cycles += 1;
                cmd_flags |= flags::BRAKE;
                report.refused_by.count(self.filter.last_breach());
                self.fallback_episode = false;
            }
            Outcome::Relaxed => {
                // The QP had no answer that meets its barrier rows; its
                // box-only optimum or its elastic answer passed the certificate.
                report.qp_active_cycles += 1;
                report.fallback_cycles += 1;
                cmd_flags |= flags::QP_ACTIVE | flags::FALLBACK;
                if !self.fallback_episode {
                    tracing::warn!(
                        cycle = s,
                        "QP rows not all met (infeasible, or the elastic QP fell short): relaxed answer, certified"
                    );
                    self.fallback_episode = true;
                }
            }
            Outcome::BadInput => {
                report.bad_input_cycles += 1;
                cmd_flags |= flags::FALLBACK | flags::BRAKE;
            }
        }
        cmd_flags
    }

    /// The header of the command for pipeline cycle `cycle`, built against
    /// the newest state, with no binding row (a filtered command adds those).
    fn command_header(
        &self,
        cycle: u64,
        since_cycle: u64,
        run_cycle: i64,
        stamps: Stamps,
        cmd_flags: u32,
        compute_ns: u64,
    ) -> CommandHeader {
        CommandHeader {
            cycle,
            state_cycle: self.newest_state.map_or(cycle, |s| s.header.cycle),
            since_cycle,
            run_cycle,
            config_hash: self.guard.config_hash(),
            stamps,
            links: self.links as u32,
            flags: cmd_flags,
            compute_ns,
            ..CommandHeader::default()
        }
    }
}
