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
/// `q̇ ← q̇ + (u − q̇)·(1 − e^(−dt/τ))`, then `q ← q + q̇·dt`. τ = 0 applies u exactly.
/// Like a real drive it ramps: no joint changes speed by more than a_i·dt per step.
#[derive(Debug, Clone)]
pub struct SimArm {
    joints: Vec<f64>,
    velocities: Vec<f64>,
    command: Vec<f64>,
    lag_s: f64,
    acceleration_limits: Vec<f64>,
    ramp_limited_steps: u64,
}

impl SimArm {
    pub fn new(initial_joints: &[f64], lag_s: f64, acceleration_limits: &[f64]) -> Self {
        let n = initial_joints.len();
        Self {
            joints: initial_joints.to_vec(),
            velocities: vec![0.0; n],
            command: vec![0.0; n],
            lag_s: lag_s.max(0.0),
            acceleration_limits: acceleration_limits.to_vec(),
            ramp_limited_steps: 0,
        }
    }

    /// Steps in which the drive's ramp limiter cut a commanded speed change.
    pub fn ramp_limited_steps(&self) -> u64 {
        self.ramp_limited_steps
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
    fn step(&mut self, dt: f64) {
        let blend = if self.lag_s > 0.0 {
            1.0 - (-dt / self.lag_s).exp()
        } else {
            1.0
        };
        let mut limited = false;
        for i in 0..self.joints.len() {
            let step = (self.command[i] - self.velocities[i]) * blend;
            let ramp = self
                .acceleration_limits
                .get(i)
                .map_or(f64::INFINITY, |a| a * dt);
            // Within rounding of the ramp is not a cut.
            if step.abs() > ramp * (1.0 + 1e-9) {
                limited = true;
            }
            self.velocities[i] += step.clamp(-ramp, ramp);
            self.joints[i] += self.velocities[i] * dt;
        }
        self.ramp_limited_steps += u64::from(limited);
    }
    fn joints(&self) -> &[f64] {
        &self.joints
    }
    fn velocities(&self) -> &[f64] {
        &self.velocities
    }
}
