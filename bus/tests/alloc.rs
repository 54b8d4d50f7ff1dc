//! The send and receive paths of every topic after warm-up: loan a sample,
//! compute into it in place, send, notify; drain the events and read every
//! sample in place. Receiving allocates nothing. Sending allocates exactly
//! once per loaned sample, inside iceoryx2 0.10: each loan puts its chunk's
//! shared state in a reference-counted box (`ChunkMutSharedState`; upstream
//! issue eclipse-iceoryx/iceoryx2#101). polyarm's own code adds none.
//! An observer's taps (the recorder's, `polyarm top`'s) read every topic,
//! the two observer-only ones included, without allocating either.
//! One process holds all the ports, under its own namespace, and leaves no
//! file behind.

// The module itself, compiled into this test: bus's own tests cannot enable
// its `alloc-count` feature.
#[path = "../src/alloc_count.rs"]
mod alloc_count;

use alloc_count::{count, Counting};
use bus::messages::{
    CommandHeader, ReferenceHeader, SetpointMsg, StateHeader, TraceHeader, TrackingMsg,
};
use bus::Namespace;

#[global_allocator]
static ALLOC: Counting = Counting;

const LINKS: usize = 24;

fn shm_files(ns: &Namespace) -> usize {
    let prefix = ns.file_prefix();
    let count_in = |dir: &str| {
        std::fs::read_dir(dir).map_or(0, |rd| {
            rd.flatten()
                .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
                .count()
        })
    };
    count_in("/dev/shm")
}

/// Removes the namespace's files when the test ends, passed or not.
struct Cleaned(Namespace);

impl Drop for Cleaned {
    fn drop(&mut self) {
        let _ = self.0.clean();
    }
}

#[test]
fn receiving_allocates_nothing_and_sending_only_in_iceoryx2s_loan() {
    let ns = Namespace::local(format!("alloc{}", std::process::id()));
    let _cleaned = Cleaned(ns.clone());
    let n = LINKS;
    {
        let node = ns.create_node("alloc").unwrap();
        let state_out = bus::open::state_outlet(&node, &ns, n).unwrap();
        let state_in = bus::open::state_inlet(&node, &ns).unwrap();
        let setpoint_out = bus::open::setpoint_outlet(&node, &ns).unwrap();
        let setpoint_in = bus::open::setpoint_inlet(&node, &ns).unwrap();
        let reference_out = bus::open::reference_outlet(&node, &ns, n).unwrap();
        let reference_in = bus::open::reference_inlet(&node, &ns).unwrap();
        let command_out = bus::open::command_outlet(&node, &ns, n).unwrap();
        let command_in = bus::open::command_inlet(&node, &ns).unwrap();
        let trace_out = bus::open::trace_outlet(&node, &ns, n).unwrap();
        let tracking_out = bus::open::tracking_outlet(&node, &ns).unwrap();
        let taps = bus::open::tap(&node, &ns).unwrap();
        let mut kept = vec![0.0; n];
        let mut received = [0usize; 4];
        let mut observed = [0usize; 6];
        let mut sum = 0.0;
        // Allocations of one cycle while sending and while receiving, apart.
        let mut cycle = |c: u64| -> (u64, u64) {
            let (mut sending, mut receiving) = (0, 0);
            // arm_sim: the state, written in place, sent without waking anyone.
            let (a, _) = count(|| {
                let mut loan = state_out.loan(2 * n).unwrap();
                for (i, v) in loan.payload_mut().iter_mut().enumerate() {
                    *v = (c as f64) * 1e-3 + i as f64;
                }
                loan.send_quietly(StateHeader {
                    cycle: c,
                    links: n as u32,
                    ..StateHeader::default()
                })
                .unwrap();
                state_out.notify().unwrap();
            });
            sending += a;
            // A polling reader first (no syscall), then the event drain.
            let (a, _) = count(|| {
                received[0] += state_in.drain_queue(|h, p| {
                    assert_eq!((h.cycle, p.len()), (c, 2 * n));
                    kept.copy_from_slice(&p[..n]);
                });
                let _ = state_in.drain(|_, _| {});
            });
            receiving += a;
            // planner: a fixed-size setpoint.
            let (a, _) = count(|| {
                setpoint_out
                    .send(SetpointMsg {
                        cycle: c,
                        run_cycle: c as i64,
                        position: [kept[0], kept[1]],
                        ..SetpointMsg::default()
                    })
                    .unwrap();
            });
            sending += a;
            let (a, _) = count(|| received[1] += setpoint_in.drain(|m| sum += m.position[0]));
            receiving += a;
            // ik: three slices solved in place.
            let (a, _) = count(|| {
                let mut loan = reference_out.loan(3 * n).unwrap();
                let (q, rest) = loan.payload_mut().split_at_mut(n);
                let (qd, qdd) = rest.split_at_mut(n);
                q.copy_from_slice(&kept);
                qd.fill(0.5);
                qdd.fill(-0.5);
                loan.send(ReferenceHeader {
                    cycle: c,
                    run_cycle: c as i64,
                    links: n as u32,
                    ..ReferenceHeader::default()
                })
                .unwrap();
            });
            sending += a;
            let (a, _) = count(|| received[2] += reference_in.drain(|_, p| sum += p[2 * n]));
            receiving += a;
            // safety: the closure form of a send.
            let (a, _) = count(|| {
                command_out
                    .send(n, |p| {
                        p.fill(0.25);
                        CommandHeader {
                            cycle: c,
                            links: n as u32,
                            ..CommandHeader::default()
                        }
                    })
                    .unwrap();
            });
            sending += a;
            let (a, _) = count(|| received[3] += command_in.drain(|_, p| sum += p[n - 1]));
            receiving += a;
            // The observer-only topics: arm_sim's trace, the planner's tracking.
            let (a, _) = count(|| {
                trace_out
                    .send_quietly(4 * n, |p| {
                        p.fill(0.125);
                        TraceHeader {
                            cycle: c,
                            links: n as u32,
                            ..TraceHeader::default()
                        }
                    })
                    .unwrap();
                tracking_out
                    .send(TrackingMsg {
                        cycle: c,
                        error_m: 1e-9,
                        ..TrackingMsg::default()
                    })
                    .unwrap();
            });
            sending += a;
            // An observer polls every topic.
            let (a, _) = count(|| {
                observed[0] += taps.state.drain(|_, p| sum += p[0]);
                observed[1] += taps.setpoint.drain(|m| sum += m.position[1]);
                observed[2] += taps.reference.drain(|_, p| sum += p[0]);
                observed[3] += taps.command.drain(|_, p| sum += p[0]);
                observed[4] += taps
                    .trace
                    .drain(|h, p| sum += p[4 * n - 1] + h.cycle as f64);
                observed[5] += taps.tracking.drain(|m| sum += m.error_m);
            });
            receiving += a;
            (sending, receiving)
        };
        for c in 0..200 {
            cycle(c);
        }
        let (mut sending, mut receiving) = (0, 0);
        for c in 200..10_200 {
            let (s, r) = cycle(c);
            sending += s;
            receiving += r;
        }
        assert_eq!(received, [10_200; 4], "every sample received once");
        assert_eq!(observed, [10_200; 6], "every sample observed once");
        assert!(sum.is_finite());
        assert_eq!(receiving, 0, "{receiving} allocations in 100 000 receives");
        // Six loans per cycle (state, setpoint, reference, command, trace, tracking).
        assert_eq!(
            sending, 60_000,
            "{sending} allocations in 60 000 sends: one per loan is iceoryx2's"
        );
    }
    let cleaned = ns.clean().unwrap();
    assert_eq!(cleaned.alive, 0);
    assert_eq!(shm_files(&ns), 0, "files of {ns} left in /dev/shm");
}
