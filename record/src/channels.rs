//! What each channel of a recording holds: its topic, its JSON Schema, and
//! the JSON form of its messages. Wire messages keep every header field and
//! name their payload's parts (`/planner/tracking` is the planner's own tip
//! error, state by state); derived channels carry one plottable value per
//! field. Non-finite numbers are written as `null` (JSON has no NaN).

use serde::{Deserialize, Serialize};
use serde_json::{json, Map, Value};

use bus::messages::{
    CommandHeader, ReferenceHeader, SetpointMsg, Stamps, StateHeader, TraceHeader, TrackingMsg,
};

/// Message encoding of every channel (MCAP's well-known name).
pub const MESSAGE_ENCODING: &str = "json";
/// Schema encoding of every channel.
pub const SCHEMA_ENCODING: &str = "jsonschema";

/// The channels of a recording, in the order they are created.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Channel {
    State,
    Setpoint,
    Reference,
    Command,
    Trace,
    Tracking,
    Latency,
    Qp,
    Margins,
}

impl Channel {
    pub const ALL: [Channel; 9] = [
        Channel::State,
        Channel::Setpoint,
        Channel::Reference,
        Channel::Command,
        Channel::Trace,
        Channel::Tracking,
        Channel::Latency,
        Channel::Qp,
        Channel::Margins,
    ];

    /// MCAP topic: the bus topic's path for wire messages, `/derived/…` otherwise.
    pub fn topic(self) -> &'static str {
        match self {
            Channel::State => "/arm/state",
            Channel::Setpoint => "/planner/setpoint",
            Channel::Reference => "/ik/reference",
            Channel::Command => "/safety/command",
            Channel::Trace => "/arm/trace",
            Channel::Tracking => "/planner/tracking",
            Channel::Latency => "/derived/latency",
            Channel::Qp => "/derived/qp",
            Channel::Margins => "/derived/margins",
        }
    }

    /// Schema name (`polyarm.v1.State`, …).
    pub fn schema_name(self) -> String {
        let name = match self {
            Channel::State => "State",
            Channel::Setpoint => "Setpoint",
            Channel::Reference => "Reference",
            Channel::Command => "Command",
            Channel::Trace => "Trace",
            Channel::Tracking => "Tracking",
            Channel::Latency => "Latency",
            Channel::Qp => "Qp",
            Channel::Margins => "Margins",
        };
        format!("polyarm.v{}.{name}", bus::messages::PROTOCOL_VERSION)
    }

    /// The JSON Schema of the channel's messages.
    pub fn schema(self) -> Value {
        use Kind::*;
        let fields: &[(&str, Kind, &str)] = match self {
            Channel::State => &[
                ("cycle", Int, "arm_sim tick"),
                ("run_cycle", Int, "task cycle r (−1: warm-up)"),
                ("phase", Int, "0 warm-up, 1 running, 2 done"),
                ("links", Int, "n"),
                ("cycles_since_disturbance", Int, ""),
                ("flags", Int, "state_flags"),
                ("next_tick_ns", Int, ""),
                ("stamps", Stamps, ""),
                ("q", Array, "joint angles, rad"),
                ("qd", Array, "joint rates, rad/s"),
            ],
            Channel::Setpoint => &[
                ("cycle", Int, ""),
                ("run_cycle", Int, "task cycle r it is for"),
                ("flags", Int, ""),
                ("stage", Int, ""),
                ("stamps", Stamps, ""),
                ("position", Xy, "tip at (r + 1)·dt, m"),
                ("velocity", Xy, "m/s"),
                ("acceleration", Xy, "m/s²"),
                ("arc_links", Int, "m"),
                ("line_links", Int, "k"),
                ("order", Int, "0 arc first, 1 line first"),
                ("mirrored", Int, ""),
                ("line", Array, "θ_rk and its rate, acceleration"),
                ("bend", Array, "bend of link m + 1, rate, acceleration"),
                ("compute_ns", Int, "planner time"),
            ],
            Channel::Reference => &[
                ("cycle", Int, ""),
                ("run_cycle", Int, ""),
                ("flags", Int, ""),
                ("solver", Int, "0 polygon, 1 pinv, 100+: external"),
                ("compute_ns", Int, "IK time"),
                ("stamps", Stamps, ""),
                ("q_ref", Array, "rad"),
                ("qd_ref", Array, "rad/s"),
                ("qdd_ref", Array, "rad/s²"),
            ],
            Channel::Command => &[
                ("cycle", Int, ""),
                (
                    "state_cycle",
                    Int,
                    "state the limit rows were built against",
                ),
                ("since_cycle", Int, ""),
                ("run_cycle", Int, ""),
                ("flags", Int, "1 done, 4 stale, 8 fallback, 16 QP active"),
                ("compute_ns", Int, "safety time"),
                ("stamps", Stamps, ""),
                ("qd_cmd", Array, "rad/s"),
            ],
            Channel::Trace => &[
                ("cycle", Int, "the state this tick produced"),
                ("run_cycle", Int, ""),
                ("t_s", Num, "time since the loop closed, s"),
                ("tip", Xy, "m"),
                ("clearance_m", Num, "to the nearest obstacle (null: none)"),
                (
                    "self_clearance_m",
                    Num,
                    "between non-adjacent links (null: not checked)",
                ),
                ("end_to_end_ns", Int, "state to command arrival (0: none)"),
                ("command_age", Int, "cycles"),
                ("speed_ratio", Num, "max |q̇_i|/q̇_max,i"),
                ("accel_ratio", Num, "max |q̈_i|/q̈_max,i"),
                ("flags", Int, "state_flags"),
                ("cycles_since_disturbance", Int, ""),
                ("q", Array, "rad"),
                ("qd", Array, "rad/s"),
                ("qdd", Array, "rad/s²"),
                ("qd_applied", Array, "rad/s: the command, or a brake"),
            ],
            Channel::Tracking => &[
                ("cycle", Int, "the state's"),
                ("run_cycle", Int, "the state's task cycle r"),
                ("tip", Xy, "m"),
                ("target", Xy, "the planned tip at r·dt, m"),
                ("error_m", Num, "|tip − target|"),
                ("stage", Int, ""),
                ("undisturbed", Bool, "no disturbance in the last 50 cycles"),
            ],
            Channel::Latency => &[
                ("cycle", Int, "the command's pipeline cycle"),
                ("state_to_planner_us", Num, "lead state to setpoint"),
                ("planner_to_ik_us", Num, ""),
                (
                    "ik_to_safety_us",
                    Num,
                    "includes the wait for the state (lead)",
                ),
                ("state_to_command_us", Num, "state to command sent"),
            ],
            Channel::Qp => &[
                ("cycle", Int, ""),
                ("run_cycle", Int, ""),
                ("qp_active", Int, "1: a limit row changed the reference"),
                ("stale", Int, "1: braking for lack of a reference"),
                ("fallback", Int, "1: braking after a QP failure"),
                ("safety_compute_us", Num, ""),
            ],
            Channel::Margins => &[
                ("cycle", Int, ""),
                ("speed_ratio", Num, "max |q̇_i|/q̇_max,i (1: at the limit)"),
                ("accel_ratio", Num, "max |q̈_i|/q̈_max,i"),
                (
                    "position_margin_rad",
                    Num,
                    "min distance of a joint to its range's ends",
                ),
                ("clearance_m", Num, ""),
                ("self_clearance_m", Num, ""),
            ],
        };
        let mut props = Map::new();
        for (name, kind, doc) in fields {
            let mut s = kind.schema();
            if !doc.is_empty() {
                s["description"] = json!(doc);
            }
            props.insert((*name).to_string(), s);
        }
        json!({
            "title": self.schema_name(),
            "type": "object",
            "properties": props,
        })
    }
}

enum Kind {
    Int,
    Num,
    Bool,
    Array,
    Xy,
    Stamps,
}

impl Kind {
    fn schema(&self) -> Value {
        let num = json!({"type": ["number", "null"]});
        match self {
            Kind::Int => json!({"type": "integer"}),
            Kind::Num => num,
            Kind::Bool => json!({"type": "boolean"}),
            Kind::Array => json!({"type": "array", "items": num}),
            Kind::Xy => json!({"type": "object", "properties": {"x": num, "y": num}}),
            Kind::Stamps => {
                let int = json!({"type": "integer"});
                json!({"type": "object", "properties": {
                    "state_ns": int, "planner_ns": int, "ik_ns": int,
                    "safety_ns": int, "lead_state_ns": int}})
            }
        }
    }
}

/// A point in the plane, as Foxglove plots it (`.x`, `.y`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Xy {
    pub x: f64,
    pub y: f64,
}

impl From<[f64; 2]> for Xy {
    fn from(v: [f64; 2]) -> Self {
        Xy { x: v[0], y: v[1] }
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct StampsJson {
    pub state_ns: u64,
    pub planner_ns: u64,
    pub ik_ns: u64,
    pub safety_ns: u64,
    pub lead_state_ns: u64,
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

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StateJson {
    pub cycle: u64,
    pub run_cycle: i64,
    pub phase: u32,
    pub links: u32,
    pub cycles_since_disturbance: u32,
    pub flags: u32,
    pub next_tick_ns: u64,
    pub stamps: StampsJson,
    pub q: Vec<f64>,
    pub qd: Vec<f64>,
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

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SetpointJson {
    pub cycle: u64,
    pub run_cycle: i64,
    pub flags: u32,
    pub stage: u32,
    pub stamps: StampsJson,
    pub position: Xy,
    pub velocity: Xy,
    pub acceleration: Xy,
    pub arc_links: u32,
    pub line_links: u32,
    pub order: u32,
    pub mirrored: u32,
    pub line: [f64; 3],
    pub bend: [f64; 3],
    pub compute_ns: u64,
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

    /// The wire message again (fields the JSON form leaves out are 0).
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

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ReferenceJson {
    pub cycle: u64,
    pub run_cycle: i64,
    pub flags: u32,
    pub solver: u32,
    pub compute_ns: u64,
    pub stamps: StampsJson,
    pub q_ref: Vec<f64>,
    pub qd_ref: Vec<f64>,
    pub qdd_ref: Vec<f64>,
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

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CommandJson {
    pub cycle: u64,
    pub state_cycle: u64,
    pub since_cycle: u64,
    pub run_cycle: i64,
    pub flags: u32,
    pub compute_ns: u64,
    pub stamps: StampsJson,
    pub qd_cmd: Vec<f64>,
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
        }
    }
}

/// `/arm/trace`: one per running tick. Reading it back gives the CSV and the figures.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TraceJson {
    pub cycle: u64,
    pub run_cycle: i64,
    pub t_s: f64,
    pub tip: Xy,
    /// `null` in the file: none.
    pub clearance_m: Option<f64>,
    pub self_clearance_m: Option<f64>,
    pub end_to_end_ns: u64,
    pub command_age: u64,
    pub speed_ratio: f64,
    pub accel_ratio: f64,
    pub flags: u32,
    pub cycles_since_disturbance: u32,
    pub q: Vec<f64>,
    pub qd: Vec<f64>,
    pub qdd: Vec<f64>,
    pub qd_applied: Vec<f64>,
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

/// `/planner/tracking`: the planner's own measure, state by state.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrackingJson {
    pub cycle: u64,
    pub run_cycle: i64,
    pub tip: Xy,
    pub target: Xy,
    pub error_m: f64,
    pub stage: u32,
    pub undisturbed: bool,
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

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LatencyJson {
    pub cycle: u64,
    pub state_to_planner_us: f64,
    pub planner_to_ik_us: f64,
    pub ik_to_safety_us: f64,
    pub state_to_command_us: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct QpJson {
    pub cycle: u64,
    pub run_cycle: i64,
    pub qp_active: u8,
    pub stale: u8,
    pub fallback: u8,
    pub safety_compute_us: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MarginsJson {
    pub cycle: u64,
    pub speed_ratio: f64,
    pub accel_ratio: f64,
    pub position_margin_rad: f64,
    pub clearance_m: Option<f64>,
    pub self_clearance_m: Option<f64>,
}
