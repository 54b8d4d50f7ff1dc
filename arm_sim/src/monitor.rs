//! An independent check of every command the arm applies, against the joint
//! limits and the arm's state at that tick. It only counts and reports; it
//! changes nothing, so a violation anywhere upstream is seen, never hidden.

use serde::Serialize;

/// Relative slack for the last bits of a bound computed elsewhere.
const SLACK: f64 = 1e-9;

/// Violations of one row kind.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct RowViolations {
    /// Joint-ticks over the limit.
    pub count: u64,
    /// Largest use of the limit seen, violations or not (1 = at the limit).
    pub worst_ratio: f64,
}

impl RowViolations {
    fn book(&mut self, ratio: f64) {
        if ratio > 1.0 + SLACK || ratio.is_nan() {
            self.count += 1;
        }
        if ratio > self.worst_ratio || ratio.is_nan() {
            self.worst_ratio = ratio;
        }
    }
}

/// Per row kind, over the run.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct LimitViolations {
    /// |u_i| / v_i. A joint already faster than v_i (a limit lowered under it)
    /// may keep |u_i| = |q̇_i| − a_i·dt, braking as hard as allowed: that is no violation.
    pub velocity: RowViolations,
    /// |u_i − q̇_i| / (a_i·dt): the commanded step against the velocity the arm has.
    pub acceleration: RowViolations,
    /// |q_i + u_i·dt − centre_i| / half-range_i of [q_min, q_max], the hard bounds.
    pub position: RowViolations,
    /// Ticks a command was applied past its own state's tick, over H: the
    /// drive may hold a command at most H ticks (brakes are not held).
    pub hold: RowViolations,
}

impl LimitViolations {
    pub fn total(&self) -> u64 {
        self.velocity.count + self.acceleration.count + self.position.count + self.hold.count
    }
}

/// The joint limits the monitor holds every applied command to.
#[derive(Debug, Clone)]
pub struct LimitMonitor {
    velocity: Vec<f64>,
    acceleration_step: Vec<f64>,
    position_min: Vec<f64>,
    position_max: Vec<f64>,
    dt: f64,
    pub seen: LimitViolations,
}

impl LimitMonitor {
    /// `position_min`/`max` may hold ±∞ (no bound).
    pub fn new(
        velocity: &[f64],
        acceleration: &[f64],
        position_min: &[f64],
        position_max: &[f64],
        dt: f64,
    ) -> Self {
        Self {
            velocity: velocity.to_vec(),
            acceleration_step: acceleration.iter().map(|a| a * dt).collect(),
            position_min: position_min.to_vec(),
            position_max: position_max.to_vec(),
            dt,
            seen: LimitViolations::default(),
        }
    }

    /// Checks the age of the applied command: `age` ticks past the tick of
    /// the state it was built for (None: the drive's brake), against `hold` (H).
    pub fn check_hold(&mut self, age: Option<u64>, hold: u64) {
        if let Some(age) = age {
            self.seen.hold.book(age as f64 / hold.max(1) as f64);
        }
    }

    /// Checks `command` as applied to an arm at `joints`, `velocities`.
    pub fn check(&mut self, joints: &[f64], velocities: &[f64], command: &[f64]) {
        let n = command.len().min(joints.len()).min(velocities.len());
        for i in 0..n.min(self.velocity.len()) {
            let (u, qd, da) = (command[i], velocities[i], self.acceleration_step[i]);
            let step = (u - qd).abs() / da;
            self.seen.acceleration.book(step);
            let speed = u.abs() / self.velocity[i];
            // Above the limit already: braking at full deceleration is the best there is.
            let braking_hard = qd.abs() > self.velocity[i]
                && u.abs() <= qd.abs() - da * (1.0 - SLACK)
                && u * qd >= 0.0;
            self.seen
                .velocity
                .book(if braking_hard { speed.min(1.0) } else { speed });
            let (lo, hi) = (self.position_min[i], self.position_max[i]);
            if lo.is_finite() && hi.is_finite() {
                let next = joints[i] + u * self.dt;
                self.seen
                    .position
                    .book((next - 0.5 * (lo + hi)).abs() / (0.5 * (hi - lo)));
            } else if (lo.is_finite() && joints[i] + u * self.dt < lo)
                || (hi.is_finite() && joints[i] + u * self.dt > hi)
            {
                self.seen.position.book(f64::INFINITY);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn monitor() -> LimitMonitor {
        LimitMonitor::new(&[2.0], &[10.0], &[-1.0], &[1.0], 0.01)
    }

    #[test]
    fn counts_each_row_kind_it_sees_crossed() {
        let mut m = monitor();
        m.check(&[0.0], &[0.0], &[0.1]); // step 0.1 = a·dt: at the limit
        assert_eq!(m.seen.total(), 0);
        assert!((m.seen.acceleration.worst_ratio - 1.0).abs() < 1e-12);
        m.check(&[0.0], &[0.0], &[0.15]); // step 1.5·a·dt
        assert_eq!(m.seen.acceleration.count, 1);
        m.check(&[0.0], &[2.0], &[2.05]); // 1.025·v
        assert_eq!(m.seen.velocity.count, 1);
        m.check(&[0.99], &[1.5], &[1.5]); // 0.99 + 0.015 > 1
        assert_eq!(m.seen.position.count, 1);
        assert!(m.seen.position.worst_ratio > 1.0);
        assert_eq!(m.seen.total(), 3);
    }

    #[test]
    fn full_braking_from_above_the_limit_is_no_violation() {
        let mut m = monitor();
        m.check(&[0.0], &[3.0], &[2.9]);
        assert_eq!(m.seen.velocity.count, 0);
        m.check(&[0.0], &[3.0], &[2.95]); // braking, but not as hard as allowed
        assert_eq!(m.seen.velocity.count, 1);
    }

    #[test]
    fn a_hold_past_h_is_a_violation() {
        let mut m = monitor();
        for age in 0..=3 {
            m.check_hold(Some(age), 3);
        }
        m.check_hold(None, 3);
        assert_eq!(m.seen.hold.count, 0);
        m.check_hold(Some(4), 3);
        assert_eq!(m.seen.hold.count, 1);
        assert_eq!(m.seen.total(), 1);
    }

    #[test]
    fn nan_is_a_violation() {
        let mut m = monitor();
        m.check(&[0.0], &[0.0], &[f64::NAN]);
        assert!(m.seen.total() >= 1);
    }
}
