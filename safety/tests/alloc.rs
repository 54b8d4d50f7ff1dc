//! The safety cycle (the ring of recent states, barrier rows from geometry, the filter on
//! its fast path, its active-set solve and through Clarabel, the latency
//! histogram) makes no heap allocation after warm-up, except one inside each
//! Clarabel solve: 0.11's
//! `solve` resets its "solve" timer, dropping the nested sub-timer maps, and
//! the first key put back into the "IP iteration" map allocates its table
//! (`timers/timers.rs`). That one is counted exactly, so any other shows.

use bus::alloc_count::{count, Counting};
use bus::ring::KeyedRing;
use config::StackConfig;
use kinematics::Arm;
use nalgebra::Vector2;
use safety::barrier::Barriers;
use safety::{FilterSettings, Outcome, SafetyFilter};

#[global_allocator]
static ALLOC: Counting = Counting;

#[test]
fn a_safety_cycle_allocates_nothing() {
    let config = StackConfig::default();
    let n = config.links;
    let arm = Arm::new(n, 1.0).unwrap();
    let (vmax, amax) = (config.velocity_limits(), config.acceleration_limits());
    let (qmin, qmax) = config.position_limits().unwrap();
    // As shipped, and with Clarabel on every active cycle, so that both solves
    // are counted.
    let [mut filter, mut clarabel] = [true, false].map(|active_set| {
        SafetyFilter::new(
            &vmax,
            &amax,
            FilterSettings {
                singular_sigma: config.safety.singular_sigma,
                barrier_rows: config.safety.barrier_rows,
                active_set,
                ..FilterSettings::new(0.001, config.safety.tip_weight)
            },
        )
        .unwrap()
        .with_position_limits(&qmin, &qmax, config.limits.position_margin)
        .unwrap()
    });
    let wall = vec![vec![Vector2::new(-5.0, 2.2), Vector2::new(5.0, 2.2)]];
    let mut barriers = Barriers::new(&arm, &config.safety, &wall);
    let drive = kinematics::Drive::new(&amax, 0.001, 0.0, config.deadline_cycles());
    let mut certifier = safety::certify::Certifier::new(
        arm,
        drive,
        &wall,
        config.safety.clearance_m,
        config.safety.self_clearance_m,
        &qmin,
        &qmax,
    );
    let mut history: KeyedRing<u64> = KeyedRing::new(2 * n, bus::topics::BUFFER);
    let mut row = vec![0.0; 2 * n];
    let mut hist = bus::stats::latency_histogram();
    let (mut jx, mut jy) = (vec![0.0; n], vec![0.0; n]);
    let (mut nominal, mut out) = (vec![0.0; n], vec![0.0; n]);
    let mut q = vec![0.3, -0.4, 0.5, -0.2, 0.6, -0.3];
    let mut qd = vec![0.0; n];
    let mut outcomes = [0u64; 4];
    let mut cycle = |c: u64, outcomes: &mut [u64; 4]| -> u64 {
        let before = bus::alloc_count::allocations();
        row[..n].copy_from_slice(&q);
        row[n..].copy_from_slice(&qd);
        history.insert(c as i64, c, &row);
        let (_, kept) = history.get(c as i64).unwrap();
        let (qh, qdh) = kept.split_at(n);
        // Alternate gentle references (fast path) with ones beyond the
        // velocity limits and into the wall (QP), and the two filters.
        let push = if c.is_multiple_of(3) { 5.0 } else { 0.2 };
        let filter = if (c / 3).is_multiple_of(2) {
            &mut filter
        } else {
            &mut clarabel
        };
        for i in 0..n {
            nominal[i] = push * ((c as f64 * 0.01 + i as f64).sin());
        }
        arm.jacobian_into(qh, &mut jx, &mut jy);
        barriers.fill(qh, filter);
        let outcome = filter.filter_into(&nominal, &jx, &jy, qh, qdh, &mut out);
        if certifier.certify(qh, qdh, &out).is_err() {
            filter.brake_into(qdh, &mut out);
        }
        outcomes[match outcome {
            Outcome::FastPath => 0,
            Outcome::Qp => 1,
            Outcome::BoxActiveSet | Outcome::RowDual => 2,
            _ => 3,
        }] += 1;
        let _ = hist.record(1000 + c);
        qd.copy_from_slice(&out);
        for (a, v) in q.iter_mut().zip(&out) {
            *a += v * 0.001;
        }
        let made = bus::alloc_count::allocations() - before;
        // The solver's own allocation, on QP cycles only.
        made - u64::from(outcome == Outcome::Qp).min(made)
    };
    for c in 0..50 {
        cycle(c, &mut outcomes);
    }
    let mut measured = [0u64; 4];
    let (allocations, ours) = count(|| (50..3050).map(|c| cycle(c, &mut measured)).sum::<u64>());
    assert_eq!(
        ours, 0,
        "{ours} allocations outside the solver ({measured:?} fast/Clarabel/active-set/other)"
    );
    assert!(
        measured[0] > 100 && measured[1] > 100 && measured[2] > 100,
        "fast {} Clarabel {} active set {} other {}",
        measured[0],
        measured[1],
        measured[2],
        measured[3]
    );
    assert_eq!(
        allocations, measured[1],
        "{allocations} allocations over 3000 cycles ({measured:?} fast/Clarabel/active-set/other): one per Clarabel solve expected"
    );
}
