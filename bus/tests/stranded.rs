//! An input whose notification never comes still reaches its stage: the
//! runtime's stranded-input check (`bus::runtime::stranded_check`) finds the
//! sample waiting and wakes the stage, and counts it. This is what iceoryx2
//! 0.10's lost wake looks like to a stage; here the publisher simply never
//! notifies (`send_quietly`), so without the check the stage would see none
//! of these samples.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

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

/// Pairs of a notified sample, then one sent quietly once the stage has
/// taken the first (the wake lost right after a wake).
const PAIRS: u64 = 20;

struct Latest<'a> {
    states: &'a SliceInlet<StateHeader>,
    /// The newest cycle the stage has taken, +1 (0: none yet).
    seen: &'a AtomicU64,
}

impl Stage for Latest<'_> {
    fn process(&mut self, _wake: Wake) -> anyhow::Result<Flow> {
        let mut stop = false;
        self.states.drain(|h: &StateHeader, _| {
            stop |= h.phase == phase::DONE;
            self.seen.store(h.cycle + 1, Ordering::SeqCst);
        });
        Ok(if stop { Flow::Stop } else { Flow::Continue })
    }
}

/// A wake lost just after a wake must not wait two checks: the check after
/// a wake still takes up waiting input. With a 10 ms check (a 20 ms lead),
/// each quiet sample is looked for for 1.05 checks; a runtime that skips the
/// check after a wake takes it up within that only when the check happens
/// to come in the first 0.5 ms (about 1 pair in 20).
#[test]
fn a_wake_lost_right_after_a_wake_waits_at_most_one_check() {
    let ns = format!("strandedpair{}", std::process::id());
    let config = StackConfig {
        namespace: ns.clone(),
        lead_ms: 20.0,
        ..StackConfig::default()
    };
    let interval = bus::runtime::stranded_check(&config);
    assert_eq!(interval, Duration::from_millis(10));
    let n = 2;
    let node = topics::create_node("safety", &ns).unwrap();
    let states = topics::state_inlet(&node, &ns).unwrap();
    let seen = AtomicU64::new(0);
    let in_time = std::thread::scope(|scope| {
        let sender = scope.spawn(|| {
            let clock = topics::create_node("arm_sim", &ns).unwrap();
            let out = topics::state_outlet(&clock, &ns, n).unwrap();
            let header = |cycle, phase| StateHeader {
                cycle,
                phase,
                links: n as u32,
                ..StateHeader::default()
            };
            let wait_for = |cycle: u64, limit: Duration| {
                let start = Instant::now();
                while seen.load(Ordering::SeqCst) < cycle + 1 {
                    if start.elapsed() > limit {
                        return false;
                    }
                    std::thread::sleep(Duration::from_micros(50));
                }
                true
            };
            let mut in_time = 0;
            for pair in 0..PAIRS {
                let (announced, quiet) = (2 * pair, 2 * pair + 1);
                out.send(2 * n, |p| {
                    p.fill(0.0);
                    header(announced, phase::RUNNING)
                })
                .unwrap();
                assert!(
                    wait_for(announced, Duration::from_secs(5)),
                    "a notified sample was not taken"
                );
                out.send_quietly(2 * n, |p| {
                    p.fill(0.0);
                    header(quiet, phase::RUNNING)
                })
                .unwrap();
                in_time += u64::from(wait_for(quiet, interval * 21 / 20));
                // Whichever check takes it, it is taken before the next pair.
                assert!(
                    wait_for(quiet, Duration::from_secs(5)),
                    "a quiet sample was never taken"
                );
            }
            out.send(2 * n, |p| {
                p.fill(0.0);
                header(2 * PAIRS, phase::DONE)
            })
            .unwrap();
            in_time
        });
        let mut runtime = RuntimeBuilder::new("safety", &config).create().unwrap();
        let mut stage = Latest {
            states: &states,
            seen: &seen,
        };
        runtime.run(&mut stage, &[&states], None).unwrap();
        sender.join().unwrap()
    });
    drop(states);
    drop(node);
    let _ = topics::clean_namespace(&ns);
    // A stall of the machine can make one late; a runtime that waits two
    // checks makes about 19 of 20 late.
    assert!(
        in_time >= PAIRS / 2,
        "quiet samples taken within one check: {in_time} of {PAIRS}"
    );
}
