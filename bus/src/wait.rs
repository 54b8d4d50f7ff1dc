//! How a process waits for its input. `event` blocks in the WaitSet and costs
//! no CPU while idle, but every input pays the kernel's wake-up. `spin` polls
//! the WaitSet with a zero timeout and yields between polls: the lowest
//! latency, one core per process. `hybrid` uses the cycle being periodic: it
//! blocks until `wake_early_us` before the next input is due (one period
//! after the last), polls for at most `spin_budget_us`, then blocks again. An
//! input that comes while it blocks still wakes it at once.

use std::cell::Cell;
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use iceoryx2::waitset::{WaitSetAttachmentId, WaitSetRunError, WaitSetRunResult};
use serde::{Deserialize, Serialize};

use crate::config::StackConfig;
use crate::timer::PeriodicTimer;

/// The wait strategy of every process of a stack (`node.wait`).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, clap::ValueEnum, Hash,
)]
#[serde(rename_all = "lowercase")]
pub enum WaitStrategy {
    /// Block in the WaitSet.
    #[default]
    Event,
    /// Poll with yield, for machines with a spare core per process.
    Spin,
    /// Block until shortly before the input is due, then poll for a bounded time.
    Hybrid,
}

impl WaitStrategy {
    pub fn name(self) -> &'static str {
        match self {
            WaitStrategy::Event => "event",
            WaitStrategy::Spin => "spin",
            WaitStrategy::Hybrid => "hybrid",
        }
    }
}

/// Runs a WaitSet's callback loop with a [`WaitStrategy`].
pub struct Waiter {
    strategy: WaitStrategy,
    period: Duration,
    wake_early: Duration,
    spin_budget: Duration,
}

type RunResult = Result<WaitSetRunResult, WaitSetRunError>;

impl Waiter {
    pub fn new(config: &StackConfig) -> Self {
        Self {
            strategy: config.node.wait,
            period: Duration::from_secs_f64(config.period_s()),
            // At most 40 % of the period each, so fast rates keep some idle time.
            wake_early: Duration::from_micros(config.node.wake_early_us)
                .min(Duration::from_secs_f64(0.4 * config.period_s())),
            spin_budget: Duration::from_micros(config.node.spin_budget_us)
                .min(Duration::from_secs_f64(0.4 * config.period_s())),
        }
    }

    /// Like `WaitSet::wait_and_process`: until the callback stops or a signal comes.
    ///
    /// # Errors
    /// The WaitSet's own.
    pub fn run<F>(&mut self, ws: &WaitSet<ipc::Service>, mut f: F) -> RunResult
    where
        F: FnMut(WaitSetAttachmentId<ipc::Service>) -> CallbackProgression,
    {
        match self.strategy {
            WaitStrategy::Event => ws.wait_and_process(f),
            WaitStrategy::Spin => loop {
                let got = Cell::new(false);
                let r = ws.wait_and_process_once_with_timeout(
                    |id| {
                        got.set(true);
                        f(id)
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
                Ok(timer) => self.hybrid(ws, &timer, f),
                Err(e) => {
                    tracing::warn!("hybrid wait needs a timerfd ({e}): waiting on events instead");
                    ws.wait_and_process(f)
                }
            },
        }
    }

    /// Blocks (inputs still wake it) until `wake_early` before one period after
    /// the first input of the last cycle, on a timerfd: the WaitSet's own
    /// timeouts are whole milliseconds. Then polls for `spin_budget`, handling
    /// every input that comes in that window, and blocks again.
    fn hybrid<F>(
        &mut self,
        ws: &WaitSet<ipc::Service>,
        timer: &PeriodicTimer,
        mut f: F,
    ) -> RunResult
    where
        F: FnMut(WaitSetAttachmentId<ipc::Service>) -> CallbackProgression,
    {
        let Ok(guard) = ws.attach_notification(timer) else {
            tracing::warn!("hybrid wait cannot attach its timer: waiting on events instead");
            return ws.wait_and_process(f);
        };
        let (period, early, budget) = (self.period, self.wake_early, self.spin_budget);
        // The first input of a cycle anchors the next wake; inputs within half a
        // period of it (safety's reference after the state) belong to the same cycle.
        let anchor: Cell<Option<Instant>> = Cell::new(None);
        let last_input: Cell<Option<Instant>> = Cell::new(None);
        let fired = Cell::new(false);
        let mut handle = |id: WaitSetAttachmentId<ipc::Service>| {
            if id.has_event_from(&guard) {
                timer.expirations();
                fired.set(true);
                return CallbackProgression::Continue;
            }
            let now = Instant::now();
            last_input.set(Some(now));
            if anchor
                .get()
                .is_none_or(|a| now.duration_since(a) > period / 2)
            {
                anchor.set(Some(now));
            }
            f(id)
        };
        loop {
            if let Some(a) = anchor.get() {
                let wake = a + period - early.min(period);
                let now = Instant::now();
                if wake > now {
                    let _ = timer.fire_in(wake - now);
                } else {
                    fired.set(true);
                }
            }
            if !fired.get() {
                let r = ws.wait_and_process_once(&mut handle)?;
                if r != WaitSetRunResult::AllEventsHandled {
                    return Ok(r);
                }
            }
            if fired.replace(false) {
                let before = anchor.get();
                let spin_end = Instant::now() + budget;
                while Instant::now() < spin_end {
                    let r = ws.wait_and_process_once_with_timeout(&mut handle, Duration::ZERO)?;
                    if r != WaitSetRunResult::AllEventsHandled {
                        return Ok(r);
                    }
                    // Yield, not spin_loop: on 2 cores four pollers would
                    // otherwise hold the CPUs the stage with work needs.
                    std::thread::yield_now();
                }
                // No input in the window: keep the schedule one period on, and
                // after ten quiet periods block until an input comes.
                if anchor.get() == before {
                    anchor.set(before.map(|a| a + period));
                }
                if last_input.get().is_none_or(|t| t.elapsed() > 10 * period) {
                    anchor.set(None);
                }
            }
        }
    }
}
