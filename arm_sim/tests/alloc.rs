//! The clock's cycle (book the returning command, check it against the limits,
//! apply it, integrate, check clearance and self-clearance, book the next
//! state; the trace it then sends is covered by `bus/tests/alloc.rs`)
//! makes no heap allocation after warm-up.

use arm_sim::clearance_monitor::ClearanceMonitor;
use arm_sim::cycle_book::{CycleBook, Returned};
use arm_sim::monitor::LimitMonitor;
use arm_sim::{ArmDriver, SimArm};
use bus::alloc_count::{count, Counting};
use kinematics::Arm;
use nalgebra::Vector2;

#[global_allocator]
static ALLOC: Counting = Counting;

#[test]
fn a_clock_cycle_allocates_nothing() {
    let n = 6;
    let arm = Arm::new(n, 1.0).unwrap();
    let mut sim = SimArm::new(&[0.2; 6], 0.0);
    let mut monitor = LimitMonitor::new(&[3.0; 6], &[30.0; 6], &[-3.0; 6], &[3.0; 6], 0.001);
    let mut book = CycleBook::default();
    let obstacles = vec![vec![Vector2::new(3.0, -1.0), Vector2::new(3.0, 4.0)]];
    let mut points = Vec::with_capacity(n + 1);
    let mut command = vec![0.0; n];
    let mut clearance = ClearanceMonitor::new(&obstacles, 0.05, 0.01, n);
    book.start_at(0);
    let mut cycle = |c: u64| {
        book.published(c);
        let base = 1_000_000 * c;
        book.returned(
            &Returned {
                cycle: c,
                since: c,
                state_ns: base,
                lead_state_ns: base,
                planner_ns: base + 100,
                ik_ns: base + 200,
                safety_ns: base + 300,
                arrival_ns: base + 400,
            },
            c,
        );
        for (i, v) in command.iter_mut().enumerate() {
            // Ramped up from rest, so every step stays inside a·dt.
            *v = 0.1 * ((c as f64) * 0.01 + i as f64).sin() * (c as f64 / 100.0).min(1.0);
        }
        monitor.check(sim.joints(), sim.velocities(), &command);
        sim.command(&command);
        sim.step(0.001);
        arm.joint_positions_into(sim.joints(), &mut points);
        clearance.check(&points);
    };
    for c in 0..20 {
        cycle(c);
    }
    let (allocations, _) = count(|| {
        for c in 20..20_020 {
            cycle(c);
        }
    });
    // Checked every cycle: the arm starts 0.97 m from the wall and sweeps
    // through it, so the monitor saw it inside d_safe, down to contact, and
    // never two of its links closer than the self margin.
    let seen = clearance.report();
    assert!(seen.obstacles.count > 0, "{seen:?}");
    assert_eq!(seen.obstacles.min_m, Some(0.0), "{seen:?}");
    assert!(seen.obstacles.worst_m >= 0.05 - 1e-9, "{seen:?}");
    assert_eq!(seen.self_links.count, 0, "{seen:?}");
    assert_eq!(allocations, 0, "{allocations} allocations in 20 000 cycles");
    assert_eq!(monitor.seen.total(), 0, "{:?}", monitor.seen);
}
