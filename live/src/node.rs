//! The viewer process (`polyarm node viewer`, `polyarm view`): taps every
//! topic of a namespace, on [`bus::node::run_node`] like the recorder
//! (scheduled below every stage, a 5 ms timer, the runtime's clock check), and serves what
//! it drains to the clients of its WebSocket server.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use bus::iceoryx2::prelude::*;
use bus::messages::{flags, phase};
use bus::node::{run_node, CommonArgs, NodeProgram, Process, Wiring};
use bus::runtime::{Flow, Stage, Wake};
use bus::timer::PeriodicTimer;
use bus::Namespace;
use config::StackConfig;
use nalgebra::Vector2;
use serde::Serialize;

use crate::channels::Channels;
use crate::draw::{arm_scene, stamp, transform, world_scene, ArmPose, ROOT_FRAME, TASK_FRAME};
use crate::plots::{ArmState, JointVelocity, Latency, Margins, Tracking, ViewerStats};
use crate::server::{Server, BACKLOG};
use crate::world::World;
use bus::observer::{ClockArrival, WallClock};

/// How often the subscribers are drained.
const POLL: Duration = Duration::from_millis(5);
/// The 3D scene's rate, per second of the stack's clock (the plots: every message).
pub const SCENE_HZ: u64 = 50;
/// At the end, how long the clients' queues may take to go out.
const FLUSH: Duration = Duration::from_millis(300);
/// How often the world and the viewer's own counts go out.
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
    /// Drawings of the arm sent (at most [`SCENE_HZ`] a second of the stack's clock).
    pub scenes: u64,
    /// Most clients connected at once.
    pub clients_max: u64,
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
        let n = self.world.arm.links();
        Ok(ViewStage {
            taps: &ports.taps,
            view: View {
                world: self.world,
                channels,
                clock: WallClock::new(),
                report,
                last_state: None,
                last_trace: None,
                latest: Latest::default(),
                points: Vec::with_capacity(n + 1),
                binding: Vec::with_capacity(n),
                last_scene_ns: 0,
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
        stage.view.last_scene_ns = 0;
        stage.view.draw();
        if stage.server.clients() > 0 {
            std::thread::sleep(FLUSH.min(stage.linger));
        }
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
        self.view.draw();
        let clients = self.server.clients() as u64;
        let report = &mut self.view.report;
        report.clients_max = report.clients_max.max(clients);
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

/// The newest of each input the scene is drawn from.
#[derive(Default)]
struct Latest {
    /// The newest state: its cycle, stamp and joint angles.
    state: Option<(u64, u64)>,
    q: Vec<f64>,
    /// The planner's newest target.
    target: Option<Vector2<f64>>,
    /// A command since the last drawing had the QP run.
    qp_ran: bool,
}

/// What the loop sends, and what it counts on the way.
struct View {
    world: World,
    channels: Channels,
    clock: WallClock,
    report: Report,
    last_state: Option<u64>,
    last_trace: Option<u64>,
    latest: Latest,
    /// The arm's points and its links' colours, reused every drawing.
    points: Vec<Vector2<f64>>,
    binding: Vec<bool>,
    /// The stack's clock at the last drawing, ns.
    last_scene_ns: u64,
}

impl View {
    /// Sends everything pending; whether a DONE state was among it.
    fn drain(&mut self, taps: &bus::open::Taps) -> bool {
        let mut done = false;
        let ch = &self.channels;
        taps.setpoint.drain(|_| {});
        taps.reference.drain(|_, _| {});
        taps.tracking.drain(|m| {
            self.report.tracking += 1;
            self.latest.target = Some(Vector2::new(m.target[0], m.target[1]));
            if ch.tracking.has_sinks() {
                ch.tracking
                    .log_with_time(&Tracking::from(m), self.clock.at(m.state_ns));
            }
        });
        taps.command.drain(|h, _| {
            self.report.commands += 1;
            self.latest.qp_ran |= h.flags & flags::QP_ACTIVE != 0;
            if ch.latency.has_sinks() {
                ch.latency
                    .log_with_time(&Latency::from(h), self.clock.at(h.stamps.safety_ns));
            }
        });
        taps.trace.drain(|h, p| {
            self.report.traces += 1;
            if let Some(last) = self.last_trace {
                self.report.trace_gaps += h.cycle.saturating_sub(last + 1);
            }
            self.last_trace = Some(h.cycle);
            if ch.margins.has_sinks() {
                let m = Margins::new(h, p, &self.world.limits);
                ch.margins.log_with_time(&m, self.clock.at(h.state_ns));
            }
        });
        taps.state.drain(|h, p| {
            self.report.states += 1;
            if let Some(last) = self.last_state {
                self.report.state_gaps += h.cycle.saturating_sub(last + 1);
            }
            self.last_state = Some(h.cycle);
            done |= h.phase == phase::DONE;
            let n = (h.links as usize).min(p.len() / 2);
            self.latest.state = Some((h.cycle, h.stamps.state_ns));
            self.latest.q.clear();
            self.latest.q.extend_from_slice(&p[..n]);
            let at = self.clock.at(h.stamps.state_ns);
            if ch.state.has_sinks() {
                let tip = self.world.arm_for(n).map_or([f64::NAN; 2], |arm| {
                    let t = arm.tip(&p[..n]);
                    [t.x, t.y]
                });
                ch.state.log_with_time(&ArmState::new(h, p, tip), at);
            }
            if ch.joint_velocity.has_sinks() {
                let v = JointVelocity::new(h, p, &self.world.limits);
                ch.joint_velocity.log_with_time(&v, at);
            }
        });
        done
    }

    /// Draws the arm at its newest state, at most [`SCENE_HZ`] a second of
    /// the stack's clock.
    fn draw(&mut self) {
        let Some((_, state_ns)) = self.latest.state else {
            return;
        };
        // A drawing at least 1/SCENE_HZ of the stack's clock after the last
        // (the first, and the last one at the end, whenever).
        if self.last_scene_ns != 0 && state_ns < self.last_scene_ns + 1_000_000_000 / SCENE_HZ {
            return;
        }
        self.last_scene_ns = state_ns.max(1);
        let Some(arm) = self.world.arm_for(self.latest.q.len()) else {
            return;
        };
        arm.joint_positions_into(&self.latest.q, &mut self.points);
        self.binding.clear();
        for seg in self.points.windows(2) {
            let row = self.world.has_barrier_row(seg[0], seg[1]);
            self.binding.push(row && self.latest.qp_ran);
        }
        self.latest.qp_ran = false;
        let at = stamp(self.clock.at(state_ns));
        let ch = &self.channels;
        if ch.arm.has_sinks() {
            let pose = ArmPose {
                points: &self.points,
                binding: &self.binding,
                target: self.latest.target,
            };
            ch.arm.log_with_time(&arm_scene(&self.world, &pose, at), at);
        }
        if ch.tf.has_sinks() {
            if let Some(&tip) = self.points.last() {
                ch.tf
                    .log_with_time(&transform(TASK_FRAME, "tip", tip, at), at);
            }
            if let Some(target) = self.latest.target {
                let t = transform(TASK_FRAME, "target", target, at);
                ch.tf.log_with_time(&t, at);
            }
        }
        self.report.scenes += 1;
    }

    /// The world (for clients that joined since) and the viewer's counts.
    fn slow(&mut self, clients: u64) {
        let at = stamp(self.clock.at(0));
        let ch = &self.channels;
        if ch.world.has_sinks() {
            ch.world.log_with_time(&world_scene(&self.world, at), at);
        }
        if ch.tf.has_sinks() {
            let root = transform(ROOT_FRAME, TASK_FRAME, Vector2::zeros(), at);
            ch.tf.log_with_time(&root, at);
        }
        if ch.stats.has_sinks() {
            let r = &self.report;
            let stats = ViewerStats {
                states: r.states,
                state_gaps: r.state_gaps,
                trace_gaps: r.trace_gaps,
                scenes: r.scenes,
                clients,
            };
            ch.stats.log_with_time(&stats, at);
        }
    }
}
