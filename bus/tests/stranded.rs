//! An input whose notification never comes still reaches its stage: the
//! runtime's stranded-input check (`bus::runtime::stranded_check`) finds the
//! sample waiting and wakes the stage, and counts it. This is what iceoryx2
//! 0.10's lost wake looks like to a stage; here the publisher simply never
//! notifies (`send_quietly`), so without the check the stage would see none
//! of these samples.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use bus::messages::{phase, StateHeader};
use bus::runtime::{Flow, RuntimeBuilder, Stage, Wake};
use bus::topics::{self, SliceInlet};
use bus::StackConfig;

/// Samples sent without a notification, 5 ms apart (so that each one is
/// unannounced for more than two periods of the 1 kHz config).
const QUIET_SAMPLES: u64 = 20;

struct Counting<'a> {
    states: &'a SliceInlet<StateHeader>,
    quiet_seen: u64,
}

impl Stage for Counting<'_> {
    fn process(&mut self, _wake: Wake) -> anyhow::Result<Flow> {
        let mut stop = false;
        self.states.drain(|h: &StateHeader, _| {
            if h.phase == phase::DONE {
                stop = true;
            } else {
                self.quiet_seen += 1;
            }
        });
        Ok(if stop { Flow::Stop } else { Flow::Continue })
    }
}

#[test]
fn samples_without_a_notification_reach_the_stage_and_are_counted() {
    let ns = format!("stranded{}", std::process::id());
    let config = StackConfig {
        namespace: ns.clone(),
        ..StackConfig::default()
    };
    let n = 2;
    let node = topics::create_node("safety", &ns).unwrap();
    let states = topics::state_inlet(&node, &ns).unwrap();
    let sent = AtomicBool::new(false);
    let report = std::thread::scope(|scope| {
        scope.spawn(|| {
            let clock = topics::create_node("arm_sim", &ns).unwrap();
            let out = topics::state_outlet(&clock, &ns, n).unwrap();
            let header = |cycle, phase| StateHeader {
                cycle,
                phase,
                links: n as u32,
                ..StateHeader::default()
            };
            for cycle in 0..QUIET_SAMPLES {
                out.send_quietly(2 * n, |p| {
                    p.fill(0.0);
                    header(cycle, phase::RUNNING)
                })
                .unwrap();
                std::thread::sleep(Duration::from_millis(5));
            }
            sent.store(true, Ordering::SeqCst);
            // Only now a notified sample, which ends the stage.
            std::thread::sleep(Duration::from_millis(50));
            out.send(2 * n, |p| {
                p.fill(0.0);
                header(QUIET_SAMPLES, phase::DONE)
            })
            .unwrap();
        });
        let mut runtime = RuntimeBuilder::new("safety", &config).create().unwrap();
        let mut stage = Counting {
            states: &states,
            quiet_seen: 0,
        };
        let report = runtime.run(&mut stage, &[&states], None).unwrap();
        (stage.quiet_seen, report)
    });
    assert!(sent.load(Ordering::SeqCst));
    let (quiet_seen, report) = report;
    assert_eq!(
        quiet_seen, QUIET_SAMPLES,
        "every unnotified sample reached the stage"
    );
    // Each sample waited, unannounced, until a check found it; a loaded
    // machine may let two pile up before one check.
    assert!(
        report.stranded_inputs >= QUIET_SAMPLES / 2,
        "stranded inputs counted: {}",
        report.stranded_inputs
    );
    drop(states);
    drop(node);
    let _ = topics::clean_namespace(&ns);
}
