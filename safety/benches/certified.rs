//! The cost of the certificate, before and after in one run: one cycle of
//! the filter as the process runs it (`FilterCycle`: the rows, the QP and
//! the certificate) against the same cycle without the certificate, at
//! n = 6, 24 and 100, on states of a closed loop that drives the arm into a
//! neck 0.6·l wide (so barrier rows are active and the certificate has to
//! simulate its plans). Criterion gives the medians; the percentiles over
//! the loop's states (p50, p99, max) of each state's median over 5 passes
//! are printed after it (a stall of the machine hits one pass of a state, not
//! its median).

use std::hint::black_box;
use std::time::Instant;

use config::PerJoint;
use config::StackConfig;
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use kinematics::{Arm, Drive};
use nalgebra::Vector2;
use safety::cycle::FilterCycle;

struct Case {
    config: StackConfig,
    arm: Arm,
    neck: Vec<Vec<Vector2<f64>>>,
    /// (q, q̇, nominal) along a closed loop into the neck.
    states: Vec<(Vec<f64>, Vec<f64>, Vec<f64>)>,
}

fn case(n: usize) -> Case {
    let l = 6.0 / n as f64;
    let mut config = StackConfig {
        links: n,
        link_length: l,
        ..StackConfig::default()
    };
    let v = 3.0 * 6.0 / n as f64;
    config.limits.joint_velocity = PerJoint::All(v);
    config.limits.joint_acceleration = PerJoint::All(10.0 * v);
    config.safety.clearance_m = 0.05 * l;
    config.safety.self_clearance_m = 0.01 * l;
    config.safety.activation_m = 2.0 * l;
    config.safety.barrier_rate = 5.0;
    config.validate().unwrap();
    let arm = Arm::new(n, l).unwrap();
    let p = Vector2::new;
    let reach = 6.0;
    let neck = vec![
        vec![p(0.5 * reach, 0.3 * l), p(1.3 * reach, 0.3 * l)],
        vec![p(0.5 * reach, -0.3 * l), p(1.3 * reach, -0.3 * l)],
    ];
    let mut filter = FilterCycle::new(&config, arm, neck.clone()).unwrap();
    let drive = Drive::new(
        &config.acceleration_limits(),
        config.period_s(),
        0.0,
        config.deadline_cycles(),
    );
    let mut q: Vec<f64> = (0..n)
        .map(|i| if i % 2 == 0 { 0.02 } else { -0.02 } * (6.0 / n as f64))
        .collect();
    let mut qd = vec![0.0; n];
    let mut out = vec![0.0; n];
    let mut states = Vec::new();
    for k in 0..2000 {
        // Sideways into a wall and back, every joint at up to its limit.
        let side = if (k / 250) % 2 == 0 { 1.0 } else { -1.0 };
        let nominal: Vec<f64> = (0..n)
            .map(|i| side * v * (1.0 - i as f64 / n as f64))
            .collect();
        states.push((q.clone(), qd.clone(), nominal.clone()));
        filter.filter_nominal(&nominal, &q, &qd, &mut out);
        drive.step(&mut q, &mut qd, &out);
    }
    Case {
        config,
        arm,
        neck,
        states,
    }
}

fn percentiles(mut t: Vec<f64>) -> (f64, f64, f64) {
    t.sort_by(f64::total_cmp);
    let at = |q: f64| t[((t.len() - 1) as f64 * q) as usize];
    (at(0.5), at(0.99), t[t.len() - 1])
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("certified");
    let mut lines = Vec::new();
    for n in [6usize, 24, 100] {
        let case = case(n);
        let mut out = vec![0.0; n];
        for (name, certified) in [("rows_and_qp", false), ("certified", true)] {
            let mut filter = FilterCycle::new(&case.config, case.arm, case.neck.clone()).unwrap();
            let mut k = 0;
            group.bench_with_input(BenchmarkId::new(name, n), &n, |b, _| {
                b.iter(|| {
                    let (q, qd, u) = &case.states[k % case.states.len()];
                    k += 1;
                    black_box(if certified {
                        filter.filter_nominal(u, q, qd, &mut out)
                    } else {
                        filter.uncertified_nominal(u, q, qd, &mut out)
                    })
                })
            });
            let mut times = vec![[0.0; 5]; case.states.len()];
            for pass in 0..5 {
                for (k, (q, qd, u)) in case.states.iter().enumerate() {
                    let t = Instant::now();
                    black_box(if certified {
                        filter.filter_nominal(u, q, qd, &mut out)
                    } else {
                        filter.uncertified_nominal(u, q, qd, &mut out)
                    });
                    times[k][pass] = t.elapsed().as_secs_f64() * 1e6;
                }
            }
            let medians = times
                .iter_mut()
                .map(|t| {
                    t.sort_by(f64::total_cmp);
                    t[2]
                })
                .collect();
            let (p50, p99, max) = percentiles(medians);
            let counts = filter.certifier.counts();
            lines.push(format!(
                "n = {n:3} {name:12}: p50 {p50:7.2} µs  p99 {p99:7.2} µs  max {max:8.2} µs  (barrier misses {}, elastic {}, refused {} of {}: {} over budget, {} where the last was)",
                filter.filter.fast_path_misses().barrier,
                filter.filter.fast_path_misses().elastic,
                counts.refused,
                counts.checked,
                counts.over_budget,
                counts.refused_where_last
            ));
        }
    }
    group.finish();
    for l in lines {
        eprintln!("{l}");
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
