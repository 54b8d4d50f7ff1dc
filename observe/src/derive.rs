//! The derived channels, computed from the wire messages as the recorder
//! writes them and the viewer sends them: each hop's latency and the lead
//! margin, the QP's activity, the margins to the limits and the joint rates
//! against theirs. (The tip error is the planner's own, on `/planner/tracking`.)

use bus::messages::{flags, CommandHeader, StateHeader, TraceHeader};
use bus::time::{position_margin_rad, stamp_gap_us as us};
use config::StackConfig;

use crate::channels::{JointVelocityJson, LatencyJson, MarginsJson, QpJson};

/// The limits the derived channels measure against.
#[derive(Debug, Clone, Default)]
pub struct Limits {
    /// Joint position limits, rad.
    pub qmin: Vec<f64>,
    pub qmax: Vec<f64>,
    /// Joint velocity limits, rad/s.
    pub vmax: Vec<f64>,
    /// d_safe (`safety.clearance_m`), m.
    pub d_safe_m: f64,
}

impl Limits {
    /// The configuration's.
    ///
    /// # Errors
    /// Position limits the configuration cannot give.
    pub fn of(config: &StackConfig) -> anyhow::Result<Self> {
        let (qmin, qmax) = config.position_limits()?;
        Ok(Limits {
            qmin,
            qmax,
            vmax: config.velocity_limits(),
            d_safe_m: config.safety.clearance_m,
        })
    }
}

/// Computes the derived channels.
pub struct Deriver {
    limits: Limits,
}

impl Deriver {
    /// Against `limits`.
    pub fn new(limits: Limits) -> Self {
        Deriver { limits }
    }

    /// A state's joint rates against their limits.
    pub fn joint_velocity(&self, h: &StateHeader, payload: &[f64]) -> JointVelocityJson {
        let n = (h.links as usize).min(payload.len() / 2);
        let qd = payload[n..2 * n].to_vec();
        let limit: Vec<f64> = (0..n)
            .map(|i| self.limits.vmax.get(i).copied().unwrap_or(f64::NAN))
            .collect();
        let ratio = qd.iter().zip(&limit).map(|(v, l)| v.abs() / l).collect();
        JointVelocityJson {
            cycle: h.cycle,
            qd,
            limit,
            ratio,
        }
    }

    /// The margins of a trace's state to its limits.
    pub fn margins(&self, h: &TraceHeader, payload: &[f64]) -> MarginsJson {
        let q = &payload[..payload.len() / 4];
        let position_margin_rad = position_margin_rad(q, &self.limits.qmin, &self.limits.qmax);
        let finite = |v: f64| v.is_finite().then_some(v);
        MarginsJson {
            cycle: h.cycle,
            speed_ratio: h.speed_ratio,
            accel_ratio: h.accel_ratio,
            position_margin_rad,
            clearance_m: finite(h.clearance_m),
            self_clearance_m: finite(h.self_clearance_m),
            d_safe_m: self.limits.d_safe_m,
        }
    }

    /// Per-hop latency of a command, from its stamps.
    pub fn latency(h: &CommandHeader) -> LatencyJson {
        let s = h.stamps;
        LatencyJson {
            cycle: h.cycle,
            state_to_planner_us: us(s.planner_ns, s.lead_state_ns),
            planner_to_ik_us: us(s.ik_ns, s.planner_ns),
            ik_to_safety_us: us(s.safety_ns, s.ik_ns),
            state_to_command_us: us(s.safety_ns, s.state_ns),
            lead_margin_us: us(s.state_ns, s.ik_ns),
        }
    }

    /// What the safety filter did with a command.
    pub fn qp(h: &CommandHeader) -> QpJson {
        let bit = |b: u32| u8::from(h.flags & b != 0);
        QpJson {
            cycle: h.cycle,
            run_cycle: h.run_cycle,
            qp_active: bit(flags::QP_ACTIVE),
            stale: bit(flags::STALE),
            fallback: bit(flags::FALLBACK),
            safety_compute_us: h.compute_ns as f64 * 1e-3,
            brake: bit(flags::BRAKE),
            binding_rows: h.binding_rows,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn margins_and_hops_of_one_tick() {
        let d = Deriver::new(Limits {
            qmin: vec![-1.0; 2],
            qmax: vec![1.0; 2],
            vmax: vec![2.0; 2],
            d_safe_m: 0.05,
        });
        let t = TraceHeader {
            clearance_m: f64::NAN,
            speed_ratio: 0.5,
            ..Default::default()
        };
        let m = d.margins(&t, &[0.9, -0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert!((m.position_margin_rad - 0.1).abs() < 1e-15);
        assert_eq!(m.speed_ratio, 0.5);
        assert!(m.clearance_m.is_none());
        assert_eq!(m.d_safe_m, 0.05);
        let h = StateHeader {
            links: 2,
            ..Default::default()
        };
        let v = d.joint_velocity(&h, &[0.0, 0.0, 1.0, -2.0]);
        assert_eq!(v.ratio, vec![0.5, 1.0]);
        // A short payload is cut, never indexed past.
        assert!(d.joint_velocity(&h, &[0.0]).qd.is_empty());
        let mut c = CommandHeader::default();
        c.stamps.lead_state_ns = 1_000;
        c.stamps.planner_ns = 3_000;
        c.stamps.ik_ns = 4_500;
        c.stamps.safety_ns = 10_000;
        c.stamps.state_ns = 9_000;
        c.flags = flags::QP_ACTIVE;
        let l = Deriver::latency(&c);
        assert_eq!(
            [
                l.state_to_planner_us,
                l.planner_to_ik_us,
                l.ik_to_safety_us,
                l.state_to_command_us
            ],
            [2.0, 1.5, 5.5, 1.0]
        );
        // A stage that has not stamped yet gives no hop, not a huge one.
        c.stamps.ik_ns = 0;
        assert!(Deriver::latency(&c).planner_to_ik_us.is_nan());
        let q = Deriver::qp(&c);
        assert_eq!((q.qp_active, q.stale, q.fallback, q.brake), (1, 0, 0, 0));
        assert_eq!(l.lead_margin_us, 4.5);
    }
}
