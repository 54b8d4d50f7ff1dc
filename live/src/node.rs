//! The viewer process (`polyarm node viewer`, `polyarm view`): taps every
//! topic of a namespace, on [`bus::node::run_node`] like the recorder
//! (scheduled below every stage, a 5 ms timer, the runtime's clock check), and serves what
//! it drains to the clients of its WebSocket server.

use std::net::SocketAddr;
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
use observe::channels::{Channel, StateJson, TrackingJson, ViewerStatsJson};
use observe::derive::{Deriver, Limits};
use observe::scene::{Drawn, Scene};
use observe::world::World;
use serde::Serialize;

use crate::channels::Channels;
use crate::server::{Server, BACKLOG};

/// How often the subscribers are drained.
const POLL: Duration = Duration::from_millis(5);
/// The 3D scene's rate, per second of the stack's clock (the plots: every
/// message): the recorder's too.
pub use observe::scene::SCENE_HZ;
/// At the end, how long the clients' queues may take to go out.
const FLUSH: Duration = Duration::from_millis(300);
/// How often the viewer's own counts go out.
const SLOW: Duration = Duration::from_secs(1);
/// The default address: this host only. Another is given explicitly.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// `viewer --listen ADDR [--task T]` + the common arguments.
#[derive(Debug, clap::Parser)]
#[command(
    name = "viewer",
    about = "polyarm viewer: a namespace live over the Foxglove WebSocket protocol"
)]
pub struct Args {
    #[command(flatten)]
    pub common: CommonArgs,
    /// Address to listen on (port 0: any free port; `--ready` says which).
    #[arg(long, default_value = DEFAULT_ADDR)]
    pub listen: SocketAddr,
    /// The task (built-in name or file) whose obstacles and inspection
    /// points to draw; without one, the arm alone.
    #[arg(long)]
    pub task: Option<String>,
    /// Write the address listened on into this file once serving (for a launcher).
    #[arg(long)]
    pub ready: Option<PathBuf>,
    /// After the run's DONE state, keep serving this long, s (the last pose stays on screen).
    #[arg(long, default_value_t = 1.0)]
    pub linger_s: f64,
}

/// The viewer's end-of-run report (with `runtime` and `realtime` around it).
#[derive(Debug, Default, Clone, Serialize)]
pub struct Report {
    pub address: String,
    pub task: String,
    /// Messages drained per topic.
    pub states: u64,
    pub tracking: u64,
    pub commands: u64,
    pub traces: u64,
    /// Missing state and trace cycles: the viewer's taps overflowed.
    pub state_gaps: u64,
    pub trace_gaps: u64,
    /// Drawings of the arm made (at most [`SCENE_HZ`] a second of the
    /// stack's clock), sent to the clients connected then, if any.
    pub scenes: u64,
    /// Most clients connected at once.
    pub clients_max: u64,
    /// Messages the server dropped, oldest first, because a client read too
    /// slowly (its queue of [`Report::backlog`] was full), all clients.
    pub client_drops: u64,
    /// Messages queued per client before its oldest are dropped.
    pub backlog: usize,
    pub done_seen: bool,
    pub elapsed_s: f64,
    /// CPU time of the whole process (drain, encoding, the server's
    /// thread), user + system, s, and as a share of one CPU over `elapsed_s`.
    pub cpu_s: f64,
    pub cpu_percent: f64,
}

/// Serves until the run is done (and the linger), a termination request,
/// the clock's node is gone, or it never came.
///
/// # Errors
/// Bad configuration or task, a bus failure (every observer place taken),
/// or an address that cannot be listened on.
pub fn run(args: Args) -> anyhow::Result<()> {
    run_node(&args.common, &[], |config| Viewer::new(&args, config))
}

/// The viewer before it joins the bus: its world and where it will listen.
pub struct Viewer {
    world: World,
    limits: Limits,
    listen: SocketAddr,
    ready: Option<PathBuf>,
    linger: Duration,
    started: Instant,
}

impl Viewer {
    fn new(args: &Args, config: &StackConfig) -> anyhow::Result<Self> {
        if !(args.linger_s.is_finite() && args.linger_s >= 0.0) {
            anyhow::bail!("--linger-s {} must be finite and ≥ 0", args.linger_s);
        }
        Ok(Viewer {
            world: World::new(config, args.task.as_deref())?,
            limits: Limits::of(config)?,
            listen: args.listen,
            ready: args.ready.clone(),
            linger: Duration::from_secs_f64(args.linger_s.min(3600.0)),
            started: Instant::now(),
        })
    }
}

/// The viewer's ports: a tap on every topic, and the timer it drains them on.
pub struct ViewerPorts {
    taps: bus::open::Taps,
    timer: PeriodicTimer,
}

impl NodeProgram for Viewer {
    const PROCESS: Process = Process::Viewer;
    type Ports = ViewerPorts;
    type Stage<'p> = ViewStage<'p>;
    type Report = Report;

    fn open(&self, node: &Node<ipc::Service>, ns: &Namespace) -> anyhow::Result<ViewerPorts> {
        Ok(ViewerPorts {
            taps: bus::open::tap(node, ns)?,
            timer: PeriodicTimer::new(POLL).context("the viewer's poll timer")?,
        })
    }

    fn wiring(ports: &ViewerPorts) -> Wiring<'_> {
        Wiring {
            inputs: Vec::new(),
            timer: Some(&ports.timer),
        }
    }

    /// Starts the server here, after the scheduling: its thread inherits it.
    fn stage<'p>(
        self,
        ports: &'p ViewerPorts,
        config: &StackConfig,
    ) -> anyhow::Result<ViewStage<'p>>
    where
        Self: 'p,
    {
        let name = format!("polyarm {}", config.namespace);
        let server = Server::start(self.listen, &name)?;
        let channels = Channels::new(&server.ctx);
        tracing::info!(
            "live view on ws://{} (Foxglove: Open connection → Foxglove WebSocket)",
            server.addr
        );
        if let Some(ready) = &self.ready {
            std::fs::write(ready, server.addr.to_string())
                .with_context(|| format!("writing {}", ready.display()))?;
        }
        let report = Report {
            address: server.addr.to_string(),
            task: self.world.task.clone(),
            backlog: BACKLOG,
            ..Report::default()
        };
        Ok(ViewStage {
            taps: &ports.taps,
            view: View {
                scene: Scene::new(self.world),
                deriver: Deriver::new(self.limits),
                channels,
                clock: WallClock::new(),
                report,
                last_state: None,
                last_trace: None,
            },
            server,
            slow_at: None,
            done_at: None,
            linger: self.linger,
            arrival: ClockArrival::new(config, self.started),
            started: self.started,
        })
    }

    /// Whatever stopped it: a last drain and drawing, a moment for the
    /// clients' queues to go out, then the server closed.
    fn report(mut stage: ViewStage<'_>) -> Report {
        if stage.view.drain(stage.taps) {
            stage.view.report.done_seen = true;
        }
        stage.view.finish_scene();
        if stage.server.clients() > 0 {
            std::thread::sleep(FLUSH.min(stage.linger));
        }
        stage.view.report.client_drops = stage.server.dropped();
        stage.server.stop();
        let mut report = stage.view.report.clone();
        report.elapsed_s = stage.started.elapsed().as_secs_f64();
        report.cpu_s = crate::clock::process_cpu_s();
        if report.elapsed_s > 0.0 {
            report.cpu_percent = 100.0 * report.cpu_s / report.elapsed_s;
        }
        report
    }
}

/// The viewer's loop: on every tick, everything pending out to the clients.
pub struct ViewStage<'p> {
    taps: &'p bus::open::Taps,
    view: View,
    server: Server,
    slow_at: Option<Instant>,
    done_at: Option<Instant>,
    linger: Duration,
    arrival: ClockArrival,
    started: Instant,
}

impl Stage for ViewStage<'_> {
    fn process(&mut self, wake: Wake) -> anyhow::Result<Flow> {
        if !matches!(wake, Wake::Tick(_)) {
            return Ok(Flow::Continue);
        }
        let done = self.view.drain(self.taps);
        let clients = self.server.clients() as u64;
        let report = &mut self.view.report;
        report.clients_max = report.clients_max.max(clients);
        report.client_drops = self.server.dropped();
        if self.slow_at.is_none_or(|t| t.elapsed() >= SLOW) {
            self.slow_at = Some(Instant::now());
            self.view.slow(clients);
        }
        if done && self.done_at.is_none() {
            self.done_at = Some(Instant::now());
            self.view.report.done_seen = true;
        }
        if self.done_at.is_some_and(|t| t.elapsed() > self.linger) {
            return Ok(Flow::Stop);
        }
        if self.arrival.never_came() {
            tracing::warn!(
                "no {} in namespace '{}': closing the live view",
                self.arrival.node,
                self.arrival.namespace
            );
            return Ok(Flow::Stop);
        }
        Ok(Flow::Continue)
    }
}

/// What the loop sends, and what it counts on the way.
struct View {
    scene: Scene,
    deriver: Deriver,
    channels: Channels,
    clock: WallClock,
    report: Report,
    last_state: Option<u64>,
    last_trace: Option<u64>,
}

/// Sends one drawing of the scene on its channel, if a client listens.
fn send_drawn(ch: &Channels, channel: Channel, wall_ns: u64, drawn: Drawn<'_>) {
    match (channel, drawn) {
        (Channel::SceneWorld, Drawn::Scene(m)) if ch.world.has_sinks() => {
            ch.world.log_with_time(m, wall_ns);
        }
        (Channel::SceneArm, Drawn::Scene(m)) if ch.arm.has_sinks() => {
            ch.arm.log_with_time(m, wall_ns);
        }
        (Channel::Tf, Drawn::Transform(m)) if ch.tf.has_sinks() => {
            ch.tf.log_with_time(m, wall_ns);
        }
        _ => {}
    }
}

impl View {
    /// Sends everything pending; whether a DONE state was among it.
    fn drain(&mut self, taps: &bus::open::Taps) -> bool {
        let mut done = false;
        let ch = &self.channels;
        let clock = &self.clock;
        taps.setpoint.drain(|_| {});
        taps.reference.drain(|h, p| self.scene.on_reference(h, p));
        taps.tracking.drain(|m| {
            self.report.tracking += 1;
            self.scene.on_tracking(m);
            if ch.tracking.has_sinks() {
                ch.tracking
                    .log_with_time(&TrackingJson::new(m), clock.at(m.state_ns));
            }
        });
        taps.command.drain(|h, _| {
            self.report.commands += 1;
            self.scene.on_command(h);
            let at = clock.at(h.stamps.safety_ns);
            if ch.latency.has_sinks() {
                ch.latency.log_with_time(&Deriver::latency(h), at);
            }
            if ch.qp.has_sinks() {
                ch.qp.log_with_time(&Deriver::qp(h), at);
            }
        });
        taps.trace.drain(|h, p| {
            self.report.traces += 1;
            if let Some(last) = self.last_trace {
                self.report.trace_gaps += h.cycle.saturating_sub(last + 1);
            }
            self.last_trace = Some(h.cycle);
            if ch.margins.has_sinks() {
                let m = self.deriver.margins(h, p);
                ch.margins.log_with_time(&m, clock.at(h.state_ns));
            }
        });
        taps.state.drain(|h, p| {
            self.report.states += 1;
            if let Some(last) = self.last_state {
                self.report.state_gaps += h.cycle.saturating_sub(last + 1);
            }
            self.last_state = Some(h.cycle);
            done |= h.phase == phase::DONE;
            let at = clock.at(h.stamps.state_ns);
            if ch.state.has_sinks() {
                ch.state.log_with_time(&StateJson::new(h, p), at);
            }
            if ch.joint_velocity.has_sinks() {
                let v = self.deriver.joint_velocity(h, p);
                ch.joint_velocity.log_with_time(&v, at);
            }
            let mut out = |c: Channel, at: u64, d: Drawn<'_>| send_drawn(ch, c, at, d);
            self.scene.on_state(h, p, clock, &mut out);
        });
        self.report.scenes = self.scene.drawings;
        done
    }

    /// The newest state drawn, if it was not: the last pose stays on screen.
    fn finish_scene(&mut self) {
        let ch = &self.channels;
        let mut out = |c: Channel, at: u64, d: Drawn<'_>| send_drawn(ch, c, at, d);
        self.scene.finish(&self.clock, &mut out);
        self.report.scenes = self.scene.drawings;
    }

    /// The viewer's counts, once a second.
    fn slow(&mut self, clients: u64) {
        let ch = &self.channels;
        if ch.stats.has_sinks() {
            let r = &self.report;
            let stats = ViewerStatsJson {
                states: r.states,
                state_gaps: r.state_gaps,
                trace_gaps: r.trace_gaps,
                scenes: r.scenes,
                clients,
                client_drops: r.client_drops,
            };
            ch.stats.log_with_time(&stats, self.clock.at(0));
        }
    }
}
