//! The link's process, on [`bus::node::run_node`]: the iceoryx2 tunnel over
//! Zenoh for the crossing topics. It relays on every wake (a local
//! publisher's notify on a crossing topic, or the tunnel's own wake for what
//! came from the other half), and discovers and checks the peer on a 100 ms
//! tick.

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context};
use bus::node::{run_node, CommonArgs, NodeProgram, Process, Wiring};
use bus::open::CrossingPorts;
use bus::ports::Inlet;
use bus::runtime::{Flow, Stage, Wake};
use bus::timer::PeriodicTimer;
use bus::topics::Topic;
use bus::Namespace;
use config::StackConfig;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use iceoryx2::service::local_threadsafe;
use iceoryx2_integrations_zenoh_link_carrier::ZenohCarrier;
use iceoryx2_link::Link;
use iceoryx2_link_tunnel::Tunnel;
use serde::Serialize;
use zenoh::Wait;

use crate::measure::{InboundReport, Measure};

/// How often the tunnel looks for services that appeared or went, on both
/// sides, and the link checks its peer.
pub const DISCOVERY: Duration = Duration::from_millis(100);

/// The node of the link's taps and listeners (see [`LinkProgram::open`]).
const PROBE_NODE: &str = "link-probe";
/// The node the tunnel owns (`iceoryx2_link::Link` takes it by value).
const TUNNEL_NODE: &str = "link-tunnel";

#[derive(Debug, clap::Parser)]
#[command(
    name = "polyarm-link",
    about = "Joins this half of a split polyarm stack to the other over Zenoh (started by `polyarm run --only … --link zenoh`)"
)]
pub struct LinkArgs {
    #[command(flatten)]
    pub common: CommonArgs,
}

/// What the link saw, written to `--report` at exit (in the envelope: the
/// waits a signal interrupted are `runtime.interrupted_waits`).
#[derive(Debug, Default, Serialize)]
pub struct LinkReport {
    pub roles: Vec<config::Role>,
    /// Service names the link carries, both ways (the allowlist).
    pub crossing: Vec<String>,
    pub listen: Vec<String>,
    pub connect: Vec<String>,
    /// Seconds from start until the other half's Zenoh peer connected.
    pub peer_connected_after_s: Option<f64>,
    /// Times the peer went away (and, but for the last, came back).
    pub peer_losses: u64,
    /// Per topic carried in: count, latency, longest gap between arrivals.
    pub inbound: BTreeMap<String, InboundReport>,
    /// Wake-ups of the loop: a local notify, the tunnel's wake, a tick.
    pub wakes: u64,
    pub discovery_errors: u64,
    pub propagation_errors: u64,
    /// Why the link stopped: "stopped", or the error that ended it.
    pub exit: String,
}

/// Runs the link until SIGTERM/SIGINT, or until the peer has been gone for
/// `link.peer_timeout_s` (an error).
///
/// # Errors
/// A config without a carrier, a Zenoh session that cannot open, a bus
/// failure, or the other half gone.
pub fn run(args: LinkArgs) -> anyhow::Result<()> {
    run_node(&args.common, &[], LinkProgram::new)
}

/// The tunnel, on this half's iceoryx2 side and the Zenoh carrier.
type TunnelLink = Link<ipc::Service, Tunnel<ZenohCarrier>>;

/// The link of a half, as its configuration sets it up.
pub struct LinkProgram {
    config: StackConfig,
    crossing: Vec<Topic>,
    /// The crossing topics published on the other half: measured here.
    inbound: Vec<Topic>,
}

impl LinkProgram {
    fn new(config: &StackConfig) -> anyhow::Result<Self> {
        let half = &config.link;
        if !half.linked() {
            bail!(
                "link.carrier is \"none\": the whole stack runs on this host, there is nothing to link"
            );
        }
        let crossing = bus::split::crossing(half);
        let inbound = crossing
            .iter()
            .filter(|t| !half.runs(t.publisher_role))
            .copied()
            .collect();
        Ok(Self {
            config: config.clone(),
            crossing,
            inbound,
        })
    }
}

/// The link's ports, in the order they close: the tunnel's wake, the
/// tunnel (with its node), the Zenoh session, the tick, the taps, their node.
pub struct LinkPorts {
    /// Signalled by the carrier when something came from the other half.
    wake: Listener<local_threadsafe::Service>,
    link: RefCell<TunnelLink>,
    session: zenoh::Session,
    tick: PeriodicTimer,
    taps: CrossingPorts,
    /// Of `taps.listeners`, the topics this half publishes: their notify
    /// wakes the link (what comes from the peer wakes the carrier).
    outbound: Vec<usize>,
    _probe_node: Node<ipc::Service>,
}

impl NodeProgram for LinkProgram {
    const PROCESS: Process = Process::Link;
    type Ports = LinkPorts;
    type Stage<'p> = LinkStage<'p>;
    type Report = LinkReport;

    /// Three nodes: `node` is the process's `link` (run_node's, without
    /// ports), whose presence stands for the clock on the half without
    /// arm_sim; the tunnel owns `link-tunnel` (it takes its node by value,
    /// and an iceoryx2 node cannot be shared); and the taps and listeners
    /// live on `link-probe`, because the tunnel counts a service as local
    /// only when another node holds a port on it.
    fn open(&self, _node: &Node<ipc::Service>, ns: &Namespace) -> anyhow::Result<LinkPorts> {
        let half = &self.config.link;
        let probe_node = ns.create_node(PROBE_NODE)?;
        let taps = bus::open::crossing_ports(&probe_node, ns, &self.crossing)?;
        let node = ns.create_node(TUNNEL_NODE)?;
        let (session, carrier) = open_carrier(half)?;
        let iceoryx_config = node.config().clone();
        let allowed: Vec<String> = self.crossing.iter().map(|t| ns.service_name(t)).collect();
        let mut link = Link::new(node, Tunnel::new(carrier, &iceoryx_config))
            .with_filter(move |name: &ServiceName| allowed.iter().any(|a| a == name.as_str()));
        let wake = link
            .listener()
            .map_err(|e| anyhow!("{e:?}"))
            .context("creating the tunnel's wake listener")?;
        let outbound = (taps.listeners.iter().enumerate())
            .filter(|(_, (topic, _))| half.runs(topic.publisher_role))
            .map(|(i, _)| i)
            .collect();
        Ok(LinkPorts {
            wake,
            link: RefCell::new(link),
            session,
            tick: PeriodicTimer::new(DISCOVERY).context("the link's discovery timer")?,
            taps,
            outbound,
            _probe_node: probe_node,
        })
    }

    fn wiring(ports: &LinkPorts) -> Wiring<'_> {
        let mut inputs: Vec<&dyn Inlet> = vec![&ports.wake];
        for &i in &ports.outbound {
            inputs.push(&ports.taps.listeners[i].1);
        }
        Wiring {
            inputs,
            timer: Some(&ports.tick),
        }
    }

    fn stage<'p>(self, ports: &'p LinkPorts, config: &StackConfig) -> anyhow::Result<LinkStage<'p>>
    where
        Self: 'p,
    {
        let half = &config.link;
        let ns = Namespace::of(config);
        let report = LinkReport {
            roles: half.roles.clone(),
            crossing: self.crossing.iter().map(|t| ns.service_name(t)).collect(),
            listen: half.listen.clone(),
            connect: half.connect.clone(),
            exit: "stopped".into(),
            ..LinkReport::default()
        };
        Ok(LinkStage {
            ports,
            measure: Measure::new(&self.inbound, half.runs(config::Role::ArmSim)),
            peer: PeerWatch::new(config),
            discovered: false,
            config: self.config,
            report,
        })
    }

    /// What is still in flight goes out before the link does (the state
    /// that says DONE, the last reference).
    fn report(stage: LinkStage<'_>) -> LinkReport {
        let LinkStage {
            ports,
            mut measure,
            mut report,
            ..
        } = stage;
        let _ = ports.link.borrow_mut().propagate();
        measure.drain(&ports.taps);
        report.inbound = measure.report();
        tracing::info!(
            "link: {} samples carried in, peer losses {}",
            measure.received(),
            report.peer_losses
        );
        report
    }
}

/// The link's loop: on every wake relay and measure; on a tick (and the
/// first wake) also discover and check the peer.
pub struct LinkStage<'p> {
    ports: &'p LinkPorts,
    measure: Measure,
    peer: PeerWatch,
    discovered: bool,
    config: StackConfig,
    report: LinkReport,
}

impl Stage for LinkStage<'_> {
    fn process(&mut self, wake: Wake) -> anyhow::Result<Flow> {
        let ports = self.ports;
        self.report.wakes += 1;
        // Consume every wake, so that the next one is a new one.
        let _ = ports.wake.try_wait(|_| {});
        for (_, listener) in &ports.taps.listeners {
            let _ = listener.try_wait(|_| {});
        }
        let mut link = ports.link.borrow_mut();
        if matches!(wake, Wake::Tick(_)) || !self.discovered {
            self.discovered = true;
            if let Err(e) = link.discover() {
                self.report.discovery_errors += 1;
                tracing::warn!("link: discovery failed: {e}");
            }
            let peers = ports.session.info().peers_zid().wait().count();
            let checked =
                self.peer
                    .check(Instant::now(), peers > 0, &self.config, &mut self.report);
            if let Err(e) = checked {
                self.report.exit = format!("{e:#}");
                return Err(e);
            }
        }
        if let Err(e) = link.propagate() {
            self.report.propagation_errors += 1;
            tracing::warn!("link: propagation failed: {e}");
        }
        self.measure.drain(&ports.taps);
        Ok(Flow::Continue)
    }
}

/// The Zenoh session of this half (as `link` configures it) and the tunnel's
/// carrier on it.
fn open_carrier(half: &config::LinkConfig) -> anyhow::Result<(zenoh::Session, ZenohCarrier)> {
    let session = zenoh::open(crate::zenoh_config::zenoh_config(half)?)
        .wait()
        .map_err(|e| anyhow!("{e}"))
        .context("opening the Zenoh session")?;
    let carrier = ZenohCarrier::open(session.clone())
        .map_err(|e| anyhow!("{e}"))
        .context("creating the Zenoh carrier")?;
    Ok((session, carrier))
}

/// Whether the other half's Zenoh peer is there, checked at each discovery.
struct PeerWatch {
    started: Instant,
    startup: Duration,
    peer_timeout: Duration,
    /// When the peer first connected.
    since: Option<Instant>,
    /// While the peer is gone: since when.
    gone_since: Option<Instant>,
}

impl PeerWatch {
    fn new(config: &config::StackConfig) -> Self {
        PeerWatch {
            started: Instant::now(),
            startup: Duration::from_secs_f64(config.startup_timeout_s),
            peer_timeout: Duration::from_secs_f64(config.link.peer_timeout_s),
            since: None,
            gone_since: None,
        }
    }

    /// Books whether the peer is `connected` at `now`; an error once it has
    /// been gone for `link.peer_timeout_s`, or has not come within
    /// `startup_timeout_s`.
    fn check(
        &mut self,
        now: Instant,
        connected: bool,
        config: &config::StackConfig,
        report: &mut LinkReport,
    ) -> anyhow::Result<()> {
        let half = &config.link;
        match (connected, self.since) {
            (true, None) => {
                self.since = Some(now);
                report.peer_connected_after_s = Some(self.started.elapsed().as_secs_f64());
                tracing::info!("link: the other half connected");
            }
            (true, Some(_)) => {
                if self.gone_since.take().is_some() {
                    tracing::info!("link: the other half is back");
                }
            }
            (false, Some(_)) => {
                let gone = *self.gone_since.get_or_insert_with(|| {
                    report.peer_losses += 1;
                    tracing::warn!("link: the other half is gone");
                    now
                });
                if now - gone > self.peer_timeout {
                    bail!(
                        "the other half has been gone for {:.1} s (link.peer_timeout_s)",
                        half.peer_timeout_s
                    );
                }
            }
            (false, None) if now - self.started > self.startup => {
                bail!(
                    "the other half did not connect within {:.0} s (startup_timeout_s) at {}",
                    config.startup_timeout_s,
                    half.listen
                        .iter()
                        .chain(&half.connect)
                        .cloned()
                        .collect::<Vec<_>>()
                        .join(", ")
                );
            }
            (false, None) => {}
        }
        Ok(())
    }
}
