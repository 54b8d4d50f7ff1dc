//! The arm_sim process: the clock. Each tick it applies the newest command,
//! integrates, publishes the state and then the tick's trace (for observers);
//! it books every cycle's return.

use std::time::Duration;

use anyhow::bail;
use bus::messages::{CommandHeader, StateHeader, TraceHeader};
use bus::node::{finish, init_logging, CommonArgs};
use bus::ports::{SliceInlet, SliceOutlet};
use bus::runtime::{Due, Flow, RuntimeBuilder, Stage, Wake};
use bus::time::now_ns;
use bus::timer::PeriodicTimer;
use kinematics::Arm;
use scene::{Scene, TaskSpec};

use crate::sim::{ArmDriver, SimArm};
pub use crate::tick::REST_SPEED;
use crate::tick_state::{TickSettings, TickState};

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
    /// Write the latency histograms (corrected for coordinated omission) here
    /// as `.hgrm` files: `end_to_end.hgrm` and one per hop.
    #[arg(long)]
    pub hgrm_dir: Option<std::path::PathBuf>,
    /// The bench's copy-forward floor: flags every state so that only floor
    /// stages run beside it (set by `polyarm bench` alone).
    #[arg(long, hide = true)]
    pub floor: bool,
}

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
    let (qmin, qmax) = config.position_limits()?;
    let scene = Scene::new(&task, arm)?;
    let sim = SimArm::new(&scene.start_joints, config.arm.actuator_lag_s);
    let dt = config.period_s();
    let task_hash = config::fnv1a(task.canonical_toml().as_bytes());
    let ns = bus::Namespace::of(&config);
    let warmup_limit = (config.startup_timeout_s * config.rate_hz).ceil() as u64;

    let node = ns.create_node("arm_sim")?;
    let commands = bus::open::command_inlet(&node, &ns)?;
    let state = bus::open::state_outlet(&node, &ns, n)?;
    let trace = bus::open::trace_outlet(&node, &ns, n)?;
    let mut runtime = RuntimeBuilder::new("arm_sim", &config).create()?;
    let timer = PeriodicTimer::new(Duration::from_secs_f64(dt))?;
    tracing::info!(rate_hz = config.rate_hz, links = n, namespace = %ns, "arm_sim up");

    let settings = TickSettings::new(&config, arm, task_hash, args.launch_ns, args.floor);
    let mut clock = TickState::new(settings, &config, &scene, (&qmin, &qmax));
    clock.report.realtime = bus::node::apply_realtime(&config, 0, 90);
    clock.publish(&state, &sim, &timer)?;

    let mut stage = ArmSimStage {
        clock,
        sim,
        commands: &commands,
        state: &state,
        trace: &trace,
        timer: &timer,
        warmup_limit,
        startup_timeout_s: config.startup_timeout_s,
        namespace: ns.clone(),
    };
    let result = runtime.run(&mut stage, &[&commands], Some(&timer));
    let ArmSimStage { clock, sim, .. } = stage;
    let mut report = clock.into_report(runtime.report(), args.hgrm_dir.as_deref());
    report.final_joints = sim.joints().to_vec();
    report.final_velocities = sim.velocities().to_vec();
    finish(args.common.report.as_deref(), &report, result.err())
}

/// The clock's per-wake step: commands in, and on each timer expiry one tick.
struct ArmSimStage<'a> {
    clock: TickState,
    sim: SimArm,
    commands: &'a SliceInlet<CommandHeader>,
    state: &'a SliceOutlet<StateHeader>,
    trace: &'a SliceOutlet<TraceHeader>,
    timer: &'a PeriodicTimer,
    warmup_limit: u64,
    startup_timeout_s: f64,
    namespace: bus::Namespace,
}

impl Stage for ArmSimStage<'_> {
    fn process(&mut self, wake: Wake) -> anyhow::Result<Flow> {
        // Commands first, so one that is already here counts for the tick below.
        self.clock
            .take_commands(self.commands, wake == Wake::Polled)?;
        let answered = self.clock.newest.answered_cycle == Some(self.clock.run.cycle);
        let tick = matches!(wake, Wake::Tick(_));
        // The stages that work ahead wake once the command is back, or once
        // arm_sim stops polling for it, or at the next tick. `Wake::Spent`:
        // the hybrid wait polled its whole budget for the command `due`
        // announced, in vain (it is late), and now blocks until an input.
        if self.clock.notify_pending && (answered || tick || wake == Wake::Spent) {
            self.clock.notify_pending = false;
            self.state.notify()?;
        }
        let Wake::Tick(expired) = wake else {
            return Ok(Flow::Continue);
        };
        // The world runs on wall time: periods that passed while this process
        // was not running are simulated as the drive runs them (the applied
        // command held, then the brake) and judged by the monitors.
        let clock = &mut self.clock;
        clock.report.missed_ticks += expired - 1;
        if clock.run.cycle >= self.warmup_limit && clock.run.run_start.is_none() {
            bail!(
                "no command came back through planner, ik and safety within {} s (namespace '{}'): is every node running?",
                self.startup_timeout_s,
                self.namespace
            );
        }
        for _ in 1..expired {
            if clock.run.done {
                break;
            }
            // Each missed period happened: its state and trace go out too,
            // late, so that observers miss none and safety answers the newest.
            clock.tick(&mut self.sim);
            clock.publish(self.state, &self.sim, self.timer)?;
            clock.trace(self.trace, &self.sim);
        }
        clock.tick(&mut self.sim);
        let at_rest = clock.run.stop_requested_ns.is_some() && clock.at_rest(&self.sim);
        if at_rest {
            clock.run.done = true;
        }
        clock.publish(self.state, &self.sim, self.timer)?;
        clock.trace(self.trace, &self.sim);
        if clock.run.done && clock.notify_pending {
            // The last state says DONE: wake its readers now, not at a tick
            // that never comes (a link to another host relays on the wake).
            clock.notify_pending = false;
            self.state.notify()?;
        }
        if at_rest {
            let (since, now) = (clock.run.stop_requested_ns.unwrap_or(0), now_ns());
            clock.report.time_to_rest_s = Some(now.saturating_sub(since) as f64 * 1e-9);
            clock.report.rest_at_ns = Some(now);
            tracing::info!("arm at rest after the stop request: exiting");
            return Ok(Flow::Stop);
        }
        if clock.run.done {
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
        let (published, answered) = (self.clock.run.cycle, self.clock.newest.answered_cycle);
        match answered {
            Some(a) if a + 1 == published && self.clock.settings.lead > 0 => Due::Now,
            _ => Due::Idle,
        }
    }

    /// A controlled stop: brake to rest within the limits, then exit.
    fn terminate(&mut self) -> Flow {
        let clock = &mut self.clock;
        if clock.run.run_start.is_none() || clock.at_rest(&self.sim) {
            clock.report.stop_requested = true;
            clock.report.time_to_rest_s = Some(0.0);
            clock.report.rest_at_ns = Some(now_ns());
            return Flow::Stop;
        }
        if clock.run.stop_requested_ns.is_none() {
            tracing::info!("stop requested: braking the arm to rest");
            clock.run.stop_requested_ns = Some(now_ns());
            clock.report.stop_requested = true;
        } else if clock.run.stop_requested_ns.is_some_and(|t| {
            now_ns().saturating_sub(t) as f64 * 1e-9 > clock.settings.rest_bound_s + 1.0
        }) {
            // A second request after the arm should long have stopped: give up.
            return Flow::Stop;
        }
        Flow::Continue
    }
}
