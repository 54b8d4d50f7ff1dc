//! The planner process: wakes on each arm state and publishes the setpoint
//! `lead_cycles` ahead. Its setpoints depend on task time alone, so it can
//! work ahead of the arm: on a state of task cycle r it sends the one for
//! r + lead, and when r stands still (warm-up, braking) it sends the whole
//! window r..=r + lead again, so that an IK that has just started (a swap, a
//! respawn) gets every setpoint `safety` still needs.
//!
//! The parts: this module makes the process (its plan, its ports, its
//! stage); `stage` is the per-state work, `source` where setpoints come
//! from (the plan, or the bench's floor), `report` what it reports.

mod report;
mod source;
mod stage;

use anyhow::bail;
use bus::iceoryx2::prelude::{ipc, Node};
use bus::messages::{StateHeader, TrackingMsg};
use bus::node::{CommonArgs, InputGuard, NodeProgram, Process, Wiring};
use bus::ports::{SetpointOutlet, SliceInlet, StructOutlet};
use bus::Namespace;
use config::{Role, StackConfig};
use kinematics::Arm;

use crate::plan::Plan;
use report::Report;
use scene::{ProfileName, TaskSpec};
pub use source::{CopyForward, Setpoints};
use stage::PlannerStage;

/// `planner [--task NAME|FILE] [--profile …] [--duration S]` + the common arguments.
#[derive(Debug, clap::Parser)]
#[command(name = "planner", about = "polyarm planner: task → tip setpoints")]
pub struct Args {
    #[command(flatten)]
    pub common: CommonArgs,
    /// Built-in task name or task file.
    #[arg(long, default_value = "bottle")]
    pub task: String,
    /// Override every stage's time profile.
    #[arg(long, value_enum)]
    pub profile: Option<ProfileName>,
    /// End the run after this many seconds of task time (default: the task's length).
    #[arg(long)]
    pub duration: Option<f64>,
    /// The bench's copy-forward floor (set by `polyarm bench` alone): sends
    /// [`CopyForward`]'s setpoints, beside the floor's arm_sim only.
    #[arg(long, hide = true)]
    pub floor: bool,
}

/// Runs the planner until the arm reports the run done or a signal arrives.
///
/// # Errors
/// Bad configuration, task or plan, a bus failure, or a peer running another config.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.floor {
        bus::node::run_node(&args.common, &[], |config| {
            let (planned, plan) = Planned::new(&args, config)?;
            Ok(planned.with(CopyForward::new(&plan)?))
        })
    } else {
        bus::node::run_node(&args.common, &[], |config| {
            let (planned, plan) = Planned::new(&args, config)?;
            Ok(planned.with(plan))
        })
    }
}

/// What the planner knows of its task before it joins the bus.
struct Planned {
    arm: Arm,
    guard: InputGuard,
    end_s: f64,
    report: Report,
}

impl Planned {
    /// The plan of `args.task` on `config`, verified against the speed
    /// limits, and what the planner knows of it.
    fn new(args: &Args, config: &StackConfig) -> anyhow::Result<(Self, Plan)> {
        let task = TaskSpec::load(&args.task)?;
        let arm = Arm::new(config.links, config.link_length)?;
        let limits = config.velocity_limits();
        let plan = Plan::new(&task, arm, &limits, args.profile)?;
        let planned_ratio = plan.verify(&limits, 0.002)?;
        if let Some(found) = &plan.search {
            tracing::info!(
                stages = found.stages,
                checked = found.checked,
                queued = found.queued,
                "stages found by search"
            );
        }
        let end_s = args.duration.unwrap_or(plan.duration_s());
        if !end_s.is_finite() {
            bail!("task {} repeats forever: give --duration", task.name);
        }
        tracing::info!(task = %task.name, stages = plan.stages.len(), planned_s = plan.motion_s, "planned");
        let planned = Planned {
            arm,
            guard: InputGuard::new(Role::Planner, config)
                .task(task.hash())
                .floor(args.floor),
            end_s,
            report: Report::new(&task.name, args.profile, &plan, planned_ratio, config),
        };
        Ok((planned, plan))
    }

    /// The planner that sends `source`'s setpoints.
    fn with<S: Setpoints>(self, source: S) -> PlannerProgram<S> {
        PlannerProgram {
            planned: self,
            source,
        }
    }
}

/// The planner as the lifecycle runs it.
struct PlannerProgram<S: Setpoints> {
    planned: Planned,
    source: S,
}

/// The planner's ports: states in, setpoints and tracking out.
struct PlannerPorts {
    state: SliceInlet<StateHeader>,
    setpoint: SetpointOutlet,
    tracking: StructOutlet<TrackingMsg>,
}

impl<S: Setpoints> NodeProgram for PlannerProgram<S> {
    const PROCESS: Process = Process::Stage(Role::Planner);
    type Ports = PlannerPorts;
    type Stage<'p>
        = PlannerStage<'p, S>
    where
        S: 'p;
    type Report = Report;

    fn open(&self, node: &Node<ipc::Service>, ns: &Namespace) -> anyhow::Result<PlannerPorts> {
        Ok(PlannerPorts {
            state: bus::open::state_inlet(node, ns)?,
            setpoint: bus::open::setpoint_outlet(node, ns)?,
            tracking: bus::open::tracking_outlet(node, ns)?,
        })
    }

    fn wiring(ports: &PlannerPorts) -> Wiring<'_> {
        Wiring {
            inputs: vec![&ports.state],
            timer: None,
        }
    }

    fn stage<'p>(
        self,
        ports: &'p PlannerPorts,
        config: &StackConfig,
    ) -> anyhow::Result<PlannerStage<'p, S>>
    where
        S: 'p,
    {
        Ok(PlannerStage::new(
            (&ports.state, &ports.setpoint, &ports.tracking),
            self.source,
            self.planned,
            config,
        ))
    }

    fn report(stage: PlannerStage<'_, S>) -> Report {
        stage.into_report()
    }
}
