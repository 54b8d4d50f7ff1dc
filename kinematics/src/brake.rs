//! The one brake of the stack: toward rest by at most a·dt per period. The
//! safety filter brakes with it on stale or bad input, and `arm_sim` on its own
//! deadline and in a controlled stop, so both stop the arm the same way.

/// The velocity after one brake step from `velocity` by at most `max_step`
/// (a·dt); it reaches exactly 0 and never overshoots. A non-finite velocity
/// counts as 0.
#[inline]
pub fn braked(velocity: f64, max_step: f64) -> f64 {
    let v = if velocity.is_finite() { velocity } else { 0.0 };
    v - v.clamp(-max_step, max_step)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reaches_zero_and_never_overshoots() {
        assert_eq!(braked(0.05, 0.03), 0.05 - 0.03);
        assert_eq!(braked(-0.02, 0.03), 0.0);
        assert_eq!(braked(f64::NAN, 0.03), 0.0);
    }
}
