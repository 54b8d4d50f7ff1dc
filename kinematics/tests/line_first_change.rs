//! Line-first structure changes L_k P_m ↔ L_{k−1} P_{m+1} and a pure arc
//! shrinking line first: the first k−1 links and the tip stay still, link k
//! turns about its proximal end, every joint's rate is the derivative of its
//! angle, and the change ends on the exact other structure.

use kinematics::{Arm, Order, Profile, ShapeParams, Structure, StructureChange};
use nalgebra::Vector2;

/// Samples `change` over a sinusoidal 2-s profile and checks the motion.
fn check_motion(change: &StructureChange, arm: &Arm) {
    let n = arm.links();
    let s = change.sampled_structure();
    assert_eq!(s.order(), Order::LineFirst);
    let k_fixed = s.line_links() - 1; // links 1..k−1 stay still
    let (mut q, mut qd, mut q_prev) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let (mut pts, mut first) = (Vec::new(), Vec::new());
    let steps = 4000;
    let dt = 2.0 / steps as f64;
    let mut worst_fd: f64 = 0.0;
    for i in 0..=steps {
        let t = i as f64 * dt;
        let (p, dp, ddp) = Profile::Sinusoid.sample(0.0, 1.0, t, 2.0);
        let sample = change.sample(p, dp, ddp).unwrap();
        s.joint_angles_into(&sample.params, &mut q).unwrap();
        s.joint_rates_into(&sample.rates, &mut qd).unwrap();
        arm.joint_positions_into(&q, &mut pts);
        if i == 0 {
            first = pts.clone();
        }
        for j in 0..=k_fixed {
            assert!(
                (pts[j] - first[j]).norm() < 1e-12,
                "point {j} moved at t = {t}"
            );
        }
        assert!((pts[n] - first[n]).norm() < 1e-9, "tip moved at t = {t}");
        if i > 0 {
            for j in 0..n {
                let fd = (q[j] - q_prev[j]) / dt;
                worst_fd = worst_fd.max((fd - qd[j]).abs());
            }
        }
        q_prev.copy_from_slice(&q);
    }
    // Backward differences of the angles against the analytic rates (O(dt)).
    assert!(worst_fd < 5e-3, "rate vs difference {worst_fd}");
    // Progress 1 is the other structure with its parameters, joint for joint.
    let end = change.sample(1.0, 0.0, 0.0).unwrap();
    s.joint_angles_into(&end.params, &mut q).unwrap();
    let mut q_end = vec![0.0; n];
    let to = if change.from_structure() == s {
        change.to_structure()
    } else {
        change.from_structure()
    };
    let to_params = if change.from_structure() == s {
        change.to_params()
    } else {
        panic!("shrinks are checked from their sampled end")
    };
    to.joint_angles_into(&to_params, &mut q_end).unwrap();
    for j in 0..n {
        assert!(
            (kinematics::unwrap_angle(q[j], q_end[j]) - q_end[j]).abs() < 1e-9,
            "joint {j}: {} vs {}",
            q[j],
            q_end[j]
        );
    }
}

#[test]
fn line_first_grow_keeps_the_line_and_the_tip_still() {
    let l = 1.0;
    let arm = Arm::new(6, l).unwrap();
    for text in ["L2P4", "L2Pbar4", "L3P3", "L1P5"] {
        let s: Structure = text.parse().unwrap();
        let theta_rk: f64 = 0.2;
        // Tip 2 m from the line's end, up and to the right.
        let line_end = s.line_links() as f64 * l * Vector2::new(theta_rk.cos(), theta_rk.sin());
        let target = line_end + Vector2::new(1.2, 1.6);
        let p = s.inverse(l, target, theta_rk).unwrap();
        let change = StructureChange::grow(l, s, p).unwrap();
        let to = change.to_structure();
        assert_eq!(to.arc_links(), s.arc_links() + 1, "{text}");
        assert_eq!(to.line_links(), s.line_links() - 1, "{text}");
        assert_eq!(to.mirrored(), s.mirrored());
        check_motion(&change, &arm);
        // The grown structure holds the same tip.
        let tip = to.tip(l, &change.to_params());
        assert!((tip - target).norm() < 1e-9, "{text}: {tip} vs {target}");
    }
}

#[test]
fn shrinking_line_first_is_the_grow_run_backwards() {
    let l = 1.0;
    let arm = Arm::new(6, l).unwrap();
    // A pure arc shrinks line first into L1 P5 with the new link along 0.3 rad.
    let p6 = Structure::arc(6, true).unwrap();
    let start = ShapeParams::new(0.2, 0.4, 0.3);
    let shrink = StructureChange::shrink_to(l, p6, start, Order::LineFirst).unwrap();
    assert_eq!(shrink.to_structure().to_string(), "L1Pbar5");
    assert_eq!(shrink.from_structure(), p6);
    let tip0 = p6.tip(l, &start);
    let end = shrink.to_params();
    assert!((end.line_angle - 0.3).abs() < 1e-15);
    assert!((shrink.to_structure().tip(l, &end) - tip0).norm() < 1e-9);
    // Growing back from there gives P̄6 with the start's shape.
    let back = StructureChange::grow(l, shrink.to_structure(), end).unwrap();
    assert_eq!(back.to_structure(), p6);
    let p = back.to_params();
    assert!((p.extension - start.extension).abs() < 1e-9, "{p:?}");
    assert!((kinematics::unwrap_angle(p.rotation, start.rotation) - start.rotation).abs() < 1e-9);
    check_motion(&back, &arm);
    // A structure that has a line keeps its order whatever is asked.
    let l2p4: Structure = "L2P4".parse().unwrap();
    let p = l2p4.inverse(l, Vector2::new(3.0, 1.5), 0.0).unwrap();
    let s = StructureChange::shrink_to(l, l2p4, p, Order::ArcFirst).unwrap();
    assert_eq!(s.to_structure().to_string(), "L3P3");
}

#[test]
fn a_bent_line_first_structure_has_its_tip_in_closed_form() {
    // Eq 40 with link k bent: forward kinematics of the joints equals the closed form.
    let l = 0.7;
    let arm = Arm::new(7, l).unwrap();
    let mut q = vec![0.0; 7];
    for text in ["L1P6", "L3P4", "L4Pbar3"] {
        let s: Structure = text.parse().unwrap();
        let p = ShapeParams::new(-0.3, 1.1, -0.4).with_bend(0.6);
        s.joint_angles_into(&p, &mut q).unwrap();
        assert!((arm.tip(&q) - s.tip(l, &p)).norm() < 1e-12, "{text}");
        // And the inverse with that bend puts the tip back on target.
        let target = s.tip(l, &p);
        let back = s.inverse_bent(l, target, p.line_angle, p.bend).unwrap();
        s.joint_angles_into(&back, &mut q).unwrap();
        assert!((arm.tip(&q) - target).norm() < 1e-12, "{text}");
    }
}
