//! What the link measures on the samples it carried in: one-way latency from
//! the sending stage's stamp on the other host to the sample in this host's
//! shared memory, and the longest gap between two arrivals (a dropped link
//! shows here). The stamps are CLOCK_MONOTONIC: a one-way latency is
//! comparable only while both halves share one clock (one machine, as in the
//! tests). The round trip needs no common clock: on the arm's host, a
//! reference (or setpoint) that came back carries the stamp of the state it
//! started from, stamped by this host's arm_sim. The lead must cover it.

use std::collections::BTreeMap;

use bus::open::CrossingPorts;
use bus::stats::{latency_histogram, Histogram, Percentiles};
use bus::topics::Topic;
use serde::Serialize;

/// One topic the link carries in from the other half.
struct Inbound {
    topic: Topic,
    latency: Histogram<u64>,
    /// From this host's state the answer started from (when arm_sim runs here).
    round_trip: Option<Histogram<u64>>,
    received: u64,
    last_ns: u64,
    longest_gap_ns: u64,
}

impl Inbound {
    fn arrived(&mut self, now: u64, sent_ns: u64) {
        self.received += 1;
        if sent_ns > 0 && now >= sent_ns {
            let _ = self.latency.record((now - sent_ns).max(1));
        }
        if self.last_ns > 0 {
            self.longest_gap_ns = self.longest_gap_ns.max(now.saturating_sub(self.last_ns));
        }
        self.last_ns = now;
    }

    fn came_back(&mut self, now: u64, state_ns: u64) {
        if let Some(h) = &mut self.round_trip {
            if state_ns > 0 && now >= state_ns {
                let _ = h.record((now - state_ns).max(1));
            }
        }
    }
}

/// The inbound topic at `path`, if it is one.
fn slot<'a>(inbound: &'a mut [Inbound], path: &str) -> Option<&'a mut Inbound> {
    inbound.iter_mut().find(|i| i.topic.path == path)
}

/// Per inbound topic, what its samples took.
pub struct Measure {
    inbound: Vec<Inbound>,
}

/// One inbound topic in the link's report.
#[derive(Debug, Clone, Serialize)]
pub struct InboundReport {
    /// The stamp the latency runs from.
    pub from_stamp: &'static str,
    pub received: u64,
    pub latency_ns: Percentiles,
    /// On the arm's host, for what the other half answered: from the state
    /// it started from (this host's arm_sim stamp) to its arrival here.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub round_trip_ns: Option<Percentiles>,
    pub longest_gap_ms: f64,
}

impl Measure {
    /// Measures the crossing topics whose publisher runs on the other half;
    /// `clock_here`: arm_sim runs on this half, so answers have a round trip.
    pub fn new(inbound: &[Topic], clock_here: bool) -> Self {
        let answers = |t: &Topic| matches!(t.path, "planner/setpoint" | "ik/reference");
        Self {
            inbound: inbound
                .iter()
                .map(|t| Inbound {
                    topic: *t,
                    latency: latency_histogram(),
                    round_trip: (clock_here && answers(t)).then(latency_histogram),
                    received: 0,
                    last_ns: 0,
                    longest_gap_ns: 0,
                })
                .collect(),
        }
    }

    /// Drains every tap once: a sample of an inbound topic is measured, one
    /// of an outbound topic (this half's own) is dropped, so no queue fills.
    pub fn drain(&mut self, ports: &CrossingPorts) {
        let now = bus::time::now_ns();
        if let Some(tap) = &ports.state {
            let mut i = slot(&mut self.inbound, "arm/state");
            tap.drain(|h, _| i.iter_mut().for_each(|i| i.arrived(now, h.stamps.state_ns)));
        }
        if let Some(tap) = &ports.setpoint {
            let mut i = slot(&mut self.inbound, "planner/setpoint");
            tap.drain(|m| {
                i.iter_mut().for_each(|i| {
                    i.arrived(now, m.stamps.planner_ns);
                    i.came_back(now, m.stamps.state_ns);
                })
            });
        }
        if let Some(tap) = &ports.reference {
            let mut i = slot(&mut self.inbound, "ik/reference");
            tap.drain(|h, _| {
                i.iter_mut().for_each(|i| {
                    i.arrived(now, h.stamps.ik_ns);
                    i.came_back(now, h.stamps.state_ns);
                })
            });
        }
        if let Some(tap) = &ports.command {
            let mut i = slot(&mut self.inbound, "safety/command");
            tap.drain(|h, _| {
                i.iter_mut()
                    .for_each(|i| i.arrived(now, h.stamps.safety_ns))
            });
        }
    }

    /// Samples received on all inbound topics.
    pub fn received(&self) -> u64 {
        self.inbound.iter().map(|i| i.received).sum()
    }

    pub fn report(&self) -> BTreeMap<String, InboundReport> {
        self.inbound
            .iter()
            .map(|i| {
                let from_stamp = match i.topic.path {
                    "arm/state" => "state_ns (arm_sim's publish)",
                    "planner/setpoint" => "planner_ns (the planner's publish)",
                    "ik/reference" => "ik_ns (the IK's publish)",
                    _ => "safety_ns (safety's publish)",
                };
                (
                    i.topic.path.to_string(),
                    InboundReport {
                        from_stamp,
                        received: i.received,
                        latency_ns: Percentiles::of(&i.latency),
                        round_trip_ns: i.round_trip.as_ref().map(Percentiles::of),
                        longest_gap_ms: i.longest_gap_ns as f64 / 1e6,
                    },
                )
            })
            .collect()
    }
}
