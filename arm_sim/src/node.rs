//! The arm_sim process: the clock. Each tick it applies the newest command,
//! integrates, and publishes the state; it books every cycle's return.

use std::time::Duration;

use anyhow::bail;
use bus::messages::{flags, phase, state_flags, CommandHeader, Stamps, StateHeader};
use bus::node::{finish, init_logging, CommonArgs};
use bus::runtime::{Due, Flow, RuntimeBuilder, Stage, Wake};
use bus::time::now_ns;
use bus::timer::PeriodicTimer;
use bus::topics;
use bus::topics::{SliceInlet, SliceOutlet};
use kinematics::Arm;
use planner::{Plan, ProfileName, TaskSpec};
use serde::Serialize;

use crate::clock::{CycleBook, Percentiles, Returned, HOPS};
use crate::monitor::{LimitMonitor, LimitViolations};
use crate::sim::{ArmDriver, SimArm};

/// Consecutive on-time commands from the whole pipeline that close the loop.
const WARMUP_CYCLES: u32 = 10;
use bus::messages::SETTLE_CYCLES;

/// `arm_sim [--task NAME|FILE]` + the common arguments.
#[derive(Debug, clap::Parser)]
#[command(
    name = "arm_sim",
    about = "polyarm simulated arm: the clock of the stack"
)]
pub struct Args {
    #[command(flatten)]
    pub common: CommonArgs,
    /// Task whose start shape the arm begins in (same as the planner's).
    #[arg(long, default_value = "bottle")]
    pub task: String,
    /// Launch time (CLOCK_MONOTONIC ns) for the start-up measurement; set by `polyarm run`.
    #[arg(long)]
    pub launch_ns: Option<u64>,
    /// Write one CSV row per cycle here (`joints.csv` in a run folder).
    #[arg(long)]
    pub record: Option<std::path::PathBuf>,
    /// Stop recording once the CSV holds this many MiB.
    #[arg(long, default_value_t = 64)]
    pub record_limit_mib: u64,
    /// Write the latency histograms (corrected for coordinated omission) here
    /// as `.hgrm` files: `end_to_end.hgrm` and one per hop.
    #[arg(long)]
    pub hgrm_dir: Option<std::path::PathBuf>,
    /// The bench's copy-forward floor: flags every state so that only floor
    /// stages run beside it (set by `polyarm bench` alone).
    #[arg(long, hide = true)]
    pub floor: bool,
}

/// Largest arm whose self-collision arm_sim checks every cycle (the check is O(n²)).
pub const SELF_CHECK_MAX_LINKS: usize = 64;

#[derive(Debug, Default, Serialize)]
pub struct LatencyReport {
    pub end_to_end: Percentiles,
    pub hops: std::collections::BTreeMap<String, Percentiles>,
}

#[derive(Debug, Default, Serialize)]
struct Report {
    rate_hz: f64,
    links: usize,
    cycles: u64,
    on_time_cycles: u64,
    late_cycles: u64,
    /// Cycles a stage dropped for a newer input of the same wake (after a stall).
    superseded_cycles: u64,
    lost_cycles: u64,
    warmup_cycles: u64,
    achieved_rate_hz: f64,
    max_joint_speed_ratio: f64,
    /// Largest commanded step |u − q̇| / (a·dt) against the arm's velocity at that tick.
    max_joint_accel_ratio: f64,
    /// What the independent monitor saw, per row kind.
    limit_violations: LimitViolations,
    /// Commands dropped as malformed (wrong length, non-finite, from the future).
    bad_commands: u64,
    /// Ticks that held the last command because the newest was built against a
    /// state whose velocity the arm no longer had.
    outdated_command_ticks: u64,
    /// Ticks that braked (task time held), and the disturbance episodes they form.
    braking_cycles: u64,
    stalls: u64,
    longest_gap_cycles: u64,
    episodes: Vec<Episode>,
    /// A termination request arrived, and the time the arm then took to rest.
    stop_requested: bool,
    time_to_rest_s: Option<f64>,
    /// CLOCK_MONOTONIC ns at which the arm was at rest after the request.
    rest_at_ns: Option<u64>,
    /// v/a of the slowest-stopping joint plus the deadline: the bound on that time.
    rest_bound_s: f64,
    runtime: bus::runtime::RuntimeReport,
    /// Times the arm stopped itself for lack of a fresh command.
    command_timeouts: u64,
    /// Timer periods that passed while arm_sim itself was not scheduled (not simulated).
    missed_ticks: u64,
    /// Smallest distance between a link and an obstacle over the run, m (null without obstacles).
    min_clearance_m: Option<f64>,
    /// A link touched an obstacle (clearance ≤ 0): the run fails.
    contact: bool,
    /// Smallest distance between two non-adjacent links, m (null above
    /// `SELF_CHECK_MAX_LINKS` links, where it is not checked per cycle).
    min_self_clearance_m: Option<f64>,
    /// Two non-adjacent links touched: the run fails.
    self_contact: bool,
    /// Rows written to the `--record` CSV, and whether its size limit cut it short.
    recorded_rows: u64,
    record_truncated: bool,
    /// Cycles whose state was flagged as disturbed (a late, missing or stale
    /// command within the last `SETTLE_CYCLES`).
    disturbed_cycles: u64,
    stale_command_cycles: u64,
    latency_ns: LatencyReport,
    /// The same, corrected for coordinated omission at the cycle period.
    latency_ns_corrected: LatencyReport,
    startup_ms: Option<f64>,
    realtime: bus::node::Realtime,
    final_joints: Vec<f64>,
    final_velocities: Vec<f64>,
    completed: bool,
}

/// What a disturbance episode was: ticks in which the arm braked (on its own
/// deadline, on a stale brake from `safety`, or in a controlled stop).
#[derive(Debug, Default, Serialize, Clone, Copy)]
pub struct Episode {
    /// CLOCK_MONOTONIC ns of the first braking tick and of the first tick that
    /// applied a pipeline command again (0: never did).
    pub start_ns: u64,
    pub end_ns: u64,
    pub gap_cycles: u64,
}

/// Episodes kept in the report, the first ones of the run: room for every
/// VM stall of a long run, so `polyarm chaos` finds the one it caused.
const EPISODES_KEPT: usize = 1024;

/// At rest: every |q̇_i| at most this, rad/s. The controlled stop ends there,
/// and `polyarm chaos` judges "at rest" by it.
pub const REST_SPEED: f64 = 1e-9;

/// Runs the clock until the pipeline reports done, or until the arm is at rest
/// after a termination request.
///
/// # Errors
/// Bad configuration or task, a bus failure (e.g. a second arm_sim), a peer on
/// another config, or a loop that never closes within `startup_timeout_s`.
pub fn run(args: Args) -> anyhow::Result<()> {
    init_logging("arm_sim");
    let config = args.common.load_config(&[])?;
    let task = TaskSpec::load(&args.task)?;
    let arm = Arm::new(config.links, config.link_length)?;
    let n = arm.links();
    let vmax = config.velocity_limits();
    let amax = config.acceleration_limits();
    let (qmin, qmax) = config.position_limits()?;
    let plan = Plan::new(&task, arm, &vmax, None::<ProfileName>)?;
    let sim = SimArm::new(plan.start_joints(), config.arm.actuator_lag_s);
    let dt = config.period_s();
    let config_hash = config.stack_hash();
    let task_hash = task.hash();
    let ns = config.namespace.clone();
    let deadline_cycles = u64::from(config.deadline_cycles);
    let warmup_limit = (config.startup_timeout_s * config.rate_hz).ceil() as u64;

    let node = topics::create_node("arm_sim", &ns)?;
    let commands = topics::command_inlet(&node, &ns)?;
    let state = topics::state_outlet(&node, &ns, n)?;
    let mut runtime = RuntimeBuilder::new("arm_sim", &config).create()?;
    let timer = PeriodicTimer::new(Duration::from_secs_f64(dt))?;
    tracing::info!(rate_hz = config.rate_hz, links = n, namespace = %ns, "arm_sim up");

    // Braking from the fastest allowed speed at the weakest deceleration, plus the deadline.
    let rest_bound_s = vmax
        .iter()
        .zip(&amax)
        .map(|(v, a)| v / a)
        .fold(0.0, f64::max)
        + deadline_cycles as f64 * dt;
    let mut clock = Clock {
        n,
        dt,
        config_hash,
        task_hash,
        deadline_cycles,
        vmax: vmax.clone(),
        amax_step: amax.iter().map(|a| a * dt).collect(),
        book: CycleBook::default(),
        cycle: 0,
        run_start: None,
        run_start_ns: 0,
        task_cycle: 0,
        newest: vec![0.0; n],
        newest_cycle: None,
        answered_cycle: None,
        lead: config.lead_cycles,
        defer_notify: config.lead_cycles > 0 && config.node.wait == bus::wait::WaitStrategy::Hybrid,
        notify_pending: false,
        newest_state_cycle: 0,
        newest_pipeline: false,
        newest_flags: 0,
        velocity_changed_at: 0,
        consecutive: 0,
        timed_out: false,
        braking: false,
        prev_velocity: vec![0.0; n],
        done: false,
        report: Report {
            rate_hz: config.rate_hz,
            links: n,
            rest_bound_s,
            // Allocated once: a tick never grows it.
            episodes: Vec::with_capacity(EPISODES_KEPT),
            ..Default::default()
        },
        launch_ns: args.launch_ns,
        since_disturbance: u32::MAX,
        done_cycle: None,
        arm,
        obstacles: plan.obstacles.clone(),
        points: Vec::with_capacity(n + 1),
        accelerations: vec![0.0; n],
        applied: vec![0.0; n],
        newest_e2e_ns: 0,
        pending_row: None,
        monitor: LimitMonitor::new(&vmax, &amax, &qmin, &qmax, dt),
        episode: None,
        stop_requested_ns: None,
        rest_bound_s,
        floor: args.floor,
        recorder: match &args.record {
            Some(path) => Some(
                crate::record::Recorder::create(path, n, args.record_limit_mib << 20).map_err(
                    |e| anyhow::anyhow!("cannot write the record {}: {e}", path.display()),
                )?,
            ),
            None => None,
        },
    };
    clock.book.period_ns = (dt * 1e9).round() as u64;
    clock.report.realtime = bus::node::apply_realtime(&config, 0, 90);
    clock.publish(&state, &sim, &timer)?;

    let mut stage = ArmSimStage {
        clock,
        sim,
        commands: &commands,
        state: &state,
        timer: &timer,
        warmup_limit,
        startup_timeout_s: config.startup_timeout_s,
        namespace: ns.clone(),
    };
    let result = runtime.run(&mut stage, &[&commands], Some(&timer));
    let ArmSimStage { clock, sim, .. } = stage;
    let Clock {
        mut book,
        cycle,
        run_start,
        run_start_ns,
        mut report,
        done_cycle,
        recorder,
        monitor,
        ..
    } = clock;
    report.runtime = runtime.report().clone();
    report.limit_violations = monitor.seen;
    report.max_joint_accel_ratio = monitor.seen.acceleration.worst_ratio;
    if let Some(r) = recorder {
        match r.finish() {
            Ok((rows, truncated)) => {
                report.recorded_rows = rows;
                report.record_truncated = truncated;
            }
            Err(e) => tracing::warn!("record: {e}"),
        }
    }
    if run_start.is_some() {
        book.close(done_cycle.map_or(cycle, |c| c + 1));
        let elapsed = now_ns().saturating_sub(run_start_ns) as f64 * 1e-9;
        report.cycles = book.cycles();
        report.on_time_cycles = book.on_time;
        report.late_cycles = book.late;
        report.superseded_cycles = book.superseded;
        report.lost_cycles = book.lost;
        report.achieved_rate_hz = if elapsed > 0.0 {
            report.cycles as f64 / elapsed
        } else {
            0.0
        };
        report.latency_ns.end_to_end = Percentiles::of(&book.end_to_end);
        report.latency_ns_corrected.end_to_end = Percentiles::of(&book.end_to_end_corrected);
        for ((name, h), c) in HOPS.iter().zip(&book.hops).zip(&book.hops_corrected) {
            report
                .latency_ns
                .hops
                .insert(name.to_string(), Percentiles::of(h));
            report
                .latency_ns_corrected
                .hops
                .insert(name.to_string(), Percentiles::of(c));
        }
        if let Some(dir) = &args.hgrm_dir {
            let files = std::iter::once(("end_to_end".to_string(), &book.end_to_end_corrected))
                .chain(
                    HOPS.iter()
                        .map(|h| h.replace("->", "-"))
                        .zip(&book.hops_corrected),
                );
            for (name, h) in files {
                let path = dir.join(format!("{name}.hgrm"));
                if let Err(e) = bus::stats::write_hgrm(h, &path) {
                    tracing::warn!("writing {}: {e}", path.display());
                }
            }
        }
    }
    report.final_joints = sim.joints().to_vec();
    report.final_velocities = sim.velocities().to_vec();
    finish(args.common.report.as_deref(), &report, result.err())
}

/// The clock's per-wake step: commands in, and on each timer expiry one tick.
struct ArmSimStage<'a> {
    clock: Clock,
    sim: SimArm,
    commands: &'a SliceInlet<CommandHeader>,
    state: &'a SliceOutlet<StateHeader>,
    timer: &'a PeriodicTimer,
    warmup_limit: u64,
    startup_timeout_s: f64,
    namespace: String,
}

impl Stage for ArmSimStage<'_> {
    fn process(&mut self, wake: Wake) -> anyhow::Result<Flow> {
        // Commands first, so one that is already here counts for the tick below.
        self.clock
            .take_commands(self.commands, wake == Wake::Polled)?;
        let answered = self.clock.answered_cycle == Some(self.clock.cycle);
        let tick = matches!(wake, Wake::Tick(_));
        // The stages that work ahead wake once the command is back, or once
        // arm_sim stops polling for it (a late one), or at the next tick.
        if self.clock.notify_pending && (answered || tick || wake == Wake::Spent) {
            self.clock.notify_pending = false;
            self.state.notify()?;
        }
        let Wake::Tick(expired) = wake else {
            return Ok(Flow::Continue);
        };
        // Periods that passed while this process was not running are not
        // simulated: the simulated world stops with its clock. They are counted.
        let clock = &mut self.clock;
        clock.report.missed_ticks += expired - 1;
        if clock.cycle >= self.warmup_limit && clock.run_start.is_none() {
            bail!(
                "no command came back through planner, ik and safety within {} s (namespace '{}'): is every node running?",
                self.startup_timeout_s,
                self.namespace
            );
        }
        clock.tick(&mut self.sim);
        let at_rest = clock.stop_requested_ns.is_some() && clock.at_rest(&self.sim);
        if at_rest {
            clock.done = true;
        }
        clock.publish(self.state, &self.sim, self.timer)?;
        clock.record(&self.sim);
        if at_rest {
            let (since, now) = (clock.stop_requested_ns.unwrap_or(0), now_ns());
            clock.report.time_to_rest_s = Some(now.saturating_sub(since) as f64 * 1e-9);
            clock.report.rest_at_ns = Some(now);
            tracing::info!("arm at rest after the stop request: exiting");
            return Ok(Flow::Stop);
        }
        if clock.done {
            clock.report.completed = true;
            return Ok(Flow::Stop);
        }
        Ok(Flow::Continue)
    }

    /// With a lead, the command of the state just published is two hops
    /// away while the pipeline answered the one before: poll for it. In
    /// lockstep it is four hops away, and polling would hold a core the
    /// pipeline needs. The tick itself comes on the timerfd.
    fn due(&self) -> Due {
        let (published, answered) = (self.clock.cycle, self.clock.answered_cycle);
        match answered {
            Some(a) if a + 1 == published && self.clock.lead > 0 => Due::Now,
            _ => Due::Idle,
        }
    }

    /// A controlled stop: brake to rest within the limits, then exit.
    fn terminate(&mut self) -> Flow {
        let clock = &mut self.clock;
        if clock.run_start.is_none() || clock.at_rest(&self.sim) {
            clock.report.stop_requested = true;
            clock.report.time_to_rest_s = Some(0.0);
            clock.report.rest_at_ns = Some(now_ns());
            return Flow::Stop;
        }
        if clock.stop_requested_ns.is_none() {
            tracing::info!("stop requested: braking the arm to rest");
            clock.stop_requested_ns = Some(now_ns());
            clock.report.stop_requested = true;
        } else if clock
            .stop_requested_ns
            .is_some_and(|t| now_ns().saturating_sub(t) as f64 * 1e-9 > clock.rest_bound_s + 1.0)
        {
            // A second request after the arm should long have stopped: give up.
            return Flow::Stop;
        }
        Flow::Continue
    }
}

/// The clock's state between wake-ups.
struct Clock {
    n: usize,
    dt: f64,
    config_hash: u64,
    task_hash: u64,
    deadline_cycles: u64,
    vmax: Vec<f64>,
    /// a_i·dt: the largest velocity step a tick may command.
    amax_step: Vec<f64>,
    book: CycleBook,
    cycle: u64,
    run_start: Option<u64>,
    run_start_ns: u64,
    /// Task time in cycles: ticks since the loop closed that did not brake.
    task_cycle: i64,
    newest: Vec<f64>,
    /// Pipeline cycle of the newest command.
    newest_cycle: Option<u64>,
    /// The newest state cycle any valid command answered (a brake too).
    answered_cycle: Option<u64>,
    /// With a lead and a hybrid wait, a state is published without waking
    /// anyone: `safety` polls for it, and the planner, which works ahead, is
    /// woken once the state's command is back (or at the next tick), so that
    /// its wake-up never competes with the sense→act path for a core.
    defer_notify: bool,
    notify_pending: bool,
    /// `lead_cycles`.
    lead: u32,
    /// The state the newest command's limit rows were built against.
    newest_state_cycle: u64,
    /// The newest command came through the whole pipeline (not a stale brake).
    newest_pipeline: bool,
    newest_flags: u32,
    /// First state cycle with the arm's present velocity: a command built
    /// against an older state may ask for a step the arm can no longer take.
    velocity_changed_at: u64,
    consecutive: u32,
    timed_out: bool,
    /// This tick braked (own deadline, stale brake, controlled stop).
    braking: bool,
    prev_velocity: Vec<f64>,
    done: bool,
    report: Report,
    launch_ns: Option<u64>,
    since_disturbance: u32,
    /// The cycle whose command carried `done`: the run ends there.
    done_cycle: Option<u64>,
    arm: Arm,
    obstacles: Vec<Vec<nalgebra::Vector2<f64>>>,
    points: Vec<nalgebra::Vector2<f64>>,
    accelerations: Vec<f64>,
    /// The command this tick applied (pipeline command or brake).
    applied: Vec<f64>,
    /// End-to-end latency of the newest command, ns.
    newest_e2e_ns: u64,
    recorder: Option<crate::record::Recorder>,
    /// The scalars of the last tick's CSV row, written after the state is out.
    pending_row: Option<PendingRow>,
    monitor: LimitMonitor,
    /// The running disturbance episode: its first braking cycle and time.
    episode: Option<(u64, u64)>,
    /// A termination request came at this time: brake to rest, then exit.
    stop_requested_ns: Option<u64>,
    rest_bound_s: f64,
    floor: bool,
}

/// What a CSV row needs from the tick besides the arm's own state.
struct PendingRow {
    t: f64,
    clearance: f64,
    self_clearance: f64,
    end_to_end_ns: u64,
    command_age: u64,
}

impl Clock {
    /// Books and keeps every pending command (arrival = now). Malformed ones
    /// are dropped and counted; they never become the newest.
    fn take_commands(
        &mut self,
        commands: &SliceInlet<CommandHeader>,
        polled: bool,
    ) -> anyhow::Result<()> {
        let arrival = now_ns();
        let mut mismatch = None;
        let drain = if polled {
            SliceInlet::drain_queue
        } else {
            SliceInlet::drain
        };
        drain(commands, |h: &CommandHeader, payload: &[f64]| {
            if h.config_hash != self.config_hash {
                mismatch = Some(h.config_hash);
                return;
            }
            let well_formed = payload.len() == self.n
                && h.links as usize == self.n
                && payload.iter().all(|v| v.is_finite())
                && h.state_cycle <= self.cycle
                && h.cycle <= self.cycle;
            if !well_formed {
                self.report.bad_commands += 1;
                return;
            }
            let pipeline = h.flags & flags::STALE == 0;
            self.answered_cycle = Some(self.answered_cycle.map_or(h.cycle, |a| a.max(h.cycle)));
            if self.newest_cycle.is_none() || h.state_cycle >= self.newest_state_cycle {
                self.newest.copy_from_slice(payload);
                self.newest_cycle = Some(h.cycle);
                self.newest_state_cycle = h.state_cycle;
                self.newest_pipeline = pipeline;
                self.newest_flags = h.flags;
                self.newest_e2e_ns = if pipeline {
                    arrival.saturating_sub(h.stamps.state_ns)
                } else {
                    0
                };
            }
            if self.run_start.is_some() && pipeline {
                self.book.returned(
                    &Returned {
                        cycle: h.cycle,
                        since: h.since_cycle,
                        state_ns: h.stamps.state_ns,
                        lead_state_ns: h.stamps.lead_state_ns,
                        planner_ns: h.stamps.planner_ns,
                        ik_ns: h.stamps.ik_ns,
                        safety_ns: h.stamps.safety_ns,
                        arrival_ns: arrival,
                    },
                    self.cycle,
                );
                if h.flags & flags::DONE != 0 && !self.done {
                    self.done = true;
                    self.done_cycle = Some(h.cycle);
                }
            }
        });
        if let Some(theirs) = mismatch {
            bail!(
                "config mismatch: safety runs stack hash {theirs:016x}, arm_sim {:016x}",
                self.config_hash
            );
        }
        Ok(())
    }

    fn at_rest(&self, sim: &SimArm) -> bool {
        sim.velocities().iter().all(|v| v.abs() <= REST_SPEED)
    }

    /// One period: choose the command (pipeline, hold, or brake), check it,
    /// integrate, advance the cycle.
    fn tick(&mut self, sim: &mut SimArm) {
        let n = self.n;
        let fresh = self.newest_cycle.is_some()
            && self.newest_state_cycle + self.deadline_cycles >= self.cycle;
        // Disturbed: the command was not there on time, or a limit, a fallback or a
        // stale brake changed it. Only undisturbed cycles measure the method itself.
        let on_time = self.newest_pipeline && self.newest_cycle == Some(self.cycle);
        let unfiltered =
            self.newest_flags & (flags::QP_ACTIVE | flags::FALLBACK | flags::STALE) == 0;
        let on_time_unfiltered = on_time && unfiltered;
        self.since_disturbance = if on_time_unfiltered {
            self.since_disturbance.saturating_add(1)
        } else {
            0
        };
        let Some(start) = self.run_start else {
            // Warm-up: hold still until the pipeline answers on time, cycle after cycle.
            self.consecutive = if on_time { self.consecutive + 1 } else { 0 };
            self.cycle += 1;
            if self.consecutive >= WARMUP_CYCLES {
                self.close_loop();
            }
            return;
        };
        let stopping = self.stop_requested_ns.is_some();
        let valid = fresh && self.newest_state_cycle >= self.velocity_changed_at;
        if stopping || !fresh {
            if !fresh && !self.timed_out {
                tracing::warn!(
                    cycle = self.cycle,
                    "no fresh command: braking the arm to rest"
                );
                self.report.command_timeouts += 1;
                self.timed_out = true;
            }
            self.report.stale_command_cycles += u64::from(!fresh);
            for i in 0..n {
                self.applied[i] = kinematics::braked(sim.velocities()[i], self.amax_step[i]);
            }
            self.braking = true;
        } else if valid {
            self.applied.copy_from_slice(&self.newest);
            self.timed_out = false;
            self.braking = !self.newest_pipeline;
        } else {
            // Built against a state whose velocity the arm no longer has: hold
            // the last command, which asks for no new velocity step.
            self.report.outdated_command_ticks += 1;
        }
        self.book_episode();
        self.monitor
            .check(sim.joints(), sim.velocities(), &self.applied);
        if self.applied != sim.velocities() {
            self.velocity_changed_at = self.cycle + 1;
        }
        sim.command(&self.applied);
        sim.step(self.dt);
        self.arm
            .joint_positions_into(sim.joints(), &mut self.points);
        let mut clearance = f64::NAN;
        if !self.obstacles.is_empty() {
            let c = kinematics::collision::clearance(&self.points, &self.obstacles);
            let r = &mut self.report;
            r.min_clearance_m = Some(r.min_clearance_m.map_or(c, |m| m.min(c)));
            r.contact |= c <= 0.0;
            clearance = c;
        }
        let mut self_clearance = f64::NAN;
        if (3..=SELF_CHECK_MAX_LINKS).contains(&n) {
            let c = kinematics::collision::self_clearance(&self.points);
            let r = &mut self.report;
            r.min_self_clearance_m = Some(r.min_self_clearance_m.map_or(c, |m| m.min(c)));
            r.self_contact |= c <= 0.0;
            self_clearance = c;
        }
        if self.since_disturbance < SETTLE_CYCLES {
            self.report.disturbed_cycles += 1;
        }
        for i in 0..n {
            let v = sim.velocities()[i];
            let r = &mut self.report;
            r.max_joint_speed_ratio = r.max_joint_speed_ratio.max(v.abs() / self.vmax[i]);
            self.accelerations[i] = (v - self.prev_velocity[i]) / self.dt;
            self.prev_velocity[i] = v;
        }
        if !self.braking {
            self.task_cycle += 1;
        } else {
            self.report.braking_cycles += 1;
        }
        self.pending_row = Some(PendingRow {
            t: (self.cycle + 1 - start) as f64 * self.dt,
            clearance,
            self_clearance,
            end_to_end_ns: if fresh { self.newest_e2e_ns } else { 0 },
            command_age: self
                .newest_cycle
                .map_or(u64::MAX, |c| self.cycle.saturating_sub(c)),
        });
        self.cycle += 1;
    }

    fn close_loop(&mut self) {
        self.run_start = Some(self.cycle);
        self.run_start_ns = now_ns();
        self.book.start_at(self.cycle);
        self.report.warmup_cycles = self.cycle;
        if let Some(launch) = self.launch_ns {
            self.report.startup_ms = Some(self.run_start_ns.saturating_sub(launch) as f64 / 1e6);
        }
        tracing::info!(cycle = self.cycle, "loop closed: running");
    }

    /// A braking tick opens a disturbance episode; the first tick that applies
    /// a pipeline command again closes it.
    fn book_episode(&mut self) {
        match (self.episode, self.braking) {
            (None, true) => self.episode = Some((self.cycle, now_ns())),
            (Some((cycle, start_ns)), false) => {
                let gap = self.cycle - cycle;
                let r = &mut self.report;
                r.stalls += 1;
                r.longest_gap_cycles = r.longest_gap_cycles.max(gap);
                if r.episodes.len() < EPISODES_KEPT {
                    r.episodes.push(Episode {
                        start_ns,
                        end_ns: now_ns(),
                        gap_cycles: gap,
                    });
                }
                self.episode = None;
            }
            _ => {}
        }
    }

    /// Writes the last tick's CSV row: after `publish`, so formatting it
    /// (≈ 0.5 ms at n = 1024) never delays the state the pipeline waits for.
    fn record(&mut self, sim: &SimArm) {
        let (Some(row), Some(rec)) = (self.pending_row.take(), &mut self.recorder) else {
            return;
        };
        let tip = self.points.last().copied().unwrap_or_default();
        rec.push(&crate::record::Row {
            t: row.t,
            joints: sim.joints(),
            velocities: sim.velocities(),
            accelerations: &self.accelerations,
            tip: [tip.x, tip.y],
            command: &self.applied,
            clearance: row.clearance,
            self_clearance: row.self_clearance,
            end_to_end_ns: row.end_to_end_ns,
            command_age: row.command_age,
        });
    }

    fn publish(
        &mut self,
        state: &SliceOutlet<StateHeader>,
        sim: &SimArm,
        timer: &PeriodicTimer,
    ) -> Result<(), bus::BusError> {
        let now = std::time::Instant::now();
        let next_tick_ns = timer
            .next_expiry(now)
            .map_or(0, |t| now_ns() + (t - now).as_nanos() as u64);
        let n = self.n;
        self.book.published(self.cycle);
        let (run_cycle, ph) = match self.run_start {
            Some(_) if self.done => (self.task_cycle, phase::DONE),
            Some(_) => (self.task_cycle, phase::RUNNING),
            None => (-1, phase::WARMUP),
        };
        let state_flags = if self.braking {
            state_flags::BRAKING
        } else {
            0
        } | if self.floor { state_flags::FLOOR } else { 0 };
        let quiet = self.defer_notify;
        self.notify_pending |= quiet;
        let fill = |p: &mut [f64]| {
            p[..n].copy_from_slice(sim.joints());
            p[n..].copy_from_slice(sim.velocities());
            StateHeader {
                cycle: self.cycle,
                run_cycle,
                phase: ph,
                links: n as u32,
                cycles_since_disturbance: self.since_disturbance,
                flags: state_flags,
                config_hash: self.config_hash,
                task_hash: self.task_hash,
                next_tick_ns,
                stamps: Stamps {
                    state_ns: now_ns(),
                    ..Stamps::default()
                },
            }
        };
        if quiet {
            state.send_quietly(2 * n, fill)
        } else {
            state.send(2 * n, fill)
        }
    }
}
