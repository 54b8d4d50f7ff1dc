//! Time profiles s(τ), τ ∈ [0, 1], for stages (eqs 27, 33, 38; paper-notes §§6–7).

use std::f64::consts::{PI, TAU};

use crate::shape::ShapeParams;
use crate::structure::Structure;

/// A rest-to-rest profile: s(0) = 0, s(1) = 1, s′(0) = s′(1) = 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Profile {
    /// The paper's `s = (1 + sin(π·τ − π/2))/2`: s″(0) = π²/2, not zero (paper-notes §6).
    #[default]
    Sinusoid,
    /// `s = τ − sin(2π·τ)/(2π)`: zero velocity and acceleration at both ends.
    Cycloid,
    /// `s = 10τ³ − 15τ⁴ + 6τ⁵`: zero velocity and acceleration at both ends.
    Quintic,
}

impl Profile {
    /// (s, ds/dτ, d²s/dτ²) at τ, clamped to [0, 1] (at rest outside).
    pub fn eval(self, tau: f64) -> (f64, f64, f64) {
        if tau <= 0.0 {
            return (0.0, 0.0, 0.0);
        }
        if tau >= 1.0 {
            return (1.0, 0.0, 0.0);
        }
        match self {
            Profile::Sinusoid => (
                0.5 * (1.0 - (PI * tau).cos()),
                0.5 * PI * (PI * tau).sin(),
                0.5 * PI * PI * (PI * tau).cos(),
            ),
            Profile::Cycloid => (
                tau - (TAU * tau).sin() / TAU,
                1.0 - (TAU * tau).cos(),
                TAU * (TAU * tau).sin(),
            ),
            Profile::Quintic => {
                let t2 = tau * tau;
                (
                    t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2),
                    30.0 * t2 * (1.0 - 2.0 * tau + t2),
                    60.0 * tau * (1.0 - 3.0 * tau + 2.0 * t2),
                )
            }
        }
    }

    /// Peak of ds/dτ: π/2, 2 and 15/8 (paper-notes §7: the paper's β of eq 32).
    pub fn peak_rate(self) -> f64 {
        match self {
            Profile::Sinusoid => 0.5 * PI,
            Profile::Cycloid => 2.0,
            Profile::Quintic => 15.0 / 8.0,
        }
    }

    /// Value, rate and acceleration of `start + delta·s(t/duration)` at time t.
    pub fn sample(self, start: f64, delta: f64, t: f64, duration: f64) -> (f64, f64, f64) {
        let (s, ds, dds) = self.eval(t / duration);
        (
            start + delta * s,
            delta * ds / duration,
            delta * dds / (duration * duration),
        )
    }
}

/// Shortest duration of a stage that moves the shape by `delta` along `profile`
/// while every joint i stays under `speed_limits[i]` (rad/s): eq 32 made exact,
///
/// ```text
/// T_min = max_i |A_i·Δp| · max s′ / v_max,i
/// ```
///
/// where θ = c + A·p (eqs 28–29 corrected, paper-notes §5). A structure change is not
/// affine in its progress; bound it by sampling. Returns 0 for no motion, and
/// `f64::INFINITY` when a moving joint has a zero limit. `scratch` needs n entries.
pub fn shortest_duration(
    structure: &Structure,
    delta: &ShapeParams,
    profile: Profile,
    speed_limits: &[f64],
    scratch: &mut [f64],
) -> f64 {
    if structure.joint_rates_into(delta, scratch).is_err() {
        return f64::INFINITY;
    }
    let mut worst: f64 = 0.0;
    for (i, &rate) in scratch.iter().enumerate() {
        let limit = speed_limits.get(i).copied().unwrap_or(f64::INFINITY);
        if rate != 0.0 {
            worst = worst.max(rate.abs() / limit);
        }
    }
    worst * profile.peak_rate()
}
