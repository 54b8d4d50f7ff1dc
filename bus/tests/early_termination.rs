//! A termination request that comes after a process's runtime is made but
//! before its loop first waits (while the stage sets itself up: a recorder
//! creating its file and its spool) ends the loop as any other request
//! does; it does not kill the process. iceoryx2 installs its signal handler
//! only at its first look for a request, so the runtime looks once when it
//! is made. Alone in its test binary: the signal goes to the whole process.

use std::time::Duration;

use bus::node::Process;
use bus::runtime::{Flow, RuntimeBuilder, Stage, Wake};
use bus::timer::PeriodicTimer;
use config::StackConfig;

/// A stage that would run until told to stop.
struct Idle;

impl Stage for Idle {
    fn process(&mut self, _wake: Wake) -> anyhow::Result<Flow> {
        Ok(Flow::Continue)
    }
}

#[test]
fn sigterm_before_the_first_wait_ends_the_loop_not_the_process() {
    let config = StackConfig {
        namespace: format!("early_term_{}", std::process::id()),
        ..StackConfig::default()
    };
    let mut runtime = RuntimeBuilder::new(Process::Stage(config::Role::Safety), &config)
        .create()
        .unwrap();
    // SAFETY: kill(2) of this process with a signal the runtime handles.
    let sent = unsafe { libc::kill(libc::getpid(), libc::SIGTERM) };
    assert_eq!(sent, 0);
    // Delivered (and, without a handler, fatal) well before the first wait.
    std::thread::sleep(Duration::from_millis(100));
    let timer = PeriodicTimer::new(Duration::from_millis(5)).unwrap();
    let report = runtime.run(&mut Idle, &[], Some(&timer)).unwrap();
    assert_eq!(report.termination_requests, 1, "{report:?}");
    let _ = bus::Namespace::local(&config.namespace).clean();
}
