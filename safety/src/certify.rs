//! The certificate every command needs before it reaches the arm: a
//! backup-set check against the drive the stack really has
//! ([`kinematics::drive`]).
//!
//! A command u at state (q, q̇) is *certified* when, for every m in 1..=H+1,
//! the plan "u applied for m ticks, then the drive's brake until rest" keeps
//! every tick of it
//! - every link at least d_safe from every obstacle segment,
//! - every two links that share no joint at least the self margin apart,
//! - every joint inside its hard position bounds.
//!
//! Those plans are exactly what the drive may do with u: apply it, hold it up
//! to H more ticks while no new command comes, then brake; a brake flag sent
//! at any tick starts the brake there. So once one command is certified, the
//! brake from any state it leads to is safe too, and a cycle whose command
//! fails the check sends the brake instead: safe by induction from a
//! certified start (a start at rest outside every margin is one).
//!
//! The check is exact at the ticks, with the nonlinear kinematics and every
//! segment, so it needs no linearisation, curvature term or nearest-feature
//! rule. It is cheap by conservative advancement: a point of link j moves at
//! most `l·Σ_{i≤j} (j − i + 1)·|Δθ_i|`, so a link whose clearance exceeds that
//! bound for the joints' travel since its last exact check needs no new one.
//! Far from every obstacle one bound over all plans settles the command.
//!
//! The parts: `bounds` (those bounds, and the screen that picks what the
//! plans must watch), `rollout` (the plans, tick by tick, and their exact
//! checks) and `geometry` (joint positions along a plan, and clearances).
//! This module holds the certifier's state and decides which of them run.

mod bounds;
mod geometry;
mod rollout;

use kinematics::drive::Drive;
use kinematics::Arm;
use nalgebra::Vector2;

use geometry::self_clearance;

/// Why a command was refused.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Breach {
    /// Link `link` (0-based) would come within `clearance` m of an obstacle,
    /// at tick `tick` of the plan that holds the command `hold` ticks.
    Obstacle {
        hold: u32,
        tick: usize,
        link: usize,
        clearance: f64,
    },
    /// Two links that share no joint would come within `clearance` m.
    SelfContact {
        hold: u32,
        tick: usize,
        clearance: f64,
    },
    /// Joint `joint` would leave its hard bounds.
    Position {
        hold: u32,
        tick: usize,
        joint: usize,
    },
    /// A plan did not settle within the tick budget, or the input was not finite.
    Unsettled,
    /// The cycle's work budget ([`Certifier::with_budget`]) ran out before
    /// the command was shown safe.
    OverBudget,
}

/// What the checks cost, counted since `new`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct CertifyCounts {
    /// Commands checked, and how many one bound over all plans settled.
    pub checked: u64,
    pub settled_by_bound: u64,
    /// Plan ticks simulated and exact clearance checks of one link.
    pub plan_ticks: u64,
    pub link_checks: u64,
    pub refused: u64,
    /// Refusals found where the last one breached, before any plan ran.
    pub refused_where_last: u64,
    /// Refusals because the cycle's work budget ran out.
    pub over_budget: u64,
}

/// The certifier of one arm, its scene and its drive. Allocates in `new` only.
pub struct Certifier {
    arm: Arm,
    drive: Drive,
    margin: f64,
    self_margin: f64,
    segments: Vec<[Vector2<f64>; 2]>,
    position_min: Vec<f64>,
    position_max: Vec<f64>,
    max_ticks: usize,
    /// Link-ticks (plan ticks × links) one cycle may spend, and spent so far.
    budget: u64,
    spent: u64,
    counts: CertifyCounts,
    // Work arrays.
    q: Vec<f64>,
    v: Vec<f64>,
    travel: Vec<f64>,
    /// What the brake may still add to each joint's travel (`settled`).
    rest: Vec<f64>,
    bound: Vec<f64>,
    points: Vec<Vector2<f64>>,
    /// Links the bound over all plans did not settle.
    watched: Vec<usize>,
    /// Per link: clearance at its last exact check, and the bound then.
    link_clearance: Vec<f64>,
    link_bound_then: Vec<f64>,
    /// Pairs of links the screen did not settle, with their clearance at the
    /// last exact check and the relative bound then.
    pairs: Vec<WatchedPair>,
    /// Prefix sums of the travel (Σ_{k<i} t_k and Σ_{k<i} k·t_k), written by
    /// `link_bounds`, for the relative bound of a pair.
    prefix: Vec<[f64; 2]>,
    /// More pairs need watching than `pairs` holds: the whole-arm check
    /// (every pair at once, against twice the widest bound) stands in.
    check_self: bool,
    check_position: bool,
    /// The state and travel the watched sets were screened for, and the
    /// verdict of the screen: a command whose travel is no larger reuses them.
    screened: Option<Result<(), Breach>>,
    screened_joints: Vec<f64>,
    screened_velocity: Vec<f64>,
    screened_travel: Vec<f64>,
    /// The state every plan starts from: its joints and, per link, the
    /// cosine and sine of its absolute angle ψ_j (for [`Self::points_at_q`]).
    start_joints: Vec<f64>,
    start_psi: Vec<f64>,
    start_angle: Vec<[f64; 2]>,
    /// Work arrays of `points_at_q`: Δψ_j, then each link's direction.
    turned: Vec<f64>,
    direction: Vec<[f64; 2]>,
    /// Where the last refused command breached (plan m, tick, link): the
    /// next check looks there first ([`Self::breaches_where_last_did`]).
    last_breach_at: Option<(u32, usize, usize)>,
    /// The watched link that kept the last `settled` test from passing.
    unsettled_link: Option<usize>,
}

/// A pair of links (i < j − 1, 0-based) close enough to need exact checks.
#[derive(Debug, Clone, Copy)]
struct WatchedPair {
    i: u32,
    j: u32,
    /// Exact at tick 0, and at the last exact check of the present plan.
    clearance_at_start: f64,
    clearance: f64,
    bound_then: f64,
}

/// Watched pairs held at most (beyond, the whole-arm self check stands in).
const MAX_WATCHED_PAIRS: usize = 1 << 14;

impl Certifier {
    /// `obstacles` as polylines (a single point is a point obstacle);
    /// `position_min`/`max` may hold ±∞.
    pub fn new(
        arm: Arm,
        drive: Drive,
        obstacles: &[Vec<Vector2<f64>>],
        margin: f64,
        self_margin: f64,
        position_min: &[f64],
        position_max: &[f64],
    ) -> Self {
        let n = arm.links();
        let segments = kinematics::collision::segments_of(obstacles);
        let max_ticks = 200_000;
        Self {
            arm,
            drive,
            margin,
            self_margin,
            segments,
            position_min: position_min.to_vec(),
            position_max: position_max.to_vec(),
            max_ticks,
            budget: u64::MAX,
            spent: 0,
            counts: CertifyCounts::default(),
            q: vec![0.0; n],
            v: vec![0.0; n],
            travel: vec![0.0; n],
            rest: vec![0.0; n],
            bound: vec![0.0; n],
            points: Vec::with_capacity(n + 1),
            watched: Vec::with_capacity(n),
            link_clearance: vec![0.0; n],
            link_bound_then: vec![0.0; n],
            pairs: Vec::with_capacity((n * n.saturating_sub(1) / 2).min(MAX_WATCHED_PAIRS)),
            prefix: vec![[0.0; 2]; n + 1],
            check_self: false,
            check_position: false,
            screened: None,
            screened_joints: vec![0.0; n],
            screened_velocity: vec![0.0; n],
            screened_travel: vec![0.0; n],
            start_joints: vec![0.0; n],
            start_psi: vec![0.0; n],
            start_angle: vec![[1.0, 0.0]; n],
            turned: vec![0.0; n],
            direction: vec![[1.0, 0.0]; n],
            last_breach_at: None,
            unsettled_link: None,
        }
    }

    /// Bounds the work of one cycle (from [`Certifier::begin_cycle`] to the
    /// next) to `link_ticks` plan ticks × links: a command not shown safe
    /// within it is refused ([`Breach::OverBudget`]), so the drive's brake,
    /// certified by induction, goes out. Safety never depends on the budget;
    /// the cost of a cycle does.
    pub fn with_budget(mut self, link_ticks: u64) -> Self {
        self.budget = link_ticks;
        self
    }

    /// Starts a cycle's budget.
    pub fn begin_cycle(&mut self) {
        self.spent = 0;
    }

    /// Whether one more plan tick fits in the cycle's budget (and counts it).
    fn spend_tick(&mut self) -> bool {
        self.spent = self.spent.saturating_add(self.q.len() as u64);
        self.spent <= self.budget
    }

    /// What the checks have cost since `new`.
    pub fn counts(&self) -> CertifyCounts {
        self.counts
    }

    /// The drive the plans are rolled out against.
    pub fn drive(&self) -> &Drive {
        &self.drive
    }

    /// d_safe, m.
    pub fn margin(&self) -> f64 {
        self.margin
    }

    /// Whether state (`joints`, `velocity`) is clear now: every link ≥ d_safe
    /// from every obstacle, self margin kept, inside the bounds.
    pub fn state_is_clear(&mut self, joints: &[f64]) -> bool {
        self.arm.joint_positions_into(joints, &mut self.points);
        let n = self.arm.links();
        let links_clear = (0..n).all(|j| self.link_clearance_now(j) >= self.margin);
        let inside =
            (0..n).all(|i| joints[i] >= self.position_min[i] && joints[i] <= self.position_max[i]);
        links_clear && inside && self_clearance(&self.points, f64::INFINITY) >= self.self_margin
    }

    /// Certifies command `command` at state (`joints`, `velocity`).
    ///
    /// # Errors
    /// The first [`Breach`] found.
    pub fn certify(
        &mut self,
        joints: &[f64],
        velocity: &[f64],
        command: &[f64],
    ) -> Result<(), Breach> {
        let n = self.arm.links();
        self.counts.checked += 1;
        let finite = |x: &[f64]| x.len() == n && x.iter().all(|v| v.is_finite());
        if !(finite(joints) && finite(velocity) && finite(command)) {
            self.counts.refused += 1;
            return Err(Breach::Unsettled);
        }
        let result = self.check(joints, velocity, command);
        self.counts.refused += u64::from(result.is_err());
        self.counts.over_budget += u64::from(result == Err(Breach::OverBudget));
        // The hint is a place to look first, never a verdict: a pass (or a
        // refusal elsewhere) retires it, so it cannot spend the budget of
        // every cycle after it.
        self.last_breach_at = match result {
            Err(Breach::Obstacle {
                hold, tick, link, ..
            }) => Some((hold + 1, tick, link)),
            _ => None,
        };
        result
    }

    /// The check of a finite command: one bound over every plan, the screen
    /// it needs (reused while the state is the same and the travel no
    /// larger), a look where the last refusal breached, then every plan,
    /// the longest hold first.
    fn check(&mut self, joints: &[f64], velocity: &[f64], command: &[f64]) -> Result<(), Breach> {
        let n = self.arm.links();
        let hold = self.drive.hold_ticks;
        // One bound over every plan: joint i travels at most
        // (H+1)·dt·w_i + brake(w_i), w_i = max(|q̇_i|, |u_i|).
        for i in 0..n {
            let w = velocity[i].abs().max(command[i].abs());
            self.travel[i] =
                f64::from(hold + 1) * self.drive.dt * w + self.drive.brake_travel_bound(i, w);
        }
        // Speeds so large that the bounds overflow (finite, but beyond 1e150)
        // would make them NaN, which no comparison below may read as room.
        if !self.travel.iter().all(|t| t.is_finite()) {
            return Err(Breach::Unsettled);
        }
        let reuse = self.screened.is_some()
            && self.screened_joints == joints
            && self.screened_velocity == velocity
            && (0..n).all(|i| self.travel[i] <= self.screened_travel[i]);
        if !reuse {
            let verdict = self.screen(joints);
            self.screened = Some(verdict);
            self.screened_joints.copy_from_slice(joints);
            self.screened_velocity.copy_from_slice(velocity);
            self.screened_travel.copy_from_slice(&self.travel);
        }
        match self.screened {
            Some(Err(breach)) => return Err(breach),
            _ if self.watched.is_empty()
                && self.pairs.is_empty()
                && !self.check_self
                && !self.check_position =>
            {
                self.counts.settled_by_bound += 1;
                return Ok(());
            }
            _ => {}
        }
        self.set_start(joints);
        if let Some(breach) = self.breaches_where_last_did(velocity, command) {
            self.counts.refused_where_last += 1;
            return Err(breach);
        }
        // The longest hold first: it is the likeliest to breach.
        for m in (1..=hold + 1).rev() {
            self.plan(joints, velocity, command, m)?;
        }
        Ok(())
    }
}

/// Whether `clearance` keeps `margin`: false for NaN, so that no bound that
/// went NaN ever reads as room.
fn has_room(clearance: f64, margin: f64) -> bool {
    clearance
        .partial_cmp(&margin)
        .is_some_and(|o| o != std::cmp::Ordering::Less)
}

#[cfg(test)]
mod tests {
    use super::geometry::small_angle_cos_sin;
    use super::*;

    fn wall_at(x: f64) -> Vec<Vec<Vector2<f64>>> {
        vec![vec![Vector2::new(x, -10.0), Vector2::new(x, 10.0)]]
    }

    fn certifier(obstacles: &[Vec<Vector2<f64>>], hold: u32, lag: f64) -> Certifier {
        let arm = Arm::new(2, 1.0).unwrap();
        let drive = Drive::new(&[10.0, 10.0], 0.01, lag, hold);
        let inf = [f64::INFINITY; 2];
        Certifier::new(arm, drive, obstacles, 0.05, 0.01, &[-4.0; 2], &inf)
    }

    /// The arm along +y, its links 0.12 m from a wall at x = 0.12 (0.07 m
    /// beyond d_safe), joint 0 swinging toward it at 1 rad/s: the brake
    /// (0.1 rad/s a tick) turns it 0.055 rad more, the tip 0.11 m, so it is
    /// refused; 0.6 m away, or swinging away, it passes.
    #[test]
    fn refuses_exactly_what_the_brake_cannot_stop_before() {
        let q = [std::f64::consts::FRAC_PI_2, 0.0];
        let toward = [-1.0, 0.0];
        let mut far = certifier(&wall_at(0.6), 0, 0.0);
        assert!(far.certify(&q, &toward, &toward).is_ok());
        let mut near = certifier(&wall_at(0.12), 0, 0.0);
        let err = near.certify(&q, &toward, &toward).unwrap_err();
        assert!(matches!(err, Breach::Obstacle { link: 1, .. }), "{err:?}");
        let away = [1.0, 0.0];
        assert!(near.certify(&q, &away, &away).is_ok());
    }

    /// The hold: a command the brake alone could stop from is refused when
    /// the drive may hold it H more ticks first.
    #[test]
    fn the_hold_counts() {
        let q = [std::f64::consts::FRAC_PI_2, 0.0];
        // Speed 0.1 rad/s for 1 tick (0.001 rad) + brake 0.1²/20 = 0.0005 rad,
        // tip travel ≈ 2·0.0016 = 3 mm: with 4 mm of room, it passes without
        // hold and fails with a 10-tick hold (2 mm more).
        let room = 0.05 + 0.004;
        let mut no_hold = certifier(&wall_at(room), 0, 0.0);
        assert!(no_hold.certify(&q, &[0.0, 0.0], &[-0.1, 0.0]).is_ok());
        let mut hold = certifier(&wall_at(room), 10, 0.0);
        assert!(hold.certify(&q, &[0.0, 0.0], &[-0.1, 0.0]).is_err());
    }

    /// Lag makes the brake slower: what passes without it can fail with it.
    #[test]
    fn lag_counts() {
        let q = [std::f64::consts::FRAC_PI_2, 0.0];
        let v = [-1.0, 0.0];
        let room = 0.05 + 0.15;
        let mut quick = certifier(&wall_at(room), 0, 0.0);
        assert!(quick.certify(&q, &v, &v).is_ok());
        let mut slow = certifier(&wall_at(room), 0, 0.05);
        assert!(slow.certify(&q, &v, &v).is_err());
    }

    /// The plan's joint positions, turned from the start by polynomials,
    /// equal the arm's own (library sine and cosine) to rounding, for turns
    /// inside and beyond the polynomials' range.
    #[test]
    fn turned_positions_equal_the_arms_own() {
        let n = 40;
        let arm = Arm::new(n, 0.15).unwrap();
        let drive = Drive::new(&vec![10.0; n], 0.01, 0.0, 0);
        let inf = vec![f64::INFINITY; n];
        let mut c = Certifier::new(
            arm,
            drive,
            &wall_at(50.0),
            0.05,
            0.01,
            &vec![-inf[0]; n],
            &inf,
        );
        let start: Vec<f64> = (0..n).map(|i| 0.3 * (i as f64 * 0.7).sin()).collect();
        c.set_start(&start);
        let mut expected = Vec::new();
        for (k, step) in [1e-4, 5e-3, 0.05].into_iter().enumerate() {
            c.q = start
                .iter()
                .enumerate()
                .map(|(i, q)| q + step * (1.0 + 0.5 * ((i + k) as f64 * 1.3).cos()))
                .collect();
            arm.joint_positions_into(&c.q, &mut expected);
            c.points_at_q();
            let far = c.turned.iter().any(|t| t.abs() > 0.5);
            assert_eq!(far, k == 2, "step {step}: turns beyond 0.5 rad");
            for (j, (a, b)) in c.points.iter().zip(&expected).enumerate() {
                assert!((a - b).norm() < 1e-13, "step {step}, point {j}: {a} vs {b}");
            }
        }
        for x in [-0.5, -0.31, -1e-3, 0.0, 2e-7, 0.12, 0.5] {
            let (c, s) = small_angle_cos_sin(x);
            assert!((c - x.cos()).abs() <= 2.0 * f64::EPSILON, "cos {x}");
            assert!((s - x.sin()).abs() <= 2.0 * f64::EPSILON, "sin {x}");
        }
    }

    /// A command refused at a tick is refused again there before any plan
    /// runs; the verdict is the full check's.
    #[test]
    fn a_refusal_is_looked_for_where_the_last_one_was() {
        let q = [std::f64::consts::FRAC_PI_2, 0.0];
        let toward = [-1.0, 0.0];
        let mut c = certifier(&wall_at(0.12), 0, 0.0);
        let first = c.certify(&q, &toward, &toward).unwrap_err();
        let ticks = c.counts().plan_ticks;
        let again = c.certify(&q, &toward, &toward).unwrap_err();
        assert_eq!(first, again);
        assert_eq!(c.counts().plan_ticks, ticks, "no plan ran the second time");
        assert_eq!(c.counts().refused_where_last, 1);
        // Swinging away it passes, whatever the hint says.
        assert!(c.certify(&q, &[1.0, 0.0], &[1.0, 0.0]).is_ok());
    }

    /// The budget bounds a cycle's work: a command whose plans need more
    /// link-ticks is refused as over budget, and the next cycle starts anew.
    #[test]
    fn the_budget_refuses_what_it_cannot_finish() {
        // The arm along +x, its tip 0.03 m beyond d_safe from a wall ahead,
        // swinging sideways: the bound cannot settle it, the plans pass it.
        let q = [0.0, 0.0];
        let slow = [0.5, 0.0];
        let wall = || wall_at(2.08);
        let mut free = certifier(&wall(), 2, 0.0);
        assert!(free.certify(&q, &slow, &slow).is_ok());
        let needed = free.counts().plan_ticks * 2;
        assert!(needed > 4, "plans ran: {needed} link-ticks");
        let mut tight = certifier(&wall(), 2, 0.0).with_budget(needed - 2);
        tight.begin_cycle();
        assert_eq!(tight.certify(&q, &slow, &slow), Err(Breach::OverBudget));
        assert_eq!(tight.counts().over_budget, 1);
        let mut enough = certifier(&wall(), 2, 0.0).with_budget(needed);
        for _ in 0..3 {
            enough.begin_cycle();
            assert!(enough.certify(&q, &slow, &slow).is_ok());
        }
        // Without begin_cycle the spent work adds up.
        assert_eq!(enough.certify(&q, &slow, &slow), Err(Breach::OverBudget));
    }

    /// Speeds so large (finite) that the travel bounds overflow are refused,
    /// never settled by a NaN bound (found by an independent review: 1e155
    /// rad/s passed before).
    #[test]
    fn speeds_that_overflow_the_bounds_are_refused() {
        let q = [std::f64::consts::FRAC_PI_2, 0.0];
        let inf = [f64::INFINITY; 2];
        for w in [1e150, 1e155, 1e200, f64::MAX] {
            // No position bounds (the stack's default), so only the obstacle
            // check can refuse.
            let drive = Drive::new(&[10.0, 10.0], 0.01, 0.0, 0);
            let arm = Arm::new(2, 1.0).unwrap();
            let mut c = Certifier::new(arm, drive, &wall_at(0.2), 0.05, 0.01, &[-inf[0]; 2], &inf);
            let v = [-w, 0.0];
            assert!(c.certify(&q, &v, &v).is_err(), "{w} rad/s passed");
        }
    }

    /// A refusal's hint never starves later commands of budget: a command
    /// that fits the budget on a fresh certifier passes again by the second
    /// cycle after a refusal elsewhere left its hint (found by an
    /// independent review: it was refused as over budget forever).
    #[test]
    fn a_stale_hint_does_not_lock_the_budget() {
        let q = [0.0, 0.0];
        let slow = [0.5, 0.0];
        let wall = || wall_at(2.08);
        let mut fresh = certifier(&wall(), 2, 0.0);
        assert!(fresh.certify(&q, &slow, &slow).is_ok());
        let budget = fresh.counts().plan_ticks * 2 + 4;
        let mut c = certifier(&wall(), 2, 0.0).with_budget(budget);
        // As a refusal late in a plan leaves it: plan 3, tick 14, link 1
        // (probing there costs 28 link-ticks, more than the budget leaves).
        c.last_breach_at = Some((3, 14, 1));
        let passed_by = (0..2).position(|_| {
            c.begin_cycle();
            c.certify(&q, &slow, &slow).is_ok()
        });
        assert!(
            passed_by.is_some(),
            "over budget every cycle: {:?}",
            c.counts()
        );
        assert!(c.last_breach_at.is_none());
    }

    /// The bound settles far commands without simulating a plan.
    #[test]
    fn far_from_everything_one_bound_settles_it() {
        let mut c = certifier(&wall_at(50.0), 3, 0.0);
        let q = [0.3, 0.2];
        assert!(c.certify(&q, &[0.5, 0.5], &[0.5, 0.5]).is_ok());
        assert_eq!(c.counts().settled_by_bound, 1);
        assert_eq!(c.counts().plan_ticks, 0);
    }

    /// The verdict with the bounds equals the one of a plain tick-by-tick
    /// simulation of every plan, on random states near a corner: with 3 links
    /// (one pair that can touch), and with 6 links folded up to 1.5 rad a
    /// joint (pairs the screen must watch).
    #[test]
    fn agrees_with_brute_force_simulation() {
        agrees_with_brute_force::<3>(0.6, 3000, 800, 30, 0);
        agrees_with_brute_force::<6>(0.35, 1500, 300, 30, 30);
    }

    fn agrees_with_brute_force<const N: usize>(
        l: f64,
        trials: usize,
        min_agree: usize,
        min_refused: usize,
        min_pairs_watched: usize,
    ) {
        let corner = vec![vec![
            Vector2::new(1.2, -3.0),
            Vector2::new(1.2, 0.4),
            Vector2::new(-3.0, 0.4),
        ]];
        let arm = Arm::new(N, l).unwrap();
        let drive = Drive::new(&[20.0; N], 0.002, 0.004, 2);
        let inf = [f64::INFINITY; N];
        let mut c = Certifier::new(arm, drive.clone(), &corner, 0.05, 0.02, &[-inf[0]; N], &inf);
        let mut seed = 7u64;
        let mut rnd = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let (mut agree, mut refused, mut pairs_watched) = (0, 0, 0);
        for _ in 0..trials {
            let q: [f64; N] = std::array::from_fn(|_| rnd() * 1.5);
            let v: [f64; N] = std::array::from_fn(|_| rnd() * 2.0);
            let u: Vec<f64> = v.iter().map(|x| x + rnd() * 0.04).collect();
            let mut points = Vec::new();
            arm.joint_positions_into(&q, &mut points);
            if kinematics::collision::clearance(&points, &corner) < 0.05 {
                continue;
            }
            let brute = (1..=3).all(|m| {
                let (mut qq, mut vv) = (q, v);
                for tick in 0..20_000 {
                    if tick < m {
                        drive.step(&mut qq, &mut vv, &u);
                    } else {
                        drive.brake_step(&mut qq, &mut vv);
                    }
                    arm.joint_positions_into(&qq, &mut points);
                    let (c, s) = (
                        kinematics::collision::clearance(&points, &corner),
                        kinematics::collision::self_clearance(&points),
                    );
                    if c < 0.05 || s < 0.02 {
                        return false;
                    }
                    if tick >= m && vv.iter().all(|x| x.abs() < 1e-12) {
                        break;
                    }
                }
                true
            });
            if kinematics::collision::self_clearance(&points) < 0.02 {
                continue;
            }
            let fast = c.certify(&q, &v, &u).is_ok();
            assert_eq!(fast, brute, "q {q:?} v {v:?} u {u:?}");
            agree += 1;
            refused += usize::from(!fast);
            pairs_watched += usize::from(!c.pairs.is_empty());
        }
        assert!(
            agree > min_agree && refused > min_refused && refused < agree - min_refused,
            "n = {N}: {agree} {refused}"
        );
        assert!(
            pairs_watched >= min_pairs_watched,
            "n = {N}: pairs watched in {pairs_watched}"
        );
        eprintln!("n = {N}: {agree} agree, {refused} refused, pairs watched in {pairs_watched}");
    }
}
