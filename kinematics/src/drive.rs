//! The drive contract: what a joint-velocity drive does with a command, tick by
//! tick. The simulated arm runs it, and the safety filter certifies every
//! command against it, so both must use exactly this arithmetic.
//!
//! - A command is applied on the tick of the state it was built for; the
//!   velocity follows it with a first-order lag, `q̇ ← q̇ + (u − q̇)·β`,
//!   `β = 1 − e^(−dt/τ)` (β = 1, q̇ = u exactly, without lag), then `q ← q + q̇·dt`.
//! - Without a new command the drive holds the last applied one for at most
//!   `hold_ticks` (H) more ticks, then brakes.
//! - The brake ([`Drive::brake_into`], the one brake of the stack): each joint
//!   toward rest by at most a_i·dt per tick ([`crate::braked`]), from the
//!   velocity the joint has. A braking drive keeps braking until a new
//!   command for its present state comes.

use crate::brake::braked;

/// One drive's limits and timing.
#[derive(Debug, Clone, PartialEq)]
pub struct Drive {
    /// Tick period dt, s.
    pub dt: f64,
    /// a_i·dt: the largest velocity step per tick, rad/s.
    pub brake_step: Vec<f64>,
    /// β = 1 − e^(−dt/τ); 1 without lag.
    pub blend: f64,
    /// H: ticks the drive holds the last applied command after its own.
    pub hold_ticks: u32,
    /// Per joint, the constants of [`Drive::brake_travel_bound`]:
    /// dt/(2βs), dt·(1 − β)/β and the bound at speed s.
    travel_terms: Vec<[f64; 3]>,
}

impl Drive {
    /// A drive with acceleration limits `acceleration` (rad/s²), period `dt`,
    /// actuator lag `lag_s` (0: none) and hold `hold_ticks`.
    pub fn new(acceleration: &[f64], dt: f64, lag_s: f64, hold_ticks: u32) -> Self {
        let blend = lag_blend(dt, lag_s);
        let brake_step: Vec<f64> = acceleration.iter().map(|a| a * dt).collect();
        let tail = dt * (1.0 - blend) / blend;
        let travel_terms = brake_step
            .iter()
            .map(|&s| [dt / (2.0 * blend * s), tail, tail * s])
            .collect();
        Self {
            dt,
            brake_step,
            blend,
            hold_ticks,
            travel_terms,
        }
    }

    pub fn links(&self) -> usize {
        self.brake_step.len()
    }

    /// The brake's command at joint velocities `velocity`.
    pub fn brake_into(&self, velocity: &[f64], out: &mut [f64]) {
        for ((o, v), s) in out.iter_mut().zip(velocity).zip(&self.brake_step) {
            *o = braked(*v, *s);
        }
    }

    /// One tick with command `command` applied: velocities, then joints.
    pub fn step(&self, joints: &mut [f64], velocity: &mut [f64], command: &[f64]) {
        for ((q, v), u) in joints.iter_mut().zip(velocity.iter_mut()).zip(command) {
            *v = lagged(*v, *u, self.blend);
            *q += *v * self.dt;
        }
    }

    /// One braking tick: the brake's command from the present velocity, applied.
    pub fn brake_step(&self, joints: &mut [f64], velocity: &mut [f64]) {
        for ((q, v), s) in joints
            .iter_mut()
            .zip(velocity.iter_mut())
            .zip(&self.brake_step)
        {
            *v = lagged(*v, braked(*v, *s), self.blend);
            *q += *v * self.dt;
        }
    }

    /// An upper bound on how far (rad) a joint moving at most `speed` w
    /// travels while the drive brakes it to rest, for step s = a·dt: above s
    /// the speed falls by βs a tick, `dt·(w²/(2βs) + w)`, and from s or less it
    /// decays as (1 − β)^k, `dt·w·(1 − β)/β`. It goes to 0 with w, so a
    /// braking plan can be settled.
    #[inline]
    pub fn brake_travel_bound(&self, joint: usize, speed: f64) -> f64 {
        let s = self.brake_step[joint];
        let [ramp, tail, tail_at_step] = self.travel_terms[joint];
        let bound = if speed <= s {
            tail * speed
        } else {
            speed * speed * ramp + self.dt * speed + tail_at_step
        };
        // The tail's sum is exact: a few ulps more for its rounding.
        bound * (1.0 + 1e-12)
    }
}

/// β for period `dt` and lag `lag_s` (≤ 0: no lag, β = 1).
pub fn lag_blend(dt: f64, lag_s: f64) -> f64 {
    if lag_s > 0.0 {
        1.0 - (-dt / lag_s).exp()
    } else {
        1.0
    }
}

/// The velocity after one tick from `velocity` under command `command`.
/// With β = 1 exactly `command`, so that holding a command holds the velocity.
#[inline]
pub fn lagged(velocity: f64, command: f64, blend: f64) -> f64 {
    if blend == 1.0 {
        command
    } else {
        velocity + (command - velocity) * blend
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bound covers the travel of the brake, with and without lag.
    #[test]
    fn brake_travel_bound_covers_the_brake() {
        for lag in [0.0, 0.001, 0.005, 0.02] {
            let d = Drive::new(&[30.0], 0.001, lag, 3);
            for w in [0.0, 0.01, 0.02999, 0.03, 0.03001, 0.5, 3.0] {
                let (mut q, mut v) = ([0.0], [w]);
                for _ in 0..200_000 {
                    d.brake_step(&mut q, &mut v);
                }
                let bound = d.brake_travel_bound(0, w);
                assert!(v[0].abs() < 1e-9, "lag {lag} w {w}: still at {}", v[0]);
                assert!(q[0] <= bound, "lag {lag} w {w}: {} > {bound}", q[0]);
                assert!(q[0] >= 0.0);
            }
        }
    }

    #[test]
    fn holding_without_lag_keeps_the_velocity_exactly() {
        let d = Drive::new(&[10.0, 10.0], 0.01, 0.0, 2);
        let (mut q, mut v) = ([0.0, 0.0], [0.3, -0.2]);
        d.step(&mut q, &mut v, &[0.3, -0.2]);
        assert_eq!(v, [0.3, -0.2]);
        d.brake_step(&mut q, &mut v);
        assert_eq!(v, [0.3 - 0.1, -0.1]);
    }
}
