//! The paper's Fig. 6 and Fig. 7 experiments, the pseudo-inverse baseline and the profiles.

use std::f64::consts::PI;

use kinematics::{
    polygon::max_extension_rate, shortest_duration, Arm, Damping, PositionSettings, Profile,
    PseudoInverse, ShapeParams, Structure, StructureChange,
};
use nalgebra::Vector2;
use proptest::prelude::*;

/// Fig. 6 (eqs 36–38): P_3, l = 1 m, tip on the circle of radius 0.5 m about (1, 1)
/// in 3 s. Each 1 ms step solves the exact inverse from the planned tip only.
#[test]
fn fig6_circle_tracks_and_starts_and_ends_at_rest() {
    let arm = Arm::new(3, 1.0).unwrap();
    let p3 = Structure::arc(3, false).unwrap();
    let zero = ShapeParams::default();
    let duration = 3.0;
    let steps = 3000;
    let mut q = vec![0.0; 3];
    let mut qd = vec![0.0; 3];
    let mut qdd = vec![0.0; 3];
    let mut prev_qd: Option<Vec<f64>> = None;
    let mut prev_q: Option<Vec<f64>> = None;
    let (mut max_err, mut max_jump, mut max_fd_err): (f64, f64, f64) = (0.0, 0.0, 0.0);
    let dt = duration / steps as f64;
    for i in 0..=steps {
        let t = i as f64 * dt;
        // φ(t) = (1 + sin(tπ/3 − π/2))·π = 2π·s(t/3) with the paper's sinusoid.
        let (phi, dphi, ddphi) = Profile::Sinusoid.sample(0.0, 2.0 * PI, t, duration);
        let (s, c) = phi.sin_cos();
        let tip = Vector2::new(1.0 + 0.5 * c, 1.0 + 0.5 * s);
        let vel = 0.5 * dphi * Vector2::new(-s, c);
        let acc = 0.5 * ddphi * Vector2::new(-s, c) - 0.5 * dphi * dphi * Vector2::new(c, s);
        let p = p3.inverse(1.0, tip, 0.0).unwrap();
        let (rates, accs) = p3.inverse_rates(1.0, &p, vel, acc, &zero, &zero).unwrap();
        p3.joint_angles_into(&p, &mut q).unwrap();
        p3.joint_rates_into(&rates, &mut qd).unwrap();
        p3.joint_rates_into(&accs, &mut qdd).unwrap();
        max_err = max_err.max((arm.tip(&q) - tip).norm());
        if let (Some(pq), Some(pqd)) = (&prev_q, &prev_qd) {
            for j in 0..3 {
                max_jump = max_jump.max((qd[j] - pqd[j]).abs());
                // The analytic velocity matches the backward difference of the angles.
                let fd = (q[j] - pq[j]) / dt;
                max_fd_err = max_fd_err.max((fd - 0.5 * (qd[j] + pqd[j])).abs());
            }
        }
        if i == 0 || i == steps {
            for j in 0..3 {
                assert!(
                    qd[j].abs() < 1e-12,
                    "joint {j} velocity {} at t = {t}",
                    qd[j]
                );
            }
        }
        prev_q = Some(q.clone());
        prev_qd = Some(qd.clone());
    }
    assert!(max_err < 1e-12, "tip off the planned path by {max_err}");
    // Continuity: at 1 ms no velocity jumps more than a small fraction of a rad/s.
    assert!(
        max_jump < 0.02,
        "velocity jump {max_jump} rad/s between 1 ms steps"
    );
    assert!(
        max_fd_err < 1e-4,
        "analytic velocity vs difference: {max_fd_err}"
    );
}

/// Fig. 7: P_5 L_2 → P_6 L_1, l = 1 m, θ_rm = θ_rk = 0 at both ends. With the
/// pivot D at (2.5, 0) the paper's end angle φ_f = β_f + π is 1.3861 rad. (The
/// paper prints y₅ = 2.5 + sin φ; with θ_rm = θ_rk = 0 the pivot lies on the x axis.)
#[test]
fn fig7_structure_change_keeps_distal_links_and_lands_on_p6l1() {
    let l = 1.0;
    let arm = Arm::new(7, l).unwrap();
    let p5l2: Structure = "P5L2".parse().unwrap();
    let p5 = Structure::arc(5, false).unwrap();
    // P_5 chord 1.5 m, so that D = (2.5, 0).
    let start = p5.inverse(l, Vector2::new(1.5, 0.0), 0.0).unwrap();
    let change =
        StructureChange::grow(l, p5l2, ShapeParams::new(start.extension, 0.0, 0.0)).unwrap();
    assert!((change.pivot() - Vector2::new(2.5, 0.0)).norm() < 1e-12);
    let (beta0, beta1) = change.link_angles();
    assert!(beta0.abs() < 1e-15);
    assert!((beta1 + PI - 1.3861).abs() < 5e-5, "phi_f = {}", beta1 + PI);

    let mut q = vec![0.0; 7];
    let mut qd = vec![0.0; 7];
    let mut pts = Vec::new();
    arm.joint_positions_into(&[0.0; 7], &mut pts);
    let mut q0 = vec![0.0; 7];
    p5l2.joint_angles_into(&ShapeParams::new(start.extension, 0.0, 0.0), &mut q0)
        .unwrap();
    let mut fixed = Vec::new();
    arm.joint_positions_into(&q0, &mut fixed);
    for i in 0..=2000 {
        let t = 2.0 * i as f64 / 2000.0;
        let (s, ds, dds) = Profile::Sinusoid.sample(0.0, 1.0, t, 2.0);
        let sample = change.sample(s, ds, dds).unwrap();
        p5l2.joint_angles_into(&sample.params, &mut q).unwrap();
        p5l2.joint_rates_into(&sample.rates, &mut qd).unwrap();
        arm.joint_positions_into(&q, &mut pts);
        // D (point 6) and the tip (point 7) stay put; E (point 5) stays l from D.
        assert!((pts[6] - fixed[6]).norm() < 1e-12, "D moved at t={t}");
        assert!((pts[7] - fixed[7]).norm() < 1e-12, "tip moved at t={t}");
        assert!(((pts[5] - pts[6]).norm() - l).abs() < 1e-12);
        if i == 0 || i == 2000 {
            assert!(
                qd.iter().all(|v| v.abs() < 1e-12),
                "at rest at the ends: {qd:?}"
            );
        }
    }
    // At progress 1 the joints are those of P_6 L_1 with θ_rm = θ_rk = 0.
    let end = change.to_params();
    assert!(end.rotation.abs() < 1e-12 && end.line_angle == 0.0);
    let p6l1 = change.to_structure();
    assert_eq!(p6l1.to_string(), "P6L1");
    let mut q_end = vec![0.0; 7];
    p6l1.joint_angles_into(&end, &mut q_end).unwrap();
    let last = change.sample(1.0, 0.0, 0.0).unwrap();
    p5l2.joint_angles_into(&last.params, &mut q).unwrap();
    for j in 0..7 {
        assert!(
            (q[j] - q_end[j]).abs() < 1e-9,
            "joint {j}: {} vs {}",
            q[j],
            q_end[j]
        );
    }
    // And back: P_6 L_1 shrinks to the very P_5 L_2 it came from.
    let back = StructureChange::shrink(l, p6l1, end).unwrap();
    assert_eq!(back.to_structure(), p5l2);
    assert!((back.to_params().extension - start.extension).abs() < 1e-9);
    assert!(back.to_params().rotation.abs() < 1e-9);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    /// Shrinking is growing run backwards: same endpoints, tip and D fixed throughout.
    #[test]
    fn shrink_reverses_grow(m in 3usize..12, k in 0usize..4, alpha in -0.8f64..0.8, rot in -PI..PI, line in -PI..PI, mirrored: bool) {
        let l = 0.7;
        let from = Structure::new(m, k, kinematics::Order::ArcFirst, mirrored).unwrap();
        let params = ShapeParams::new(alpha, rot, line);
        let arm = Arm::new(m + k, l).unwrap();
        let mut q0 = vec![0.0; m + k];
        from.joint_angles_into(&params, &mut q0).unwrap();
        let change = match StructureChange::shrink(l, from, params) {
            Ok(c) => c,
            Err(_) => return Ok(()), // E out of P_{m-1}'s reach: refused, not wrong
        };
        let small = change.sampled_structure();
        let mut q = vec![0.0; m + k];
        let start = change.sample(0.0, 0.0, 0.0).unwrap();
        small.joint_angles_into(&start.params, &mut q).unwrap();
        for j in 0..m + k {
            prop_assert!((kinematics::unwrap_angle(q[j], q0[j]) - q0[j]).abs() < 1e-8, "joint {j}");
        }
        let tip0 = arm.tip(&q0);
        for i in 0..=20 {
            let s = change.sample(i as f64 / 20.0, 0.0, 0.0).unwrap();
            small.joint_angles_into(&s.params, &mut q).unwrap();
            prop_assert!((arm.tip(&q) - tip0).norm() < 1e-9);
        }
        let end = change.to_params();
        prop_assert_eq!(change.to_structure().arc_links(), m - 1);
        let mut q_end = vec![0.0; m + k];
        change.to_structure().joint_angles_into(&end, &mut q_end).unwrap();
        prop_assert!((arm.tip(&q_end) - tip0).norm() < 1e-9);
    }

    /// Pseudo-inverse position solve reaches random reachable targets.
    #[test]
    fn pinv_reaches_targets(
        n in prop::sample::select(vec![6usize, 24, 100]),
        frac in 0.05f64..0.9, angle in -PI..PI,
    ) {
        let arm = Arm::new(n, 1.0).unwrap();
        let mut solver = PseudoInverse::new(arm, Damping::for_link_length(1.0));
        let p = Structure::arc(n, false).unwrap();
        let mut q = vec![0.0; n];
        p.joint_angles_into(&ShapeParams::new(0.0, 0.0, 0.0), &mut q).unwrap();
        let mut scratch = vec![0.0; n];
        let target = frac * arm.reach() * Vector2::new(angle.cos(), angle.sin());
        let out = solver.solve_position_into(target, &PositionSettings::default(), &mut q, &mut scratch).unwrap();
        prop_assert!(out.converged, "{out:?}");
        prop_assert!((arm.tip(&q) - target).norm() <= 1e-12);
    }
}

#[test]
fn pinv_velocity_step_matches_eq4_and_refuses_bad_input() {
    let arm = Arm::new(6, 1.0).unwrap();
    let mut solver = PseudoInverse::new(arm, Damping::NONE);
    let q = [0.3, -0.2, 0.4, 0.1, -0.5, 0.2];
    let mut qd = [0.0; 6];
    let v = Vector2::new(0.3, -0.7);
    solver.velocity_into(&q, v, &mut qd).unwrap();
    let mut dx = [0.0; 6];
    let mut dy = [0.0; 6];
    arm.jacobian_into(&q, &mut dx, &mut dy);
    let jv = Vector2::new(
        dx.iter().zip(&qd).map(|(a, b)| a * b).sum(),
        dy.iter().zip(&qd).map(|(a, b)| a * b).sum(),
    );
    assert!((jv - v).norm() < 1e-12, "J q̇ = ẋ");
    // Jacobian columns against finite differences of FK.
    for i in 0..6 {
        let mut qp = q;
        qp[i] += 1e-7;
        let d = (arm.tip(&qp) - arm.tip(&q)) / 1e-7;
        assert!((d.x - dx[i]).abs() < 1e-6 && (d.y - dy[i]).abs() < 1e-6);
    }
    // Fully stretched: singular without damping, bounded with it.
    let straight = [0.0; 6];
    assert!(solver
        .velocity_into(&straight, Vector2::new(1.0, 0.0), &mut qd)
        .is_err());
    let mut damped = PseudoInverse::new(arm, Damping::for_link_length(1.0));
    damped
        .velocity_into(&straight, Vector2::new(1.0, 0.0), &mut qd)
        .unwrap();
    assert!(qd.iter().all(|v| v.is_finite()));
    assert!(damped
        .velocity_into(&q, Vector2::new(f64::NAN, 0.0), &mut qd)
        .is_err());
    assert!(damped.velocity_into(&q[..5], v, &mut qd).is_err());
    let mut scratch = [0.0; 6];
    let mut qq = q;
    let far = damped.solve_position_into(
        Vector2::new(7.0, 0.0),
        &PositionSettings::default(),
        &mut qq,
        &mut scratch,
    );
    assert!(matches!(far, Err(kinematics::PinvError::OutOfReach { .. })));
}

#[test]
fn profiles_have_their_end_conditions() {
    for p in [Profile::Sinusoid, Profile::Cycloid, Profile::Quintic] {
        let (s0, v0, _) = p.eval(1e-12);
        let (s1, v1, _) = p.eval(1.0 - 1e-12);
        assert!(s0.abs() < 1e-9 && (s1 - 1.0).abs() < 1e-9);
        assert!(v0.abs() < 1e-9 && v1.abs() < 1e-9);
        // Peak rate is where the code says it is.
        let peak = (0..=10000)
            .map(|i| p.eval(i as f64 / 10000.0).1)
            .fold(0.0, f64::max);
        assert!((peak - p.peak_rate()).abs() < 1e-6, "{p:?}");
        // Acceleration is the derivative of the rate.
        for i in 1..100 {
            let t = i as f64 / 100.0;
            let h = 1e-6;
            let fd = (p.eval(t + h).1 - p.eval(t - h).1) / (2.0 * h);
            assert!((fd - p.eval(t).2).abs() < 1e-5);
        }
    }
    // paper-notes §6: the paper's sinusoid starts with s'' = π²/2; the others with 0.
    assert!((Profile::Sinusoid.eval(1e-12).2 - PI * PI / 2.0).abs() < 1e-9);
    assert!(Profile::Cycloid.eval(1e-12).2.abs() < 1e-9);
    assert!(Profile::Quintic.eval(1e-12).2.abs() < 1e-9);
}

/// Eq 32 made exact: at the shortest duration the fastest joint just reaches its limit.
#[test]
fn shortest_duration_hits_the_limit_exactly() {
    let s: Structure = "P4L2".parse().unwrap();
    let limits = [1.0, 0.8, 0.8, 0.8, 0.5, 0.5];
    let delta = ShapeParams::new(-0.6, 0.9, 0.4);
    let mut scratch = [0.0; 6];
    for profile in [Profile::Sinusoid, Profile::Cycloid, Profile::Quintic] {
        let t = shortest_duration(&s, &delta, profile, &limits, &mut scratch);
        let mut worst: f64 = 0.0;
        let mut qd = [0.0; 6];
        for i in 0..=10000 {
            let (_, ds, _) = profile.eval(i as f64 / 10000.0);
            let rate = ShapeParams::new(
                delta.extension * ds / t,
                delta.rotation * ds / t,
                delta.line_angle * ds / t,
            );
            s.joint_rates_into(&rate, &mut qd).unwrap();
            for j in 0..6 {
                worst = worst.max(qd[j].abs() / limits[j]);
            }
        }
        assert!(
            (worst - 1.0).abs() < 1e-6,
            "{profile:?}: peak ratio {worst}"
        );
    }
    // Eqs 30–31 corrected: pure extension of P_m bound by joint 1 or joints 2..m.
    let m = 5;
    let (v1, vi) = (1.0, 0.5);
    let amax = max_extension_rate(m, v1, vi);
    let p5 = Structure::arc(m, false).unwrap();
    let mut qd = [0.0; 5];
    p5.joint_rates_into(&ShapeParams::new(amax, 0.0, 0.0), &mut qd)
        .unwrap();
    assert!(qd[0].abs() <= v1 + 1e-12 && qd[1..].iter().all(|v| v.abs() <= vi + 1e-12));
    assert!(
        (qd[0].abs() - v1).abs() < 1e-12 || (qd[1].abs() - vi).abs() < 1e-12,
        "one binds"
    );
}
