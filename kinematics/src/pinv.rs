//! The Jacobian pseudo-inverse baseline (eqs 3–4), undamped and damped.
//!
//! J is 2×n, so `J·Jᵀ` is 2×2: one velocity step is O(n) (paper-notes §12).

use nalgebra::Vector2;
use thiserror::Error;

use crate::arm::Arm;

/// Damped least squares `q̇ = Jᵀ(J·Jᵀ + λ²·I)⁻¹·ẋ` with λ chosen from σ_min of J:
/// `λ² = 0` while σ_min ≥ `threshold`, else `λ² = (1 − (σ_min/threshold)²)·max_damping²`
/// (Maciejewski–Klein). λ then vanishes away from singularities, so the exact
/// eq-4 solution is used wherever it is well conditioned, and stays bounded near full extension.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Damping {
    /// σ_min below which damping starts, in metres (typically 0.02–0.2·l).
    pub threshold: f64,
    /// λ at a full singularity, in metres (typically 0.01–0.1·l).
    pub max_damping: f64,
}

impl Damping {
    /// No damping: exactly eq 4.
    pub const NONE: Damping = Damping {
        threshold: 0.0,
        max_damping: 0.0,
    };
    /// Defaults scaled to the link length: threshold 0.1·l, λ_max 0.05·l.
    pub fn for_link_length(link_length: f64) -> Self {
        Self {
            threshold: 0.1 * link_length,
            max_damping: 0.05 * link_length,
        }
    }
    fn lambda_squared(&self, sigma_min: f64) -> f64 {
        if sigma_min >= self.threshold || self.threshold <= 0.0 {
            0.0
        } else {
            let q = sigma_min / self.threshold;
            (1.0 - q * q) * self.max_damping * self.max_damping
        }
    }
}

/// Why a pseudo-inverse solve was refused.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum PinvError {
    #[error("target ({x}, {y}) is {distance:.6} m from the base, beyond the reach {reach:.6} m")]
    OutOfReach {
        x: f64,
        y: f64,
        distance: f64,
        reach: f64,
    },
    #[error("non-finite input ({what})")]
    NonFinite { what: &'static str },
    #[error("buffer of {got} joints for an arm of {want}")]
    WrongLength { got: usize, want: usize },
    #[error("J·Jᵀ is singular (arm fully stretched) and no damping is set")]
    Singular,
}

/// Outcome of an iterated position solve; not converging is data, not an error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionSolve {
    pub converged: bool,
    pub iterations: u32,
    /// Tip-to-target distance at the end, metres.
    pub error: f64,
}

/// Settings of [`PseudoInverse::solve_position_into`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionSettings {
    /// Stop when the tip is this close, metres (typical 1e-12 to 1e-6).
    pub tolerance: f64,
    /// Iteration cap (typical 50–500).
    pub max_iterations: u32,
    /// Largest task-space step per iteration, in links (typical 0.1–1).
    pub max_step_links: f64,
}

impl Default for PositionSettings {
    fn default() -> Self {
        Self {
            tolerance: 1e-12,
            max_iterations: 500,
            max_step_links: 0.5,
        }
    }
}

/// Pseudo-inverse workspace for one arm: the Jacobian rows are allocated once.
#[derive(Debug, Clone)]
pub struct PseudoInverse {
    arm: Arm,
    damping: Damping,
    dx: Vec<f64>,
    dy: Vec<f64>,
}

impl PseudoInverse {
    pub fn new(arm: Arm, damping: Damping) -> Self {
        Self {
            arm,
            damping,
            dx: vec![0.0; arm.links()],
            dy: vec![0.0; arm.links()],
        }
    }

    pub fn arm(&self) -> &Arm {
        &self.arm
    }

    /// One velocity step: `q̇ = Jᵀ(J·Jᵀ + λ²I)⁻¹·ẋ` at `joints`, into `velocities`.
    /// Returns σ_min of J.
    ///
    /// # Errors
    /// [`PinvError`] on wrong lengths, non-finite input, or an undamped singular J.
    pub fn velocity_into(
        &mut self,
        joints: &[f64],
        tip_velocity: Vector2<f64>,
        velocities: &mut [f64],
    ) -> Result<f64, PinvError> {
        let n = self.arm.links();
        if joints.len() != n || velocities.len() != n {
            return Err(PinvError::WrongLength {
                got: joints.len().min(velocities.len()),
                want: n,
            });
        }
        if !(tip_velocity.x.is_finite() && tip_velocity.y.is_finite())
            || joints.iter().any(|q| !q.is_finite())
        {
            return Err(PinvError::NonFinite {
                what: "joints or tip velocity",
            });
        }
        self.arm.jacobian_into(joints, &mut self.dx, &mut self.dy);
        let (mut a, mut b, mut c) = (0.0, 0.0, 0.0);
        for (x, y) in self.dx.iter().zip(&self.dy) {
            a += x * x;
            b += x * y;
            c += y * y;
        }
        // Eigenvalues of the symmetric 2×2 [[a, b], [b, c]] are σ².
        let mean = 0.5 * (a + c);
        let spread = (0.25 * (a - c) * (a - c) + b * b).sqrt();
        let sigma_min = (mean - spread).max(0.0).sqrt();
        let lambda2 = self.damping.lambda_squared(sigma_min);
        let (a, c) = (a + lambda2, c + lambda2);
        let det = a * c - b * b;
        if det.abs() <= 1e-300 || !det.is_finite() {
            return Err(PinvError::Singular);
        }
        let wx = (c * tip_velocity.x - b * tip_velocity.y) / det;
        let wy = (a * tip_velocity.y - b * tip_velocity.x) / det;
        for ((v, x), y) in velocities.iter_mut().zip(&self.dx).zip(&self.dy) {
            *v = x * wx + y * wy;
        }
        Ok(sigma_min)
    }

    /// Iterates the damped step to put the tip on `target`, starting from and
    /// writing into `joints`. `scratch` must have n entries.
    ///
    /// # Errors
    /// [`PinvError::OutOfReach`] beyond n·l, [`PinvError::NonFinite`], [`PinvError::WrongLength`].
    pub fn solve_position_into(
        &mut self,
        target: Vector2<f64>,
        settings: &PositionSettings,
        joints: &mut [f64],
        scratch: &mut [f64],
    ) -> Result<PositionSolve, PinvError> {
        if !(target.x.is_finite() && target.y.is_finite()) {
            return Err(PinvError::NonFinite { what: "target" });
        }
        let distance = target.norm();
        if distance > self.arm.reach() * (1.0 + 1e-12) {
            return Err(PinvError::OutOfReach {
                x: target.x,
                y: target.y,
                distance,
                reach: self.arm.reach(),
            });
        }
        let max_step = settings.max_step_links * self.arm.link_length();
        let mut error = (target - self.arm.tip(joints)).norm();
        for iteration in 0..settings.max_iterations {
            if error <= settings.tolerance {
                return Ok(PositionSolve {
                    converged: true,
                    iterations: iteration,
                    error,
                });
            }
            let mut step = target - self.arm.tip(joints);
            if step.norm() > max_step {
                step *= max_step / step.norm();
            }
            self.velocity_into(joints, step, scratch)?;
            for (q, dq) in joints.iter_mut().zip(scratch.iter()) {
                *q += dq;
            }
            error = (target - self.arm.tip(joints)).norm();
        }
        Ok(PositionSolve {
            converged: error <= settings.tolerance,
            iterations: settings.max_iterations,
            error,
        })
    }
}
