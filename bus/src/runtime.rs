//! One loop for every process: waiting, signals, silence and the clock check.
//!
//! A stage plugs in its per-wake step ([`Stage::process`]) the way a copper-rs
//! task plugs in `process`; the runtime owns the WaitSet, the wait strategy,
//! SIGINT/SIGTERM, and what happens when the inputs fall silent. Resilience is
//! written here once:
//! - an interrupted wait (EINTR, e.g. the `SIGCONT` after a `SIGSTOP`) is not a
//!   stop: the loop goes on. Treating it as one ended a stalled process with
//!   status 0, and the loop never closed again;
//! - every [`SILENCE`] without input the runtime checks the clock (the stage
//!   is not called: a stage brakes on the clock's states, not on wall time);
//! - a stage that is not the clock stops cleanly once the clock's node
//!   (`arm_sim`) is gone from the namespace, and not while it is merely
//!   stalled, nor before it ever came (a stage may start first). On the half
//!   of a split stack without the clock, the link's node stands for it: the
//!   link exits when the other half has been gone for `link.peer_timeout_s`;
//! - SIGINT/SIGTERM go to [`Stage::terminate`], which may keep the loop
//!   running (the clock brakes the arm to rest before it exits).

use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use iceoryx2::waitset::{WaitSetRunError, WaitSetRunResult};
use serde::Serialize;

use crate::error::BusError;
use crate::namespace::Namespace;
use crate::ports::{Inlet, SliceInlet};
use crate::process::Process;
use crate::timer::PeriodicTimer;
pub use crate::wait::Due;
use crate::wait::{Waiter, Woken};
use config::StackConfig;

/// How long without input before the runtime checks that the clock is alive.
pub const SILENCE: Duration = Duration::from_millis(100);

/// How often the runtime looks for input waiting in a queue, and wakes the
/// stage for it: half the lead (`lead_ms`), within these bounds. iceoryx2 0.10's event can
/// lose a wake for good: a notify that lands while the listener empties its
/// socket leaves the event marked notified with no datagram queued, and
/// every later notify sees "notified" and sends none (a 10 kHz run stopped
/// so, its IK 60 s without a wake while the planner sent). Draining the
/// inputs (their listener's `try_wait`) clears it. Half the lead takes the
/// input up before the lead runs out.
pub const STRANDED_CHECK_MIN: Duration = Duration::from_millis(1);
pub const STRANDED_CHECK_MAX: Duration = Duration::from_millis(10);

/// The stranded-input check's interval for `config` (see [`STRANDED_CHECK_MIN`]).
pub fn stranded_check(config: &StackConfig) -> Duration {
    Duration::from_secs_f64(0.5e-3 * config.lead_ms).clamp(STRANDED_CHECK_MIN, STRANDED_CHECK_MAX)
}

/// Whether the runtime should keep calling the stage.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    Continue,
    Stop,
}

impl Flow {
    fn progression(self) -> CallbackProgression {
        match self {
            Flow::Continue => CallbackProgression::Continue,
            Flow::Stop => CallbackProgression::Stop,
        }
    }
}

/// Why the stage is called.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// An input was notified, or the stranded-input check found one
    /// waiting: drain the inlets.
    Input,
    /// A polling wait saw a sample in a queue, before its notification:
    /// drain the queues ([`crate::ports::SliceInlet::drain_queue`]); the
    /// notification wakes the stage once more later, off the critical path.
    Polled,
    /// The clock's timer fired this many periods since the last tick (only
    /// for a stage run with a timer; at least 1).
    Tick(u64),
    /// A hybrid wait polled for the input [`Stage::due`] announced, for its
    /// whole budget, in vain; it now blocks until the next input.
    PollBudgetSpent,
}

impl Wake {
    /// Drains `inlet` as this wake asks: its queue alone after a poll saw a
    /// sample there ([`Wake::Polled`]), its listener and queue otherwise.
    pub fn drain<H: std::fmt::Debug + iceoryx2::prelude::ZeroCopySend + 'static>(
        self,
        inlet: &SliceInlet<H>,
        each: impl FnMut(&H, &[f64]),
    ) -> usize {
        if self == Wake::Polled {
            inlet.drain_queue(each)
        } else {
            inlet.drain(each)
        }
    }
}

/// A process's per-wake work; inlets and outlets live in the stage.
pub trait Stage {
    /// One wake-up: drain, compute, publish. An error ends the process.
    ///
    /// # Errors
    /// Whatever makes going on wrong (a peer on another config, a bus failure).
    fn process(&mut self, wake: Wake) -> anyhow::Result<Flow>;

    /// SIGINT or SIGTERM arrived. The default stops at once.
    fn terminate(&mut self) -> Flow {
        Flow::Stop
    }

    /// After a wake: when the next input on the sense→act path is due, for a
    /// hybrid wait. The default, [`Due::Idle`], blocks.
    fn due(&self) -> Due {
        Due::Idle
    }

    /// A hybrid wait opened a polling window for the input [`Stage::due`]
    /// announced (`wake_early_us` before it), and that input has not come
    /// yet: prepare for it (loan the output's sample, rehearse the work so
    /// that its code is in the caches). Must not change the values, flags or
    /// headers the stage sends. The default does nothing.
    fn warm(&mut self) {}
}

/// What the runtime itself saw, for the process's report.
#[derive(Debug, Clone, Default, Serialize, PartialEq, Eq)]
pub struct RuntimeReport {
    /// Waits interrupted by a signal (SIGCONT after SIGSTOP, …) and resumed.
    pub interrupted_waits: u64,
    /// Wake-ups with no input for [`SILENCE`].
    pub silent_wakes: u64,
    /// The longest time without any input, ms.
    pub longest_silence_ms: u64,
    /// Checks ([`stranded_check`]) that found input waiting and woke the
    /// stage for it.
    pub check_wakes: u64,
    /// Of those, the checks with no wake since the check before and none for
    /// two periods: a lost notification, or one queued behind a stall of the
    /// process. A wake lost right after another wake is taken up too, but not
    /// counted here.
    pub stranded_inputs: u64,
    /// SIGINT/SIGTERM received.
    pub termination_requests: u64,
    /// The stage stopped because the clock's node was gone.
    pub clock_gone: bool,
    /// What a hybrid wait polled.
    pub polls: crate::wait::PollReport,
}

/// Builder of a [`Runtime`].
pub struct RuntimeBuilder<'a> {
    role: &'static str,
    config: &'a StackConfig,
    watch_clock: bool,
    stage: bool,
}

impl<'a> RuntimeBuilder<'a> {
    /// The runtime of `process`; it watches the clock if
    /// [`Process::watches_clock`].
    pub fn new(process: Process, config: &'a StackConfig) -> Self {
        Self {
            role: process.name(),
            config,
            watch_clock: process.watches_clock(),
            stage: process.is_stage(),
        }
    }

    /// The node whose end means the clock is gone: `arm_sim`, or on a half
    /// of a split stack without it, the link to the half that has it.
    fn clock_node(&self) -> &'static str {
        crate::observer::clock_node(self.config)
    }

    /// # Errors
    /// [`BusError::Node`] if the WaitSet cannot be created.
    pub fn create(self) -> Result<Runtime, BusError> {
        // iceoryx2 installs its SIGINT/SIGTERM handler at its first look
        // for a request (a WaitSet's first wait, or a publisher zeroing its
        // memory): look now, so that a request between here and the first
        // wait (a stage's set-up, a recorder's `--ready`) is handled, not
        // fatal. The look takes the request: `run` acts on it first.
        let early_termination = iceoryx2_bb_posix::signal::SignalHandler::termination_requested();
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
            .create::<ipc::Service>()
            .map_err(|e| BusError::Node {
                role: self.role.to_string(),
                reason: format!("waitset: {e:?}"),
            })?;
        Ok(Runtime {
            role: self.role,
            clock_node: self.clock_node(),
            namespace: Namespace::of(self.config),
            waitset,
            waiter: if self.stage {
                Waiter::new(self.config)
            } else {
                Waiter::blocking(self.config)
            },
            stranded_check: self.stage.then(|| stranded_check(self.config)),
            period: Duration::from_secs_f64(self.config.period_s()),
            watch_clock: self.watch_clock,
            report: RuntimeReport::default(),
            early_termination,
        })
    }
}

/// The loop of one process.
pub struct Runtime {
    role: &'static str,
    /// The node whose end means the clock is gone ([`RuntimeBuilder`]).
    clock_node: &'static str,
    namespace: Namespace,
    waitset: WaitSet<ipc::Service>,
    waiter: Waiter,
    /// The stranded-input check's interval; none for an observer.
    stranded_check: Option<Duration>,
    period: Duration,
    watch_clock: bool,
    report: RuntimeReport,
    /// A termination request came before the loop's first wait.
    early_termination: bool,
}

impl Runtime {
    /// Calls `stage` on every input of `inputs` and every tick of `timer`, and
    /// checks the clock every [`SILENCE`] without input, until the stage
    /// stops, fails, or accepts a termination.
    ///
    /// # Errors
    /// The stage's error, or a WaitSet failure.
    pub fn run<S: Stage>(
        &mut self,
        stage: &mut S,
        inputs: &[&dyn Inlet],
        timer: Option<&PeriodicTimer>,
    ) -> anyhow::Result<RuntimeReport> {
        if std::mem::take(&mut self.early_termination) {
            self.report.termination_requests += 1;
            if stage.terminate() == Flow::Stop {
                return Ok(self.report.clone());
            }
        }
        let ws = &self.waitset;
        let attach_err = |e| anyhow::anyhow!("{}: waitset: {e:?}", self.role);
        let mut guards = Vec::with_capacity(inputs.len());
        for l in inputs {
            guards.push(ws.attach_notification(l.listener()).map_err(attach_err)?);
        }
        // A polling wait looks at the queues without a syscall.
        let ready = || inputs.iter().any(|i| i.has_samples());
        let tick_guard = match timer {
            Some(t) => Some(ws.attach_notification(t).map_err(attach_err)?),
            None => None,
        };
        let silence_guard = ws.attach_interval(SILENCE).map_err(attach_err)?;
        let stranded_guard = match self.stranded_check {
            Some(every) => Some(ws.attach_interval(every).map_err(attach_err)?),
            None => None,
        };
        let mut failure: Option<anyhow::Error> = None;
        let mut watch = InputWatch::new(self.period);
        let clock = ClockWatch {
            role: self.role,
            namespace: self.namespace.clone(),
            node: self.clock_node,
            watched: self.watch_clock,
        };
        let role = self.role;
        let report = &mut self.report;
        let due = std::cell::Cell::new(Due::Idle);
        let stage_ran = std::cell::Cell::new(false);
        loop {
            let result = self.waiter.run(ws, &due, &ready, &stage_ran, |woken| {
                let id = match woken {
                    Woken::Attachment(id) => Some(id),
                    Woken::Polled => None,
                    Woken::PollBudgetSpent => {
                        return step(stage, &due, &stage_ran, &mut failure, Wake::PollBudgetSpent)
                    }
                    Woken::Opened => {
                        stage.warm();
                        return CallbackProgression::Continue;
                    }
                };
                let from = |guard: &WaitSetGuard<'_, '_, ipc::Service>| {
                    id.as_ref().is_some_and(|id| id.has_event_from(guard))
                };
                let wake = if tick_guard.as_ref().is_some_and(from) {
                    let expired = timer.map_or(0, PeriodicTimer::expirations);
                    if expired == 0 {
                        return CallbackProgression::Continue;
                    }
                    Wake::Tick(expired)
                } else if id.is_none() {
                    // A polling wait saw a sample before its notification.
                    watch.input();
                    Wake::Polled
                } else if stranded_guard.as_ref().is_some_and(from) {
                    match watch.stranded_check(ready(), report) {
                        Some(wake) => wake,
                        None => return CallbackProgression::Continue,
                    }
                } else if from(&silence_guard) {
                    // Silence is the runtime's business alone: no stage acts on it.
                    return watch.silence(&clock, report);
                } else {
                    watch.input();
                    Wake::Input
                };
                step(stage, &due, &stage_ran, &mut failure, wake)
            });
            if end_of_wait(result, stage, report, &mut failure, role) {
                break;
            }
        }
        report.polls = self.waiter.polls;
        match failure {
            Some(e) => Err(e),
            None => Ok(report.clone()),
        }
    }

    /// What the runtime saw so far (also after a failed `run`).
    pub fn report(&self) -> &RuntimeReport {
        &self.report
    }
}

/// What the loop knows between wakes: when input last came, whether the
/// clock was seen, and whether input woke it since the last stranded-input
/// check.
struct InputWatch {
    period: Duration,
    last_input: Instant,
    /// Every input starts at the clock, so one proves the clock was there.
    clock_seen: bool,
    woken_since_check: bool,
}

impl InputWatch {
    fn new(period: Duration) -> Self {
        Self {
            period,
            last_input: Instant::now(),
            clock_seen: false,
            woken_since_check: false,
        }
    }

    /// An input woke the loop.
    fn input(&mut self) {
        self.last_input = Instant::now();
        self.clock_seen = true;
        self.woken_since_check = true;
    }

    /// The stranded-input check: an input wake when input waits.
    ///
    /// Waiting input is taken up at every check, even after a wake since the
    /// last one: a wake lost after that wake would otherwise wait two
    /// intervals, the whole lead. A sample whose notify is still to come
    /// (arm_sim notifies its state once the command is back) costs one empty
    /// wake when it comes (`check_wakes` counts them all). Otherwise a notify
    /// follows its send within microseconds: one unannounced for two periods
    /// was lost.
    fn stranded_check(&mut self, ready: bool, report: &mut RuntimeReport) -> Option<Wake> {
        let announced = self.woken_since_check;
        self.woken_since_check = false;
        if !ready {
            return None;
        }
        report.check_wakes += 1;
        report.stranded_inputs +=
            u64::from(!announced && self.last_input.elapsed() >= 2 * self.period);
        self.last_input = Instant::now();
        Some(Wake::Input)
    }

    /// The silence check: counts a silence of [`SILENCE`] or more, and stops
    /// the loop once a clock that was seen is gone.
    fn silence(&mut self, clock: &ClockWatch, report: &mut RuntimeReport) -> CallbackProgression {
        let quiet = self.last_input.elapsed();
        if quiet < SILENCE {
            return CallbackProgression::Continue;
        }
        report.silent_wakes += 1;
        report.longest_silence_ms = report.longest_silence_ms.max(quiet.as_millis() as u64);
        if !clock.watched {
            return CallbackProgression::Continue;
        }
        let alive = clock.namespace.node_alive(clock.node);
        if !self.clock_seen && alive {
            self.clock_seen = true;
        } else if self.clock_seen && !alive {
            tracing::warn!("{}: {} is gone: exiting", clock.role, clock.node);
            report.clock_gone = true;
            return CallbackProgression::Stop;
        }
        CallbackProgression::Continue
    }
}

/// Which node's end means the clock is gone, for a process that watches it.
struct ClockWatch {
    role: &'static str,
    namespace: Namespace,
    node: &'static str,
    watched: bool,
}

/// Counts how one WaitSet run ended; true when the loop ends (a stop, a
/// termination the stage accepts, or a WaitSet failure kept in `failure`).
fn end_of_wait<S: Stage>(
    result: Result<WaitSetRunResult, WaitSetRunError>,
    stage: &mut S,
    report: &mut RuntimeReport,
    failure: &mut Option<anyhow::Error>,
    role: &str,
) -> bool {
    match result {
        Ok(WaitSetRunResult::Interrupt) => {
            report.interrupted_waits += 1;
            false
        }
        Ok(WaitSetRunResult::TerminationRequest) => {
            report.termination_requests += 1;
            stage.terminate() == Flow::Stop
        }
        Ok(WaitSetRunResult::AllEventsHandled) => false,
        Ok(WaitSetRunResult::StopRequest) => true,
        Err(e) => {
            failure.get_or_insert(anyhow::anyhow!("{role}: waitset: {e:?}"));
            true
        }
    }
}

/// One call of the stage: its flow for the WaitSet, its next due for the
/// waiter (and that it ran), its error kept for the caller.
fn step<S: Stage>(
    stage: &mut S,
    due: &std::cell::Cell<Due>,
    stage_ran: &std::cell::Cell<bool>,
    failure: &mut Option<anyhow::Error>,
    wake: Wake,
) -> CallbackProgression {
    let flow = stage.process(wake);
    stage_ran.set(true);
    due.set(stage.due());
    match flow {
        Ok(flow) => flow.progression(),
        Err(e) => {
            *failure = Some(e);
            CallbackProgression::Stop
        }
    }
}
