//! The recorder process (`polyarm node recorder`, `polyarm record`): taps
//! every topic of a namespace and writes each message, the derived
//! channels and the 3D scene (drawn as the live view draws it,
//! `observe::scene`) to an MCAP file until the run is done or it is asked
//! to stop.
//!
//! It runs on [`bus::node::run_node`] like every process, below every stage
//! ([`bus::sched::apply_observer`]): on the normal scheduler beside SCHED_FIFO
//! stages, so that a stage that wakes preempts it at once while other work
//! on the machine cannot starve it; SCHED_IDLE beside stages on the normal
//! scheduler. The runtime's clock check ends it once arm_sim's node is gone.
//! It drains its subscribers on a 5 ms timer; a subscriber buffers 128
//! samples, so it may fall behind by a tenth of a second at 1 kHz without
//! losing one. Gaps in the state and trace cycles count any loss.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use bus::iceoryx2::prelude::*;
use bus::messages::phase;
use bus::node::{run_node, CommonArgs, NodeProgram, Process, Wiring};
use bus::observer::{ClockArrival, WallClock};
use bus::runtime::{Flow, Stage, Wake};
use bus::timer::PeriodicTimer;
use bus::Namespace;
use config::StackConfig;
use serde::Serialize;

use observe::scene::{Drawn, Scene};
use observe::world::World;

use crate::channels::{
    Channel, CommandJson, ReferenceJson, SetpointJson, StateJson, TraceJson, TrackingJson,
};
use crate::derive::{Deriver, Limits};
use crate::writer::{McapSink, RecordError, SinkCounts};

/// How often the subscribers are drained.
const POLL: Duration = Duration::from_millis(5);
/// After the DONE state, how long the last commands and traces may take.
const LINGER: Duration = Duration::from_millis(300);

/// `recorder --out FILE` + the common arguments.
#[derive(Debug, clap::Parser)]
#[command(
    name = "recorder",
    about = "polyarm recorder: every message of a namespace into an MCAP file"
)]
pub struct Args {
    #[command(flatten)]
    pub common: CommonArgs,
    /// The MCAP file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Attach this file to the recording under its file name (repeatable):
    /// `polyarm run` attaches `stack.toml` and `task.toml`, which replay reads.
    #[arg(long)]
    pub attach: Vec<PathBuf>,
    /// Create this file once every topic is tapped (for a launcher to wait on).
    #[arg(long)]
    pub ready: Option<PathBuf>,
    /// Stop writing messages past this many MiB of them, before compression
    /// (the skipped ones are counted): a soak must not fill the disk. 6 links
    /// at 1 kHz take about 1.3 MiB a second before compression.
    #[arg(long, default_value_t = 4096)]
    pub limit_mib: u64,
    /// The task (built-in name or file) whose obstacles and inspection
    /// points the scene channels draw; without one, the arm alone.
    #[arg(long)]
    pub task: Option<String>,
}

/// The recorder's end-of-run report. How it was scheduled (below SCHED_FIFO
/// stages, SCHED_IDLE, or the niceness) is in the envelope's `realtime`,
/// what its loop saw in `runtime`.
#[derive(Debug, Default, Serialize)]
pub struct Report {
    pub file: String,
    /// The file could not be closed: the process fails with this, after the
    /// report is written (`NodeProgram::ending_failure`).
    #[serde(skip)]
    close_error: Option<RecordError>,
    #[serde(flatten)]
    pub counts: SinkCounts,
    /// Messages of the running phase per wire topic (warm-up excluded).
    pub running_messages: BTreeMap<String, u64>,
    /// Missing state and trace cycles (a subscriber overflowed): 0 in a full recording.
    pub state_gaps: u64,
    pub trace_gaps: u64,
    pub done_seen: bool,
    pub elapsed_s: f64,
}

/// Records until the run is done, a termination request, the clock's node
/// is gone (the runtime's check), or it never came.
///
/// # Errors
/// Bad configuration, a bus failure (every observer place taken), or a file
/// that cannot be written or closed.
pub fn run(args: Args) -> anyhow::Result<()> {
    run_node(&args.common, &[], |config| Recorder::new(&args, config))
}

/// The recorder as its arguments and configuration set it up, before it
/// joins the bus.
pub struct Recorder {
    out: PathBuf,
    attach: Vec<PathBuf>,
    ready: Option<PathBuf>,
    limit_bytes: u64,
    deriver: Deriver,
    world: World,
    started: Instant,
}

impl Recorder {
    fn new(args: &Args, config: &StackConfig) -> anyhow::Result<Self> {
        Ok(Self {
            out: args.out.clone(),
            attach: args.attach.clone(),
            ready: args.ready.clone(),
            limit_bytes: args.limit_mib << 20,
            deriver: Deriver::new(Limits::of(config)?),
            world: World::new(config, args.task.as_deref())?,
            started: Instant::now(),
        })
    }

    /// Creates the file with its metadata and attachments, then the
    /// `--ready` file (the taps are open by then).
    fn create_file(&self, config: &StackConfig, clock: &WallClock) -> anyhow::Result<McapSink> {
        let mut sink = McapSink::create(&self.out, self.limit_bytes)?;
        let mut meta = BTreeMap::new();
        meta.insert("namespace".to_string(), config.namespace.clone());
        meta.insert("links".to_string(), config.links.to_string());
        meta.insert("rate_hz".to_string(), config.rate_hz.to_string());
        meta.insert(
            "protocol_version".to_string(),
            bus::messages::PROTOCOL_VERSION.to_string(),
        );
        sink.metadata("polyarm", meta)?;
        for path in &self.attach {
            let data =
                std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
            let name = path
                .file_name()
                .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
            sink.attach(&name, "application/toml", &data, clock.at(0))?;
        }
        if let Some(ready) = &self.ready {
            std::fs::write(ready, b"").with_context(|| format!("writing {}", ready.display()))?;
        }
        Ok(sink)
    }
}

/// The recorder's ports: a tap on every topic, and the timer it drains them on.
pub struct RecorderPorts {
    taps: bus::open::Taps,
    timer: PeriodicTimer,
}

impl NodeProgram for Recorder {
    const PROCESS: Process = Process::Recorder;
    type Ports = RecorderPorts;
    type Stage<'p> = RecordStage<'p>;
    type Report = Report;

    fn open(&self, node: &Node<ipc::Service>, ns: &Namespace) -> anyhow::Result<RecorderPorts> {
        Ok(RecorderPorts {
            taps: bus::open::tap(node, ns)?,
            timer: PeriodicTimer::new(POLL).context("the recorder's poll timer")?,
        })
    }

    /// No input wakes it (a tap has no listener): its timer does.
    fn wiring(ports: &RecorderPorts) -> Wiring<'_> {
        Wiring {
            inputs: Vec::new(),
            timer: Some(&ports.timer),
        }
    }

    fn stage<'p>(
        self,
        ports: &'p RecorderPorts,
        config: &StackConfig,
    ) -> anyhow::Result<RecordStage<'p>>
    where
        Self: 'p,
    {
        let clock = WallClock::new();
        let sink = self.create_file(config, &clock)?;
        tracing::info!(file = %self.out.display(), "recording");
        let report = Report {
            file: self.out.display().to_string(),
            ..Report::default()
        };
        Ok(RecordStage {
            taps: &ports.taps,
            tape: Tape {
                sink,
                clock,
                report,
                last_state: None,
                last_trace: None,
                error: None,
                scene: Scene::new(self.world),
            },
            deriver: self.deriver,
            done_at: None,
            arrival: ClockArrival::new(config, self.started),
            started: self.started,
        })
    }

    /// Whatever stopped it (the run done, a signal, the clock gone, a
    /// failure): the last drain, then the file closed.
    fn report(stage: RecordStage<'_>) -> Report {
        stage.close()
    }

    /// A file that could not be closed fails the process.
    fn ending_failure(report: &mut Report) -> Option<anyhow::Error> {
        report.close_error.take().map(Into::into)
    }
}

/// The recorder's loop: on every tick, everything pending into the file.
pub struct RecordStage<'p> {
    taps: &'p bus::open::Taps,
    tape: Tape,
    deriver: Deriver,
    /// When the DONE state came.
    done_at: Option<Instant>,
    arrival: ClockArrival,
    started: Instant,
}

impl Stage for RecordStage<'_> {
    fn process(&mut self, wake: Wake) -> anyhow::Result<Flow> {
        if !matches!(wake, Wake::Tick(_)) {
            return Ok(Flow::Continue);
        }
        let done = self.tape.drain(self.taps, &self.deriver);
        if let Some(e) = self.tape.error.take() {
            return Err(e.into());
        }
        if done && self.done_at.is_none() {
            self.done_at = Some(Instant::now());
            self.tape.report.done_seen = true;
        }
        if self.done_at.is_some_and(|t| t.elapsed() > LINGER) {
            return Ok(Flow::Stop);
        }
        if self.arrival.never_came() {
            if !self.tape.report.done_seen {
                tracing::warn!(
                    "no {} in namespace '{}': closing the recording",
                    self.arrival.node,
                    self.arrival.namespace
                );
            }
            return Ok(Flow::Stop);
        }
        Ok(Flow::Continue)
    }
}

impl RecordStage<'_> {
    /// Drains the taps a last time and closes the file; a failure to close
    /// it goes into the report (`close_error`). A write failure of the last
    /// drain is not one.
    fn close(mut self) -> Report {
        self.tape.drain(self.taps, &self.deriver);
        self.tape.finish_scene();
        let Tape {
            sink, mut report, ..
        } = self.tape;
        report.counts = sink.counts.clone();
        match sink.finish() {
            Ok(counts) => {
                report.counts = counts;
                tracing::info!(bytes = report.counts.bytes, "recording closed");
            }
            Err(e) => report.close_error = Some(e),
        }
        report.elapsed_s = self.started.elapsed().as_secs_f64();
        report
    }
}

/// The file being written, and what the report counts on the way.
struct Tape {
    sink: McapSink,
    clock: WallClock,
    report: Report,
    last_state: Option<u64>,
    last_trace: Option<u64>,
    error: Option<RecordError>,
    scene: Scene,
}

/// Writes one drawing of the scene (its wall-clock time given) into `sink`.
fn write_drawn(
    sink: &mut McapSink,
    error: &mut Option<RecordError>,
    channel: Channel,
    wall_ns: u64,
    drawn: Drawn<'_>,
) {
    if error.is_some() {
        return;
    }
    let written = match drawn {
        Drawn::Scene(m) => sink.write(channel, wall_ns, m),
        Drawn::Transform(m) => sink.write(channel, wall_ns, m),
    };
    if let Err(e) = written {
        *error = Some(e);
    }
}

impl Tape {
    /// The newest state drawn, if it was not: the file ends on the last pose.
    fn finish_scene(&mut self) {
        let (sink, error) = (&mut self.sink, &mut self.error);
        let mut out = |c: Channel, at: u64, d: Drawn<'_>| write_drawn(sink, error, c, at, d);
        self.scene.finish(&self.clock, &mut out);
    }

    fn write<T: foxglove::Encode>(&mut self, channel: Channel, mono_ns: u64, msg: &T) {
        if self.error.is_none() {
            if let Err(e) = self.sink.write(channel, self.clock.at(mono_ns), msg) {
                self.error = Some(e);
            }
        }
    }

    fn running(&mut self, channel: Channel, run_cycle: i64) {
        if run_cycle >= 0 {
            *self
                .report
                .running_messages
                .entry(channel.topic().to_string())
                .or_default() += 1;
        }
    }

    /// Writes everything pending; whether a DONE state was among it. The
    /// planner's tracking and the commands go before the states, as in the
    /// live view, so that a drawing has the newest target and QP activity.
    fn drain(&mut self, taps: &bus::open::Taps, deriver: &Deriver) -> bool {
        let mut done = false;
        taps.setpoint.drain(|m| {
            self.running(Channel::Setpoint, m.run_cycle);
            self.write(
                Channel::Setpoint,
                m.stamps.planner_ns,
                &SetpointJson::new(m),
            );
        });
        taps.reference.drain(|h, p| {
            self.scene.on_reference(h, p);
            self.running(Channel::Reference, h.run_cycle);
            self.write(
                Channel::Reference,
                h.stamps.ik_ns,
                &ReferenceJson::new(h, p),
            );
        });
        taps.tracking.drain(|m| {
            self.scene.on_tracking(m);
            self.write(Channel::Tracking, m.state_ns, &TrackingJson::new(m));
        });
        taps.command.drain(|h, p| {
            self.scene.on_command(h);
            self.running(Channel::Command, h.run_cycle);
            self.write(
                Channel::Command,
                h.stamps.safety_ns,
                &CommandJson::new(h, p),
            );
            self.write(Channel::Latency, h.stamps.safety_ns, &Deriver::latency(h));
            self.write(Channel::Qp, h.stamps.safety_ns, &Deriver::qp(h));
        });
        taps.trace.drain(|h, p| {
            if let Some(last) = self.last_trace {
                self.report.trace_gaps += h.cycle.saturating_sub(last + 1);
            }
            self.last_trace = Some(h.cycle);
            self.running(Channel::Trace, 0);
            self.write(Channel::Trace, h.state_ns, &TraceJson::new(h, p));
            let margins = deriver.margins(h, p);
            self.write(Channel::Margins, h.state_ns, &margins);
        });
        taps.state.drain(|h, p| {
            if let Some(last) = self.last_state {
                self.report.state_gaps += h.cycle.saturating_sub(last + 1);
            }
            self.last_state = Some(h.cycle);
            done |= h.phase == phase::DONE;
            if h.phase != phase::WARMUP {
                self.running(Channel::State, 0);
            }
            let ns = h.stamps.state_ns;
            self.write(Channel::State, ns, &StateJson::new(h, p));
            self.write(Channel::JointVelocity, ns, &deriver.joint_velocity(h, p));
            let (sink, error) = (&mut self.sink, &mut self.error);
            let mut out = |c: Channel, at: u64, d: Drawn<'_>| write_drawn(sink, error, c, at, d);
            self.scene.on_state(h, p, &self.clock, &mut out);
        });
        done
    }
}
