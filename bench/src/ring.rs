//! The bench's second floor: a raw two-hop ring. Two processes, and
//! nothing of the stack's work: a clock that publishes a state on its timer
//! and waits for its command, and an echo that answers each state at once.
//!
//! What they share with the stack's sense→act path is everything but the
//! work. They use the same topics, message sizes and namespace ports
//! (`bus::topics`), and the same runtime and wait strategy (`bus::runtime`,
//! `bus::wait`). They also use the same scheduling (`bus::sched`: the clock
//! is arm_sim's, at FIFO 90 on CPU 0, and the echo is safety's, at FIFO 85 on
//! CPU 1). The clock defers its notification and polls for the command, as
//! arm_sim does with a lead. The echo polls from `wake_early_us` before the
//! next state is due, as safety does.
//!
//! So the stack's sense→act latency over this ring's, both measured in one
//! bench run, is what the stack's own work and hops cost above the
//! transport and the scheduler. The nodes take the names arm_sim and safety
//! in the ring's own namespace: the echo stops when the clock is gone, as a
//! stack stage does.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::bail;
use bus::messages::{phase, CommandHeader, Stamps, StateHeader};
use bus::node::{finish, init_logging, CommonArgs};
use bus::ports::{SliceInlet, SliceLoan, SliceOutlet};
use bus::runtime::{Due, Flow, RuntimeBuilder, Stage, Wake};
use bus::time::now_ns;
use bus::timer::PeriodicTimer;
use serde::Serialize;

/// `polyarm ring --role clock|echo`: one end of the raw two-hop ring.
#[derive(Debug, clap::Parser)]
pub struct RingArgs {
    #[arg(long, value_enum)]
    pub role: RingRole,
    /// Seconds the clock runs (the echo runs until the clock is gone).
    #[arg(long, default_value_t = 10.0)]
    pub duration: f64,
    #[command(flatten)]
    pub common: CommonArgs,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RingRole {
    Clock,
    Echo,
}

impl RingRole {
    /// The role of the stack process whose place this end takes.
    pub fn stack_role(self) -> &'static str {
        match self {
            RingRole::Clock => "arm_sim",
            RingRole::Echo => "safety",
        }
    }
}

/// The clock's report: the ring's latency (state sent → command back).
#[derive(Debug, Default, Serialize)]
struct ClockReport {
    rate_hz: f64,
    links: usize,
    /// States sent once the ring closed (the echo answered one).
    cycles: u64,
    /// Commands back before the next state, after it, states answered only
    /// by a newer one's command (the echo saw both at once), and never.
    on_time_cycles: u64,
    late_cycles: u64,
    superseded_cycles: u64,
    lost_cycles: u64,
    missed_ticks: u64,
    /// State sent → command back, corrected for coordinated omission at
    /// the period (as the stack's `latency_ns_corrected`), and raw.
    latency_ns: bus::stats::Percentiles,
    latency_ns_raw: bus::stats::Percentiles,
    cpu_s: f64,
    wall_s: f64,
    realtime: bus::node::Realtime,
    runtime: bus::runtime::RuntimeReport,
}

#[derive(Debug, Default, Serialize)]
struct EchoReport {
    answered: u64,
    cpu_s: f64,
    wall_s: f64,
    realtime: bus::node::Realtime,
    runtime: bus::runtime::RuntimeReport,
}

/// Runs one end of the ring until its time is up (the clock) or the clock
/// is gone (the echo).
///
/// # Errors
/// Bad configuration, or a bus failure.
pub fn run(args: RingArgs) -> anyhow::Result<std::process::ExitCode> {
    init_logging(args.role.stack_role());
    if !(args.duration.is_finite() && args.duration > 0.0) {
        bail!("--duration {} must be > 0", args.duration);
    }
    let config = args.common.load_config(&[])?;
    let report = args.common.report.clone();
    let result = match args.role {
        RingRole::Clock => clock(&config, args.duration, report),
        RingRole::Echo => echo(&config, report),
    };
    Ok(bus::node::exit_code(result))
}

fn clock(
    config: &config::StackConfig,
    duration_s: f64,
    report_path: Option<PathBuf>,
) -> anyhow::Result<()> {
    let ns = &bus::Namespace::of(config);
    let n = config.links;
    let node = ns.create_node("arm_sim")?;
    let commands = bus::open::command_inlet(&node, ns)?;
    let state = bus::open::state_outlet(&node, ns, n)?;
    let mut runtime =
        RuntimeBuilder::new(bus::node::Process::Stage(config::Role::ArmSim), config).create()?;
    let timer = PeriodicTimer::new(Duration::from_secs_f64(config.period_s()))?;
    let mut stage = ClockStage {
        commands: &commands,
        state: &state,
        timer: &timer,
        joints: vec![0.0; 2 * n],
        config_hash: config.stack_hash(),
        cycles: (duration_s * config.rate_hz).ceil() as u64,
        warmup_limit: (config.startup_timeout_s * config.rate_hz).ceil() as u64,
        cycle: 0,
        state_ns: 0,
        first: None,
        newest_back: None,
        notify_pending: false,
        // A lead defers the notification and polls, as arm_sim does.
        poll: config.lead_cycles() > 0 && config.node.wait == config::WaitStrategy::Hybrid,
        started: (0, 0.0),
        period_ns: (config.period_s() * 1e9).round() as u64,
        raw: bus::stats::latency_histogram(),
        corrected: bus::stats::latency_histogram(),
        report: ClockReport {
            rate_hz: config.rate_hz,
            links: n,
            realtime: bus::node::apply_realtime(config, 0, 90),
            ..Default::default()
        },
    };
    stage.send(phase::RUNNING)?;
    let result = runtime.run(&mut stage, &[&commands], Some(&timer));
    // The last state says DONE: the echo exits.
    stage.cycle += 1;
    let _ = stage.send(phase::DONE);
    let mut report = stage.report;
    report.latency_ns = bus::stats::Percentiles::of(&stage.corrected);
    report.latency_ns_raw = bus::stats::Percentiles::of(&stage.raw);
    report.lost_cycles = report
        .cycles
        .saturating_sub(report.on_time_cycles + report.late_cycles + report.superseded_cycles);
    if stage.first.is_some() {
        report.wall_s = now_ns().saturating_sub(stage.started.0) as f64 * 1e-9;
        report.cpu_s = cpu_s() - stage.started.1;
    }
    report.runtime = runtime.report().clone();
    finish(report_path.as_deref(), &report, result.err())
}

struct ClockStage<'a> {
    commands: &'a SliceInlet<CommandHeader>,
    state: &'a SliceOutlet<StateHeader>,
    timer: &'a PeriodicTimer,
    /// The state's payload, always zero: the ring carries no arm.
    joints: Vec<f64>,
    config_hash: u64,
    /// States to measure, once the echo answered the first.
    cycles: u64,
    /// Cycles to wait for the echo's first answer.
    warmup_limit: u64,
    /// The newest state's cycle and publication time.
    cycle: u64,
    state_ns: u64,
    /// The first state answered: the ring is closed from there on.
    first: Option<u64>,
    /// The newest cycle whose command came back.
    newest_back: Option<u64>,
    notify_pending: bool,
    poll: bool,
    /// When the ring closed: wall ns and CPU s.
    started: (u64, f64),
    period_ns: u64,
    raw: bus::stats::Histogram<u64>,
    corrected: bus::stats::Histogram<u64>,
    report: ClockReport,
}

impl ClockStage<'_> {
    fn send(&mut self, ph: u32) -> Result<(), bus::BusError> {
        let now = std::time::Instant::now();
        let next_tick_ns = self
            .timer
            .next_expiry(now)
            .map_or(0, |t| now_ns() + (t - now).as_nanos() as u64);
        self.state_ns = now_ns();
        let header = StateHeader {
            cycle: self.cycle,
            run_cycle: self.cycle as i64,
            phase: ph,
            links: (self.joints.len() / 2) as u32,
            config_hash: self.config_hash,
            next_tick_ns,
            stamps: Stamps {
                state_ns: self.state_ns,
                ..Stamps::default()
            },
            ..StateHeader::default()
        };
        let joints = &self.joints;
        let fill = |p: &mut [f64]| {
            p.copy_from_slice(joints);
            header
        };
        if self.poll && ph != phase::DONE {
            self.notify_pending = true;
            self.state.send_quietly(joints.len(), fill)
        } else {
            self.state.send(joints.len(), fill)
        }
    }
}

impl Stage for ClockStage<'_> {
    fn process(&mut self, wake: Wake) -> anyhow::Result<Flow> {
        let arrival = now_ns();
        let drain = if wake == Wake::Polled {
            SliceInlet::drain_queue
        } else {
            SliceInlet::drain
        };
        let (cycle, hash, period_ns) = (self.cycle, self.config_hash, self.period_ns);
        // States after the one that closed the ring count.
        let counted_after = self.first;
        let mut on_time = false;
        let (newest_back, report) = (&mut self.newest_back, &mut self.report);
        let (raw, corrected) = (&mut self.raw, &mut self.corrected);
        drain(self.commands, |h: &CommandHeader, _: &[f64]| {
            let new = h.config_hash == hash
                && h.cycle <= cycle
                && newest_back.is_none_or(|b| h.cycle > b);
            if !new {
                return;
            }
            let skipped = newest_back.map_or(0, |b| h.cycle - b - 1);
            *newest_back = Some(h.cycle);
            on_time |= h.cycle == cycle;
            if counted_after.is_some_and(|f| h.cycle > f) {
                // States the echo never saw on their own: a newer one came first.
                report.superseded_cycles += skipped;
                if h.cycle == cycle {
                    report.on_time_cycles += 1;
                } else {
                    report.late_cycles += 1;
                }
                // As arm_sim's: raw, and corrected for coordinated omission.
                let latency = arrival.saturating_sub(h.stamps.state_ns).max(1);
                let _ = raw.record(latency);
                let _ = corrected.record_correct(latency, period_ns);
            }
        });
        if on_time && self.first.is_none() {
            self.first = Some(cycle);
            self.started = (now_ns(), cpu_s());
        }
        let answered = self.newest_back == Some(self.cycle);
        let tick = matches!(wake, Wake::Tick(_));
        if self.notify_pending && (answered || tick || wake == Wake::PollBudgetSpent) {
            self.notify_pending = false;
            self.state.notify()?;
        }
        let Wake::Tick(expired) = wake else {
            return Ok(Flow::Continue);
        };
        match self.first {
            None if self.cycle >= self.warmup_limit => {
                bail!("the ring's echo answered no state in {} cycles", self.cycle)
            }
            None => {}
            Some(_) => {
                // Each state counted has had a period for its answer.
                self.report.missed_ticks += expired - 1;
                if self.report.cycles >= self.cycles {
                    return Ok(Flow::Stop);
                }
            }
        }
        // As arm_sim: a state for every period, the missed ones late.
        for _ in 0..expired {
            self.cycle += 1;
            self.report.cycles += u64::from(self.first.is_some());
            self.send(phase::RUNNING)?;
        }
        Ok(Flow::Continue)
    }

    /// As arm_sim's: poll for this state's command once the one before came
    /// back (not in warm-up, nor after a lost one).
    fn due(&self) -> Due {
        match self.newest_back {
            Some(b) if self.poll && b + 1 == self.cycle => Due::Now,
            _ => Due::Idle,
        }
    }
}

fn echo(config: &config::StackConfig, report_path: Option<PathBuf>) -> anyhow::Result<()> {
    let ns = &bus::Namespace::of(config);
    let n = config.links;
    let node = ns.create_node("safety")?;
    let states = bus::open::state_inlet(&node, ns)?;
    let command = bus::open::command_outlet(&node, ns, n)?;
    let mut runtime =
        RuntimeBuilder::new(bus::node::Process::Stage(config::Role::Safety), config).create()?;
    let mut stage = EchoStage {
        states: &states,
        command: &command,
        loaned: None,
        links: n,
        config_hash: config.stack_hash(),
        answered: None,
        started: None,
        next_due: None,
        announced_tick_ns: 0,
        tick_lateness_ns: 0,
        poll: config.lead_cycles() > 0,
        period_ns: (config.period_s() * 1e9).round() as u64,
        report: EchoReport {
            realtime: bus::node::apply_realtime(config, 1, 85),
            ..Default::default()
        },
    };
    let result = runtime.run(&mut stage, &[&states], None);
    let mut report = stage.report;
    // From its first answer, as the clock counts from the ring's closing.
    if let Some((wall, cpu)) = stage.started {
        report.wall_s = now_ns().saturating_sub(wall) as f64 * 1e-9;
        report.cpu_s = cpu_s() - cpu;
    }
    report.runtime = runtime.report().clone();
    finish(report_path.as_deref(), &report, result.err())
}

struct EchoStage<'a> {
    states: &'a SliceInlet<StateHeader>,
    command: &'a SliceOutlet<CommandHeader>,
    /// The next command's sample, loaned when the polling window opened.
    loaned: Option<SliceLoan<'a, CommandHeader>>,
    links: usize,
    config_hash: u64,
    answered: Option<u64>,
    /// When it first answered: wall ns and CPU s.
    started: Option<(u64, f64)>,
    next_due: Option<std::time::Instant>,
    /// As safety: the tick the newest state announced, and how late after
    /// its tick a state comes at least (a floor rising 1 µs per state).
    announced_tick_ns: u64,
    tick_lateness_ns: u64,
    poll: bool,
    period_ns: u64,
    report: EchoReport,
}

impl Stage for EchoStage<'_> {
    fn process(&mut self, wake: Wake) -> anyhow::Result<Flow> {
        let drain = if wake == Wake::Polled {
            SliceInlet::drain_queue
        } else {
            SliceInlet::drain
        };
        let mut newest = None;
        drain(self.states, |h: &StateHeader, _: &[f64]| newest = Some(*h));
        let Some(h) = newest else {
            return Ok(Flow::Continue);
        };
        if h.phase == phase::DONE {
            return Ok(Flow::Stop);
        }
        if self.answered.is_some_and(|a| a >= h.cycle) {
            return Ok(Flow::Continue);
        }
        let header = CommandHeader {
            cycle: h.cycle,
            state_cycle: h.cycle,
            since_cycle: h.cycle,
            run_cycle: h.run_cycle,
            config_hash: self.config_hash,
            stamps: Stamps {
                safety_ns: now_ns(),
                ..h.stamps
            },
            links: self.links as u32,
            ..CommandHeader::default()
        };
        // As safety: the sample loaned ahead when the polling window opened.
        let mut loan = self.command.held_or_loan(&mut self.loaned, self.links)?;
        loan.payload_mut().fill(0.0);
        loan.send(header)?;
        self.answered = Some(h.cycle);
        self.report.answered += 1;
        if self.started.is_none() {
            self.started = Some((now_ns(), cpu_s()));
        }
        // The next state, as safety expects it: the announced tick and the
        // lateness seen.
        if self.announced_tick_ns > 0 && h.stamps.state_ns > self.announced_tick_ns {
            let late = h.stamps.state_ns - self.announced_tick_ns;
            self.tick_lateness_ns = (self.tick_lateness_ns + 1000).min(late);
        }
        self.announced_tick_ns = h.next_tick_ns;
        let due_ns = match h.next_tick_ns {
            0 => h.stamps.state_ns + self.period_ns,
            t => t + self.tick_lateness_ns,
        };
        self.next_due = std::time::Instant::now()
            .checked_add(Duration::from_nanos(due_ns.saturating_sub(now_ns())));
        Ok(Flow::Continue)
    }

    fn due(&self) -> Due {
        match (self.poll, self.next_due) {
            (true, Some(t)) => Due::At(t),
            _ => Due::Idle,
        }
    }

    fn warm(&mut self) {
        self.command.loan_ahead(&mut self.loaned, self.links);
    }
}

/// This process's CPU time (user + system), s.
fn cpu_s() -> f64 {
    // SAFETY: getrusage writes into the struct it is given.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } != 0 {
        return f64::NAN;
    }
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    tv(u.ru_utime) + tv(u.ru_stime)
}
