//! An input whose notification never comes still reaches its stage: the
//! runtime's stranded-input check (`bus::runtime::stranded_check`) finds the
//! sample waiting and wakes the stage, and counts it. This is what iceoryx2
//! 0.10's lost wake looks like to a stage; here the publisher simply never
//! notifies (`send_quietly`), so without the check the stage would see none
//! of these samples.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use bus::messages::{phase, StateHeader};
use bus::ports::{SliceInlet, SliceOutlet};
use bus::runtime::{Flow, RuntimeBuilder, Stage, Wake};
use bus::Namespace;
use config::StackConfig;

/// Samples sent without a notification, 5 ms apart (so that each one is
/// unannounced for more than two periods of the 1 kHz config).
const QUIET_SAMPLES: u64 = 20;

/// The tests' stage: takes every state, counts those of the running phase,
/// keeps the newest cycle (+1, 0 for none), and stops on `DONE`.
struct Taking<'a> {
    states: &'a SliceInlet<StateHeader>,
    running: &'a AtomicU64,
    newest: &'a AtomicU64,
}

impl Stage for Taking<'_> {
    fn process(&mut self, _wake: Wake) -> anyhow::Result<Flow> {
        let mut stop = false;
        self.states.drain(|h: &StateHeader, _| {
            if h.phase == phase::DONE {
                stop = true;
            } else {
                self.running.fetch_add(1, Ordering::SeqCst);
            }
            self.newest.store(h.cycle + 1, Ordering::SeqCst);
        });
        Ok(if stop { Flow::Stop } else { Flow::Continue })
    }
}

/// A state of `n` links, zero joints: sent notified or quietly.
fn send_state(out: &SliceOutlet<StateHeader>, n: usize, cycle: u64, phase: u32, notify: bool) {
    let fill = |p: &mut [f64]| {
        p.fill(0.0);
        StateHeader {
            cycle,
            phase,
            links: n as u32,
            ..StateHeader::default()
        }
    };
    let sent = if notify {
        out.send(2 * n, fill)
    } else {
        out.send_quietly(2 * n, fill)
    };
    sent.unwrap();
}

#[test]
fn samples_without_a_notification_reach_the_stage_and_are_counted() {
    let ns = Namespace::local(format!("stranded{}", std::process::id()));
    let config = StackConfig {
        namespace: ns.name().to_string(),
        ..StackConfig::default()
    };
    let n = 2;
    let node = ns.create_node("safety").unwrap();
    let states = bus::open::state_inlet(&node, &ns).unwrap();
    let sent = AtomicBool::new(false);
    let (running, newest) = (AtomicU64::new(0), AtomicU64::new(0));
    let report = std::thread::scope(|scope| {
        scope.spawn(|| {
            let clock = ns.create_node("arm_sim").unwrap();
            let out = bus::open::state_outlet(&clock, &ns, n).unwrap();
            for cycle in 0..QUIET_SAMPLES {
                send_state(&out, n, cycle, phase::RUNNING, false);
                std::thread::sleep(Duration::from_millis(5));
            }
            sent.store(true, Ordering::SeqCst);
            // Only now a notified sample, which ends the stage.
            std::thread::sleep(Duration::from_millis(50));
            send_state(&out, n, QUIET_SAMPLES, phase::DONE, true);
        });
        let mut runtime =
            RuntimeBuilder::new(bus::node::Process::Stage(config::Role::Safety), &config)
                .create()
                .unwrap();
        let mut stage = Taking {
            states: &states,
            running: &running,
            newest: &newest,
        };
        runtime.run(&mut stage, &[&states], None).unwrap()
    });
    assert!(sent.load(Ordering::SeqCst));
    let quiet_seen = running.load(Ordering::SeqCst);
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
    let _ = ns.clean();
}

/// Pairs of a notified sample, then one sent quietly once the stage has
/// taken the first (the wake lost right after a wake).
const PAIRS: u64 = 20;

/// A wake lost just after a wake must not wait two checks: the check after
/// a wake still takes up waiting input. With a 10 ms check (a 20 ms lead),
/// each quiet sample is looked for for 1.5 checks. The checks run on a fixed
/// grid and each pair starts right after the check that took the last quiet
/// sample, so a runtime that takes it at the next check needs about one
/// check, and one that skips the check after a wake about two (0 of 20 in
/// time).
#[test]
fn a_wake_lost_right_after_a_wake_waits_at_most_one_check() {
    let ns = Namespace::local(format!("strandedpair{}", std::process::id()));
    let config = StackConfig {
        namespace: ns.name().to_string(),
        lead_ms: 20.0,
        ..StackConfig::default()
    };
    let interval = bus::runtime::stranded_check(&config);
    assert_eq!(interval, Duration::from_millis(10));
    let n = 2;
    let node = ns.create_node("safety").unwrap();
    let states = bus::open::state_inlet(&node, &ns).unwrap();
    let (running, seen) = (AtomicU64::new(0), AtomicU64::new(0));
    let in_time = std::thread::scope(|scope| {
        let sender = scope.spawn(|| {
            let clock = ns.create_node("arm_sim").unwrap();
            let out = bus::open::state_outlet(&clock, &ns, n).unwrap();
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
            let pairs = || {
                let mut in_time = 0;
                for pair in 0..PAIRS {
                    let (announced, quiet) = (2 * pair, 2 * pair + 1);
                    send_state(&out, n, announced, phase::RUNNING, true);
                    if !wait_for(announced, Duration::from_secs(5)) {
                        return Err(format!("notified sample {announced} was not taken"));
                    }
                    send_state(&out, n, quiet, phase::RUNNING, false);
                    in_time += u64::from(wait_for(quiet, interval * 3 / 2));
                    // Whichever check takes it, it is taken before the next pair.
                    if !wait_for(quiet, Duration::from_secs(5)) {
                        return Err(format!("quiet sample {quiet} was never taken"));
                    }
                }
                Ok(in_time)
            };
            let in_time = pairs();
            // Always, so that the stage stops and the namespace is cleaned.
            send_state(&out, n, 2 * PAIRS, phase::DONE, true);
            in_time
        });
        let mut runtime =
            RuntimeBuilder::new(bus::node::Process::Stage(config::Role::Safety), &config)
                .create()
                .unwrap();
        let mut stage = Taking {
            states: &states,
            running: &running,
            newest: &seen,
        };
        runtime.run(&mut stage, &[&states], None).unwrap();
        sender.join().unwrap()
    });
    drop(states);
    drop(node);
    let _ = ns.clean();
    let in_time = in_time.unwrap();
    // A stall of the machine can make one late; a runtime that waits two
    // checks makes every one late.
    assert!(
        in_time >= PAIRS / 2,
        "quiet samples taken within one check: {in_time} of {PAIRS}"
    );
}
