//! The plot channels' messages: protobuf with a schema the SDK derives from
//! each struct (`#[derive(foxglove::Encode)]`), made from one wire message
//! each, at the full rate. The clearance and limit margins are the ones the
//! recorder derives (`record::derive`), computed here the same way.

use bus::messages::{flags, CommandHeader, StateHeader, TraceHeader, TrackingMsg};
use bus::time::{position_margin_rad, stamp_gap_us as us};

/// `/arm/state`: the mirror of one `arm/state` message.
#[derive(Debug, Clone, Default, PartialEq, foxglove::Encode)]
pub struct ArmState {
    pub cycle: u64,
    pub run_cycle: i64,
    pub phase: u32,
    pub links: u32,
    pub flags: u32,
    /// Joint angles, rad.
    pub q: Vec<f64>,
    /// Joint velocities, rad/s.
    pub qd: Vec<f64>,
    /// The tip from forward kinematics of `q`, m, in the task's frame.
    pub tip_x: f64,
    pub tip_y: f64,
}

impl ArmState {
    /// From a state's header and payload `[q, q̇]`, with its tip.
    pub fn new(h: &StateHeader, payload: &[f64], tip: [f64; 2]) -> Self {
        let n = (h.links as usize).min(payload.len() / 2);
        ArmState {
            cycle: h.cycle,
            run_cycle: h.run_cycle,
            phase: h.phase,
            links: h.links,
            flags: h.flags,
            q: payload[..n].to_vec(),
            qd: payload[n..2 * n].to_vec(),
            tip_x: tip[0],
            tip_y: tip[1],
        }
    }
}

/// `/plot/tracking`: the planner's tip against the plan (`planner/tracking`).
#[derive(Debug, Clone, Default, PartialEq, foxglove::Encode)]
pub struct Tracking {
    pub cycle: u64,
    pub run_cycle: i64,
    pub tip_x: f64,
    pub tip_y: f64,
    pub target_x: f64,
    pub target_y: f64,
    /// |tip − target|, m.
    pub error_m: f64,
    pub undisturbed: bool,
}

impl From<&TrackingMsg> for Tracking {
    fn from(m: &TrackingMsg) -> Self {
        Tracking {
            cycle: m.cycle,
            run_cycle: m.run_cycle,
            tip_x: m.tip[0],
            tip_y: m.tip[1],
            target_x: m.target[0],
            target_y: m.target[1],
            error_m: m.error_m,
            undisturbed: m.undisturbed != 0,
        }
    }
}

/// `/plot/margins`: what one tick left of each limit (`arm/trace`).
#[derive(Debug, Clone, Default, PartialEq, foxglove::Encode)]
pub struct Margins {
    pub cycle: u64,
    /// Time since the loop closed, s.
    pub t_s: f64,
    /// Distance to the nearest obstacle, m (NaN without obstacles).
    pub clearance_m: f64,
    /// d_safe, the clearance the barrier keeps, m: a line to plot it against.
    pub d_safe_m: f64,
    /// Between the nearest links that share no joint, m (NaN: not checked).
    pub self_clearance_m: f64,
    /// Largest |q̇_i| / q̇_max,i and |q̈_i| / q̈_max,i (1: at the limit).
    pub speed_ratio: f64,
    pub accel_ratio: f64,
    /// Smallest distance of a joint to its position limit, rad.
    pub position_margin_rad: f64,
}

impl Margins {
    /// From a trace and the joints' position limits.
    pub fn new(h: &TraceHeader, payload: &[f64], limits: &Limits) -> Self {
        let q = &payload[..payload.len() / 4];
        let position_margin_rad = position_margin_rad(q, &limits.qmin, &limits.qmax);
        Margins {
            cycle: h.cycle,
            t_s: h.t_s,
            clearance_m: h.clearance_m,
            d_safe_m: limits.d_safe_m,
            self_clearance_m: h.self_clearance_m,
            speed_ratio: h.speed_ratio,
            accel_ratio: h.accel_ratio,
            position_margin_rad,
        }
    }
}

/// `/plot/joint_velocity`: each joint's velocity with its limit beside it.
#[derive(Debug, Clone, Default, PartialEq, foxglove::Encode)]
pub struct JointVelocity {
    pub cycle: u64,
    /// q̇_i, rad/s.
    pub qd: Vec<f64>,
    /// q̇_max,i, rad/s (plot ±).
    pub limit: Vec<f64>,
    /// |q̇_i| / q̇_max,i.
    pub ratio: Vec<f64>,
}

impl JointVelocity {
    /// From a state's payload `[q, q̇]`.
    pub fn new(h: &StateHeader, payload: &[f64], limits: &Limits) -> Self {
        let n = (h.links as usize).min(payload.len() / 2);
        let qd = payload[n..2 * n].to_vec();
        let limit: Vec<f64> = (0..n)
            .map(|i| limits.vmax.get(i).copied().unwrap_or(f64::NAN))
            .collect();
        let ratio = qd.iter().zip(&limit).map(|(v, l)| v.abs() / l).collect();
        JointVelocity {
            cycle: h.cycle,
            qd,
            limit,
            ratio,
        }
    }
}

/// `/plot/latency`: a command's sense→act latency and lead margin, from its stamps.
#[derive(Debug, Clone, Default, PartialEq, foxglove::Encode)]
pub struct Latency {
    pub cycle: u64,
    pub run_cycle: i64,
    /// The state's publication to the command's, µs (NaN: a stamp missing).
    pub state_to_command_us: f64,
    /// How long before its state the reference was published, µs
    /// (negative: after it; in lockstep, lead 0, always negative).
    pub lead_margin_us: f64,
    /// The state the planner started from to the command, µs.
    pub lead_state_to_command_us: f64,
    pub qp_active: bool,
    pub stale: bool,
    pub fallback: bool,
    pub brake: bool,
    /// The filter's compute time, µs.
    pub safety_compute_us: f64,
}

impl From<&CommandHeader> for Latency {
    fn from(h: &CommandHeader) -> Self {
        let s = h.stamps;
        let bit = |b: u32| h.flags & b != 0;
        Latency {
            cycle: h.cycle,
            run_cycle: h.run_cycle,
            state_to_command_us: us(s.safety_ns, s.state_ns),
            lead_margin_us: us(s.state_ns, s.ik_ns),
            lead_state_to_command_us: us(s.safety_ns, s.lead_state_ns),
            qp_active: bit(flags::QP_ACTIVE),
            stale: bit(flags::STALE),
            fallback: bit(flags::FALLBACK),
            brake: bit(flags::BRAKE),
            safety_compute_us: h.compute_ns as f64 * 1e-3,
        }
    }
}

/// `/live/stats`: what the viewer itself saw, once a second.
#[derive(Debug, Clone, Default, PartialEq, foxglove::Encode)]
pub struct ViewerStats {
    pub states: u64,
    /// Missing state and trace cycles (a tap overflowed while the viewer
    /// was starved): the viewer's own losses, not the stack's.
    pub state_gaps: u64,
    pub trace_gaps: u64,
    pub scenes: u64,
    pub clients: u64,
}

/// The limits the plots are drawn against.
#[derive(Debug, Clone, Default)]
pub struct Limits {
    pub qmin: Vec<f64>,
    pub qmax: Vec<f64>,
    pub vmax: Vec<f64>,
    pub d_safe_m: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn margins_latency_and_velocity_of_one_tick() {
        let limits = Limits {
            qmin: vec![-1.0; 2],
            qmax: vec![1.0; 2],
            vmax: vec![2.0; 2],
            d_safe_m: 0.05,
        };
        let t = TraceHeader {
            clearance_m: 0.3,
            ..Default::default()
        };
        let m = Margins::new(&t, &[0.9, -0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], &limits);
        assert!((m.position_margin_rad - 0.1).abs() < 1e-15);
        assert_eq!((m.clearance_m, m.d_safe_m), (0.3, 0.05));
        let mut c = CommandHeader::default();
        c.stamps.state_ns = 9_000;
        c.stamps.ik_ns = 4_000;
        c.stamps.safety_ns = 10_000;
        c.flags = flags::QP_ACTIVE;
        let l = Latency::from(&c);
        assert_eq!((l.state_to_command_us, l.lead_margin_us), (1.0, 5.0));
        assert!(l.qp_active && !l.stale);
        assert!(l.lead_state_to_command_us.is_nan());
        let h = StateHeader {
            links: 2,
            ..Default::default()
        };
        let v = JointVelocity::new(&h, &[0.0, 0.0, 1.0, -2.0], &limits);
        assert_eq!(v.ratio, vec![0.5, 1.0]);
        // A short payload is cut, never indexed past.
        assert!(JointVelocity::new(&h, &[0.0], &limits).qd.is_empty());
    }
}
