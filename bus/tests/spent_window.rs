//! A hybrid wait whose polling budget ran out blocks until the stage is
//! called again (an input, a tick), not until any timer of the runtime
//! fires: the stranded-input check (every millisecond here) and the silence
//! check must not reopen it. Otherwise a stage that waits for an answer that
//! does not come (arm_sim beside a stalled safety) spins its whole budget
//! again every millisecond.

use std::time::Duration;

use bus::messages::{phase, StateHeader};
use bus::ports::SliceInlet;
use bus::runtime::{Due, Flow, RuntimeBuilder, Stage, Wake};
use bus::Namespace;
use config::StackConfig;

/// How long no input comes: about 150 stranded-input checks of 1 ms.
const QUIET: Duration = Duration::from_millis(150);

/// Always waiting for an answer "any moment" (`Due::Now`); stops on `DONE`.
struct Waiting<'a> {
    states: &'a SliceInlet<StateHeader>,
}

impl Stage for Waiting<'_> {
    fn process(&mut self, _wake: Wake) -> anyhow::Result<Flow> {
        let mut stop = false;
        self.states
            .drain(|h: &StateHeader, _| stop |= h.phase == phase::DONE);
        Ok(if stop { Flow::Stop } else { Flow::Continue })
    }

    fn due(&self) -> Due {
        Due::Now
    }
}

#[test]
fn a_spent_polling_window_stays_closed_until_the_stage_is_called() {
    let ns = Namespace::local(format!("spentwindow{}", std::process::id()));
    let config = StackConfig {
        namespace: ns.name().to_string(),
        ..StackConfig::default()
    };
    assert_eq!(
        bus::runtime::stranded_check(&config),
        Duration::from_millis(1)
    );
    let n = 2;
    let node = ns.create_node("safety").unwrap();
    let states = bus::open::state_inlet(&node, &ns).unwrap();
    let report = std::thread::scope(|scope| {
        scope.spawn(|| {
            let clock = ns.create_node("arm_sim").unwrap();
            let out = bus::open::state_outlet(&clock, &ns, n).unwrap();
            let send = |cycle, phase| {
                out.send(2 * n, |p| {
                    p.fill(0.0);
                    StateHeader {
                        cycle,
                        phase,
                        links: n as u32,
                        ..StateHeader::default()
                    }
                })
                .unwrap();
            };
            // One input, so that the stage has been called once; then none.
            send(0, phase::RUNNING);
            std::thread::sleep(QUIET);
            send(1, phase::DONE);
        });
        let mut runtime =
            RuntimeBuilder::new(bus::node::Process::Stage(config::Role::Safety), &config)
                .create()
                .unwrap();
        let mut stage = Waiting { states: &states };
        runtime.run(&mut stage, &[&states], None)
    });
    drop(states);
    drop(node);
    let _ = ns.clean();
    let report = report.unwrap();
    // The window at start, the one after the first input, and one more if
    // the DONE sample came during a window: at most 3 ran out. Reopened at
    // every timer of the runtime, 39 did in one run.
    assert!(
        report.polls.windows_spent <= 3,
        "polling windows spent: {} (opened {})",
        report.polls.windows_spent,
        report.polls.windows
    );
    assert!(report.polls.windows_spent >= 1, "the wait never polled");
}
