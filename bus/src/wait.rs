//! How a process waits for its input. `event` blocks in the WaitSet and costs
//! no CPU while idle, but every input pays the kernel's wake-up (30–40 µs on
//! the VM this was built on). `spin` polls the WaitSet with a zero timeout and
//! yields between polls: the lowest latency, one core per process. `hybrid`
//! polls only where an input is about to come, as the stage says after each
//! wake ([`Due`]): `arm_sim` between publishing a state and receiving its
//! command, `safety` from `wake_early_us` before the next state is due. The
//! planner and the IK, off the sense→act path once they work ahead, block.
//! An input that comes while a process blocks still wakes it at once. When a
//! polling window opens before its input, the stage may warm its caches for
//! it ([`crate::runtime::Stage::warm`]).

use std::cell::Cell;
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use iceoryx2::waitset::{WaitSetAttachmentId, WaitSetRunError, WaitSetRunResult};

use crate::timer::PeriodicTimer;
use config::{StackConfig, WaitStrategy};

/// When a stage expects its next input on the sense→act path, for a hybrid
/// wait. Told by the stage after each wake; the other strategies ignore it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Due {
    /// Nothing soon: block until an input comes.
    #[default]
    Idle,
    /// Any moment (an answer is in flight): poll for up to `spin_budget_us`.
    Now,
    /// At this time (the next state of a periodic clock): block until
    /// `wake_early_us` before it, then poll until `spin_budget_us` after it.
    /// A stage fixes it once per input, so that polling ends when it changes.
    At(Instant),
}

/// How long before its input is due a hybrid wait starts to poll:
/// `node.wake_early_us`, capped as [`capped_by_period`] says.
pub fn wake_early(config: &StackConfig) -> Duration {
    capped_by_period(config.node.wake_early_us, config)
}

/// `us` microseconds, at most 40 % of the period: the cap of both the
/// polling lead and the spin budget, so that fast rates keep some idle time.
fn capped_by_period(us: u64, config: &StackConfig) -> Duration {
    Duration::from_micros(us).min(Duration::from_secs_f64(0.4 * config.period_s()))
}

/// Why a waiter calls back.
pub enum Woken {
    /// An attachment of the WaitSet fired.
    Attachment(WaitSetAttachmentId<ipc::Service>),
    /// A polling wait saw `ready()` before any notification.
    Polled,
    /// A polling window's budget ran out before the stage's `due` changed.
    PollBudgetSpent,
    /// A polling window opened, before its first poll, and no input is
    /// waiting yet.
    Opened,
}

/// What a hybrid wait did, for the process's report.
#[derive(Debug, Clone, Copy, Default, serde::Serialize, PartialEq, Eq)]
pub struct PollReport {
    /// Polling windows opened, and those whose budget ran out before the
    /// stage got what it waited for (it then blocked until the next input).
    pub windows: u64,
    pub windows_spent: u64,
    /// Time spent polling, µs.
    pub polled_us: u64,
}

/// Runs a WaitSet's callback loop with a [`WaitStrategy`].
pub struct Waiter {
    pub polls: PollReport,
    strategy: WaitStrategy,
    wake_early: Duration,
    spin_budget: Duration,
}

type RunResult = Result<WaitSetRunResult, WaitSetRunError>;

impl Waiter {
    pub fn new(config: &StackConfig) -> Self {
        Self {
            polls: PollReport::default(),
            strategy: config.node.wait,
            wake_early: wake_early(config),
            spin_budget: capped_by_period(config.node.spin_budget_us, config),
        }
    }

    /// A waiter that never polls ([`WaitStrategy::Event`]) whatever the
    /// config says: an observer's, which must not hold a core.
    pub fn blocking(config: &StackConfig) -> Self {
        Self {
            strategy: WaitStrategy::Event,
            ..Self::new(config)
        }
    }

    /// Like `WaitSet::wait_and_process`: until the callback stops or a signal
    /// comes. The callback keeps `due` up to date for a hybrid wait. `f` gets
    /// the attachment that fired, [`Woken::Polled`] when a polling wait saw
    /// `ready()` before any notification, [`Woken::PollBudgetSpent`] when a polling
    /// window ran out, [`Woken::Opened`] when one opened before its input.
    /// The callback sets `stage_ran` when it called the stage: only that
    /// reopens a polling window whose budget ran out (a timer of the runtime
    /// alone does not).
    ///
    /// # Errors
    /// The WaitSet's own.
    pub fn run<F>(
        &mut self,
        ws: &WaitSet<ipc::Service>,
        due: &Cell<Due>,
        ready: &dyn Fn() -> bool,
        stage_ran: &Cell<bool>,
        mut f: F,
    ) -> RunResult
    where
        F: FnMut(Woken) -> CallbackProgression,
    {
        match self.strategy {
            WaitStrategy::Event => ws.wait_and_process(|id| f(Woken::Attachment(id))),
            WaitStrategy::Spin => loop {
                let got = Cell::new(false);
                let r = ws.wait_and_process_once_with_timeout(
                    |id| {
                        got.set(true);
                        f(Woken::Attachment(id))
                    },
                    Duration::ZERO,
                )?;
                if r != WaitSetRunResult::AllEventsHandled {
                    return Ok(r);
                }
                if !got.get() {
                    std::thread::yield_now();
                }
            },
            WaitStrategy::Hybrid => match PeriodicTimer::disarmed() {
                Ok(timer) => self.hybrid(ws, &timer, due, ready, stage_ran, f),
                Err(e) => {
                    tracing::warn!("hybrid wait needs a timerfd ({e}): waiting on events instead");
                    ws.wait_and_process(|id| f(Woken::Attachment(id)))
                }
            },
        }
    }

    /// Blocks until the stage's [`Due`] says an input is near: at once for
    /// [`Due::Now`], or `wake_early` before [`Due::At`] on a timerfd (the
    /// WaitSet's own timeouts are whole milliseconds). Then polls until the
    /// stage's `due` changes (it got what it waited for) or until
    /// `spin_budget` after the due time; after that it blocks until an input
    /// comes.
    fn hybrid<F>(
        &mut self,
        ws: &WaitSet<ipc::Service>,
        timer: &PeriodicTimer,
        due: &Cell<Due>,
        ready: &dyn Fn() -> bool,
        stage_ran: &Cell<bool>,
        mut f: F,
    ) -> RunResult
    where
        F: FnMut(Woken) -> CallbackProgression,
    {
        let Ok(guard) = ws.attach_notification(timer) else {
            tracing::warn!("hybrid wait cannot attach its timer: waiting on events instead");
            return ws.wait_and_process(|id| f(Woken::Attachment(id)));
        };
        let (early, budget) = (self.wake_early, self.spin_budget);
        let mut handle = |w: Woken| {
            if matches!(&w, Woken::Attachment(id) if id.has_event_from(&guard)) {
                timer.expirations();
                return CallbackProgression::Continue;
            }
            f(w)
        };
        // The due whose polling budget ran out: block until the next input.
        let mut spent: Option<Due> = None;
        loop {
            let d = due.get();
            let now = Instant::now();
            let poll_from = match d {
                _ if spent == Some(d) => None,
                Due::Idle => None,
                Due::Now => Some(now),
                Due::At(t) => Some(t.checked_sub(early).unwrap_or(t)),
            };
            if poll_from.is_none_or(|from| from > now) {
                if let Some(from) = poll_from {
                    let _ = timer.fire_in(from - now);
                }
                let r = ws.wait_and_process_once(|id| handle(Woken::Attachment(id)))?;
                if r != WaitSetRunResult::AllEventsHandled {
                    return Ok(r);
                }
                // Only a call of the stage (an input, a tick) ends the block.
                if stage_ran.replace(false) {
                    spent = None;
                }
                continue;
            }
            spent = None;
            self.polls.windows += 1;
            // Warm only while the input has not come: a late window (the
            // timerfd fires 20–60 µs late on some VMs) goes straight to it.
            if !ready() && handle(Woken::Opened) == CallbackProgression::Stop {
                return Ok(WaitSetRunResult::StopRequest);
            }
            let opened = Instant::now();
            // Until `spin_budget` after the due time (after now for `Now`).
            let end = match d {
                Due::At(t) => t.max(now),
                _ => now,
            } + budget;
            match self.poll_window(ws, due, d, end, ready, stage_ran, &mut handle)? {
                WindowEnd::Return(r) => return Ok(r),
                WindowEnd::PollBudgetSpent => spent = Some(d),
                WindowEnd::Served => {}
            }
            self.polls.polled_us += opened.elapsed().as_micros() as u64;
        }
    }

    /// One polling window for due `d`, until `end`: polls the queues without a
    /// syscall and the WaitSet every [`WAITSET_CHECK`], and yields the CPU
    /// every [`YIELD_EVERY`].
    #[allow(clippy::too_many_arguments)]
    fn poll_window<H>(
        &mut self,
        ws: &WaitSet<ipc::Service>,
        due: &Cell<Due>,
        d: Due,
        end: Instant,
        ready: &dyn Fn() -> bool,
        stage_ran: &Cell<bool>,
        handle: &mut H,
    ) -> Result<WindowEnd, WaitSetRunError>
    where
        H: FnMut(Woken) -> CallbackProgression,
    {
        let mut next_check = Instant::now();
        let mut next_yield = next_check;
        loop {
            // The queue, without a syscall: a sample is there before its
            // notification, which costs the publisher one syscall per listener.
            if ready() && handle(Woken::Polled) == CallbackProgression::Stop {
                return Ok(WindowEnd::Return(WaitSetRunResult::StopRequest));
            }
            let now = Instant::now();
            if now >= next_check || due.get() != d {
                // The WaitSet now and then: signals, timers, drained notifications.
                let r = ws.wait_and_process_once_with_timeout(
                    |id| handle(Woken::Attachment(id)),
                    Duration::ZERO,
                )?;
                if r != WaitSetRunResult::AllEventsHandled {
                    return Ok(WindowEnd::Return(r));
                }
                next_check = now + WAITSET_CHECK;
            }
            if due.get() != d {
                return Ok(WindowEnd::Served);
            }
            if now >= end {
                self.polls.windows_spent += 1;
                if handle(Woken::PollBudgetSpent) == CallbackProgression::Stop {
                    return Ok(WindowEnd::Return(WaitSetRunResult::StopRequest));
                }
                // The stage's answer to its spent budget does not reopen it.
                stage_ran.set(false);
                return Ok(WindowEnd::PollBudgetSpent);
            }
            // Yield now and then (every 20 µs): a process woken on this
            // CPU (arm_sim on its timer) would otherwise wait for this
            // one's time slice to end, which is milliseconds. Yielding at
            // every poll costs a syscall each, which a sample then waits out.
            if now >= next_yield {
                std::thread::yield_now();
                next_yield = now + YIELD_EVERY;
            } else {
                std::hint::spin_loop();
            }
        }
    }
}

/// How a polling window ended.
enum WindowEnd {
    /// The stage's due changed: it got what it waited for.
    Served,
    /// Its budget ran out before that.
    PollBudgetSpent,
    /// The WaitSet or the stage ends the run.
    Return(WaitSetRunResult),
}

/// How often a polling wait yields the CPU.
const YIELD_EVERY: Duration = Duration::from_micros(20);

/// How often a polling wait also asks the WaitSet (signals, timer, events).
const WAITSET_CHECK: Duration = Duration::from_micros(20);
