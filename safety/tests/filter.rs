//! The safety filter's guarantees, on thousands of random inputs.

use proptest::prelude::*;
use safety::{FilterSettings, Outcome, SafetyFilter};

const DT: f64 = 0.001;

fn settings(w: f64) -> FilterSettings {
    FilterSettings::new(DT, w)
}

fn inside(out: &[f64], prev: &[f64], v: &[f64], a: &[f64]) -> Result<(), String> {
    for i in 0..out.len() {
        if !out[i].is_finite() {
            return Err(format!("joint {i} not finite"));
        }
        if out[i].abs() > v[i] + 1e-9 && out[i].abs() > prev[i].abs() {
            return Err(format!("joint {i}: |{}| > v {}", out[i], v[i]));
        }
        if (out[i] - prev[i]).abs() > a[i] * DT + 1e-9 {
            return Err(format!(
                "joint {i}: step {} > a·dt {}",
                out[i] - prev[i],
                a[i] * DT
            ));
        }
    }
    Ok(())
}

/// Runs `cases` deterministic cases of `strategy`; `check` returns whether the
/// case reached a solver (QP or active set). Fails if fewer than 80 % did, so
/// that the rows are tested where they bind, not only on the fast path.
fn solver_cases<S: Strategy>(
    cases: u32,
    strategy: S,
    check: impl Fn(S::Value) -> Result<bool, TestCaseError>,
) where
    S::Value: std::fmt::Debug,
{
    use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
    use std::sync::atomic::{AtomicU32, Ordering};
    let reached = AtomicU32::new(0);
    let mut runner = TestRunner::new_with_rng(
        Config {
            cases,
            failure_persistence: None,
            ..Config::default()
        },
        TestRng::deterministic_rng(RngAlgorithm::ChaCha),
    );
    runner
        .run(&strategy, |v| {
            if check(v)? {
                reached.fetch_add(1, Ordering::Relaxed);
            }
            Ok(())
        })
        .unwrap();
    let reached = reached.load(Ordering::Relaxed);
    assert!(
        reached * 10 >= cases * 8,
        "only {reached} of {cases} cases reached a solver"
    );
}

fn reached_solver(o: Outcome) -> bool {
    matches!(o, Outcome::Qp | Outcome::BoxActiveSet | Outcome::RowDual)
}

/// Per joint: the arm's velocity (up to twice its limit: a limit lowered under
/// a moving joint), how far the nominal asks it to step (in a·dt, at times
/// far beyond), v, a, and the Jacobian entries.
fn joint_case() -> impl Strategy<Value = (f64, f64, f64, f64, f64, f64)> {
    (
        -2.0f64..2.0,
        prop_oneof![8 => -3.0f64..3.0, 1 => -1e6f64..1e6],
        0.2f64..5.0,
        1.0f64..100.0,
        -1.0f64..1.0,
        -1.0f64..1.0,
    )
}

/// Output finite and inside the velocity and acceleration rows of the arm's
/// state; where the arm is faster than v + a·dt, it decelerates at exactly
/// a·dt; equal to the reference wherever the reference is feasible. The
/// nominal is built against an older state (up to 5 cycles), as after a
/// backlog: the rows hold against the state the filter is given.
#[test]
fn output_is_inside_the_rows_of_the_arms_state() {
    let strategy = (
        2usize..24,
        prop::collection::vec(joint_case(), 24),
        0.0f64..50.0,
        0usize..6,
    );
    solver_cases(3000, strategy, |(n, seed, w, age)| {
        let v: Vec<f64> = seed[..n].iter().map(|s| s.2).collect();
        let a: Vec<f64> = seed[..n].iter().map(|s| s.3).collect();
        let prev: Vec<f64> = seed[..n].iter().map(|s| s.0 * s.2).collect();
        // The reference's own state was `age` cycles ago; the arm has moved since.
        let old: Vec<f64> = (0..n)
            .map(|i| prev[i] - age as f64 * a[i] * DT * seed[i].4.signum())
            .collect();
        let nominal: Vec<f64> = (0..n).map(|i| old[i] + seed[i].1 * a[i] * DT).collect();
        let jx: Vec<f64> = seed[..n].iter().map(|s| s.4).collect();
        let jy: Vec<f64> = seed[..n].iter().map(|s| s.5).collect();
        let mut f = SafetyFilter::new(&v, &a, settings(w)).unwrap();
        let mut out = vec![0.0; n];
        let outcome = f.filter_into(&nominal, &jx, &jy, &vec![0.0; n], &prev, &mut out);
        inside(&out, &prev, &v, &a).map_err(TestCaseError::fail)?;
        for i in 0..n {
            let da = a[i] * DT;
            if prev[i].abs() - da > v[i] {
                let braked = prev[i] - da * prev[i].signum();
                prop_assert!(
                    (out[i] - braked).abs() <= 1e-12,
                    "joint {} faster than v: {} vs {}",
                    i,
                    out[i],
                    braked
                );
            }
        }
        let feasible = nominal
            .iter()
            .enumerate()
            .all(|(i, &u)| u.abs() <= v[i] && (u - prev[i]).abs() <= a[i] * DT);
        if feasible {
            prop_assert_eq!(outcome, Outcome::FastPath);
            prop_assert_eq!(&out, &nominal);
        }
        prop_assert_ne!(outcome, Outcome::BadInput);
        Ok(reached_solver(outcome))
    });
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]

    /// A non-finite entry anywhere (reference, Jacobian, state) is bad input:
    /// the output brakes inside the rows, finite.
    #[test]
    fn bad_input_brakes_inside_the_rows(
        n in 2usize..16,
        seed in prop::collection::vec(joint_case(), 16),
        bad in prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY)],
        slot in 0usize..4,
        at in 0usize..16,
    ) {
        let at = at % n;
        let v: Vec<f64> = seed[..n].iter().map(|s| s.2).collect();
        let a: Vec<f64> = seed[..n].iter().map(|s| s.3).collect();
        let prev: Vec<f64> = seed[..n].iter().map(|s| s.0.clamp(-1.0, 1.0) * s.2).collect();
        let mut nominal: Vec<f64> = seed[..n].iter().map(|s| s.1).collect();
        let mut jx: Vec<f64> = seed[..n].iter().map(|s| s.4).collect();
        let mut jy: Vec<f64> = seed[..n].iter().map(|s| s.5).collect();
        let mut q = vec![0.0; n];
        match slot {
            0 => nominal[at] = bad,
            1 => jx[at] = bad,
            2 => jy[at] = bad,
            _ => q[at] = bad,
        }
        let mut f = SafetyFilter::new(&v, &a, settings(10.0)).unwrap();
        let mut out = vec![0.0; n];
        let outcome = f.filter_into(&nominal, &jx, &jy, &q, &prev, &mut out);
        prop_assert_eq!(outcome, Outcome::BadInput);
        inside(&out, &prev, &v, &a).map_err(TestCaseError::fail)?;
    }

    /// With only velocity rows (huge acceleration limit) and w = 0, the QP optimum
    /// is the per-joint clamp.
    #[test]
    fn clamp_oracle(n in 2usize..32, seed in prop::collection::vec((-10.0f64..10.0, 0.1f64..3.0, -1.0f64..1.0, -1.0f64..1.0), 32)) {
        let nominal: Vec<f64> = seed[..n].iter().map(|s| s.0).collect();
        let v: Vec<f64> = seed[..n].iter().map(|s| s.1).collect();
        let a = vec![1e9; n];
        let jx: Vec<f64> = seed[..n].iter().map(|s| s.2).collect();
        let jy: Vec<f64> = seed[..n].iter().map(|s| s.3).collect();
        let mut f = SafetyFilter::new(&v, &a, settings(0.0)).unwrap();
        let mut out = vec![0.0; n];
        f.filter_into(&nominal, &jx, &jy, &vec![0.0; n], &vec![0.0; n], &mut out);
        for i in 0..n {
            let clamp = nominal[i].clamp(-v[i], v[i]);
            prop_assert!((out[i] - clamp).abs() < 1e-12, "joint {}: {} vs clamp {}", i, out[i], clamp);
        }
    }

    /// With the tip term (w > 0) the output satisfies the QP's optimality
    /// conditions: zero gradient on free joints, outward gradient on bound ones,
    /// whether the active-set loop or Clarabel solved it.
    #[test]
    fn output_is_the_qp_optimum(n in 2usize..32, w in 0.1f64..100.0, active_set in any::<bool>(),
        seed in prop::collection::vec((-6.0f64..6.0, 0.2f64..3.0, -1.0f64..1.0, -1.0f64..1.0), 32)) {
        let u: Vec<f64> = seed[..n].iter().map(|s| s.0).collect();
        let v: Vec<f64> = seed[..n].iter().map(|s| s.1).collect();
        let jx: Vec<f64> = seed[..n].iter().map(|s| s.2).collect();
        let jy: Vec<f64> = seed[..n].iter().map(|s| s.3).collect();
        let mut f = SafetyFilter::new(&v, &vec![1e9; n], FilterSettings { active_set, ..settings(w) }).unwrap();
        let mut out = vec![0.0; n];
        let outcome = f.filter_into(&u, &jx, &jy, &vec![0.0; n], &vec![0.0; n], &mut out);
        if outcome == Outcome::FastPath {
            return Ok(());
        }
        // Only box rows here: the active-set loop solves every case it is given.
        prop_assert_eq!(outcome, if active_set { Outcome::BoxActiveSet } else { Outcome::Qp });
        let tx: f64 = jx.iter().zip(&u).map(|(a, b)| a * b).sum();
        let ty: f64 = jy.iter().zip(&u).map(|(a, b)| a * b).sum();
        let vx: f64 = jx.iter().zip(&out).map(|(a, b)| a * b).sum::<f64>() - tx;
        let vy: f64 = jy.iter().zip(&out).map(|(a, b)| a * b).sum::<f64>() - ty;
        for j in 0..n {
            let g = (out[j] - u[j]) + w * (jx[j] * vx + jy[j] * vy);
            let scale = 1e-7 * (1.0 + w);
            if out[j] >= v[j] - 1e-12 {
                prop_assert!(g <= scale, "joint {} at +v pushes {}", j, g);
            } else if out[j] <= -v[j] + 1e-12 {
                prop_assert!(g >= -scale, "joint {} at -v pushes {}", j, g);
            } else {
                prop_assert!(g.abs() <= scale, "free joint {} gradient {} status {:?} polished {}", j, g, f.last_status(), f.polished());
            }
        }
    }
}

/// With position rows and the singularity row: velocity and acceleration rows
/// always hold; the position rows hold to 1e-9 wherever they can be met within
/// the acceleration window, and then the joint, held for 3 more cycles and
/// braked, stops inside them; the tip-speed rows hold to solver tolerance.
#[test]
fn position_and_singularity_rows_hold() {
    let strategy = (
        2usize..16,
        prop::collection::vec(
            (
                -6.0f64..6.0,
                -0.3f64..0.3,
                -1.0f64..1.0,
                -1.0f64..1.0,
                -1.2f64..1.2,
            ),
            16,
        ),
        0.0f64..0.5,
    );
    solver_cases(3000, strategy, |(n, seed, sigma_s)| {
        let v = vec![2.0; n];
        let a = vec![50.0; n];
        let (qmin, qmax, margin) = (vec![-1.0; n], vec![1.0; n], 0.05);
        let nominal: Vec<f64> = seed[..n].iter().map(|s| s.0).collect();
        let prev: Vec<f64> = seed[..n].iter().map(|s| s.1).collect();
        let jx: Vec<f64> = seed[..n].iter().map(|s| s.2).collect();
        let jy: Vec<f64> = seed[..n].iter().map(|s| s.3).collect();
        let q: Vec<f64> = seed[..n].iter().map(|s| s.4).collect();
        let settings = FilterSettings {
            singular_sigma: sigma_s,
            max_tip_speed: 1.0,
            hold_cycles: 3,
            ..settings(10.0)
        };
        let mut f = SafetyFilter::new(&v, &a, settings)
            .unwrap()
            .with_position_limits(&qmin, &qmax, margin)
            .unwrap();
        let mut out = vec![0.0; n];
        let outcome = f.filter_into(&nominal, &jx, &jy, &q, &prev, &mut out);
        inside(&out, &prev, &v, &a).map_err(TestCaseError::fail)?;
        for i in 0..n {
            let window = (
                (-v[i]).max(prev[i] - a[i] * DT),
                v[i].min(prev[i] + a[i] * DT),
            );
            let (low, high) = (q[i] - (qmin[i] + margin), qmax[i] - margin - q[i]);
            let (plo, phi) = (
                (-low / DT).max(-settings.stopping_speed(low, a[i])),
                (high / DT).min(settings.stopping_speed(high, a[i])),
            );
            if plo <= window.1 && phi >= window.0 {
                let next = q[i] + out[i] * DT;
                prop_assert!(
                    next >= qmin[i] + margin - 1e-9 && next <= qmax[i] - margin + 1e-9,
                    "joint {} to {}",
                    i,
                    next
                );
                // Held through a stall of `hold_cycles`, then braked at a·dt
                // per tick, as arm_sim does: it stops inside the margin.
                let (mut at, mut speed) = (q[i] + 4.0 * out[i] * DT, out[i]);
                while speed != 0.0 {
                    speed -= speed.clamp(-a[i] * DT, a[i] * DT);
                    at += speed * DT;
                }
                prop_assert!(
                    at >= qmin[i] + margin - 1e-9 && at <= qmax[i] - margin + 1e-9,
                    "joint {} stops at {}",
                    i,
                    at
                );
            }
        }
        if matches!(
            outcome,
            Outcome::Qp | Outcome::BoxActiveSet | Outcome::RowDual | Outcome::FastPath
        ) {
            let tx: f64 = jx.iter().zip(&out).map(|(a, b)| a * b).sum();
            let ty: f64 = jy.iter().zip(&out).map(|(a, b)| a * b).sum();
            let (mut aa, mut bb, mut cc) = (0.0, 0.0, 0.0);
            for j in 0..n {
                aa += jx[j] * jx[j];
                bb += jx[j] * jy[j];
                cc += jy[j] * jy[j];
            }
            let sigma = (0.5 * (aa + cc) - (0.25 * (aa - cc) * (aa - cc) + bb * bb).sqrt())
                .max(0.0)
                .sqrt();
            let reachable: f64 = (0..n).map(|j| (jx[j].abs() + jy[j].abs()) * 2.0).sum();
            let bound = settings.tip_speed_bound(sigma, reachable);
            // Box projection after the solve may move the tip by the joints' share of solver tolerance.
            prop_assert!(
                tx.abs() <= bound + 1e-6 && ty.abs() <= bound + 1e-6,
                "tip ({}, {}) vs bound {}",
                tx,
                ty,
                bound
            );
        }
        prop_assert_ne!(outcome, Outcome::BadInput);
        Ok(reached_solver(outcome))
    });
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    /// Barrier (obstacle) rows: where a row allows q̇ = 0 (the arm outside the
    /// safety distance), the output meets every row to solver tolerance, and
    /// the box rows exactly.
    #[test]
    fn barrier_rows_hold(
        n in 2usize..12,
        seed in prop::collection::vec((-4.0f64..4.0, -1.0f64..1.0, -1.0f64..1.0), 12),
        rows in prop::collection::vec((prop::collection::vec(-1.0f64..1.0, 12), 0.0f64..2.0), 0..4),
    ) {
        let v = vec![2.0; n];
        let a = vec![1e6; n];
        let nominal: Vec<f64> = seed[..n].iter().map(|s| s.0).collect();
        let jx: Vec<f64> = seed[..n].iter().map(|s| s.1).collect();
        let jy: Vec<f64> = seed[..n].iter().map(|s| s.2).collect();
        let settings = FilterSettings { barrier_rows: 4, ..settings(10.0) };
        let mut f = SafetyFilter::new(&v, &a, settings).unwrap();
        for (r, (c, slack)) in rows.iter().enumerate() {
            // lower = −slack ≤ 0: q̇ = 0 satisfies the row, so the QP is feasible.
            f.set_barrier(r, &c[..n], -slack);
        }
        let mut out = vec![0.0; n];
        let outcome = f.filter_into(&nominal, &jx, &jy, &vec![0.0; n], &vec![0.0; n], &mut out);
        prop_assert!(matches!(outcome, Outcome::Qp | Outcome::BoxActiveSet | Outcome::RowDual | Outcome::FastPath), "{:?}", outcome);
        for (c, slack) in &rows {
            let lhs: f64 = c[..n].iter().zip(&out).map(|(a, b)| a * b).sum();
            prop_assert!(lhs >= -slack - 1e-6, "barrier {} < {}", lhs, -slack);
        }
        prop_assert!(out.iter().all(|u| u.abs() <= 2.0));
        let nominal_meets_rows = rows
            .iter()
            .all(|(c, s)| c[..n].iter().zip(&nominal).map(|(a, b)| a * b).sum::<f64>() >= -s);
        if nominal_meets_rows && nominal.iter().all(|u| u.abs() <= 2.0) {
            prop_assert_eq!(outcome, Outcome::FastPath);
        }
        f.clear_barriers();
        f.set_barrier(0, &vec![f64::NAN; n], -1.0);
        prop_assert_eq!(f.filter_into(&nominal, &jx, &jy, &vec![0.0; n], &vec![0.0; n], &mut out), Outcome::BadInput);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    /// The active-set answer is the QP's optimum: on random arms, velocities,
    /// acceleration windows, position rows, barrier rows and singularity rows,
    /// whenever the filter keeps its own answer (box only, or through the dual
    /// with the barrier and tip rows), that answer meets every row to 1e-9, its
    /// cost is no higher than that of a filter that always runs Clarabel, and
    /// Clarabel's command lies as close to it as strong convexity says the
    /// optimum must (an interior point stops short of a barely-binding bound).
    /// When only the box binds, it also meets the box's KKT conditions to 1e-9.
    #[test]
    fn active_set_matches_clarabel(
        n in 2usize..40,
        w in 0.0f64..100.0,
        sigma_s in 0.0f64..0.3,
        seed in prop::collection::vec((-6.0f64..6.0, -2.0f64..2.0, -1.0f64..1.0, -1.0f64..1.0, -1.2f64..1.2), 40),
        rows in prop::collection::vec((prop::collection::vec(-1.0f64..1.0, 40), 0.0f64..3.0), 0..4),
    ) {
        let v = vec![2.0; n];
        let a = vec![300.0; n];
        let u: Vec<f64> = seed[..n].iter().map(|s| s.0).collect();
        let prev: Vec<f64> = seed[..n].iter().map(|s| s.1).collect();
        let jx: Vec<f64> = seed[..n].iter().map(|s| s.2).collect();
        let jy: Vec<f64> = seed[..n].iter().map(|s| s.3).collect();
        let q: Vec<f64> = seed[..n].iter().map(|s| s.4).collect();
        let build = |active_set| {
            let s = FilterSettings { active_set, singular_sigma: sigma_s, barrier_rows: 4, ..settings(w) };
            let mut f = SafetyFilter::new(&v, &a, s).unwrap()
                .with_position_limits(&vec![-1.0; n], &vec![1.0; n], 0.02).unwrap();
            for (r, (c, slack)) in rows.iter().enumerate() {
                f.set_barrier(r, &c[..n], -slack);
            }
            f
        };
        let (mut fast, mut slow) = (build(true), build(false));
        let (mut x, mut y) = (vec![0.0; n], vec![0.0; n]);
        let outcome = fast.filter_into(&u, &jx, &jy, &q, &prev, &mut x);
        let reference = slow.filter_into(&u, &jx, &jy, &q, &prev, &mut y);
        let tx: f64 = jx.iter().zip(&u).map(|(a, b)| a * b).sum();
        let ty: f64 = jy.iter().zip(&u).map(|(a, b)| a * b).sum();
        let tip = |c: &[f64]| {
            let vx: f64 = jx.iter().zip(c).map(|(a, b)| a * b).sum::<f64>();
            let vy: f64 = jy.iter().zip(c).map(|(a, b)| a * b).sum::<f64>();
            (vx, vy)
        };
        let cost = |c: &[f64]| {
            let (vx, vy) = tip(c);
            0.5 * c.iter().zip(&u).map(|(a, b)| (a - b) * (a - b)).sum::<f64>()
                + 0.5 * w * ((vx - tx).powi(2) + (vy - ty).powi(2))
        };
        match outcome {
            Outcome::BoxActiveSet | Outcome::RowDual => {
                // Clarabel is the reference where it converges. On a rare
                // near-degenerate case it stops at its iteration cap (one is in
                // the regressions file: n = 3, three barrier rows; it also
                // stops there with 1000 iterations); there only the rows and
                // the KKT conditions below are checked.
                let reference_ok = reference == Outcome::Qp;
                prop_assert!(
                    reference_ok || reference == Outcome::Relaxed,
                    "reference {:?}", reference
                );
                let (lo, hi) = (fast.bounds_lo(), fast.bounds_hi());
                for j in 0..n {
                    prop_assert!(x[j] >= lo[j] && x[j] <= hi[j], "joint {} outside its box", j);
                }
                let mut binding = false;
                for (c, slack) in &rows {
                    // A row asking more than the box gives is lowered to the box's most.
                    let most: f64 = (0..n).map(|j| (c[j] * lo[j]).max(c[j] * hi[j])).sum();
                    let lower = (-slack).min(most);
                    let lhs: f64 = c[..n].iter().zip(&x).map(|(a, b)| a * b).sum();
                    prop_assert!(lhs >= lower - 1e-9, "barrier {} < {}", lhs, lower);
                    binding |= lhs <= lower + 1e-9;
                }
                let (vx, vy) = tip(&x);
                let bound = fast.tip_bound();
                prop_assert!(vx.abs() <= bound + 1e-9 && vy.abs() <= bound + 1e-9, "tip ({}, {}) vs {}", vx, vy, bound);
                binding |= vx.abs() >= bound - 1e-9 || vy.abs() >= bound - 1e-9;
                if reference_ok {
                    prop_assert!(cost(&x) <= cost(&y) + 1e-9 * (1.0 + cost(&y)), "cost {} vs Clarabel {}", cost(&x), cost(&y));
                    // The cost's Hessian is ≥ I: a feasible y lies within
                    // √(2·(cost(y) − cost(x*))) of the optimum x*.
                    let gap = (cost(&y) - cost(&x)).max(0.0);
                    let dist2: f64 = x.iter().zip(&y).map(|(a, b)| (a - b) * (a - b)).sum();
                    prop_assert!(0.5 * dist2 <= gap + 1e-9 * (1.0 + cost(&y)), "½‖x − y‖² = {} > cost gap {} ({:?})", 0.5 * dist2, gap, slow.last_status());
                }
                if !binding {
                    let (ex, ey) = (vx - tx, vy - ty);
                    for j in 0..n {
                        let g = (x[j] - u[j]) + w * (jx[j] * ex + jy[j] * ey);
                        let tol = 1e-9 * (1.0 + w);
                        if x[j] == hi[j] && hi[j] > lo[j] {
                            prop_assert!(g <= tol, "joint {} at hi pushes {}", j, g);
                        } else if x[j] == lo[j] && hi[j] > lo[j] {
                            prop_assert!(g >= -tol, "joint {} at lo pushes {}", j, g);
                        } else if hi[j] > lo[j] {
                            prop_assert!(g.abs() <= tol, "free joint {} gradient {}", j, g);
                        }
                    }
                }
            }
            Outcome::Qp => prop_assert_eq!(reference, Outcome::Qp),
            other => prop_assert_eq!(other, reference),
        }
    }
}

/// A 100-link box-bound cycle, the case that cost a Clarabel solve of about
/// 1 ms per cycle: the active-set loop solves it, to Clarabel's answer.
#[test]
fn a_hundred_links_bound_by_the_box_skip_clarabel() {
    let n = 100;
    let arm = kinematics::Arm::new(n, 1.0).unwrap();
    let q: Vec<f64> = (0..n).map(|i| 0.05 * ((i as f64) * 0.3).sin()).collect();
    let (mut jx, mut jy) = (vec![0.0; n], vec![0.0; n]);
    arm.jacobian_into(&q, &mut jx, &mut jy);
    let prev: Vec<f64> = (0..n).map(|i| 0.5 * ((i as f64) * 0.7).cos()).collect();
    // Every joint asks for a step beyond its acceleration window (30·dt).
    let u: Vec<f64> = prev
        .iter()
        .enumerate()
        .map(|(i, p)| p + if i % 2 == 0 { 0.05 } else { -0.04 })
        .collect();
    let (v, a) = (vec![3.0; n], vec![30.0; n]);
    let mut fast = SafetyFilter::new(&v, &a, settings(10.0)).unwrap();
    let mut slow = SafetyFilter::new(
        &v,
        &a,
        FilterSettings {
            active_set: false,
            ..settings(10.0)
        },
    )
    .unwrap();
    let (mut x, mut y) = (vec![0.0; n], vec![0.0; n]);
    assert_eq!(
        fast.filter_into(&u, &jx, &jy, &q, &prev, &mut x),
        Outcome::BoxActiveSet
    );
    assert_eq!(
        slow.filter_into(&u, &jx, &jy, &q, &prev, &mut y),
        Outcome::Qp
    );
    let bound = (0..n)
        .filter(|&j| (x[j] - prev[j]).abs() >= 30.0 * DT - 1e-12)
        .count();
    assert!(bound > 10, "{bound} joints at their acceleration bound");
    for j in 0..n {
        assert!(
            (x[j] - y[j]).abs() <= 1e-7,
            "joint {j}: {} vs {}",
            x[j],
            y[j]
        );
        assert!((x[j] - prev[j]).abs() <= 30.0 * DT + 1e-12);
    }
}

/// Near full extension the allowed tip speed shrinks smoothly with σ_min; away
/// from it the row is off (only an absolute cap, if set, applies).
#[test]
fn tip_speed_bound_shrinks_with_sigma() {
    let s = FilterSettings {
        singular_sigma: 0.1,
        ..FilterSettings::new(DT, 1.0)
    };
    assert_eq!(s.tip_speed_bound(0.5, 4.0), f64::INFINITY);
    assert_eq!(s.tip_speed_bound(0.1, 4.0), f64::INFINITY);
    assert!((s.tip_speed_bound(0.05, 4.0) - 1.0).abs() < 1e-12);
    assert!(
        (s.tip_speed_bound(0.0, 4.0) - 0.4).abs() < 1e-12,
        "a floor lets the arm leave the singularity"
    );
    let capped = FilterSettings {
        max_tip_speed: 2.0,
        ..s
    };
    assert_eq!(capped.tip_speed_bound(0.5, 4.0), 2.0);
    assert_eq!(
        FilterSettings::new(DT, 1.0).tip_speed_bound(0.0, 4.0),
        f64::INFINITY
    );
}

/// When limits bind, the tip-velocity term keeps the tip on course better than
/// per-joint clamping (the arm's redundancy is used).
#[test]
fn tip_term_beats_clamping_when_limits_bind() {
    let n = 6;
    let v = vec![1.0; n];
    let a = vec![1e9; n];
    // A curled arm's Jacobian rows.
    let arm = kinematics::Arm::new(n, 1.0).unwrap();
    let q = [1.0, -0.6, -0.6, -0.6, -0.6, -0.6];
    let (mut jx, mut jy) = (vec![0.0; n], vec![0.0; n]);
    arm.jacobian_into(&q, &mut jx, &mut jy);
    let nominal = [2.5, -0.3, 0.2, 0.1, 1.8, -0.4];
    let tip = |u: &[f64]| {
        (
            jx.iter().zip(u).map(|(a, b)| a * b).sum::<f64>(),
            jy.iter().zip(u).map(|(a, b)| a * b).sum::<f64>(),
        )
    };
    let (tx, ty) = tip(&nominal);
    let clamp: Vec<f64> = nominal.iter().map(|u| u.clamp(-1.0, 1.0)).collect();
    let (cx, cy) = tip(&clamp);
    let mut f = SafetyFilter::new(&v, &a, settings(100.0)).unwrap();
    let mut out = vec![0.0; n];
    assert_eq!(
        f.filter_into(&nominal, &jx, &jy, &q, &[0.0; 6], &mut out),
        Outcome::BoxActiveSet
    );
    let (qx, qy) = tip(&out);
    let clamp_err = ((cx - tx).powi(2) + (cy - ty).powi(2)).sqrt();
    let qp_err = ((qx - tx).powi(2) + (qy - ty).powi(2)).sqrt();
    assert!(out.iter().all(|u| u.abs() <= 1.0 + 1e-12));
    assert!(
        qp_err < 0.25 * clamp_err,
        "QP tip error {qp_err} vs clamp {clamp_err}"
    );
}

#[test]
fn bad_limits_are_refused() {
    assert!(SafetyFilter::new(&[1.0, 0.0], &[1.0, 1.0], settings(1.0)).is_err());
    assert!(SafetyFilter::new(&[1.0, 1.0], &[1.0], settings(1.0)).is_err());
    assert!(SafetyFilter::new(&[1.0, f64::NAN], &[1.0, 1.0], settings(1.0)).is_err());
    assert!(SafetyFilter::new(&[1.0], &[1.0], FilterSettings::new(0.0, 1.0)).is_err());
}

#[test]
fn brake_reaches_zero_within_the_acceleration_limit() {
    let f = SafetyFilter::new(&[2.0; 3], &[10.0; 3], settings(1.0)).unwrap();
    let mut v = vec![1.5, -0.004, f64::NAN];
    let mut out = vec![0.0; 3];
    for _ in 0..200 {
        f.brake_into(&v, &mut out);
        for i in 0..3 {
            let prev = if v[i].is_finite() { v[i] } else { 0.0 };
            assert!((out[i] - prev).abs() <= 10.0 * DT + 1e-12);
        }
        v.copy_from_slice(&out);
    }
    assert_eq!(v, vec![0.0; 3]);
}

/// Reusing the solver with `update_*` gives what a fresh solver gives.
#[test]
fn updated_solver_matches_a_fresh_one() {
    let settings = |w| FilterSettings {
        active_set: false,
        ..settings(w)
    };
    let n = 8;
    let v = vec![1.0; n];
    let a = vec![1e6; n];
    let case = |k: f64| {
        let u: Vec<f64> = (0..n).map(|i| 2.0 * ((i as f64 + k) * 1.7).sin()).collect();
        let jx: Vec<f64> = (0..n).map(|i| ((i as f64) * 0.9 + k).cos()).collect();
        let jy: Vec<f64> = (0..n).map(|i| ((i as f64) * 1.3 - k).sin()).collect();
        (u, jx, jy)
    };
    let mut reused = SafetyFilter::new(&v, &a, settings(10.0)).unwrap();
    let mut out = vec![0.0; n];
    for k in 0..5 {
        let (u, jx, jy) = case(k as f64);
        reused.filter_into(&u, &jx, &jy, &vec![0.0; n], &vec![0.0; n], &mut out);
    }
    let (u, jx, jy) = case(7.0);
    assert_eq!(
        reused.filter_into(&u, &jx, &jy, &vec![0.0; n], &vec![0.0; n], &mut out),
        Outcome::Qp
    );
    let mut fresh = SafetyFilter::new(&v, &a, settings(10.0)).unwrap();
    let mut expect = vec![0.0; n];
    fresh.filter_into(&u, &jx, &jy, &vec![0.0; n], &vec![0.0; n], &mut expect);
    for i in 0..n {
        assert!(
            (out[i] - expect[i]).abs() < 1e-9,
            "joint {i}: {} vs {}",
            out[i],
            expect[i]
        );
    }
}

/// An infeasible QP (two rows no command in the box can meet together)
/// answers with its box-only optimum, inside every box row, and says so; it
/// never brakes blind to the rows: the certificate judges that answer next
/// (see `tests/certification.rs`). A single row asking more than the box
/// gives is lowered to what the box gives, so it alone stays feasible.
#[test]
fn infeasible_rows_relax_to_the_box_optimum() {
    let n = 4;
    let v = vec![1.0; n];
    let a = vec![100.0; n];
    let settings = FilterSettings {
        barrier_rows: 2,
        ..settings(1.0)
    };
    let prev = [0.5, -0.5, 0.05, 0.0];
    let nominal = [2.0, 2.0, 2.0, 2.0];
    let mut out = vec![0.0; n];
    // One row asking Σq̇ ≥ 100 with |q̇_i| ≤ 1: lowered to the box's best.
    let mut f = SafetyFilter::new(&v, &a, settings).unwrap();
    f.set_barrier(0, &[1.0; 4], 100.0);
    let outcome = f.filter_into(&nominal, &[1.0; 4], &[0.0; 4], &[0.0; 4], &prev, &mut out);
    assert!(outcome != Outcome::Relaxed, "{outcome:?}");
    let hi: Vec<f64> = prev.iter().map(|p| (p + a[0] * DT).min(1.0)).collect();
    for i in 0..n {
        assert!(
            (out[i] - hi[i]).abs() < 1e-6,
            "joint {i}: {} vs the box's top {}",
            out[i],
            hi[i]
        );
    }
    // Two rows that contradict each other: relaxed.
    f.set_barrier(1, &[-1.0; 4], 100.0);
    let outcome = f.filter_into(&nominal, &[1.0; 4], &[0.0; 4], &[0.0; 4], &prev, &mut out);
    assert_eq!(outcome, Outcome::Relaxed);
    for i in 0..n {
        assert!(
            (out[i] - prev[i]).abs() <= a[i] * DT + 1e-12 && out[i].abs() <= v[i] + 1e-12,
            "joint {i} inside its box: {}",
            out[i]
        );
    }
    // The box-only optimum: the nominal pushed to the top of each window.
    for i in 0..n {
        assert!(
            (out[i] - hi[i]).abs() < 1e-6,
            "joint {i}: {} vs {}",
            out[i],
            hi[i]
        );
    }
}

/// Barrier and tip-speed rows binding, 500 seeded cases at n = 6 to 100: the
/// dual solve answers nearly all of them without Clarabel, with a row binding
/// in most, and each answer meets every row, costs no more than Clarabel's, and
/// lies as close to Clarabel's as strong convexity says the optimum must.
#[test]
fn binding_rows_are_solved_without_clarabel() {
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut rand = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    let (mut ours, mut with_row_binding, mut cases) = (0, 0, 0);
    for case in 0..500 {
        let n = [6, 24, 100][case % 3];
        let arm = kinematics::Arm::new(n, 1.0).unwrap();
        let q: Vec<f64> = (0..n).map(|_| 0.4 * rand()).collect();
        let (mut jx, mut jy) = (vec![0.0; n], vec![0.0; n]);
        arm.jacobian_into(&q, &mut jx, &mut jy);
        let prev: Vec<f64> = (0..n).map(|_| 0.5 * rand()).collect();
        let u: Vec<f64> = prev.iter().map(|p| p + 0.1 * rand()).collect();
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        // Rows that q̇ = prev meets (so the QP is feasible) and u breaks.
        let s = FilterSettings {
            barrier_rows: 2,
            max_tip_speed: dot(&jx, &prev).abs().max(dot(&jy, &prev).abs()) + 0.3 * rand().abs(),
            ..settings(10.0)
        };
        let (v, a) = (vec![3.0; n], vec![30.0; n]);
        let mut fast = SafetyFilter::new(&v, &a, s).unwrap();
        let mut slow = SafetyFilter::new(
            &v,
            &a,
            FilterSettings {
                active_set: false,
                ..s
            },
        )
        .unwrap();
        // A wall the tip is heading for: sgn·J_y·q̇ may grow by half of what u asks.
        let change = dot(&jy, &u) - dot(&jy, &prev);
        let sgn = change.signum();
        let cap = sgn * dot(&jy, &prev) + 0.5 * change.abs();
        let down: Vec<f64> = jy.iter().map(|v| -sgn * v).collect();
        for f in [&mut fast, &mut slow] {
            f.set_barrier(0, &down, -cap);
        }
        let (mut x, mut y) = (vec![0.0; n], vec![0.0; n]);
        let outcome = fast.filter_into(&u, &jx, &jy, &q, &prev, &mut x);
        if outcome == Outcome::FastPath {
            continue;
        }
        cases += 1;
        assert_eq!(
            slow.filter_into(&u, &jx, &jy, &q, &prev, &mut y),
            Outcome::Qp
        );
        let lhs: f64 = down.iter().zip(&x).map(|(a, b)| a * b).sum();
        // To rounding of the row's terms (J_y·q̇ reaches 100 m/s at n = 100).
        let row_scale = 1.0 + cap.abs() + down.iter().map(|d| d.abs() * 3.0).sum::<f64>();
        assert!(
            lhs >= -cap - 1e-11 * row_scale,
            "case {case} ({outcome:?}): barrier {lhs} < {}",
            -cap
        );
        let vx: f64 = jx.iter().zip(&x).map(|(a, b)| a * b).sum();
        let vy: f64 = jy.iter().zip(&x).map(|(a, b)| a * b).sum();
        let bound = fast.tip_bound();
        let tip_scale = 1.0 + bound + jx.iter().chain(&jy).map(|d| d.abs() * 3.0).sum::<f64>();
        assert!(
            vx.abs() <= bound + 1e-11 * tip_scale && vy.abs() <= bound + 1e-11 * tip_scale,
            "case {case} ({outcome:?}): tip ({vx}, {vy}) vs {bound}"
        );
        if matches!(outcome, Outcome::BoxActiveSet | Outcome::RowDual) {
            ours += 1;
            with_row_binding += usize::from(lhs <= -cap + 1e-9 || vx.abs() >= bound - 1e-9);
            let tx = dot(&jx, &u);
            let ty = dot(&jy, &u);
            let cost = |c: &[f64]| {
                let (ex, ey) = (dot(&jx, c) - tx, dot(&jy, c) - ty);
                0.5 * c
                    .iter()
                    .zip(&u)
                    .map(|(a, b)| (a - b) * (a - b))
                    .sum::<f64>()
                    + 5.0 * (ex * ex + ey * ey)
            };
            assert!(
                cost(&x) <= cost(&y) + 1e-9 * (1.0 + cost(&y)),
                "case {case}: cost {} vs Clarabel {}",
                cost(&x),
                cost(&y)
            );
            // The cost's Hessian is ≥ I, so a feasible y lies within
            // √(2·(cost(y) − cost(x*))) of the optimum x*.
            let gap = (cost(&y) - cost(&x)).max(0.0);
            let dist2: f64 = x.iter().zip(&y).map(|(a, b)| (a - b) * (a - b)).sum();
            assert!(
                0.5 * dist2 <= gap + 1e-9 * (1.0 + cost(&y)),
                "case {case}: ½‖x − y‖² = {} > cost gap {gap}",
                0.5 * dist2
            );
        }
    }
    assert!(cases > 400, "{cases} QP cases");
    assert!(
        ours * 100 >= cases * 95,
        "{ours} of {cases} without Clarabel"
    );
    assert!(
        with_row_binding * 2 >= ours,
        "{with_row_binding} of {ours} with a row binding"
    );
}

/// The row's braking cap budgets a brake *along the row*; the drive brakes
/// joint by joint, and the receding joint stops first. A two-link arm along
/// +y, the tip approaching a wall at +x at 1.1 m/s (joint 1 at −1 rad/s with
/// a = 10, joint 2 at +0.9 rad/s with a = 100): the cap allows that approach
/// with 30 mm of room, but the joint-wise brake closes about 95 mm. The
/// certificate refuses it there and passes it with 0.2 m of room.
#[test]
fn the_certificate_refuses_what_the_row_cap_lets_through() {
    use kinematics::{Arm, Drive};
    use nalgebra::Vector2;
    use safety::certify::{Breach, Certifier};
    let a = [10.0, 100.0];
    let f = SafetyFilter::new(&[3.0; 2], &a, settings(10.0)).unwrap();
    let arm = Arm::new(2, 1.0).unwrap();
    let q = [std::f64::consts::FRAC_PI_2, 0.0];
    let qd = [-1.0, 0.9];
    // The tip's row with the normal from the wall (−x).
    let mut row = [0.0; 2];
    safety::barrier::link_point_row(&q, 1.0, 2, 1.0, Vector2::new(-1.0, 0.0), &mut row);
    let approach = -(row[0] * qd[0] + row[1] * qd[1]);
    assert!((approach - 1.1).abs() < 1e-9, "{approach}");
    let d_safe = 0.05;
    let certify = |room: f64| {
        let x = d_safe + room;
        let wall = vec![vec![Vector2::new(x, -5.0), Vector2::new(x, 5.0)]];
        let drive = Drive::new(&a, DT, 0.0, 0);
        let inf = [f64::INFINITY; 2];
        Certifier::new(arm, drive, &wall, d_safe, 0.01, &[-inf[0]; 2], &inf).certify(&q, &qd, &qd)
    };
    assert!(
        f.approach_cap(&row, 0.03) > approach,
        "the row alone lets it through"
    );
    let near = certify(0.03);
    assert!(
        matches!(near, Err(Breach::Obstacle { link: 1, .. })),
        "{near:?}"
    );
    assert_eq!(certify(0.2), Ok(()));
}

/// Where the exact dual gives up without a proof (small random QPs, a few
/// per cent of them), the filter with `elastic` answers without Clarabel:
/// inside the box, no dearer than Clarabel's exact optimum (it may give up a
/// little of a row, never of the cost), and with its rows short by at most
/// 1e-4 of their size where Clarabel shows they can hold. The stack's filter is built so
/// (`FilterCycle`), since the certificate judges every answer.
#[test]
fn the_elastic_qp_answers_where_the_dual_gives_up() {
    let mut seed = 11u64;
    let mut rnd = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    let n = 3;
    let (v, a) = (vec![1.0; n], vec![1e6; n]);
    let build = |active_set: bool, elastic: bool| {
        SafetyFilter::new(
            &v,
            &a,
            FilterSettings {
                barrier_rows: 3,
                active_set,
                elastic,
                ..settings(0.5)
            },
        )
        .unwrap()
    };
    let (mut cases, mut feasible, mut worst_short) = (0, 0, 0.0f64);
    for t in 0..20_000 {
        let u: Vec<f64> = (0..n).map(|_| 2.0 * rnd()).collect();
        let jx: Vec<f64> = (0..n).map(|_| rnd()).collect();
        let jy: Vec<f64> = (0..n).map(|_| rnd()).collect();
        let rows: Vec<(Vec<f64>, f64)> = (0..1 + t % 3)
            .map(|_| {
                let c: Vec<f64> = (0..n).map(|_| (3.0 * rnd()).round()).collect();
                let most: f64 = c.iter().map(|x| x.abs()).sum();
                (c, most - 0.5 * (3.0 * rnd().abs()).round())
            })
            .collect();
        let (mut fast, mut exact) = (build(true, true), build(false, false));
        for f in [&mut fast, &mut exact] {
            for (r, (c, h)) in rows.iter().enumerate() {
                f.set_barrier(r, c, *h);
            }
        }
        let (mut x, mut y) = (vec![0.0; n], vec![0.0; n]);
        let zero = vec![0.0; n];
        fast.filter_into(&u, &jx, &jy, &zero, &zero, &mut x);
        if fast.fast_path_misses().elastic == 0 {
            continue;
        }
        cases += 1;
        assert!(x.iter().all(|q| q.abs() <= 1.0 + 1e-12), "{x:?}");
        if exact.filter_into(&u, &jx, &jy, &zero, &zero, &mut y) != Outcome::Qp {
            continue;
        }
        feasible += 1;
        let (tx, ty): (f64, f64) = (
            jx.iter().zip(&u).map(|(j, u)| j * u).sum(),
            jy.iter().zip(&u).map(|(j, u)| j * u).sum(),
        );
        let cost = |c: &[f64]| {
            let vx: f64 = jx.iter().zip(c).map(|(j, q)| j * q).sum();
            let vy: f64 = jy.iter().zip(c).map(|(j, q)| j * q).sum();
            0.5 * c
                .iter()
                .zip(&u)
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f64>()
                + 0.25 * ((vx - tx).powi(2) + (vy - ty).powi(2))
        };
        assert!(
            cost(&x) <= cost(&y) + 1e-6 * (1.0 + cost(&y)),
            "case {t}: elastic cost {} > Clarabel's {}",
            cost(&x),
            cost(&y)
        );
        for (c, h) in &rows {
            let most: f64 = c.iter().map(|x| x.abs()).sum();
            let lhs: f64 = c.iter().zip(&x).map(|(a, b)| a * b).sum();
            // On the row's own scale, 1 + |h| + Σ|c_j|·max|q̇_j|.
            worst_short = worst_short.max((h.min(most) - lhs) / (1.0 + h.abs() + most));
        }
    }
    eprintln!("{cases} elastic cases, {feasible} feasible, worst shortfall {worst_short:.2e}");
    assert!(
        cases >= 100 && feasible >= 50,
        "{cases} cases, {feasible} feasible"
    );
    assert!(
        worst_short <= 1e-4,
        "rows short by {worst_short} of their size"
    );
}
