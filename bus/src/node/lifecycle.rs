//! The one lifecycle of every process: set up, schedule, run, report, finish.
//!
//! A process is a [`NodeProgram`]: what it read before the bus (its task,
//! its plan, its solver), the ports it opens, and the stage that runs on
//! them. [`run_node`] does the rest the same way for each:
//! 1. logging, the configuration (with `--set` overrides), the program;
//! 2. the process's node in its namespace, and its ports;
//! 3. its scheduling ([`Process::scheduling`]): SCHED_FIFO and a CPU for a
//!    stage where the machine permits it, below every stage for the recorder;
//! 4. the runtime ([`crate::runtime::Runtime`]) until the stage stops;
//! 5. the report: the program's own, with what the runtime saw and the
//!    scheduling granted ([`Envelope`]), written to `--report`;
//! 6. the stage's failure, if any, as the process's error.

use iceoryx2::prelude::*;
use serde::Serialize;

use config::StackConfig;

use super::{finish, init_logging, CommonArgs};
use crate::namespace::Namespace;
use crate::ports::Inlet;
use crate::process::{Process, Scheduling};
use crate::runtime::{RuntimeBuilder, RuntimeReport, Stage};
use crate::sched::{apply_observer, apply_realtime, Realtime};
use crate::timer::PeriodicTimer;

/// What a program's stage waits on: the inputs that wake it and, for the
/// clock, its timer.
pub struct Wiring<'p> {
    pub inputs: Vec<&'p dyn Inlet>,
    pub timer: Option<&'p PeriodicTimer>,
}

/// What a process is, given its configuration: the ports it opens, the
/// stage that runs on them, and what it reports at the end.
pub trait NodeProgram: Sized {
    /// Which process; sets its node name, scheduling and clock watch.
    const PROCESS: Process;
    /// Its ports, open for the whole run; the stage borrows them.
    type Ports;
    /// Its per-wake step.
    type Stage<'p>: Stage
    where
        Self: 'p;
    /// What it reports at the end (with the [`Envelope`] around it).
    type Report: Serialize;

    /// Opens the ports on the process's `node`.
    ///
    /// # Errors
    /// A bus failure (e.g. a second publisher on a topic that allows one).
    fn open(&self, node: &Node<ipc::Service>, ns: &Namespace) -> anyhow::Result<Self::Ports>;

    /// What wakes the stage.
    fn wiring(ports: &Self::Ports) -> Wiring<'_>;

    /// The stage, on the open ports.
    ///
    /// # Errors
    /// Whatever makes starting wrong (e.g. a first message that cannot go out).
    fn stage<'p>(
        self,
        ports: &'p Self::Ports,
        config: &StackConfig,
    ) -> anyhow::Result<Self::Stage<'p>>
    where
        Self: 'p;

    /// The report of a stage that has stopped (or failed).
    fn report(stage: Self::Stage<'_>) -> Self::Report;

    /// A failure in ending the stage that the report holds (a file that
    /// cannot be closed), taken out before the report is written: the
    /// report still goes out, and the process exits 1 with it. None by
    /// default.
    fn ending_failure(_report: &mut Self::Report) -> Option<anyhow::Error> {
        None
    }
}

/// A process's report as it is written: its program's own fields, and the
/// runtime's and the scheduling's beside them (the JSON keys `runtime` and
/// `realtime`).
#[derive(Debug, Serialize)]
pub struct Envelope<R> {
    #[serde(flatten)]
    pub report: R,
    pub runtime: RuntimeReport,
    pub realtime: Realtime,
}

/// Runs a process: `program` is made from the configuration once it is
/// loaded (with `extra` overrides after the command line's), before the
/// process joins the bus, so a bad task or file is a one-line error with
/// nothing to clean up.
///
/// # Errors
/// Bad configuration, the program's own error, a bus failure, the stage's
/// failure, or a report that cannot be written.
pub fn run_node<P: NodeProgram>(
    common: &CommonArgs,
    extra: &[String],
    program: impl FnOnce(&StackConfig) -> anyhow::Result<P>,
) -> anyhow::Result<()> {
    let process = P::PROCESS;
    init_logging(process.name());
    let config = common.load_config(extra)?;
    let program = program(&config)?;
    let ns = Namespace::of(&config);
    let node = ns.create_node(process.name())?;
    let ports = program.open(&node, &ns)?;
    let mut runtime = RuntimeBuilder::new(process, &config).create()?;
    let realtime = match process.scheduling() {
        Scheduling::Realtime { slot, priority } => apply_realtime(&config, slot, priority),
        Scheduling::Observer => apply_observer(&config),
        Scheduling::Inherited => Realtime::default(),
    };
    let mut stage = program.stage(&ports, &config)?;
    tracing::info!(namespace = %ns, "{} up", process.name());
    let wiring = P::wiring(&ports);
    let result = runtime.run(&mut stage, &wiring.inputs, wiring.timer);
    let mut report = P::report(stage);
    let failure = result.err().or_else(|| P::ending_failure(&mut report));
    let envelope = Envelope {
        report,
        runtime: runtime.report().clone(),
        realtime,
    };
    finish(common.report.as_deref(), &envelope, failure)
}
