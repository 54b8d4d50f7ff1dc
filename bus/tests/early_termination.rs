//! A termination request that comes before a process's loop first waits
//! (while the stage sets itself up: a recorder creating its file and its
//! spool) ends the loop as any other request does: it neither kills the
//! process nor is lost. iceoryx2 installs its signal handler only at its
//! first look for a request (a WaitSet's first wait, or a publisher zeroing
//! its memory), and a look takes the request, so the runtime looks when it
//! is made and acts on what it saw when it runs. One test, alone in its
//! binary: the signal goes to the whole process, and its two cases must
//! come in this order (once installed, the handler stays).

use std::time::Duration;

use bus::node::Process;
use bus::runtime::{Flow, Runtime, RuntimeBuilder, Stage, Wake};
use bus::timer::PeriodicTimer;
use config::StackConfig;

/// A stage that stops by itself after 2 s of ticks, if nothing stops it.
struct Idle {
    ticks: u64,
}

impl Stage for Idle {
    fn process(&mut self, wake: Wake) -> anyhow::Result<Flow> {
        if let Wake::Tick(n) = wake {
            self.ticks += n;
        }
        Ok(if self.ticks >= 400 {
            Flow::Stop
        } else {
            Flow::Continue
        })
    }
}

fn sigterm_to_self() {
    // SAFETY: kill(2) of this process with a signal the runtime handles.
    let sent = unsafe { libc::kill(libc::getpid(), libc::SIGTERM) };
    assert_eq!(sent, 0);
    // Delivered (and, without a handler, fatal) well before the first wait.
    std::thread::sleep(Duration::from_millis(100));
}

fn runtime(config: &StackConfig) -> Runtime {
    RuntimeBuilder::new(Process::Stage(config::Role::Safety), config)
        .create()
        .unwrap()
}

/// Runs `runtime` on [`Idle`]: the termination requests it saw, and the ticks.
fn run(mut runtime: Runtime) -> (u64, u64) {
    let timer = PeriodicTimer::new(Duration::from_millis(5)).unwrap();
    let mut stage = Idle { ticks: 0 };
    let report = runtime.run(&mut stage, &[], Some(&timer)).unwrap();
    (report.termination_requests, stage.ticks)
}

#[test]
fn sigterm_before_the_first_wait_ends_the_loop_and_is_not_lost() {
    let config = StackConfig {
        namespace: format!("early_term_{}", std::process::id()),
        ..StackConfig::default()
    };
    // No handler yet: the runtime's making installs it.
    let first = runtime(&config);
    sigterm_to_self();
    let (requests, ticks) = run(first);
    assert_eq!(requests, 1, "after {ticks} ticks");
    // The handler is installed (as a publisher's opening does) and takes a
    // request before the runtime is made: the runtime's look must keep it.
    sigterm_to_self();
    let (requests, ticks) = run(runtime(&config));
    assert_eq!(requests, 1, "after {ticks} ticks: the request was lost");
    let _ = bus::Namespace::local(&config.namespace).clean();
}
