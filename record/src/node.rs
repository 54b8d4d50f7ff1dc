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
//! Its stage only copies: on a 5 ms timer it moves every pending sample of
//! its taps (128 samples each, a tenth of a second at 1 kHz) into the spool
//! ([`crate::spool`], seconds of history), and a writer thread
//! ([`crate::tape`]) encodes and writes them, so a chunk's compression or a
//! slow disk never keeps the taps from being emptied. Gaps in the state and
//! trace cycles count any loss.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::Context;
use bus::iceoryx2::prelude::*;
use bus::node::{run_node, CommonArgs, NodeProgram, Process, Wiring};
use bus::observer::{ClockArrival, WallClock};
use bus::runtime::{Flow, Stage, Wake};
use bus::timer::PeriodicTimer;
use bus::Namespace;
use config::StackConfig;
use serde::Serialize;

use observe::scene::Scene;
use observe::world::World;

use crate::derive::{Deriver, Limits};
use crate::spool::{spool, Depth, HistoryCounts, Pass, SpoolIn};
use crate::tape::{Ending, Tape, Written};
use crate::writer::{McapSink, RecordError};

/// How often the subscribers are drained.
const POLL: Duration = Duration::from_millis(5);
/// The spool's default depth in seconds of the run, and its default bound.
pub const HISTORY_S: f64 = 4.0;
pub const HISTORY_MIB: u64 = 64;
/// After the DONE state, how long the last commands and traces may take.
const LINGER: Duration = Duration::from_millis(300);
/// At the end, how long the tap thread waits for records to empty the taps
/// into (the writer frees them as it writes).
const EMPTYING: Duration = Duration::from_secs(1);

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
    /// Seconds of the run the recorder may hold between emptying its taps
    /// and writing the file (each tap itself holds 128 samples).
    #[arg(long, default_value_t = HISTORY_S)]
    pub history_s: f64,
    /// No more than this many MiB for that history: with many links it is
    /// shorter (about 0.8 s at n = 1024 and 1 kHz).
    #[arg(long, default_value_t = HISTORY_MIB)]
    pub history_mib: u64,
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
    pub written: Written,
    #[serde(flatten)]
    pub history: HistoryCounts,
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
    depth: Depth,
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
            depth: Depth::of(
                config.rate_hz,
                config.links,
                args.history_s,
                args.history_mib << 20,
            ),
            started: Instant::now(),
        })
    }

    /// Creates the file with its metadata and attachments.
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
        Ok(sink)
    }

    /// The `--ready` file, once the taps are open and the spool is made.
    fn announce_ready(&self) -> anyhow::Result<()> {
        if let Some(ready) = &self.ready {
            std::fs::write(ready, b"").with_context(|| format!("writing {}", ready.display()))?;
        }
        Ok(())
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
        let (spool_in, spool_out) = spool(self.depth);
        let file = self.out.display().to_string();
        self.announce_ready()?;
        let tape = Tape::new(sink, clock, self.deriver, Scene::new(self.world));
        let writer = tape
            .spawn(spool_out)
            .context("the recorder's writer thread")?;
        Ok(RecordStage {
            taps: &ports.taps,
            spool: Some(spool_in),
            writer: Some(writer),
            ending: None,
            history: HistoryCounts::default(),
            file,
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

/// The recorder's loop: on every tick, everything pending into the spool.
pub struct RecordStage<'p> {
    taps: &'p bus::open::Taps,
    /// Dropped to end the writer.
    spool: Option<SpoolIn>,
    writer: Option<JoinHandle<Ending>>,
    /// The writer's, once it has ended.
    ending: Option<Ending>,
    /// The spool's counts, once the writer has ended.
    history: HistoryCounts,
    file: String,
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
        let Some(spool) = self.spool.as_mut() else {
            return Ok(Flow::Stop);
        };
        let copied = spool.copy(self.taps);
        let writer_ended = self.writer.as_ref().is_none_or(JoinHandle::is_finished);
        let done = match copied {
            Ok(pass) if !writer_ended => pass.done,
            _ => return Err(self.writer_failure()),
        };
        if done && self.done_at.is_none() {
            self.done_at = Some(Instant::now());
        }
        if self.done_at.is_some_and(|t| t.elapsed() > LINGER) {
            return Ok(Flow::Stop);
        }
        if self.arrival.never_came() {
            if self.done_at.is_none() {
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
    /// Drops the tap thread's end and waits for the writer to close the file.
    fn end_writer(&mut self) {
        if let Some(spool) = self.spool.take() {
            self.history = spool.counts();
        }
        if let Some(writer) = self.writer.take() {
            self.ending = Some(writer.join().unwrap_or_else(|_| Ending {
                close_error: Some(RecordError::WriterPanicked),
                ..Ending::default()
            }));
        }
    }

    /// The writer stopped before it was asked to: its failure (a write
    /// error, or its panic).
    fn writer_failure(&mut self) -> anyhow::Error {
        self.end_writer();
        let ending = self.ending.as_mut();
        match ending.and_then(|e| e.write_error.take().or_else(|| e.close_error.take())) {
            Some(e) => e.into(),
            None => anyhow::anyhow!("the recorder's writer thread ended early"),
        }
    }

    /// Empties the taps into the spool (waiting, up to [`EMPTYING`], for
    /// the writer to free records if it is full), then ends the writer,
    /// which closes the file. A write failure not yet reported, or a
    /// failure to close the file, goes into the report (`close_error`): the
    /// process fails with it.
    fn close(mut self) -> Report {
        if let Some(spool) = self.spool.as_mut() {
            let since = Instant::now();
            while let Ok(Pass { left: true, .. }) = spool.copy(self.taps) {
                if since.elapsed() > EMPTYING {
                    tracing::warn!("recording: the taps were not emptied within {EMPTYING:?}");
                    break;
                }
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        self.end_writer();
        let ending = self.ending.take().unwrap_or_default();
        if let (Some(_), Some(close)) = (&ending.write_error, &ending.close_error) {
            tracing::warn!("recording: {close}");
        }
        Report {
            file: self.file,
            close_error: ending.write_error.or(ending.close_error),
            written: ending.written,
            history: self.history,
            done_seen: self.done_at.is_some(),
            elapsed_s: self.started.elapsed().as_secs_f64(),
        }
    }
}
