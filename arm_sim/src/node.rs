//! The arm_sim process: the clock. Each tick it applies the newest command,
//! integrates, publishes the state and then the tick's trace (for observers);
//! it books every cycle's return.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::bail;
use bus::iceoryx2::prelude::{ipc, Node};
use bus::messages::{CommandHeader, StateHeader, TraceHeader};
use bus::node::{CommonArgs, InputGuard, NodeProgram, Process, Wiring};
use bus::ports::{SliceInlet, SliceOutlet};
use bus::runtime::{Due, Flow, Stage, Wake};
use bus::time::now_ns;
use bus::timer::PeriodicTimer;
use bus::Namespace;
use config::{Role, StackConfig};
use kinematics::Arm;
use scene::{Scene, TaskSpec};

use crate::report::Report;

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
    bus::node::run_node(&args.common, &[], |config| {
        let task = TaskSpec::load(&args.task)?;
        let arm = Arm::new(config.links, config.link_length)?;
        let limits = config.position_limits()?;
        let scene = Scene::new(&task, arm)?;
        let settings = TickSettings::new(config, arm, task.hash(), args.launch_ns, args.floor);
        let clock = TickState::new(settings, config, &scene, (&limits.0, &limits.1));
        tracing::info!(
            rate_hz = config.rate_hz,
            links = arm.links(),
            "arm_sim clock"
        );
        Ok(ArmSimProgram {
            clock,
            sim: SimArm::new(&scene.start_joints, config.arm.actuator_lag_s),
            guard: InputGuard::new(Role::ArmSim, config),
            hgrm_dir: args.hgrm_dir.clone(),
        })
    })
}

/// The clock as the lifecycle runs it: the simulated arm and its books.
struct ArmSimProgram {
    clock: TickState,
    sim: SimArm,
    guard: InputGuard,
    hgrm_dir: Option<PathBuf>,
}

/// The clock's ports: commands in, states and traces out, and its timer.
struct ArmSimPorts {
    commands: SliceInlet<CommandHeader>,
    state: SliceOutlet<StateHeader>,
    trace: SliceOutlet<TraceHeader>,
    timer: PeriodicTimer,
}

impl NodeProgram for ArmSimProgram {
    const PROCESS: Process = Process::Stage(Role::ArmSim);
    type Ports = ArmSimPorts;
    type Stage<'p> = ArmSimStage<'p>;
    type Report = Report;

    fn open(&self, node: &Node<ipc::Service>, ns: &Namespace) -> anyhow::Result<ArmSimPorts> {
        let n = self.clock.settings.n;
        Ok(ArmSimPorts {
            commands: bus::open::command_inlet(node, ns)?,
            state: bus::open::state_outlet(node, ns, n)?,
            trace: bus::open::trace_outlet(node, ns, n)?,
            timer: PeriodicTimer::new(Duration::from_secs_f64(self.clock.settings.dt))?,
        })
    }

    fn wiring(ports: &ArmSimPorts) -> Wiring<'_> {
        Wiring {
            inputs: vec![&ports.commands],
            timer: Some(&ports.timer),
        }
    }

    /// The stage, with the first state published.
    fn stage<'p>(
        self,
        ports: &'p ArmSimPorts,
        config: &StackConfig,
    ) -> anyhow::Result<ArmSimStage<'p>>
    where
        Self: 'p,
    {
        let mut clock = self.clock;
        clock.publish(&ports.state, &self.sim, &ports.timer)?;
        Ok(ArmSimStage {
            clock,
            sim: self.sim,
            guard: self.guard,
            commands: &ports.commands,
            state: &ports.state,
            trace: &ports.trace,
            timer: &ports.timer,
            warmup_limit: (config.startup_timeout_s * config.rate_hz).ceil() as u64,
            startup_timeout_s: config.startup_timeout_s,
            namespace: Namespace::of(config),
            hgrm_dir: self.hgrm_dir,
        })
    }

    fn report(stage: ArmSimStage<'_>) -> Report {
        let ArmSimStage {
            clock,
            sim,
            hgrm_dir,
            ..
        } = stage;
        let mut report = clock.into_report(hgrm_dir.as_deref());
        report.final_joints = sim.joints().to_vec();
        report.final_velocities = sim.velocities().to_vec();
        report
    }
}

/// The clock's per-wake step: commands in, and on each timer expiry one tick.
struct ArmSimStage<'a> {
    clock: TickState,
    sim: SimArm,
    guard: InputGuard,
    commands: &'a SliceInlet<CommandHeader>,
    state: &'a SliceOutlet<StateHeader>,
    trace: &'a SliceOutlet<TraceHeader>,
    timer: &'a PeriodicTimer,
    warmup_limit: u64,
    startup_timeout_s: f64,
    namespace: bus::Namespace,
    hgrm_dir: Option<PathBuf>,
}

impl Stage for ArmSimStage<'_> {
    fn process(&mut self, wake: Wake) -> anyhow::Result<Flow> {
        // Commands first, so one that is already here counts for the tick below.
        self.clock.take_commands(self.commands, &self.guard, wake)?;
        let answered = self.clock.newest.answered_cycle == Some(self.clock.run.cycle);
        let tick = matches!(wake, Wake::Tick(_));
        // The stages that work ahead wake once the command is back, or once
        // arm_sim stops polling for it, or at the next tick. `Wake::PollBudgetSpent`:
        // the hybrid wait polled its whole budget for the command `due`
        // announced, in vain (it is late), and now blocks until an input.
        if self.clock.notify_pending && (answered || tick || wake == Wake::PollBudgetSpent) {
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
