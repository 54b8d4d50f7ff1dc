//! Filter time per cycle at n = 6, 24, 100: the fast path, the QP with only the
//! velocity rows binding, and the QP with every row (velocity and acceleration
//! binding, position, singularity and 8 barrier rows present, 4 of them in use).
//! Each QP case runs twice: as shipped (the active-set solve first, `…_active_set`)
//! and with Clarabel on every cycle (`…_clarabel`), which is what a cycle costs
//! when the active-set answer is refused.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use kinematics::{Arm, ShapeParams, Structure};
use safety::{FilterSettings, SafetyFilter};

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("filter");
    for n in [6usize, 24, 100] {
        let arm = Arm::new(n, 1.0).unwrap();
        let mut q = vec![0.0; n];
        Structure::arc(n, false)
            .unwrap()
            .joint_angles_into(&ShapeParams::new(0.2, 0.5, 0.0), &mut q)
            .unwrap();
        let (mut jx, mut jy) = (vec![0.0; n], vec![0.0; n]);
        arm.jacobian_into(&q, &mut jx, &mut jy);
        let settings = FilterSettings::new(0.001, 10.0);
        let v = vec![1.0; n];
        let mut out = vec![0.0; n];
        // Alternating signs, a third of the joints over the velocity limit.
        let nominal: Vec<f64> = (0..n)
            .map(|i| if i % 3 == 0 { 1.6 } else { 0.4 } * if i % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        let slow: Vec<f64> = nominal.iter().map(|u| 0.5 * u.clamp(-1.0, 1.0)).collect();

        let mut fast = SafetyFilter::new(&v, &vec![1e6; n], settings).unwrap();
        group.bench_with_input(BenchmarkId::new("fast_path", n), &n, |b, _| {
            b.iter(|| black_box(fast.filter_into(black_box(&slow), &jx, &jy, &q, &slow, &mut out)))
        });
        let mut probe = SafetyFilter::new(&v, &vec![1e6; n], settings).unwrap();
        let outcome = probe.filter_into(&nominal, &jx, &jy, &q, &slow, &mut out);
        eprintln!("n = {n}, velocity rows: {outcome:?}");
        for (name, active_set) in [
            ("velocity_rows_active_set", true),
            ("velocity_rows_clarabel", false),
        ] {
            let s = FilterSettings {
                active_set,
                ..settings
            };
            let mut velocity_rows = SafetyFilter::new(&v, &vec![1e6; n], s).unwrap();
            group.bench_with_input(BenchmarkId::new(name, n), &n, |b, _| {
                b.iter(|| {
                    black_box(velocity_rows.filter_into(
                        black_box(&nominal),
                        &jx,
                        &jy,
                        &q,
                        &slow,
                        &mut out,
                    ))
                })
            });
        }
        // Acceleration rows binding, position rows (±1.5 rad about the current
        // shape) and the singularity row (σ_s = 0.5 m) present.
        let all = FilterSettings {
            singular_sigma: 0.5,
            max_tip_speed: 2.0,
            barrier_rows: 8,
            ..settings
        };
        let qmin: Vec<f64> = q.iter().map(|x| x - 1.5).collect();
        let qmax: Vec<f64> = q.iter().map(|x| x + 1.5).collect();
        for (name, active_set) in [("all_rows_active_set", true), ("all_rows_clarabel", false)] {
            let s = FilterSettings { active_set, ..all };
            let mut all_rows = SafetyFilter::new(&v, &vec![300.0; n], s)
                .unwrap()
                .with_position_limits(&qmin, &qmax, 0.02)
                .unwrap();
            // Four of the eight barrier rows in use, as near a wall.
            for r in 0..4 {
                let row: Vec<f64> = (0..n)
                    .map(|i| if i <= r + 1 { jy[i] } else { 0.0 })
                    .collect();
                all_rows.set_barrier(r, &row, -0.05);
            }
            let outcome = all_rows.filter_into(&nominal, &jx, &jy, &q, &slow, &mut out);
            eprintln!("n = {n}, {name}: {outcome:?}");
            group.bench_with_input(BenchmarkId::new(name, n), &n, |b, _| {
                b.iter(|| {
                    black_box(all_rows.filter_into(
                        black_box(&nominal),
                        &jx,
                        &jy,
                        &q,
                        &slow,
                        &mut out,
                    ))
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
