//! The link's loop: discover every 100 ms, relay on every wake, watch the peer.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context};
use bus::half::LINK_ROLE;
use bus::node::CommonArgs;
use bus::topics::Topic;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use iceoryx2_integrations_zenoh_link_carrier::ZenohCarrier;
use iceoryx2_link::Link;
use iceoryx2_link_tunnel::Tunnel;
use serde::Serialize;
use zenoh::Wait;

use crate::measure::{InboundReport, Measure};

/// How often the tunnel looks for services that appeared or went, on both
/// sides, and the link checks its peer.
pub const DISCOVERY: Duration = Duration::from_millis(100);

#[derive(Debug, clap::Parser)]
#[command(
    name = "polyarm-link",
    about = "Joins this half of a split polyarm stack to the other over Zenoh (started by `polyarm run --only … --link zenoh`)"
)]
pub struct LinkArgs {
    #[command(flatten)]
    pub common: CommonArgs,
}

/// What the link saw, written to `--report` at exit.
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
    pub wakes: u64,
    pub discovery_errors: u64,
    pub propagation_errors: u64,
    pub interrupted_waits: u64,
    /// Why the link stopped.
    pub exit: String,
}

/// Runs the link until SIGTERM/SIGINT, or until the peer has been gone for
/// `link.peer_timeout_s` (an error).
///
/// # Errors
/// A config without a carrier, a Zenoh session that cannot open, a bus
/// failure, or the other half gone.
pub fn run(args: LinkArgs) -> anyhow::Result<()> {
    let config = args.common.load_config(&[])?;
    let half = &config.link;
    if !half.linked() {
        bail!(
            "link.carrier is \"none\": the whole stack runs on this host, there is nothing to link"
        );
    }
    let ns = bus::Namespace::of(&config);
    let crossing = bus::half::crossing(half);
    let inbound: Vec<Topic> = crossing
        .iter()
        .filter(|t| !half.runs(t.publisher_role))
        .copied()
        .collect();
    let mut report = LinkReport {
        roles: half.roles.clone(),
        crossing: crossing.iter().map(|t| ns.service_name(t)).collect(),
        listen: half.listen.clone(),
        connect: half.connect.clone(),
        ..LinkReport::default()
    };
    let result = relay(&config, &crossing, &inbound, &mut report);
    report.exit = match &result {
        Ok(()) => "stopped".into(),
        Err(e) => format!("{e:#}"),
    };
    bus::node::finish(args.common.report.as_deref(), &report, result.err())
}

/// Opens the tunnel over Zenoh for the `crossing` topics and relays until a
/// termination request or a failure; measures what comes `inbound`.
fn relay(
    config: &config::StackConfig,
    crossing: &[Topic],
    inbound: &[Topic],
    report: &mut LinkReport,
) -> anyhow::Result<()> {
    let half = &config.link;
    let ns = &bus::Namespace::of(config);
    // The tunnel counts a service as local only when another node holds a
    // port on it, so the link's taps and listeners live on a node of their own.
    let probe_node = ns.create_node("link-probe")?;
    let ports = bus::open::crossing_ports(&probe_node, ns, crossing)?;
    let node = ns.create_node(LINK_ROLE)?;
    let (session, carrier) = open_carrier(half)?;
    let iceoryx_config = node.config().clone();
    let allowed: Vec<String> = crossing.iter().map(|t| ns.service_name(t)).collect();
    let mut link = Link::new(node, Tunnel::new(carrier, &iceoryx_config))
        .with_filter(move |name: &ServiceName| allowed.iter().any(|a| a == name.as_str()));
    let wake = link
        .listener()
        .map_err(|e| anyhow!("{e:?}"))
        .context("creating the tunnel's wake listener")?;
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
        .create::<ipc::Service>()
        .map_err(|e| anyhow!("waitset: {e:?}"))?;
    let attach = |e| anyhow!("waitset: {e:?}");
    let _wake_guard = waitset.attach_notification(&wake).map_err(attach)?;
    // Wake on what a local publisher sent; what comes from the peer wakes the carrier.
    let mut guards = Vec::new();
    for (topic, listener) in &ports.listeners {
        if half.runs(topic.publisher_role) {
            guards.push(waitset.attach_notification(listener).map_err(attach)?);
        }
    }
    let _interval = waitset.attach_interval(DISCOVERY).map_err(attach)?;

    let mut measure = Measure::new(inbound, half.runs(config::Role::ArmSim));
    let mut last_discovery: Option<Instant> = None;
    let mut peer = PeerWatch::new(config);
    let mut failure: Option<anyhow::Error> = None;
    let ended = loop {
        let result = waitset.wait_and_process(|_| {
            report.wakes += 1;
            // Consume every wake, so that the next one is a new one.
            let _ = wake.try_wait(|_| {});
            for (_, listener) in &ports.listeners {
                let _ = listener.try_wait(|_| {});
            }
            let now = Instant::now();
            if last_discovery.is_none_or(|t| now - t >= DISCOVERY) {
                last_discovery = Some(now);
                if let Err(e) = link.discover() {
                    report.discovery_errors += 1;
                    tracing::warn!("link: discovery failed: {e}");
                }
                let peers = session.info().peers_zid().wait().count();
                if let Err(e) = peer.check(now, peers > 0, config, report) {
                    failure = Some(e);
                    return CallbackProgression::Stop;
                }
            }
            if let Err(e) = link.propagate() {
                report.propagation_errors += 1;
                tracing::warn!("link: propagation failed: {e}");
            }
            measure.drain(&ports);
            CallbackProgression::Continue
        });
        match result {
            Ok(WaitSetRunResult::Interrupt) => report.interrupted_waits += 1,
            Ok(WaitSetRunResult::AllEventsHandled) => {}
            Ok(WaitSetRunResult::TerminationRequest) | Ok(WaitSetRunResult::StopRequest) => {
                break Ok(())
            }
            Err(e) => break Err(anyhow!("waitset: {e:?}")),
        }
    };
    // What is still in flight goes out before the link does (the state that
    // says DONE, the last reference).
    let _ = link.propagate();
    measure.drain(&ports);
    report.inbound = measure.report();
    tracing::info!(
        "link: {} samples carried in, peer losses {}",
        measure.received(),
        report.peer_losses
    );
    match failure {
        Some(e) => Err(e),
        None => ended,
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
