//! The recorder's writer thread: it takes the samples the tap thread
//! queued in the spool ([`crate::spool`]), writes each with its derived
//! channels and the scene's drawings into the file, counts gaps in the
//! state and trace cycles, and closes the file once the tap thread's end is
//! dropped. Encoding, drawing and compressing a chunk all happen here, off
//! the thread that empties the taps.

use std::collections::BTreeMap;
use std::thread::JoinHandle;
use std::time::Duration;

use bus::messages::phase;
use bus::observer::WallClock;
use observe::scene::{Drawn, Scene};
use serde::Serialize;

use crate::channels::{
    Channel, CommandJson, ReferenceJson, SetpointJson, StateJson, TraceJson, TrackingJson,
};
use crate::derive::Deriver;
use crate::spool::{Open, SpoolOut};
use crate::writer::{McapSink, RecordError, SinkCounts};

/// How often the writer looks at the spool.
const POLL: Duration = Duration::from_millis(5);

/// What the writer wrote: the file's counts, the messages of the running
/// phase and the gaps.
#[derive(Debug, Default, Serialize)]
pub struct Written {
    #[serde(flatten)]
    pub counts: SinkCounts,
    /// Messages of the running phase per wire topic (warm-up excluded).
    pub running_messages: BTreeMap<&'static str, u64>,
    /// Missing state and trace cycles (a tap overflowed): 0 in a full recording.
    pub state_gaps: u64,
    pub trace_gaps: u64,
}

/// How the writer ended.
#[derive(Debug, Default)]
pub struct Ending {
    pub written: Written,
    /// A message could not be written: the writer stopped there.
    pub write_error: Option<RecordError>,
    /// The file could not be closed.
    pub close_error: Option<RecordError>,
}

/// The file being written, and what it counts on the way.
pub struct Tape {
    sink: McapSink,
    clock: WallClock,
    deriver: Deriver,
    scene: Scene,
    written: Written,
    last_state: Option<u64>,
    last_trace: Option<u64>,
    error: Option<RecordError>,
}

impl Tape {
    pub fn new(sink: McapSink, clock: WallClock, deriver: Deriver, scene: Scene) -> Self {
        Tape {
            sink,
            clock,
            deriver,
            scene,
            written: Written::default(),
            last_state: None,
            last_trace: None,
            error: None,
        }
    }

    /// Starts the writer thread on `spool`.
    ///
    /// # Errors
    /// The OS refused the thread.
    pub fn spawn(self, spool: SpoolOut) -> std::io::Result<JoinHandle<Ending>> {
        std::thread::Builder::new()
            .name("recorder-writer".into())
            .spawn(move || self.write_until_closed(&spool))
    }

    /// Writes what the spool holds every [`POLL`], until the tap thread's
    /// end is dropped or a write fails; then the file is closed.
    fn write_until_closed(mut self, spool: &SpoolOut) -> Ending {
        loop {
            let open = self.drain(spool);
            if self.error.is_some() {
                break;
            }
            if open == Open::Closed {
                // Everything queued before the end was dropped is there now.
                self.drain(spool);
                break;
            }
            std::thread::sleep(POLL);
        }
        self.close()
    }

    fn close(mut self) -> Ending {
        if self.error.is_none() {
            self.finish_scene();
        }
        let mut ending = Ending {
            write_error: self.error.take(),
            ..Ending::default()
        };
        self.written.counts = self.sink.counts.clone();
        match self.sink.finish() {
            Ok(counts) => {
                self.written.counts = counts;
                tracing::info!(bytes = self.written.counts.bytes, "recording closed");
            }
            Err(e) => ending.close_error = Some(e),
        }
        ending.written = self.written;
        ending
    }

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
                .written
                .running_messages
                .entry(channel.topic())
                .or_default() += 1;
        }
    }

    /// Writes everything queued; whether the tap thread's end is still
    /// there. The planner's tracking and the commands go before the states,
    /// as in the live view, so that a drawing has the newest target and QP
    /// activity.
    fn drain(&mut self, spool: &SpoolOut) -> Open {
        spool.setpoint.drain_structs(|m| {
            self.running(Channel::Setpoint, m.run_cycle);
            self.write(
                Channel::Setpoint,
                m.stamps.planner_ns,
                &SetpointJson::new(m),
            );
        });
        spool.reference.drain(|h, p| {
            self.scene.on_reference(h, p);
            self.running(Channel::Reference, h.run_cycle);
            self.write(
                Channel::Reference,
                h.stamps.ik_ns,
                &ReferenceJson::new(h, p),
            );
        });
        spool.tracking.drain_structs(|m| {
            self.scene.on_tracking(m);
            self.write(Channel::Tracking, m.state_ns, &TrackingJson::new(m));
        });
        spool.command.drain(|h, p| {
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
        spool.trace.drain(|h, p| {
            if let Some(last) = self.last_trace {
                self.written.trace_gaps += h.cycle.saturating_sub(last + 1);
            }
            self.last_trace = Some(h.cycle);
            self.running(Channel::Trace, 0);
            self.write(Channel::Trace, h.state_ns, &TraceJson::new(h, p));
            let margins = self.deriver.margins(h, p);
            self.write(Channel::Margins, h.state_ns, &margins);
        });
        spool.state.drain(|h, p| {
            if let Some(last) = self.last_state {
                self.written.state_gaps += h.cycle.saturating_sub(last + 1);
            }
            self.last_state = Some(h.cycle);
            if h.phase != phase::WARMUP {
                self.running(Channel::State, 0);
            }
            let ns = h.stamps.state_ns;
            self.write(Channel::State, ns, &StateJson::new(h, p));
            let velocity = self.deriver.joint_velocity(h, p);
            self.write(Channel::JointVelocity, ns, &velocity);
            let (sink, error) = (&mut self.sink, &mut self.error);
            let mut out = |c: Channel, at: u64, d: Drawn<'_>| write_drawn(sink, error, c, at, d);
            self.scene.on_state(h, p, &self.clock, &mut out);
        })
    }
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
