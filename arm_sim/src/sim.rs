//! The simulated arm, behind the small trait a real arm driver would implement.

/// What the stack needs from an arm: command joint velocities, advance, read back.
pub trait ArmDriver {
    /// Joint count.
    fn links(&self) -> usize;
    /// Sets the commanded joint velocities (rad/s), held until the next call.
    fn command(&mut self, velocities: &[f64]);
    /// Advances the arm by `dt` seconds.
    fn step(&mut self, dt: f64);
    /// Relative joint angles, rad.
    fn joints(&self) -> &[f64];
    /// Joint velocities, rad/s.
    fn velocities(&self) -> &[f64];
}

/// A kinematic arm with optional first-order actuator lag τ:
/// `q̇ ← q̇ + (u − q̇)·(1 − e^(−dt/τ))`, then `q ← q + q̇·dt`. τ = 0 applies u
/// exactly. Which command a tick applies (own, held, or the brake) is the
/// clock's choice ([`crate::tick`]), by the same contract.
///
/// It applies what it is commanded and never clamps: a command outside the
/// limits shows in [`crate::monitor::LimitMonitor`], it is not hidden here.
#[derive(Debug, Clone)]
pub struct SimArm {
    joints: Vec<f64>,
    velocities: Vec<f64>,
    command: Vec<f64>,
    lag_s: f64,
}

impl SimArm {
    pub fn new(initial_joints: &[f64], lag_s: f64) -> Self {
        let n = initial_joints.len();
        Self {
            joints: initial_joints.to_vec(),
            velocities: vec![0.0; n],
            command: vec![0.0; n],
            lag_s: lag_s.max(0.0),
        }
    }
}

impl ArmDriver for SimArm {
    fn links(&self) -> usize {
        self.joints.len()
    }
    fn command(&mut self, velocities: &[f64]) {
        for (c, v) in self.command.iter_mut().zip(velocities) {
            // A non-finite command never reaches the joints.
            *c = if v.is_finite() { *v } else { 0.0 };
        }
    }
    /// The drive contract's step ([`kinematics::drive`]), the arithmetic the
    /// safety filter certifies commands with.
    fn step(&mut self, dt: f64) {
        let blend = kinematics::drive::lag_blend(dt, self.lag_s);
        for i in 0..self.joints.len() {
            self.velocities[i] =
                kinematics::drive::lagged(self.velocities[i], self.command[i], blend);
            self.joints[i] += self.velocities[i] * dt;
        }
    }
    fn joints(&self) -> &[f64] {
        &self.joints
    }
    fn velocities(&self) -> &[f64] {
        &self.velocities
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn applies_a_command_exactly_even_beyond_any_limit() {
        let mut arm = SimArm::new(&[0.0, 0.0], 0.0);
        arm.command(&[100.0, -0.25]);
        arm.step(0.001);
        assert_eq!(arm.velocities(), &[100.0, -0.25]);
        assert!((arm.joints()[0] - 0.1).abs() < 1e-15);
        arm.command(&[f64::NAN, 1.0]);
        arm.step(0.001);
        assert_eq!(arm.velocities(), &[0.0, 1.0]);
    }
}
