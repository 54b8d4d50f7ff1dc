//! The safety process: wakes on each joint reference (and on each arm state, to
//! brake in step with the clock when references stop) and publishes the command.

use bus::messages::{
    flags, phase, state_flags, CommandHeader, ReferenceHeader, Stamps, StateHeader,
};
use bus::node::{finish, init_logging, CommonArgs};
use bus::runtime::{Flow, Newest, RuntimeBuilder, Stage, Wake};
use bus::time::now_ns;
use bus::topics;
use bus::topics::{SliceInlet, SliceOutlet};
use kinematics::polygon::max_extension_rate;
use kinematics::Arm;
use serde::Serialize;

use crate::filter::{FilterSettings, Outcome, SafetyFilter};

/// `safety` + the common arguments.
#[derive(Debug, clap::Parser)]
#[command(
    name = "safety",
    about = "polyarm safety filter: joint reference → safe velocity command"
)]
pub struct Args {
    #[command(flatten)]
    pub common: CommonArgs,
    /// Task whose obstacles get barrier rows (the one `arm_sim` runs; checked).
    #[arg(long)]
    pub task: Option<String>,
    /// The bench's copy-forward floor (set by `polyarm bench` alone): forwards
    /// q̇_ref unfiltered, and so refuses to run beside a non-floor arm_sim.
    #[arg(long, hide = true)]
    pub floor: bool,
}

#[derive(Debug, Default, Serialize)]
struct Report {
    cycles: u64,
    fast_path_cycles: u64,
    /// Cycles the filter changed the command (a row bound), and of those, the
    /// ones solved exactly by the active-set loop without Clarabel.
    qp_active_cycles: u64,
    active_set_cycles: u64,
    fallback_cycles: u64,
    bad_input_cycles: u64,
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
    /// Valid references superseded by a newer one in the same wake.
    superseded_references: u64,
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
    let ns = config.namespace.clone();
    let vmax = config.velocity_limits();
    let amax = config.acceleration_limits();
    let gain = config.safety.feedback_gain;
    let (obstacles, task_hash) = match &args.task {
        Some(t) => {
            let task = planner::TaskSpec::load(t)?;
            let plan = planner::Plan::new(&task, arm, &vmax, None)?;
            (plan.obstacles, Some(task.hash()))
        }
        None => (Vec::new(), None),
    };
    if task_hash.is_none() {
        tracing::warn!("no --task given: no obstacle barrier rows (give the task arm_sim runs)");
    }
    let (qmin, qmax) = config.position_limits()?;
    let filter = SafetyFilter::new(
        &vmax,
        &amax,
        FilterSettings {
            singular_sigma: config.safety.singular_sigma,
            max_tip_speed: config.safety.max_tip_speed.unwrap_or(f64::INFINITY),
            // Without obstacles the QP carries no barrier rows at all.
            barrier_rows: if obstacles.is_empty() {
                0
            } else {
                config.safety.barrier_rows
            },
            active_set: config.safety.active_set,
            hold_cycles: config.deadline_cycles,
            ..FilterSettings::new(dt, config.safety.tip_weight)
        },
    )?
    .with_position_limits(&qmin, &qmax, config.limits.position_margin)?;

    let barriers = crate::barrier::Barriers::new(&arm, &config.safety);

    let node = topics::create_node("safety", &ns)?;
    let references = topics::reference_inlet(&node, &ns)?;
    let state = topics::state_inlet(&node, &ns)?;
    let command = topics::command_outlet(&node, &ns, n)?;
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
        references: &references,
        command: &command,
        filter,
        barriers,
        obstacles,
        arm,
        config_hash,
        task_hash,
        dt,
        gain,
        deadline_cycles: u64::from(config.deadline_cycles),
        floor: args.floor,
        q: vec![0.0; n],
        qd_arm: vec![0.0; n],
        newest_state: None,
        history: crate::history::StateHistory::new(n, topics::BUFFER),
        q_ref: vec![0.0; n],
        qd_ref: vec![0.0; n],
        qdd_ref: vec![0.0; n],
        jx: vec![0.0; n],
        jy: vec![0.0; n],
        nominal: vec![0.0; n],
        out: vec![0.0; n],
        last_ref_cycle: None,
        stale: false,
        fallback_episode: false,
        hist: bus::stats::latency_histogram(),
        report: Report {
            alpha_rate_max_per_s: alpha_bound.0,
            alpha_rate_bound_by: alpha_bound.1,
            realtime: bus::node::apply_realtime(&config, 1, 80),
            ..Default::default()
        },
    };
    let result = runtime.run(&mut stage, &[&state.listener, &references.listener], None);
    let mut report = stage.report;
    report.filter_time_ns = bus::stats::Percentiles::of(&stage.hist);
    report.fast_path_misses = stage.filter.fast_path_misses();
    report.runtime = runtime.report().clone();
    finish(args.common.report.as_deref(), &report, result.err())
}

/// Safety's per-wake step: the newest states in (kept by cycle), then the
/// newest valid reference filtered against the newest state.
struct SafetyStage<'a> {
    state: &'a SliceInlet<StateHeader>,
    references: &'a SliceInlet<ReferenceHeader>,
    command: &'a SliceOutlet<CommandHeader>,
    filter: SafetyFilter,
    barriers: crate::barrier::Barriers,
    obstacles: Vec<Vec<nalgebra::Vector2<f64>>>,
    arm: Arm,
    config_hash: u64,
    task_hash: Option<u64>,
    dt: f64,
    gain: f64,
    deadline_cycles: u64,
    floor: bool,
    /// The newest valid state: every limit row is built against it.
    q: Vec<f64>,
    qd_arm: Vec<f64>,
    newest_state: Option<StateHeader>,
    /// Recent states by cycle, for the tracking term of an older reference.
    history: crate::history::StateHistory,
    q_ref: Vec<f64>,
    qd_ref: Vec<f64>,
    qdd_ref: Vec<f64>,
    jx: Vec<f64>,
    jy: Vec<f64>,
    nominal: Vec<f64>,
    out: Vec<f64>,
    last_ref_cycle: Option<u64>,
    stale: bool,
    fallback_episode: bool,
    hist: bus::stats::Histogram<u64>,
    report: Report,
}

impl Stage for SafetyStage<'_> {
    /// Run without a timer, a wake is always an input.
    fn process(&mut self, _: Wake) -> anyhow::Result<Flow> {
        // States first, on every wake: a reference must meet the newest state,
        // even when both events arrive in one wake-up.
        if let Some(h) = self.take_states()? {
            if h.phase == phase::DONE {
                return Ok(Flow::Stop);
            }
            self.brake_if_stale(&h)?;
        }
        self.take_reference()
    }
}

impl SafetyStage<'_> {
    /// Drains the states: valid ones go to the history and the newest becomes
    /// the arm's state; malformed ones are counted and change nothing.
    fn take_states(&mut self) -> anyhow::Result<Option<StateHeader>> {
        let n = self.q.len();
        let mut latest = None;
        let mut mismatch = None;
        let (q, qd, history, bad) = (
            &mut self.q,
            &mut self.qd_arm,
            &mut self.history,
            &mut self.report.bad_states,
        );
        self.state.drain(|h, payload| {
            if h.config_hash != self.config_hash {
                mismatch = Some(format!(
                    "config mismatch: arm_sim runs stack hash {:016x}, safety {:016x}",
                    h.config_hash, self.config_hash
                ));
                return;
            }
            if self.task_hash.is_some_and(|t| t != h.task_hash) {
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
            q.copy_from_slice(&payload[..n]);
            qd.copy_from_slice(&payload[n..]);
            history.push(h.cycle, &payload[..n], &payload[n..]);
            latest = Some(*h);
        });
        if let Some(m) = mismatch {
            anyhow::bail!(m);
        }
        if let Some(h) = latest {
            if self.floor && h.flags & state_flags::FLOOR == 0 {
                anyhow::bail!(
                    "the floor safety forwards references unfiltered and refuses to run beside a non-floor arm_sim"
                );
            }
            self.newest_state = Some(h);
        }
        Ok(latest)
    }

    /// Brakes in step with the clock when the reference has gone stale.
    fn brake_if_stale(&mut self, h: &StateHeader) -> anyhow::Result<()> {
        let fresh = self
            .last_ref_cycle
            .is_some_and(|c| c + self.deadline_cycles >= h.cycle);
        if fresh {
            return Ok(());
        }
        let started = self.last_ref_cycle.is_some();
        if !self.stale && started {
            tracing::warn!(cycle = h.cycle, "no fresh joint reference: braking to rest");
            self.report.stale_stops += 1;
        }
        self.stale |= started;
        self.report.stale_cycles += u64::from(started);
        self.filter.brake_into(&self.q, &self.qd_arm, &mut self.out);
        let stamps = Stamps {
            state_ns: h.stamps.state_ns,
            safety_ns: now_ns(),
            ..Stamps::default()
        };
        self.send(h.cycle, h.cycle, h.run_cycle, stamps, flags::STALE, 0)
    }

    /// The newest valid reference of this wake, filtered into one command.
    fn take_reference(&mut self) -> anyhow::Result<Flow> {
        let n = self.q.len();
        let mut newest = Newest::default();
        let mut latest: Option<ReferenceHeader> = None;
        let (q_ref, qd_ref, qdd_ref, bad) = (
            &mut self.q_ref,
            &mut self.qd_ref,
            &mut self.qdd_ref,
            &mut self.report.bad_input_cycles,
        );
        let last = self.last_ref_cycle;
        self.references.drain(|h, payload| {
            let valid = h.config_hash == self.config_hash
                && h.links as usize == n
                && payload.len() == 3 * n
                && payload.iter().all(|v| v.is_finite())
                && last.is_none_or(|c| h.cycle >= c);
            if !valid {
                *bad += 1;
                tracing::debug!(
                    cycle = h.cycle,
                    "dropped invalid reference (NaN, wrong n, config or seq going backwards)"
                );
                return;
            }
            newest.take(h.since_cycle);
            q_ref.copy_from_slice(&payload[..n]);
            qd_ref.copy_from_slice(&payload[n..2 * n]);
            qdd_ref.copy_from_slice(&payload[2 * n..]);
            latest = Some(*h);
        });
        self.report.superseded_references += newest.superseded;
        let (Some(h), Some(_)) = (latest, self.newest_state) else {
            return Ok(Flow::Continue);
        };
        if self.stale {
            tracing::info!(cycle = h.cycle, "fresh joint reference again: resuming");
            self.stale = false;
        }
        let since = newest.since(h.cycle, self.last_ref_cycle);
        self.last_ref_cycle = Some(h.cycle);
        let started = now_ns();
        let (dt, gain) = (self.dt, self.gain);
        // Tracking: the error against the state this reference was computed
        // from (the newest if it is gone), u = (1 − g)·q̄̇ + g·(q_ref − q)/dt.
        let (q_own, _) = self.history.get(h.cycle).unwrap_or((&self.q, &self.qd_arm));
        for i in 0..n {
            let mean = self.qd_ref[i] - 0.5 * self.qdd_ref[i] * dt;
            self.nominal[i] = (1.0 - gain) * mean + gain * (self.q_ref[i] - q_own[i]) / dt;
        }
        // Every limit row: against the newest state, the one the command acts on.
        let outcome = if self.floor {
            // The floor copies its input forward: q̇_ref, unfiltered.
            self.out.copy_from_slice(&self.qd_ref);
            Outcome::FastPath
        } else {
            self.arm.jacobian_into(&self.q, &mut self.jx, &mut self.jy);
            self.barriers
                .fill(&self.q, &self.obstacles, &mut self.filter);
            self.filter.filter_into(
                &self.nominal,
                &self.jx,
                &self.jy,
                &self.q,
                &self.qd_arm,
                &mut self.out,
            )
        };
        let mut cmd_flags = h.flags & flags::DONE;
        let report = &mut self.report;
        match outcome {
            Outcome::FastPath => {
                report.fast_path_cycles += 1;
                self.fallback_episode = false;
            }
            Outcome::Qp | Outcome::ActiveSet => {
                report.qp_active_cycles += 1;
                report.active_set_cycles += u64::from(outcome == Outcome::ActiveSet);
                cmd_flags |= flags::QP_ACTIVE;
                self.fallback_episode = false;
            }
            Outcome::Fallback(status) => {
                report.fallback_cycles += 1;
                cmd_flags |= flags::FALLBACK;
                if !self.fallback_episode {
                    tracing::warn!(
                        cycle = h.cycle,
                        ?status,
                        "QP failed: braking inside the limits"
                    );
                    self.fallback_episode = true;
                }
            }
            Outcome::BadInput => {
                report.bad_input_cycles += 1;
                cmd_flags |= flags::FALLBACK;
            }
        }
        let compute_ns = now_ns().saturating_sub(started);
        let _ = self.hist.record(compute_ns.max(1));
        let mut stamps = h.stamps;
        stamps.safety_ns = now_ns();
        self.send(h.cycle, since, h.run_cycle, stamps, cmd_flags, compute_ns)?;
        self.report.cycles += 1;
        Ok(if h.flags & flags::DONE != 0 {
            Flow::Stop
        } else {
            Flow::Continue
        })
    }

    /// Publishes `out` for pipeline cycle `cycle`, built against the newest state.
    fn send(
        &self,
        cycle: u64,
        since_cycle: u64,
        run_cycle: i64,
        stamps: Stamps,
        cmd_flags: u32,
        compute_ns: u64,
    ) -> anyhow::Result<()> {
        let n = self.out.len();
        let state_cycle = self.newest_state.map_or(cycle, |s| s.cycle);
        self.command.send(n, |p| {
            p.copy_from_slice(&self.out);
            CommandHeader {
                cycle,
                state_cycle,
                since_cycle,
                run_cycle,
                config_hash: self.config_hash,
                stamps,
                links: n as u32,
                flags: cmd_flags,
                compute_ns,
            }
        })?;
        Ok(())
    }
}
