//! Every closed form used by the crate checked against forward kinematics (eqs 1–2).

use std::f64::consts::PI;

use kinematics::polygon::{
    chord_length, chord_length_derivatives, extension_from_chord, inscribed_circle, link_angle,
};
use kinematics::{arm::absolute_angles_into, Arm, Order, ShapeParams, Structure};
use nalgebra::Vector2;
use proptest::prelude::*;

const TOL: f64 = 1e-12;

fn joints_of(s: &Structure, p: &ShapeParams) -> Vec<f64> {
    let mut q = vec![0.0; s.links()];
    s.joint_angles_into(p, &mut q).unwrap();
    q
}

fn any_structure() -> impl Strategy<Value = Structure> {
    (2usize..=64, 0usize..=8, any::<bool>(), any::<bool>()).prop_map(
        |(m, k, line_first, mirrored)| {
            let order = if line_first {
                Order::LineFirst
            } else {
                Order::ArcFirst
            };
            Structure::new(m, k, order, mirrored).unwrap()
        },
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    /// Eq 14 and paper-notes §1: the standard P_m has its tip at (r_m, 0).
    #[test]
    fn standard_arc_tip_is_on_x_axis_at_chord(m in 2usize..=64, alpha in -1.0f64..=1.0) {
        let s = Structure::arc(m, false).unwrap();
        let q = joints_of(&s, &ShapeParams::new(alpha, 0.0, 0.0));
        let tip = Arm::new(m, 1.0).unwrap().tip(&q);
        prop_assert!((tip.x - chord_length(m, 1.0, alpha)).abs() < TOL, "{tip:?}");
        prop_assert!(tip.y.abs() < TOL);
    }

    /// Eq 12 corrected (paper-notes §2) against the running sum of eqs 6–7.
    #[test]
    fn link_angles_match_running_sum(m in 2usize..=64, alpha in -1.0f64..=1.0) {
        let s = Structure::arc(m, false).unwrap();
        let q = joints_of(&s, &ShapeParams::new(alpha, 0.0, 0.0));
        let mut psi = vec![0.0; m];
        absolute_angles_into(&q, &mut psi);
        for (i, p) in psi.iter().enumerate() {
            prop_assert!((p - link_angle(m, alpha, i + 1)).abs() < TOL);
        }
        prop_assert!((psi[m - 1] + q[0]).abs() < TOL, "psi_m = -theta_1");
    }

    /// Eq 40 for every structure form, against FK, with link length l.
    #[test]
    fn structure_tip_matches_fk(
        s in any_structure(), alpha in -1.0f64..=1.0, rot in -PI..PI, line in -PI..PI,
        l in 0.1f64..2.0,
    ) {
        let p = ShapeParams::new(alpha, rot, line);
        let q = joints_of(&s, &p);
        let fk = Arm::new(s.links(), l).unwrap().tip(&q);
        let closed = s.tip(l, &p);
        prop_assert!((fk - closed).norm() < TOL * s.links() as f64 * l, "{fk:?} vs {closed:?}");
    }

    /// The exact inverse round-trips α (α ≤ 0.9) and the tip (all α) to 1e-12.
    #[test]
    fn inverse_round_trips(s in any_structure(), alpha in -1.0f64..=1.0, rot in -PI..PI, line in -PI..PI) {
        let p = ShapeParams::new(alpha, rot, line);
        let q = joints_of(&s, &p);
        let arm = Arm::new(s.links(), 1.0).unwrap();
        let target = arm.tip(&q);
        let back = s.inverse(1.0, target, line).unwrap();
        if alpha <= 0.9 {
            prop_assert!((back.extension - alpha).abs() < TOL, "alpha {alpha} -> {}", back.extension);
        }
        let tip = arm.tip(&joints_of(&s, &back));
        prop_assert!((tip - target).norm() < TOL, "tip error {}", (tip - target).norm());
    }

    /// Fact 4: the inscribed centre is R_m from every link's line, on the inner
    /// (right-hand) side: the arc turns clockwise from its base.
    #[test]
    fn inscribed_circle_touches_every_link(m in 2usize..=64, alpha in -1.0f64..0.999) {
        let c = inscribed_circle(m, 1.0, alpha).unwrap();
        let s = Structure::arc(m, false).unwrap();
        let q = joints_of(&s, &ShapeParams::new(alpha, 0.0, 0.0));
        let mut pts = Vec::new();
        Arm::new(m, 1.0).unwrap().joint_positions_into(&q, &mut pts);
        for w in pts.windows(2) {
            let d = (w[1] - w[0]).normalize();
            let rel = c.centre - w[0];
            let dist = d.y * rel.x - d.x * rel.y; // signed: > 0 on the right
            prop_assert!((dist - c.radius).abs() < 1e-9 * c.radius.max(1.0), "{dist} vs {}", c.radius);
        }
    }

    /// dr/dα and d²r/dα² against central differences of eq 26.
    #[test]
    fn chord_derivatives_match_differences(m in 2usize..=64, alpha in -0.99f64..0.99) {
        let (r, dr, ddr) = chord_length_derivatives(m, 1.0, alpha);
        let h = 1e-5;
        let (rp, rm) = (chord_length(m, 1.0, alpha + h), chord_length(m, 1.0, alpha - h));
        prop_assert!((r - chord_length(m, 1.0, alpha)).abs() < 1e-12 * m as f64);
        prop_assert!((dr - (rp - rm) / (2.0 * h)).abs() < 1e-6 * m as f64);
        prop_assert!((ddr - (rp - 2.0 * r + rm) / (h * h)).abs() < 1e-3 * m as f64);
    }

    /// Joint rates `A·ṗ` agree with finite differences of the shape → joints map.
    #[test]
    fn joint_rates_match_differences(
        s in any_structure(), alpha in -1.0f64..=1.0, rot in -PI..PI, line in -PI..PI,
        da in -1.0f64..1.0, dr in -1.0f64..1.0, dl in -1.0f64..1.0, db in -1.0f64..1.0,
    ) {
        let rate = ShapeParams::new(da, dr, dl).with_bend(db);
        let h = 1e-6;
        let step = |k: f64| ShapeParams::new(alpha + k * da, rot + k * dr, line + k * dl).with_bend(0.2 + k * db);
        let (qp, qm) = (joints_of(&s, &step(h)), joints_of(&s, &step(-h)));
        let mut qd = vec![0.0; s.links()];
        s.joint_rates_into(&rate, &mut qd).unwrap();
        for i in 0..s.links() {
            prop_assert!((qd[i] - (qp[i] - qm[i]) / (2.0 * h)).abs() < 1e-7);
        }
    }

    /// inverse_rates: the joint velocities they imply move the FK tip at the asked velocity,
    /// and their accelerations match a difference of velocities along the path.
    /// (α ≥ −0.8: near the closed polygon the chord is tiny and a finite
    /// difference of θ_rm is ill-conditioned; `tip_motion_inverts_inverse_rates`
    /// covers the whole range exactly.)
    #[test]
    fn inverse_rates_reproduce_tip_motion(
        s in any_structure(), alpha in -0.8f64..0.9, rot in -PI..PI, line in -PI..PI,
        vx in -1.0f64..1.0, vy in -1.0f64..1.0, ax in -1.0f64..1.0, ay in -1.0f64..1.0,
        wl in -0.5f64..0.5, al in -0.5f64..0.5,
    ) {
        let l = 1.0;
        let p = ShapeParams::new(alpha, rot, line);
        let v = Vector2::new(vx, vy);
        let a = Vector2::new(ax, ay);
        let lr = ShapeParams::new(0.0, 0.0, wl);
        let la = ShapeParams::new(0.0, 0.0, al);
        let (rates, accs) = s.inverse_rates(l, &p, v, a, &lr, &la).unwrap();
        // Tip path x(t) = x0 + v t + a t²/2 with the line angle following its own rates.
        let x0 = s.tip(l, &p);
        let at = |t: f64| {
            let target = x0 + v * t + a * (0.5 * t * t);
            let line_t = line + wl * t + 0.5 * al * t * t;
            let mut pt = s.inverse(l, target, line_t).unwrap();
            pt.rotation = kinematics::unwrap_angle(pt.rotation, rot);
            joints_of(&s, &pt)
        };
        let h = 1e-4;
        let (q0, qp, qm) = (at(0.0), at(h), at(-h));
        let mut qd = vec![0.0; s.links()];
        let mut qdd = vec![0.0; s.links()];
        s.joint_rates_into(&rates, &mut qd).unwrap();
        s.joint_rates_into(&accs, &mut qdd).unwrap();
        let scale = 1.0 + rates.extension.abs() + accs.extension.abs();
        for i in 0..s.links() {
            prop_assert!((qd[i] - (qp[i] - qm[i]) / (2.0 * h)).abs() < 1e-5 * scale, "qd[{i}]");
            prop_assert!((qdd[i] - (qp[i] - 2.0 * q0[i] + qm[i]) / (h * h)).abs() < 1e-2 * scale, "qdd[{i}]");
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]
    /// tip_motion and inverse_rates are inverses; tip_motion's position is eq 40.
    #[test]
    fn tip_motion_inverts_inverse_rates(
        s in any_structure(), alpha in -0.95f64..0.9, rot in -PI..PI, line in -PI..PI, bend in -1.0f64..1.0,
        da in -1.0f64..1.0, dr in -1.0f64..1.0, dl in -1.0f64..1.0, db in -1.0f64..1.0,
        aa in -1.0f64..1.0, ar in -1.0f64..1.0, al in -1.0f64..1.0, ab in -1.0f64..1.0,
    ) {
        let bend = if s.order() == Order::ArcFirst && s.line_links() > 0 { bend } else { 0.0 };
        let (db, ab) = if bend == 0.0 { (0.0, 0.0) } else { (db, ab) };
        let (dl, al) = if s.line_links() == 0 { (0.0, 0.0) } else { (dl, al) };
        let p = ShapeParams::new(alpha, rot, line).with_bend(bend);
        let rates = ShapeParams::new(da, dr, dl).with_bend(db);
        let accs = ShapeParams::new(aa, ar, al).with_bend(ab);
        let (x, v, a) = s.tip_motion(1.0, &p, &rates, &accs);
        let q = joints_of(&s, &p);
        prop_assert!((Arm::new(s.links(), 1.0).unwrap().tip(&q) - x).norm() < TOL * s.links() as f64);
        let (r2, a2) = s.inverse_rates(1.0, &p, v, a, &rates, &accs).unwrap();
        prop_assert!((r2.extension - da).abs() < 1e-8 && (r2.rotation - dr).abs() < 1e-8);
        prop_assert!((a2.extension - aa).abs() < 1e-6 && (a2.rotation - ar).abs() < 1e-6);
    }
}

#[test]
fn edge_extensions() {
    for m in 2..=64 {
        let mf = m as f64;
        // α = 1: straight, r = m·l; α = 0: r = l/sin(π/(2m)); α = −1: closed, r = 0.
        assert!((chord_length(m, 1.0, 1.0) - mf).abs() < 1e-12);
        assert!((chord_length(m, 1.0, 0.0) - 1.0 / (PI / (2.0 * mf)).sin()).abs() < 1e-12 * mf);
        assert!(chord_length(m, 1.0, -1.0).abs() < 1e-12);
        assert_eq!(extension_from_chord(m, 1.0, mf).extension, 1.0);
        assert_eq!(extension_from_chord(m, 1.0, 0.0).extension, -1.0);
        let closed = Structure::arc(m, false).unwrap();
        let q = joints_of(&closed, &ShapeParams::new(-1.0, 0.3, 0.0));
        assert!(
            Arm::new(m, 1.0).unwrap().tip(&q).norm() < 1e-12,
            "closed m-gon returns to base"
        );
    }
}

#[test]
fn newton_converges_in_few_steps() {
    let mut worst = 0;
    for m in [2usize, 3, 6, 24, 64, 1000] {
        for i in 0..=200 {
            let alpha = -1.0 + 2.0 * i as f64 / 200.0;
            let r = chord_length(m, 1.0, alpha);
            let inv = extension_from_chord(m, 1.0, r);
            worst = worst.max(inv.iterations);
            let tip_err = (chord_length(m, 1.0, inv.extension) - r).abs();
            assert!(
                tip_err < 1e-12 * m as f64,
                "m={m} alpha={alpha}: chord error {tip_err}"
            );
        }
    }
    assert!(worst <= 6, "worst Newton iteration count {worst}");
}

#[test]
fn inverse_edge_cases() {
    let p4 = Structure::arc(4, false).unwrap();
    // Target on the base: closed 4-gon.
    let at_base = p4.inverse(1.0, Vector2::zeros(), 0.0).unwrap();
    assert_eq!(at_base.extension, -1.0);
    // Full reach: straight.
    let full = p4.inverse(1.0, Vector2::new(0.0, 4.0), 0.0).unwrap();
    assert_eq!(full.extension, 1.0);
    assert!((full.rotation - PI / 2.0).abs() < 1e-15);
    // Unreachable.
    let err = p4
        .inverse(1.0, Vector2::new(4.0 + 1e-9, 0.0), 0.0)
        .unwrap_err();
    assert!(
        matches!(err, kinematics::ShapeError::OutOfReach { arc_links: 4, .. }),
        "{err}"
    );
    assert!(
        err.to_string().contains("reaches at most 4.000000 m"),
        "{err}"
    );
    // Line subtracts from the reach: P2L2 with line pointing away from the target.
    let p2l2: Structure = "P2L2".parse().unwrap();
    assert!(p2l2.inverse(1.0, Vector2::new(3.5, 0.0), 0.0).is_ok());
    assert!(p2l2.inverse(1.0, Vector2::new(3.5, 0.0), PI).is_err());
    // NaN and infinity.
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        assert!(matches!(
            p4.inverse(1.0, Vector2::new(bad, 0.0), 0.0),
            Err(kinematics::ShapeError::NonFinite { .. })
        ));
        assert!(p2l2.inverse(1.0, Vector2::new(1.0, 0.0), bad).is_err());
    }
    // m < 2 and structures that do not fit.
    assert!(Structure::new(1, 3, Order::ArcFirst, false).is_err());
    assert!("P1L3".parse::<Structure>().is_err());
    assert!(p2l2.check_fits(5).is_err());
    assert!(p2l2.check_fits(4).is_ok());
    let mut short = vec![0.0; 3];
    assert!(p2l2
        .joint_angles_into(&ShapeParams::default(), &mut short)
        .is_err());
    assert!(Arm::new(1, 1.0).is_err());
    assert!(Arm::new(1025, 1.0).is_err());
    assert!(Arm::new(6, f64::NAN).is_err());
    assert!(Arm::new(6, 0.0).is_err());
}

#[test]
fn enumerate_counts_and_names() {
    assert_eq!(kinematics::enumerate(2).len(), 2);
    for n in 3..=40 {
        let all = kinematics::enumerate(n);
        assert_eq!(all.len(), 4 * (n - 2) + 2, "n = {n}");
        let mut names: Vec<String> = all.iter().map(|s| s.to_string()).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), all.len(), "all distinct");
        for s in &all {
            assert_eq!(s.links(), n);
            assert_eq!(s.to_string().parse::<Structure>().unwrap(), *s);
        }
    }
    assert_eq!(
        "P\u{304}4".parse::<Structure>().unwrap().to_string(),
        "Pbar4"
    );
    assert_eq!(
        "l2pbar3".parse::<Structure>().unwrap().to_string(),
        "L2Pbar3"
    );
    for bad in ["", "P", "Q3", "P3L", "P3L2P", "L2", "P-3"] {
        assert!(bad.parse::<Structure>().is_err(), "{bad}");
    }
}

#[test]
fn segment_distances() {
    use kinematics::collision::*;
    let v = |x: f64, y: f64| Vector2::new(x, y);
    assert_eq!(
        segment_distance(v(0.0, 0.0), v(1.0, 0.0), v(0.5, -1.0), v(0.5, 1.0)),
        0.0,
        "crossing"
    );
    assert!(
        (segment_distance(v(0.0, 0.0), v(1.0, 0.0), v(0.0, 2.0), v(1.0, 2.0)) - 2.0).abs() < 1e-15
    );
    assert!(
        (segment_distance(v(0.0, 0.0), v(1.0, 0.0), v(2.0, 1.0), v(3.0, 5.0)) - 2f64.sqrt()).abs()
            < 1e-15
    );
    let wall = vec![vec![v(-1.0, 1.5), v(5.0, 1.5)]];
    let pts = [v(0.0, 0.0), v(1.0, 0.0), v(1.0, 1.0)];
    assert!((clearance(&pts, &wall) - 0.5).abs() < 1e-15);
    assert_eq!(clearance(&pts, &[]), f64::INFINITY);
    let (d, n) = nearest_obstacle(v(1.0, 1.0), &wall).unwrap();
    assert!((d - 0.5).abs() < 1e-15 && (n - v(0.0, -1.0)).norm() < 1e-15);
    // A closed square arm (P4 at α = −1) touches itself only at shared joints.
    let sq = [
        v(0.0, 0.0),
        v(1.0, 0.0),
        v(1.0, 1.0),
        v(0.0, 1.0),
        v(0.0, 0.0),
    ];
    assert_eq!(self_clearance(&sq[..4]), 1.0);
    assert_eq!(self_clearance(&sq), 0.0, "link 4 ends on the base");
}
