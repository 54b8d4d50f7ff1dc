//! The safety process: on each arm state, the reference of that state's task
//! cycle, filtered against it, is the command. References come `lead_cycles`
//! ahead and wait in a ring by task cycle, so with a lead the command goes
//! out on the state's own wake-up: arm_sim → safety → arm_sim, two hops. In
//! lockstep (lead 0) it goes out when the reference comes. Without a command
//! for `deadline_cycles` states, safety brakes in step with the clock until
//! a reference comes again.
//!
//! The parts: this module sets the process up (its ports, its filters, its
//! stage) and writes the report at the end; `stage` is the per-cycle work,
//! `inputs` drains the states and references, `law` what turns a reference
//! into a command (the filter, or the bench's floor), `report` is what it
//! reports.

mod inputs;
mod law;
mod report;
mod stage;

use bus::iceoryx2::prelude::{ipc, Node};
use bus::messages::{CommandHeader, ReferenceHeader, StateHeader};
use bus::node::{CommonArgs, InputGuard, NodeProgram, Process, Wiring};
use bus::ports::{SliceInlet, SliceLoan, SliceOutlet};
use bus::ring::KeyedRing;
use bus::topics;
use bus::Namespace;
use config::{Role, StackConfig};
use kinematics::polygon::max_extension_rate;
use kinematics::Arm;

use crate::cycle::FilterCycle;
use crate::lead::LeadMisses;
use law::{CommandLaw, CopyForward};
use report::Report;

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
    /// q̇_ref unfiltered ([`law::CopyForward`]), beside the floor's arm_sim only.
    #[arg(long, hide = true)]
    pub floor: bool,
}

/// A state as safety keeps it, with when it came.
#[derive(Debug, Default, Clone, Copy)]
struct SeenState {
    header: StateHeader,
    /// The wake it came in (a reference already there then was on time).
    wake: u64,
}

/// Runs the filter (with `--floor`, the bench's copy-forward floor) until
/// the task is done or a signal arrives.
///
/// # Errors
/// Bad configuration, a bus failure (e.g. a second safety on the command topic),
/// or a peer running another config.
pub fn run(args: Args) -> anyhow::Result<()> {
    let Some(task) = &args.task else {
        anyhow::bail!(
            "safety needs --task, the task arm_sim runs: its obstacles certify every command (a task without obstacles is a task too)"
        );
    };
    if args.floor {
        bus::node::run_node(&args.common, &[], |config| {
            SafetyProgram::new(config, task, true, CopyForward::new)
        })
    } else {
        bus::node::run_node(&args.common, &[], |config| {
            SafetyProgram::new(config, task, false, |filter| filter)
        })
    }
}

/// Safety as the lifecycle runs it: its law twice (one answers, one
/// rehearses) and what it checks.
struct SafetyProgram<L: CommandLaw> {
    filter: L,
    rehearsal: L,
    guard: InputGuard,
    links: usize,
}

impl<L: CommandLaw> SafetyProgram<L> {
    /// The law `law` makes of the filter of `config` for the obstacles of
    /// `task`; `floor`: beside the floor's arm_sim only.
    fn new(
        config: &StackConfig,
        task: &str,
        floor: bool,
        law: impl Fn(FilterCycle) -> L,
    ) -> anyhow::Result<Self> {
        let task = scene::TaskSpec::load(task)?;
        let arm = Arm::new(config.links, config.link_length)?;
        let scene = scene::Scene::new(&task, arm)?;
        Ok(SafetyProgram {
            rehearsal: law(FilterCycle::new(config, arm, scene.obstacles.clone())?),
            filter: law(FilterCycle::new(config, arm, scene.obstacles)?),
            guard: InputGuard::new(Role::Safety, config)
                .task(task.hash())
                .floor(floor),
            links: config.links,
        })
    }
}

/// Safety's ports: states and references in, commands out.
struct SafetyPorts {
    state: SliceInlet<StateHeader>,
    references: SliceInlet<ReferenceHeader>,
    command: SliceOutlet<CommandHeader>,
}

impl<L: CommandLaw> NodeProgram for SafetyProgram<L> {
    const PROCESS: Process = Process::Stage(Role::Safety);
    type Ports = SafetyPorts;
    type Stage<'p>
        = SafetyStage<'p, L>
    where
        L: 'p;
    type Report = Report;

    fn open(&self, node: &Node<ipc::Service>, ns: &Namespace) -> anyhow::Result<SafetyPorts> {
        Ok(SafetyPorts {
            references: bus::open::reference_inlet(node, ns)?,
            state: bus::open::state_inlet(node, ns)?,
            command: bus::open::command_outlet(node, ns, self.links)?,
        })
    }

    fn wiring(ports: &SafetyPorts) -> Wiring<'_> {
        Wiring {
            inputs: vec![&ports.state, &ports.references],
            timer: None,
        }
    }

    fn stage<'p>(
        self,
        ports: &'p SafetyPorts,
        config: &StackConfig,
    ) -> anyhow::Result<SafetyStage<'p, L>>
    where
        L: 'p,
    {
        Ok(SafetyStage::new(ports, self, config))
    }

    fn report(mut stage: SafetyStage<'_, L>) -> Report {
        final_report(&mut stage)
    }
}

impl<'a, L: CommandLaw> SafetyStage<'a, L> {
    fn new(ports: &'a SafetyPorts, program: SafetyProgram<L>, config: &StackConfig) -> Self {
        let n = program.links;
        let dt = config.period_s();
        let alpha_bound = alpha_rate_bound(n, &config.velocity_limits());
        SafetyStage {
            state: &ports.state,
            reference_inlet: &ports.references,
            command: &ports.command,
            loaned: None,
            rehearsal: program.rehearsal,
            work: vec![0.0; n],
            last_filter_ns: 0,
            last_cheap: false,
            last_rehearsal_ns: 0,
            rehearse_below_ns: rehearse_below_ns(config),
            filter: program.filter,
            guard: program.guard,
            deadline_cycles: u64::from(config.deadline_cycles()),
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
                lead_cycles: config.lead_cycles(),
                ..Default::default()
            },
        }
    }
}

/// α̇_max of the arc P_n and which joints set it: eq 30 (corrected) bounds
/// α̇ by joint 1, eq 31 by the slowest of joints 2..n.
fn alpha_rate_bound(n: usize, vmax: &[f64]) -> (f64, &'static str) {
    let inner = vmax[1..].iter().copied().fold(f64::INFINITY, f64::min);
    let by_first = max_extension_rate(n, vmax[0], f64::INFINITY);
    let by_inner = max_extension_rate(n, f64::INFINITY, inner);
    if by_first <= by_inner {
        (by_first, "joint 1")
    } else {
        (by_inner, "joints 2..n")
    }
}

/// The stage's report (taken from it) with what its filter, certificate,
/// lead-miss record and histograms counted.
fn final_report<L: CommandLaw>(stage: &mut SafetyStage<'_, L>) -> Report {
    let mut report = std::mem::take(&mut stage.report);
    report.filter_time_ns = bus::stats::Percentiles::of(&stage.hist);
    if !stage.margins.is_empty() {
        let m = &stage.margins;
        report.lead_margin_ns.p50 = m.value_at_quantile(0.5);
        report.lead_margin_ns.p99 = m.value_at_quantile(0.99);
        report.lead_margin_ns.p1 = m.value_at_quantile(0.01);
        report.lead_margin_ns.count = m.len();
    }
    report.lead_miss_causes = stage.misses.causes();
    report.lead_misses_after_clock_stall = stage.misses.after_clock_stall();
    stage.filter.close_report(&mut report);
    report
}

/// Safety's per-wake step: the states in (kept by cycle), the references in
/// (kept by task cycle), then the newest state answered if its reference is
/// there, or braked on if none came for `deadline_cycles`.
struct SafetyStage<'a, L: CommandLaw> {
    state: &'a SliceInlet<StateHeader>,
    reference_inlet: &'a SliceInlet<ReferenceHeader>,
    command: &'a SliceOutlet<CommandHeader>,
    /// The next command's sample, loaned ahead by [`bus::runtime::Stage::warm`].
    loaned: Option<SliceLoan<'a, CommandHeader>>,
    /// The filter and the tracking law (shared with `polyarm replay`), or
    /// the bench's floor.
    filter: L,
    /// A second law of the same configuration that [`bus::runtime::Stage::warm`] runs
    /// on the cycle to come, its answer thrown away.
    rehearsal: L,
    work: Vec<f64>,
    /// The last answer's time; whether it took the fast path or the
    /// box-only active set; the longest last answer after which the next
    /// cycle is still rehearsed; the last rehearsal's time. A rehearsal must
    /// end well before its state.
    last_filter_ns: u64,
    last_cheap: bool,
    rehearse_below_ns: u64,
    last_rehearsal_ns: u64,
    guard: InputGuard,
    deadline_cycles: u64,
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

/// At most 20 µs, a quarter of the time a polling window opens before its
/// state (`node.wake_early_us`, at most 40 % of the period), and 2 % of the
/// period: a rehearsal takes CPU from the planner, which shares safety's CPU.
fn rehearse_below_ns(config: &StackConfig) -> u64 {
    let period_ns = config.period_s() * 1e9;
    let early_ns = bus::wait::wake_early(config).as_nanos() as f64;
    (0.25 * early_ns).min(0.02 * period_ns).min(20_000.0) as u64
}
