//! The recorder process (`polyarm node recorder`, `polyarm record`): taps
//! every topic of a namespace and writes each message, and the derived
//! channels, to an MCAP file until the run is done or it is asked to stop.
//!
//! It polls its subscribers every few milliseconds as SCHED_IDLE (nice 19
//! where that is refused): a stage of the stack that wakes preempts it at
//! once, and a subscriber buffers 128 samples, so it may fall behind by a
//! tenth of a second at 1 kHz without losing one. Gaps in the state and trace
//! cycles count any loss.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use bus::messages::phase;
use bus::node::{finish, init_logging, CommonArgs};
use bus::time::now_ns;
use serde::Serialize;

use crate::channels::{
    Channel, CommandJson, ReferenceJson, SetpointJson, StateJson, TraceJson, TrackingJson,
};
use crate::derive::Deriver;
use crate::writer::{McapSink, RecordError, SinkCounts};

/// How often the subscribers are drained.
const POLL: Duration = Duration::from_millis(5);
/// After the DONE state, how long the last commands and traces may take.
const LINGER: Duration = Duration::from_millis(300);
/// With no arm_sim left in the namespace for this long, the recording ends.
const ORPHAN: Duration = Duration::from_secs(2);
/// With no arm_sim in the namespace yet after this long, it ends too.
const NEVER_CAME: Duration = Duration::from_secs(60);
/// Niceness where SCHED_IDLE is refused: below every stage of the stack.
const NICE: i32 = 19;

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
    /// Stop writing messages past this size (they are counted): a soak must
    /// not fill the disk. 6 links at 1 kHz take about 4 MiB a second.
    #[arg(long, default_value_t = 4096)]
    pub limit_mib: u64,
}

/// The recorder's end-of-run report.
#[derive(Debug, Default, Serialize)]
pub struct Report {
    pub file: String,
    #[serde(flatten)]
    pub counts: SinkCounts,
    /// Messages of the running phase per wire topic (warm-up excluded).
    pub running_messages: BTreeMap<String, u64>,
    /// Missing state and trace cycles (a subscriber overflowed): 0 in a full recording.
    pub state_gaps: u64,
    pub trace_gaps: u64,
    pub done_seen: bool,
    /// Ran as SCHED_IDLE; else at `niceness`.
    pub sched_idle: bool,
    pub niceness: Option<i32>,
    pub elapsed_s: f64,
}

/// Wall-clock time of a CLOCK_MONOTONIC stamp, so viewers show real dates.
struct WallClock {
    offset_ns: i128,
}

impl WallClock {
    fn new() -> Self {
        let wall = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as i128);
        WallClock {
            offset_ns: wall - now_ns() as i128,
        }
    }
    fn at(&self, mono_ns: u64) -> u64 {
        let mono = if mono_ns == 0 { now_ns() } else { mono_ns };
        (mono as i128 + self.offset_ns).max(0) as u64
    }
}

/// Records until the run is done, a termination request, or arm_sim is gone.
///
/// # Errors
/// Bad configuration, a bus failure (every observer place taken), or a file
/// that cannot be written.
pub fn run(args: Args) -> anyhow::Result<()> {
    init_logging("recorder");
    let config = args.common.load_config(&[])?;
    let ns = bus::Namespace::of(&config);
    let (qmin, qmax) = config.position_limits()?;
    let started = Instant::now();
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: changes this process's own scheduling policy, with a valid param.
    let sched_idle = unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) } == 0;
    let mut report = Report {
        file: args.out.display().to_string(),
        sched_idle,
        // SAFETY: setpriority changes this process's own niceness only.
        niceness: (!sched_idle && unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, NICE) } == 0)
            .then_some(NICE),
        ..Default::default()
    };
    let node = ns.create_node("recorder")?;
    let taps = bus::open::tap(&node, &ns)?;
    let clock = WallClock::new();
    let mut sink = McapSink::create(&args.out, args.limit_mib << 20)?;
    let mut meta = BTreeMap::new();
    meta.insert("namespace".to_string(), ns.name().to_string());
    meta.insert("links".to_string(), config.links.to_string());
    meta.insert("rate_hz".to_string(), config.rate_hz.to_string());
    meta.insert(
        "protocol_version".to_string(),
        bus::messages::PROTOCOL_VERSION.to_string(),
    );
    sink.metadata("polyarm", meta)?;
    for path in &args.attach {
        let data = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        let name = path
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
        sink.attach(&name, "application/toml", &data, clock.at(0))?;
    }
    if let Some(ready) = &args.ready {
        std::fs::write(ready, b"").with_context(|| format!("writing {}", ready.display()))?;
    }
    tracing::info!(namespace = %ns, file = %args.out.display(), "recorder up");

    let deriver = Deriver::new(qmin, qmax);
    let mut recorder = Recorder {
        sink,
        clock,
        report: &mut report,
        last_state: None,
        last_trace: None,
        error: None,
    };
    let mut done_at: Option<Instant> = None;
    let mut arm_seen_at: Option<Instant> = None;
    let mut checked_at = Instant::now();
    loop {
        let stop = node.wait(POLL).is_err();
        let phase_done = recorder.drain(&taps, &deriver);
        if let Some(e) = recorder.error.take() {
            return Err(e.into());
        }
        if phase_done && done_at.is_none() {
            done_at = Some(Instant::now());
            recorder.report.done_seen = true;
        }
        if checked_at.elapsed() > Duration::from_millis(500) {
            checked_at = Instant::now();
            if ns.find_node(config::Role::ArmSim.name()) != Some(false) {
                arm_seen_at = Some(checked_at);
            }
        }
        // Gone after it was there; or never there (a stack that did not start).
        let orphaned = arm_seen_at.map_or(started.elapsed() > NEVER_CAME, |t| t.elapsed() > ORPHAN);
        if stop || orphaned || done_at.is_some_and(|t| t.elapsed() > LINGER) {
            if orphaned && !recorder.report.done_seen {
                tracing::warn!("no arm_sim in namespace '{ns}': closing the recording");
            }
            recorder.drain(&taps, &deriver);
            break;
        }
    }
    let Recorder {
        sink, report: r, ..
    } = recorder;
    r.counts = sink.finish()?;
    r.elapsed_s = started.elapsed().as_secs_f64();
    tracing::info!(bytes = r.counts.bytes, "recording closed");
    finish(args.common.report.as_deref(), &report, None)
}

struct Recorder<'a> {
    sink: McapSink,
    clock: WallClock,
    report: &'a mut Report,
    last_state: Option<u64>,
    last_trace: Option<u64>,
    error: Option<RecordError>,
}

impl Recorder<'_> {
    fn write<T: Serialize>(&mut self, channel: Channel, mono_ns: u64, msg: &T) {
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

    /// Writes everything pending; whether a DONE state was among it.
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
        taps.state.drain(|h, p| {
            if let Some(last) = self.last_state {
                self.report.state_gaps += h.cycle.saturating_sub(last + 1);
            }
            self.last_state = Some(h.cycle);
            done |= h.phase == phase::DONE;
            if h.phase != phase::WARMUP {
                self.running(Channel::State, 0);
            }
            self.write(Channel::State, h.stamps.state_ns, &StateJson::new(h, p));
        });
        taps.tracking.drain(|m| {
            self.write(Channel::Tracking, m.state_ns, &TrackingJson::new(m));
        });
        taps.reference.drain(|h, p| {
            self.running(Channel::Reference, h.run_cycle);
            self.write(
                Channel::Reference,
                h.stamps.ik_ns,
                &ReferenceJson::new(h, p),
            );
        });
        taps.command.drain(|h, p| {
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
        done
    }
}
