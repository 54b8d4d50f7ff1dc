//! Validation: every key in range, named in one line when it is not.

use crate::link::{valid_name, NAME_RULE};
use crate::{ConfigError, StackConfig, MAX_DEADLINE_CYCLES, MAX_LEAD_CYCLES};

impl StackConfig {
    /// # Errors
    /// [`ConfigError::Invalid`] naming the first key out of range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.validate_arm_and_rate()?;
        self.validate_timing()?;
        self.validate_limits()?;
        self.validate_safety()?;
        self.link.validate()
    }

    fn validate_arm_and_rate(&self) -> Result<(), ConfigError> {
        if !(2..=1024).contains(&self.links) {
            return bad("links", format!("= {} is outside 2..=1024", self.links));
        }
        if !(self.link_length.is_finite() && self.link_length > 0.0) {
            return bad(
                "link_length",
                format!("= {} must be finite and > 0", self.link_length),
            );
        }
        if !(self.rate_hz.is_finite() && (1.0..=20000.0).contains(&self.rate_hz)) {
            return bad(
                "rate_hz",
                format!("= {} is outside 1..=20000", self.rate_hz),
            );
        }
        if !valid_name(&self.namespace) {
            return bad(
                "namespace",
                format!("'{}' must be {}", self.namespace, NAME_RULE),
            );
        }
        if !(self.arm.actuator_lag_s.is_finite() && self.arm.actuator_lag_s >= 0.0) {
            return bad(
                "arm.actuator_lag_s",
                format!("= {} must be >= 0", self.arm.actuator_lag_s),
            );
        }
        Ok(())
    }

    fn validate_timing(&self) -> Result<(), ConfigError> {
        if !(self.deadline_ms.is_finite() && self.deadline_ms > 0.0) {
            return bad(
                "deadline_ms",
                format!("= {} must be finite and > 0", self.deadline_ms),
            );
        }
        if self.deadline_cycles() > MAX_DEADLINE_CYCLES {
            return bad(
                "deadline_ms",
                format!(
                    "= {} is {} cycles at rate_hz = {}: at most {MAX_DEADLINE_CYCLES} (the certificate checks a plan per cycle of it)",
                    self.deadline_ms,
                    self.deadline_cycles(),
                    self.rate_hz
                ),
            );
        }
        if !(self.lead_ms.is_finite() && self.lead_ms >= 0.0) {
            return bad(
                "lead_ms",
                format!("= {} must be finite and >= 0", self.lead_ms),
            );
        }
        if self.lead_cycles() > MAX_LEAD_CYCLES {
            return bad(
                "lead_ms",
                format!(
                    "= {} is {} cycles at rate_hz = {}: at most {MAX_LEAD_CYCLES} (the references ahead must fit a subscriber's buffer)",
                    self.lead_ms,
                    self.lead_cycles(),
                    self.rate_hz
                ),
            );
        }
        for (key, us) in [
            ("node.wake_early_us", self.node.wake_early_us),
            ("node.spin_budget_us", self.node.spin_budget_us),
        ] {
            if us > 1_000_000 {
                return bad(key, format!("= {us} is above 1 s"));
            }
        }
        if let Some(m) = self.shm_limit_mib {
            if !(m.is_finite() && m >= 0.0) {
                return bad("shm_limit_mib", format!("= {m} must be ≥ 0"));
            }
        }
        if !(self.startup_timeout_s.is_finite() && self.startup_timeout_s > 0.0) {
            return bad(
                "startup_timeout_s",
                format!("= {} must be > 0", self.startup_timeout_s),
            );
        }
        Ok(())
    }

    fn validate_limits(&self) -> Result<(), ConfigError> {
        self.limits
            .joint_velocity
            .resolve("limits.joint_velocity", self.links)?;
        self.limits
            .joint_acceleration
            .resolve("limits.joint_acceleration", self.links)?;
        let (lo, hi) = self.position_limits()?;
        let margin = self.limits.position_margin;
        if !(margin.is_finite() && margin >= 0.0) {
            return bad("limits.position_margin", format!("= {margin} must be >= 0"));
        }
        if let Some(i) = (0..self.links).find(|&i| lo[i] + 2.0 * margin >= hi[i]) {
            return bad(
                "limits.joint_position_min",
                format!(
                    "joint {i}: [{}, {}] leaves no room inside the {margin} rad margin",
                    lo[i], hi[i]
                ),
            );
        }
        Ok(())
    }

    fn validate_safety(&self) -> Result<(), ConfigError> {
        let g = self.safety.feedback_gain;
        if self.safety.barrier_rows > 64 {
            return bad(
                "safety.barrier_rows",
                format!("= {} is outside 0..=64", self.safety.barrier_rows),
            );
        }
        if self.safety.certificate_budget == 0 {
            return bad(
                "safety.certificate_budget",
                "= 0 would refuse every command that needs a plan; give at least 1".to_string(),
            );
        }
        for (key, v) in [
            ("safety.singular_sigma", self.safety.singular_sigma),
            (
                "safety.max_tip_speed",
                self.safety.max_tip_speed.unwrap_or(0.0),
            ),
            ("safety.barrier_rate", self.safety.barrier_rate),
            ("safety.clearance_m", self.safety.clearance_m),
            ("safety.self_clearance_m", self.safety.self_clearance_m),
            ("safety.activation_m", self.safety.activation_m),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(key, format!("= {v} must be finite and >= 0"));
            }
        }
        if !(g.is_finite() && g > 0.0 && g <= 1.0) {
            return bad("safety.feedback_gain", format!("= {g} is outside (0, 1]"));
        }
        if !(self.safety.tip_weight.is_finite() && self.safety.tip_weight >= 0.0) {
            return bad(
                "safety.tip_weight",
                format!("= {} must be >= 0", self.safety.tip_weight),
            );
        }
        Ok(())
    }
}

fn bad(key: &str, reason: String) -> Result<(), ConfigError> {
    Err(ConfigError::Invalid {
        key: key.into(),
        reason,
    })
}
