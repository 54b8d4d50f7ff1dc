//! Polygon inverse (shape + joints + joint velocities) against the pseudo-inverse:
//! one velocity step and a full position solve, at n = 6, 24, 100, 1000.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use kinematics::{Arm, Damping, PositionSettings, PseudoInverse, ShapeParams, Structure};
use nalgebra::Vector2;

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("ik");
    for n in [6usize, 24, 100, 1000] {
        let arm = Arm::new(n, 1.0).unwrap();
        let p = Structure::arc(n, false).unwrap();
        let target = Vector2::new(0.3 * n as f64, 0.4 * n as f64);
        let velocity = Vector2::new(0.1, -0.2);
        let zero = ShapeParams::default();
        let mut q = vec![0.0; n];
        let mut qd = vec![0.0; n];
        group.bench_with_input(BenchmarkId::new("polygon_full", n), &n, |b, _| {
            b.iter(|| {
                let s = p.inverse(1.0, black_box(target), 0.0).unwrap();
                let (rates, _) = p
                    .inverse_rates(1.0, &s, velocity, Vector2::zeros(), &zero, &zero)
                    .unwrap();
                p.joint_angles_into(&s, &mut q).unwrap();
                p.joint_rates_into(&rates, &mut qd).unwrap();
                black_box(&qd);
            })
        });
        let mut pinv = PseudoInverse::new(arm, Damping::for_link_length(1.0));
        let mut start = vec![0.0; n];
        p.joint_angles_into(&ShapeParams::new(0.2, 0.9, 0.0), &mut start)
            .unwrap();
        group.bench_with_input(BenchmarkId::new("pinv_velocity_step", n), &n, |b, _| {
            b.iter(|| {
                pinv.velocity_into(black_box(&start), velocity, &mut qd)
                    .unwrap();
                black_box(&qd);
            })
        });
        let mut scratch = vec![0.0; n];
        let settings = PositionSettings::default();
        group.bench_with_input(BenchmarkId::new("pinv_position_solve", n), &n, |b, _| {
            b.iter(|| {
                q.copy_from_slice(&start);
                let out = pinv
                    .solve_position_into(black_box(target), &settings, &mut q, &mut scratch)
                    .unwrap();
                black_box(out);
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
