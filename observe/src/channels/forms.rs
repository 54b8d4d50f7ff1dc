//! The form of each channel's messages (protobuf in a file, JSON in one
//! made before protobuf), declared field by field with `json_form!`, and how
//! a wire message becomes its form.

use bus::messages::{
    CommandHeader, ReferenceHeader, SetpointMsg, Stamps, StateHeader, TraceHeader, TrackingMsg,
};

json_form! {
    /// A point in the plane, as Foxglove plots it (`.x`, `.y`).
    #[derive(Debug, Clone, Copy, Default, PartialEq)]
    pub struct Xy {
        x: f64,
        y: f64,
    }
}

impl From<[f64; 2]> for Xy {
    fn from(v: [f64; 2]) -> Self {
        Xy { x: v[0], y: v[1] }
    }
}

json_form! {
    /// [`Stamps`], field by field.
    #[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
    pub struct StampsJson {
        state_ns: u64,
        planner_ns: u64,
        ik_ns: u64,
        safety_ns: u64,
        lead_state_ns: u64,
    }
}

impl From<Stamps> for StampsJson {
    fn from(s: Stamps) -> Self {
        StampsJson {
            state_ns: s.state_ns,
            planner_ns: s.planner_ns,
            ik_ns: s.ik_ns,
            safety_ns: s.safety_ns,
            lead_state_ns: s.lead_state_ns,
        }
    }
}

json_form! {
    /// `/arm/state`.
    #[derive(Debug, Clone)]
    pub struct StateJson {
        cycle: u64 = "arm_sim tick",
        run_cycle: i64 = "task cycle r (−1: warm-up)",
        phase: u32 = "0 warm-up, 1 running, 2 done",
        links: u32 = "n",
        cycles_since_disturbance: u32,
        flags: u32 = "state_flags",
        next_tick_ns: u64,
        stamps: StampsJson,
        q: Vec<f64> = "joint angles, rad",
        qd: Vec<f64> = "joint rates, rad/s",
    }
}

impl StateJson {
    pub fn new(h: &StateHeader, p: &[f64]) -> Self {
        let n = (p.len() / 2).min(h.links as usize);
        StateJson {
            cycle: h.cycle,
            run_cycle: h.run_cycle,
            phase: h.phase,
            links: h.links,
            cycles_since_disturbance: h.cycles_since_disturbance,
            flags: h.flags,
            next_tick_ns: h.next_tick_ns,
            stamps: h.stamps.into(),
            q: p[..n].to_vec(),
            qd: p[n..2 * n].to_vec(),
        }
    }
}

json_form! {
    /// `/planner/setpoint`.
    #[derive(Debug, Clone)]
    pub struct SetpointJson {
        cycle: u64,
        run_cycle: i64 = "task cycle r it is for",
        flags: u32,
        stage: u32,
        stamps: StampsJson,
        position: Xy = "tip at (r + 1)·dt, m",
        velocity: Xy = "m/s",
        acceleration: Xy = "m/s²",
        arc_links: u32 = "m",
        line_links: u32 = "k",
        order: u32 = "0 arc first, 1 line first",
        mirrored: u32,
        line: [f64; 3] = "θ_rk and its rate, acceleration",
        bend: [f64; 3] = "bend of link m + 1, rate, acceleration",
        compute_ns: u64 = "planner time",
    }
}

impl SetpointJson {
    pub fn new(m: &SetpointMsg) -> Self {
        SetpointJson {
            cycle: m.cycle,
            run_cycle: m.run_cycle,
            flags: m.flags,
            stage: m.stage,
            stamps: m.stamps.into(),
            position: m.position.into(),
            velocity: m.velocity.into(),
            acceleration: m.acceleration.into(),
            arc_links: m.arc_links,
            line_links: m.line_links,
            order: m.order,
            mirrored: m.mirrored,
            line: m.line,
            bend: m.bend,
            compute_ns: m.compute_ns,
        }
    }

    /// The wire message again (fields the form leaves out are 0).
    pub fn to_msg(&self) -> SetpointMsg {
        SetpointMsg {
            cycle: self.cycle,
            since_cycle: self.cycle,
            run_cycle: self.run_cycle,
            config_hash: 0,
            stamps: Stamps {
                state_ns: self.stamps.state_ns,
                planner_ns: self.stamps.planner_ns,
                ik_ns: self.stamps.ik_ns,
                safety_ns: self.stamps.safety_ns,
                lead_state_ns: self.stamps.lead_state_ns,
            },
            flags: self.flags,
            stage: self.stage,
            position: [self.position.x, self.position.y],
            velocity: [self.velocity.x, self.velocity.y],
            acceleration: [self.acceleration.x, self.acceleration.y],
            arc_links: self.arc_links,
            line_links: self.line_links,
            order: self.order,
            mirrored: self.mirrored,
            line: self.line,
            bend: self.bend,
            compute_ns: self.compute_ns,
        }
    }
}

json_form! {
    /// `/ik/reference`.
    #[derive(Debug, Clone)]
    pub struct ReferenceJson {
        cycle: u64,
        run_cycle: i64,
        flags: u32,
        solver: u32 = "0 polygon, 1 pinv, 100+: external",
        compute_ns: u64 = "IK time",
        stamps: StampsJson,
        q_ref: Vec<f64> = "rad",
        qd_ref: Vec<f64> = "rad/s",
        qdd_ref: Vec<f64> = "rad/s²",
    }
}

impl ReferenceJson {
    pub fn new(h: &ReferenceHeader, p: &[f64]) -> Self {
        let n = (p.len() / 3).min(h.links as usize);
        ReferenceJson {
            cycle: h.cycle,
            run_cycle: h.run_cycle,
            flags: h.flags,
            solver: h.solver,
            compute_ns: h.compute_ns,
            stamps: h.stamps.into(),
            q_ref: p[..n].to_vec(),
            qd_ref: p[n..2 * n].to_vec(),
            qdd_ref: p[2 * n..3 * n].to_vec(),
        }
    }
}

json_form! {
    /// `/safety/command`.
    #[derive(Debug, Clone)]
    pub struct CommandJson {
        cycle: u64,
        state_cycle: u64 = "state the limit rows were built against",
        since_cycle: u64,
        run_cycle: i64,
        flags: u32 = "1 done, 4 stale, 8 fallback, 16 QP active",
        compute_ns: u64 = "safety time",
        stamps: StampsJson,
        qd_cmd: Vec<f64> = "rad/s",
        binding_rows: u32 = "barrier rows the QP's answer met with equality (or missed)",
        binding_links: Vec<u32> = "the links (0-based) those rows hold",
    }
}

impl CommandJson {
    pub fn new(h: &CommandHeader, p: &[f64]) -> Self {
        let n = p.len().min(h.links as usize);
        CommandJson {
            cycle: h.cycle,
            state_cycle: h.state_cycle,
            since_cycle: h.since_cycle,
            run_cycle: h.run_cycle,
            flags: h.flags,
            compute_ns: h.compute_ns,
            stamps: h.stamps.into(),
            qd_cmd: p[..n].to_vec(),
            binding_rows: h.binding_rows,
            binding_links: (0..h.links as usize)
                .filter(|&i| h.binds(i))
                .map(|i| i as u32)
                .collect(),
        }
    }
}

json_form! {
    /// `/arm/trace`: one per running tick. Reading it back gives the CSV and the figures.
    #[derive(Debug, Clone)]
    pub struct TraceJson {
        cycle: u64 = "the state this tick produced",
        run_cycle: i64,
        t_s: f64 = "time since the loop closed, s",
        tip: Xy = "m",
        clearance_m: Option<f64> = "to the nearest obstacle (null: none)",
        self_clearance_m: Option<f64> = "between non-adjacent links (null: not checked)",
        end_to_end_ns: u64 = "state to command arrival (0: none)",
        command_age: u64 = "cycles",
        speed_ratio: f64 = "max |q̇_i|/q̇_max,i",
        accel_ratio: f64 = "max |q̈_i|/q̈_max,i",
        flags: u32 = "state_flags",
        cycles_since_disturbance: u32,
        q: Vec<f64> = "rad",
        qd: Vec<f64> = "rad/s",
        qdd: Vec<f64> = "rad/s²",
        qd_applied: Vec<f64> = "rad/s: the command, or a brake",
    }
}

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

impl TraceJson {
    pub fn new(h: &TraceHeader, p: &[f64]) -> Self {
        let n = (p.len() / 4).min(h.links as usize);
        TraceJson {
            cycle: h.cycle,
            run_cycle: h.run_cycle,
            t_s: h.t_s,
            tip: h.tip.into(),
            clearance_m: finite(h.clearance_m),
            self_clearance_m: finite(h.self_clearance_m),
            end_to_end_ns: h.end_to_end_ns,
            command_age: h.command_age,
            speed_ratio: h.speed_ratio,
            accel_ratio: h.accel_ratio,
            flags: h.flags,
            cycles_since_disturbance: h.cycles_since_disturbance,
            q: p[..n].to_vec(),
            qd: p[n..2 * n].to_vec(),
            qdd: p[2 * n..3 * n].to_vec(),
            qd_applied: p[3 * n..4 * n].to_vec(),
        }
    }
}

json_form! {
    /// `/planner/tracking`: the planner's own measure, state by state.
    #[derive(Debug, Clone)]
    pub struct TrackingJson {
        cycle: u64 = "the state's",
        run_cycle: i64 = "the state's task cycle r",
        tip: Xy = "m",
        target: Xy = "the planned tip at r·dt, m",
        error_m: f64 = "|tip − target|",
        stage: u32,
        undisturbed: bool = "no disturbance in the last 50 cycles",
    }
}

impl TrackingJson {
    pub fn new(m: &TrackingMsg) -> Self {
        TrackingJson {
            cycle: m.cycle,
            run_cycle: m.run_cycle,
            tip: m.tip.into(),
            target: m.target.into(),
            error_m: m.error_m,
            stage: m.stage,
            undisturbed: m.undisturbed != 0,
        }
    }
}

json_form! {
    /// `/derived/latency`: each hop of a command, µs.
    #[derive(Debug, Clone)]
    pub struct LatencyJson {
        cycle: u64 = "the command's pipeline cycle",
        state_to_planner_us: f64 = "lead state to setpoint",
        planner_to_ik_us: f64,
        ik_to_safety_us: f64 = "includes the wait for the state (lead)",
        state_to_command_us: f64 = "state to command sent",
        lead_margin_us: f64 = "how long before its state the IK published the reference (negative: after it, as in lockstep)",
    }
}

json_form! {
    /// `/derived/qp`: what the safety filter did with a command.
    #[derive(Debug, Clone)]
    pub struct QpJson {
        cycle: u64,
        run_cycle: i64,
        qp_active: u8 = "1: a limit row changed the reference",
        stale: u8 = "1: braking for lack of a reference",
        fallback: u8 = "1: braking after a QP failure",
        safety_compute_us: f64,
        brake: u8 = "1: the command is the brake",
        binding_rows: u32 = "barrier rows that bound the QP's answer",
    }
}

json_form! {
    /// `/derived/margins`: a trace's state against its limits.
    #[derive(Debug, Clone)]
    pub struct MarginsJson {
        cycle: u64,
        speed_ratio: f64 = "max |q̇_i|/q̇_max,i (1: at the limit)",
        accel_ratio: f64 = "max |q̈_i|/q̈_max,i",
        position_margin_rad: f64 = "min distance of a joint to its range's ends",
        clearance_m: Option<f64>,
        self_clearance_m: Option<f64>,
        d_safe_m: f64 = "the clearance the barrier keeps (safety.clearance_m): a line to plot clearance_m against",
    }
}

json_form! {
    /// `/derived/joint_velocity`: a state's joint rates with their limits beside them.
    #[derive(Debug, Clone)]
    pub struct JointVelocityJson {
        cycle: u64,
        qd: Vec<f64> = "q̇_i, rad/s",
        limit: Vec<f64> = "q̇_max,i, rad/s",
        ratio: Vec<f64> = "|q̇_i|/q̇_max,i (1: at the limit)",
    }
}

json_form! {
    /// `/live/stats`: what the live viewer itself saw (live only, never recorded).
    #[derive(Debug, Clone, Default)]
    pub struct ViewerStatsJson {
        states: u64,
        state_gaps: u64 = "missing state cycles: the viewer's taps overflowed (its loss, not the stack's)",
        trace_gaps: u64,
        scenes: u64 = "drawings of the arm sent",
        clients: u64,
        client_drops: u64 = "messages the server dropped, oldest first, because a client read too slowly (all clients)",
    }
}
