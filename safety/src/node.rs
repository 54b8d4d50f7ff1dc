//! The safety process: on each arm state, the reference of that state's task
//! cycle, filtered against it, is the command. References come `lead_cycles`
//! ahead and wait in a ring by task cycle, so with a lead the command goes
//! out on the state's own wake-up: arm_sim → safety → arm_sim, two hops. In
//! lockstep (lead 0) it goes out when the reference comes. Without a command
//! for `deadline_cycles` states, safety brakes in step with the clock until
//! a reference comes again.

use bus::messages::{
    flags, phase, state_flags, CommandHeader, ReferenceHeader, Stamps, StateHeader,
};
use bus::node::{finish, init_logging, CommonArgs};
use bus::ports::{SliceInlet, SliceLoan, SliceOutlet};
use bus::ring::KeyedRing;
use bus::runtime::{Due, Flow, RuntimeBuilder, Stage, Wake};
use bus::time::now_ns;
use bus::topics;
use kinematics::polygon::max_extension_rate;
use kinematics::Arm;
use serde::Serialize;

use crate::certify::Breach;
use crate::cycle::FilterCycle;
use crate::filter::Outcome;
use crate::lead::{LeadMisses, MissCauses};

/// `safety` + the common arguments.
#[derive(Debug, clap::Parser)]
#[command(
    name = "safety",
    about = "polyarm safety filter: joint reference → safe velocity command"
)]
pub struct Args {
    #[command(flatten)]
    pub common: CommonArgs,
    /// Task whose obstacles get barrier rows and certify every command: the
    /// one `arm_sim` runs (its hash is checked on every state). Required: a
    /// task without obstacles is a task too.
    #[arg(long)]
    pub task: Option<String>,
    /// The bench's copy-forward floor (set by `polyarm bench` alone): forwards
    /// q̇_ref unfiltered, and so refuses to run beside a non-floor arm_sim.
    #[arg(long, hide = true)]
    pub floor: bool,
}

/// How long before its state each reference was published, ns. `p1`: 99 %
/// of the references came at least this early; `min` may be negative (a miss).
#[derive(Debug, Default, Serialize, Clone, Copy)]
struct LeadMargin {
    p50: u64,
    p99: u64,
    p1: u64,
    min: Option<i64>,
    count: u64,
}

/// What the certificate refused, by the first breach it found.
#[derive(Debug, Default, Serialize, Clone, Copy)]
struct RefusedBy {
    obstacle: u64,
    self_contact: u64,
    position: u64,
    unsettled: u64,
    over_budget: u64,
}

/// A state as safety keeps it, with when it came.
#[derive(Debug, Default, Clone, Copy)]
struct SeenState {
    header: StateHeader,
    /// The wake it came in (a reference already there then was on time).
    wake: u64,
}

#[derive(Debug, Default, Serialize)]
struct Report {
    cycles: u64,
    /// Cycles rehearsed by the second filter before their state came
    /// ([`Stage::warm`]).
    rehearsals: u64,
    fast_path_cycles: u64,
    /// Cycles the filter changed the command (a row bound), and of those, the
    /// ones solved exactly without Clarabel: by the box-only active set, and
    /// by the dual with the binding tip-speed or barrier rows.
    qp_active_cycles: u64,
    box_active_set_cycles: u64,
    row_dual_cycles: u64,
    fallback_cycles: u64,
    bad_input_cycles: u64,
    /// Cycles whose QP answer the certificate refused: the drive's brake
    /// went out instead (see `safety::certify`), the kind of the first breach
    /// of each, and what the checks cost.
    refused_cycles: u64,
    /// Cycles whose QP answer was refused but a share of it beside the brake
    /// passed the certificate and was sent.
    blended_cycles: u64,
    refused_by: RefusedBy,
    certificate: crate::certify::CertifyCounts,
    /// Cycles braked for lack of a fresh valid reference, and how many episodes.
    stale_cycles: u64,
    stale_stops: u64,
    filter_time_ns: bus::stats::Percentiles,
    /// α̇_max of the arc P_n from the corrected eqs 30–31, and which joint sets it:
    /// "joint 1" (eq 30) or "joints 2..n" (eq 31).
    alpha_rate_max_per_s: f64,
    alpha_rate_bound_by: &'static str,
    /// Which rows turned the fast path down, in cycles.
    fast_path_misses: crate::filter::FastPathMisses,
    /// States dropped as malformed (wrong length, non-finite): they never
    /// become the arm's state.
    bad_states: u64,
    /// States not answered by a pipeline command: a newer state came first
    /// (its command answers for them).
    superseded_states: u64,
    /// References for a task cycle the arm had already passed.
    stale_references: u64,
    /// Cycles filtered with at least one barrier row.
    barrier_row_cycles: u64,
    lead_cycles: u32,
    /// States of the running task (the loop closed) whose reference was not
    /// there when they came (lead > 0), and how long before its state each
    /// reference was published. Warm-up states, which may come before any IK
    /// is up, do not count.
    lead_misses: u64,
    /// The misses by cause ([`crate::lead`]): they sum to `lead_misses`.
    lead_miss_causes: MissCauses,
    /// Of the misses, those within the lead window after a clock stall
    /// (a state a period or more after its announced tick): the machine's.
    lead_misses_after_clock_stall: u64,
    lead_margin_ns: LeadMargin,
    realtime: bus::node::Realtime,
    runtime: bus::runtime::RuntimeReport,
}

/// Runs the filter until the task is done or a signal arrives.
///
/// # Errors
/// Bad configuration, a bus failure (e.g. a second safety on the command topic),
/// or a peer running another config.
pub fn run(args: Args) -> anyhow::Result<()> {
    init_logging("safety");
    let config = args.common.load_config(&[])?;
    let arm = Arm::new(config.links, config.link_length)?;
    let n = arm.links();
    let dt = config.period_s();
    let config_hash = config.stack_hash();
    let ns = bus::Namespace::of(&config);
    let vmax = config.velocity_limits();
    let Some(task) = &args.task else {
        anyhow::bail!(
            "safety needs --task, the task arm_sim runs: its obstacles certify every command (a task without obstacles is a task too)"
        );
    };
    let task = scene::TaskSpec::load(task)?;
    let scene = scene::Scene::new(&task, arm)?;
    let task_hash = config::fnv1a(task.canonical_toml().as_bytes());
    let rehearsal = FilterCycle::new(&config, arm, scene.obstacles.clone())?;
    let filter = FilterCycle::new(&config, arm, scene.obstacles)?;

    let node = ns.create_node("safety")?;
    let references = bus::open::reference_inlet(&node, &ns)?;
    let state = bus::open::state_inlet(&node, &ns)?;
    let command = bus::open::command_outlet(&node, &ns, n)?;
    let mut runtime = RuntimeBuilder::new("safety", &config).create()?;
    tracing::info!(namespace = %ns, "safety up");

    // Eq 30 (corrected) bounds α̇ by joint 1, eq 31 by the slowest of joints 2..n.
    let inner = vmax[1..].iter().copied().fold(f64::INFINITY, f64::min);
    let by_first = max_extension_rate(n, vmax[0], f64::INFINITY);
    let by_inner = max_extension_rate(n, f64::INFINITY, inner);
    let alpha_bound = if by_first <= by_inner {
        (by_first, "joint 1")
    } else {
        (by_inner, "joints 2..n")
    };
    let mut stage = SafetyStage {
        state: &state,
        reference_inlet: &references,
        command: &command,
        loaned: None,
        rehearsal,
        work: vec![0.0; n],
        last_filter_ns: 0,
        last_cheap: false,
        last_rehearsal_ns: 0,
        rehearse_below_ns: rehearse_below_ns(&config),
        filter,
        config_hash,
        task_hash,
        deadline_cycles: u64::from(config.deadline_cycles()),
        floor: args.floor,
        lead: config.lead_cycles(),
        period_ns: (dt * 1e9).round() as u64,
        tick_lateness_ns: 0,
        announced_tick_ns: 0,
        tick_before_ns: 0,
        next_due: None,
        links: n,
        newest_state: None,
        states: KeyedRing::new(2 * n, topics::BUFFER),
        references: KeyedRing::new(3 * n, topics::BUFFER),
        answered: None,
        braked: None,
        missed: None,
        wakes: 0,
        started: false,
        stale: false,
        margins: bus::stats::latency_histogram(),
        misses: LeadMisses::new(config.lead_cycles(), (dt * 1e9).round() as u64),
        fallback_episode: false,
        hist: bus::stats::latency_histogram(),
        report: Report {
            alpha_rate_max_per_s: alpha_bound.0,
            alpha_rate_bound_by: alpha_bound.1,
            realtime: bus::node::apply_realtime(&config, 1, 85),
            lead_cycles: config.lead_cycles(),
            ..Default::default()
        },
    };
    let result = runtime.run(&mut stage, &[&state, &references], None);
    let mut report = stage.report;
    report.filter_time_ns = bus::stats::Percentiles::of(&stage.hist);
    if !stage.margins.is_empty() {
        let m = &stage.margins;
        report.lead_margin_ns.p50 = m.value_at_quantile(0.5);
        report.lead_margin_ns.p99 = m.value_at_quantile(0.99);
        report.lead_margin_ns.p1 = m.value_at_quantile(0.01);
        report.lead_margin_ns.count = m.len();
    }
    report.lead_miss_causes = stage.misses.causes();
    report.barrier_row_cycles = stage.filter.barrier_row_cycles;
    report.lead_misses_after_clock_stall = stage.misses.after_clock_stall();
    report.fast_path_misses = stage.filter.filter.fast_path_misses();
    report.certificate = stage.filter.certifier.counts();
    report.runtime = runtime.report().clone();
    finish(args.common.report.as_deref(), &report, result.err())
}

/// Safety's per-wake step: the states in (kept by cycle), the references in
/// (kept by task cycle), then the newest state answered if its reference is
/// there, or braked on if none came for `deadline_cycles`.
struct SafetyStage<'a> {
    state: &'a SliceInlet<StateHeader>,
    reference_inlet: &'a SliceInlet<ReferenceHeader>,
    command: &'a SliceOutlet<CommandHeader>,
    /// The next command's sample, loaned ahead by [`Stage::warm`].
    loaned: Option<SliceLoan<'a, CommandHeader>>,
    /// The filter and the tracking law (shared with `polyarm replay`).
    filter: FilterCycle,
    /// A second filter of the same configuration that [`Stage::warm`] runs
    /// on the cycle to come, its answer thrown away.
    rehearsal: FilterCycle,
    work: Vec<f64>,
    /// The last answer's time; whether it took the fast path or the
    /// box-only active set; the longest last answer after which the next
    /// cycle is still rehearsed; the last rehearsal's time. A rehearsal must
    /// end well before its state.
    last_filter_ns: u64,
    last_cheap: bool,
    rehearse_below_ns: u64,
    last_rehearsal_ns: u64,
    config_hash: u64,
    task_hash: u64,
    deadline_cycles: u64,
    floor: bool,
    /// `lead_cycles`: 0 is lockstep.
    lead: u32,
    period_ns: u64,
    /// How long after its tick a state is published, at least: a floor that
    /// follows the smallest lateness seen and rises 1 µs per state (the
    /// timerfd became readable 20–60 µs late on the VM this was built on).
    tick_lateness_ns: u64,
    /// The tick the newest state announced as next.
    announced_tick_ns: u64,
    /// The same, for the stall check, which reads every state of a wake.
    tick_before_ns: u64,
    /// When the state after the newest is due.
    next_due: Option<std::time::Instant>,
    links: usize,
    /// The newest valid state: every limit row is built against it (its
    /// joints and velocity are the newest row of `states`).
    newest_state: Option<SeenState>,
    /// Recent states by cycle: the tracking term of an older state's answer.
    states: KeyedRing<SeenState>,
    /// References by task cycle, `[q_ref, q̇_ref, q̈_ref]`: the ones ahead wait here.
    references: KeyedRing<ReferenceHeader>,
    /// The newest state answered by a pipeline command.
    answered: Option<u64>,
    /// The newest state answered by a stale brake.
    braked: Option<u64>,
    /// The newest state counted as a lead miss.
    missed: Option<u64>,
    wakes: u64,
    /// A reference has been filtered: from now on a gap is stale input.
    started: bool,
    stale: bool,
    fallback_episode: bool,
    hist: bus::stats::Histogram<u64>,
    margins: bus::stats::Histogram<u64>,
    /// The lead misses' causes, as their references come.
    misses: LeadMisses,
    report: Report,
}

impl Stage for SafetyStage<'_> {
    /// Run without a timer, a wake is always an input.
    fn process(&mut self, wake: Wake) -> anyhow::Result<Flow> {
        self.wakes += 1;
        let polled = wake == Wake::Polled;
        let newest = self.take_states(polled)?;
        self.take_references(polled);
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
        if self.floor || !self.last_cheap || self.last_filter_ns > self.rehearse_below_ns {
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
        let _ = self.rehearsal.command(r, q, q, qd, &mut self.work);
        self.last_rehearsal_ns = now.elapsed().as_nanos() as u64;
        self.report.rehearsals += 1;
    }
}

/// At most 20 µs, a quarter of the time a polling window opens before its
/// state (`node.wake_early_us`, at most 40 % of the period), and 2 % of the
/// period: a rehearsal takes CPU from the planner, which shares safety's CPU.
fn rehearse_below_ns(config: &config::StackConfig) -> u64 {
    let period_ns = config.period_s() * 1e9;
    let early_ns = bus::wait::wake_early(config).as_nanos() as f64;
    (0.25 * early_ns).min(0.02 * period_ns).min(20_000.0) as u64
}

impl SafetyStage<'_> {
    /// Drains the states: valid ones are kept by cycle and the newest becomes
    /// the arm's state; malformed ones are counted and change nothing.
    fn take_states(&mut self, polled: bool) -> anyhow::Result<Option<SeenState>> {
        let n = self.links;
        let mut latest = None;
        let mut mismatch = None;
        let wake = self.wakes;
        let (states, bad) = (&mut self.states, &mut self.report.bad_states);
        // Each state against the tick the one before it announced: a clock
        // stall shows on the state after it, however many come in one wake.
        let (mut announced, period_ns) = (self.tick_before_ns, self.period_ns);
        let mut stalled_at = None;
        let drain = if polled {
            SliceInlet::drain_queue
        } else {
            SliceInlet::drain
        };
        drain(self.state, |h: &StateHeader, payload: &[f64]| {
            if h.config_hash != self.config_hash {
                mismatch = Some(format!(
                    "config mismatch: arm_sim runs stack hash {:016x}, safety {:016x}",
                    h.config_hash, self.config_hash
                ));
                return;
            }
            if self.task_hash != h.task_hash {
                mismatch = Some(
                    "task mismatch: safety has the obstacles of another task than arm_sim's"
                        .to_string(),
                );
                return;
            }
            let well_formed = payload.len() == 2 * n
                && h.links as usize == n
                && payload.iter().all(|v| v.is_finite());
            if !well_formed {
                *bad += 1;
                return;
            }
            if announced > 0 && h.stamps.state_ns >= announced.saturating_add(period_ns) {
                stalled_at = Some(h.stamps.state_ns);
            }
            announced = h.next_tick_ns;
            let seen = SeenState { header: *h, wake };
            states.insert(h.cycle as i64, seen, payload);
            latest = Some(seen);
        });
        self.tick_before_ns = announced;
        if let Some(t) = stalled_at {
            self.misses.clock_stalled(t);
        }
        if let Some(m) = mismatch {
            anyhow::bail!(m);
        }
        if let Some(s) = latest {
            if self.floor && s.header.flags & state_flags::FLOOR == 0 {
                anyhow::bail!(
                    "the floor safety forwards references unfiltered and refuses to run beside a non-floor arm_sim"
                );
            }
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
    fn take_references(&mut self, polled: bool) {
        let n = self.links;
        let passed = self.newest_state.map(|s| s.header.run_cycle);
        let (references, report, misses) =
            (&mut self.references, &mut self.report, &mut self.misses);
        let drain = if polled {
            SliceInlet::drain_queue
        } else {
            SliceInlet::drain
        };
        drain(
            self.reference_inlet,
            |h: &ReferenceHeader, payload: &[f64]| {
                let valid = h.config_hash == self.config_hash
                    && h.links as usize == n
                    && payload.len() == 3 * n
                    && payload.iter().all(|v| v.is_finite());
                if !valid {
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
        self.filter
            .filter
            .brake_into(&arm_now[n..], loan.payload_mut());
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
        let qd_ref = &r[n..2 * n];
        // Every limit row: against the newest state, the one the command acts on.
        let newest = self.newest_state.map_or(s, |n| n.header.cycle);
        let Some((_, arm_now)) = self.states.get(newest as i64) else {
            return Ok(Flow::Continue);
        };
        let (q_arm, qd_arm) = (&arm_now[..n], &arm_now[n..]);
        // The command is computed in place, in the loaned sample.
        let mut loan = self.command.held_or_loan(&mut self.loaned, n)?;
        let out = loan.payload_mut();
        let outcome = if self.floor {
            // The floor copies its input forward: q̇_ref, unfiltered.
            out.copy_from_slice(qd_ref);
            Outcome::FastPath
        } else {
            self.filter.command(r, q_own, q_arm, qd_arm, out)
        };
        let mut cmd_flags = h.flags & flags::DONE;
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
                let by = &mut report.refused_by;
                match self.filter.last_breach {
                    Some(Breach::Obstacle { .. }) => by.obstacle += 1,
                    Some(Breach::SelfContact { .. }) => by.self_contact += 1,
                    Some(Breach::Position { .. }) => by.position += 1,
                    Some(Breach::OverBudget) => by.over_budget += 1,
                    _ => by.unsettled += 1,
                }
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
        loan.send(self.command_header(s, since, h.run_cycle, stamps, cmd_flags, compute_ns))?;
        self.report.cycles += 1;
        Ok(if h.flags & flags::DONE != 0 {
            Flow::Stop
        } else {
            Flow::Continue
        })
    }

    /// The header of the command for pipeline cycle `cycle`, built against the newest state.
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
            config_hash: self.config_hash,
            stamps,
            links: self.links as u32,
            flags: cmd_flags,
            compute_ns,
        }
    }
}
