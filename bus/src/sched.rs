//! How the processes are scheduled: SCHED_FIFO and a CPU each where the
//! machine permits it (`node.realtime`, `auto` by default), else the normal
//! scheduler for every stage. The priorities follow the sense→act path:
//! arm_sim 90, safety 85 (it shares its CPU with the planner, and FIFO never
//! preempts an equal priority), planner and IK 80. No stage ever runs as SCHED_IDLE: the arm waits
//! on all four, the planner and the IK through the lead. An observer (the
//! recorder) stays below every stage: on the normal scheduler beside
//! SCHED_FIFO stages, as SCHED_IDLE beside normal ones ([`apply_observer`]).
//!
//! The guard against a runaway real-time spinner is both: every spin of the
//! default `hybrid` wait is bounded (`node.wake_early_us` and
//! `node.spin_budget_us`, each at most 40 % of the period, then it blocks),
//! `auto` never chooses SCHED_FIFO for the unbounded `spin` wait, and the
//! kernel's RT throttling (`kernel.sched_rt_runtime_us`) is read at start and
//! named in the line that says what was chosen.

use serde::Serialize;

use config::WaitStrategy;
use config::{RealtimeMode, StackConfig};

/// The highest SCHED_FIFO priority a process of the stack asks for (arm_sim).
pub const TOP_PRIORITY: i32 = 90;

/// What [`apply_realtime`] was granted, for the process's report.
#[derive(Debug, Clone, Default, Serialize, PartialEq, Eq)]
pub struct Realtime {
    /// CPU the process was pinned to.
    pub cpu: Option<usize>,
    /// SCHED_FIFO priority granted.
    pub fifo_priority: Option<i32>,
    /// Why something was refused (e.g. EPERM without CAP_SYS_NICE).
    pub refused: Vec<String>,
    /// Ran as SCHED_IDLE (an observer: [`apply_idle`]).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub sched_idle: bool,
    /// The niceness set where SCHED_IDLE was refused.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub niceness: Option<i32>,
    /// An observer left on the normal scheduler because the stages run
    /// SCHED_FIFO ([`apply_observer`]).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub below_fifo_stages: bool,
}

/// Niceness where SCHED_IDLE is refused: below every stage of the stack.
pub const OBSERVER_NICE: i32 = 19;

/// For an observer (the recorder): SCHED_IDLE, or nice
/// [`OBSERVER_NICE`] where that is refused, so that a stage that wakes
/// preempts it at once.
pub fn apply_idle() -> Realtime {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: changes this process's own scheduling policy, with a valid param.
    let sched_idle = unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) } == 0;
    // SAFETY: setpriority changes this process's own niceness only.
    let niced =
        !sched_idle && unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, OBSERVER_NICE) } == 0;
    Realtime {
        sched_idle,
        niceness: niced.then_some(OBSERVER_NICE),
        ..Realtime::default()
    }
}

/// For an observer (the recorder): below every stage, and through when the
/// machine is busy. Where the stages run SCHED_FIFO (`node.realtime` and
/// this machine permit it), the normal scheduler: any stage that wakes
/// preempts it at once, and it shares the rest fairly with other work (as
/// SCHED_IDLE, two busy loops beside the stack starved it of most of a run).
/// Where the stages run on the normal scheduler themselves, [`apply_idle`].
pub fn apply_observer(config: &StackConfig) -> Realtime {
    if realtime_wanted(config) && fifo_permitted(TOP_PRIORITY).is_ok() {
        Realtime {
            below_fifo_stages: true,
            ..Realtime::default()
        }
    } else {
        apply_idle()
    }
}

/// Whether the stages ask for SCHED_FIFO under `config.node.realtime`.
fn realtime_wanted(config: &StackConfig) -> bool {
    match config.node.realtime {
        RealtimeMode::On => true,
        RealtimeMode::Off => false,
        RealtimeMode::Auto => realtime_choice(config).realtime,
    }
}

/// The scheduling a configuration gets on this machine, and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RealtimeChoice {
    pub realtime: bool,
    /// One line for the user: what was chosen, why, and what to change.
    pub line: String,
}

/// Whether this user may run SCHED_FIFO at `priority`: asked on a
/// short-lived thread, which then exits (its policy goes with it).
///
/// # Errors
/// The OS's refusal, as text.
pub fn fifo_permitted(priority: i32) -> Result<(), String> {
    std::thread::Builder::new()
        .name("fifo-probe".into())
        .spawn(move || {
            let param = libc::sched_param {
                sched_priority: priority,
            };
            // SAFETY: a plain syscall on the calling thread with a valid param.
            if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0 {
                Ok(())
            } else {
                Err(std::io::Error::last_os_error().to_string())
            }
        })
        .map_err(|e| format!("no probe thread: {e}"))?
        .join()
        .unwrap_or_else(|_| Err("the probe thread failed".into()))
}

/// The kernel's RT throttling: (runtime, period) in µs; runtime −1: off.
pub fn rt_throttling() -> Option<(i64, i64)> {
    let read = |name: &str| -> Option<i64> {
        std::fs::read_to_string(format!("/proc/sys/kernel/{name}"))
            .ok()?
            .trim()
            .parse()
            .ok()
    };
    Some((read("sched_rt_runtime_us")?, read("sched_rt_period_us")?))
}

fn throttling_text() -> String {
    match rt_throttling() {
        Some((-1, _)) => "kernel RT throttling is off (sched_rt_runtime_us = -1)".into(),
        Some((run, period)) => format!(
            "kernel RT throttling leaves {:.0} % of each {} ms to other work",
            100.0 * (1.0 - run as f64 / period as f64),
            period / 1000
        ),
        None => "kernel RT throttling unknown".into(),
    }
}

/// What `config.node.realtime` comes to here. `auto` takes SCHED_FIFO when
/// [`fifo_permitted`] at [`TOP_PRIORITY`] and the wait strategy's spins are
/// bounded.
pub fn realtime_choice(config: &StackConfig) -> RealtimeChoice {
    let realtime_line = |how: &str| {
        format!(
            "SCHED_FIFO, each process pinned to a CPU ({how}; spins bounded by node.spin_budget_us; {})",
            throttling_text()
        )
    };
    match config.node.realtime {
        RealtimeMode::Off => RealtimeChoice {
            realtime: false,
            line: "the normal scheduler (node.realtime = false)".into(),
        },
        RealtimeMode::On if config.node.wait == WaitStrategy::Spin => RealtimeChoice {
            realtime: true,
            line: format!(
                "SCHED_FIFO, each process pinned to a CPU (node.realtime = true) with node.wait = \
                 spin, which polls without bound: only the kernel's RT throttling keeps other \
                 work alive ({})",
                throttling_text()
            ),
        },
        RealtimeMode::On => RealtimeChoice {
            realtime: true,
            line: realtime_line("node.realtime = true"),
        },
        RealtimeMode::Auto if config.node.wait == WaitStrategy::Spin => RealtimeChoice {
            realtime: false,
            line: "the normal scheduler: node.wait = spin polls without bound, which SCHED_FIFO \
                   would turn into a starved machine (node.realtime = true forces it)"
                .into(),
        },
        RealtimeMode::Auto => match fifo_permitted(TOP_PRIORITY) {
            Ok(()) => RealtimeChoice {
                realtime: true,
                line: realtime_line("node.realtime = auto; false turns it off"),
            },
            Err(why) => RealtimeChoice {
                realtime: false,
                line: format!(
                    "the normal scheduler: SCHED_FIFO was refused ({why}), so other work on this \
                     machine can delay the stages and make the arm brake; allow it with \
                     `ulimit -r {TOP_PRIORITY}` (an rtprio limit), CAP_SYS_NICE, or root"
                ),
            },
        },
    }
}

/// When [`realtime_choice`] says so: pin to CPU `slot % cpus` and ask for
/// SCHED_FIFO at `priority` (at most [`TOP_PRIORITY`]). Refusals are logged
/// and returned, never fatal.
pub fn apply_realtime(config: &StackConfig, slot: usize, priority: i32) -> Realtime {
    let mut granted = Realtime::default();
    if !realtime_wanted(config) {
        return granted;
    }
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    let cpu = slot % cpus;
    // SAFETY: cpu_set_t is plain data; the calls only read the set and param.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0 {
            granted.cpu = Some(cpu);
        } else {
            granted.refused.push(format!(
                "pin to CPU {cpu}: {}",
                std::io::Error::last_os_error()
            ));
        }
        let param = libc::sched_param {
            sched_priority: priority.min(TOP_PRIORITY),
        };
        if libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0 {
            granted.fifo_priority = Some(param.sched_priority);
        } else {
            granted.refused.push(format!(
                "SCHED_FIFO {priority}: {}",
                std::io::Error::last_os_error()
            ));
        }
    }
    for r in &granted.refused {
        tracing::warn!("realtime refused, carrying on: {r}");
    }
    granted
}
