//! Message types. Each is `#[repr(C)]` and `ZeroCopySend`, defined here only,
//! with a type name that carries the protocol version: iceoryx2 compares type
//! names and layouts, so a definition that differs is refused as
//! IncompatibleTypes. `docs/protocol.md` lists every field, and
//! `bus/tests/protocol.rs` checks the two against each other through
//! [`layout`], which the Python example's and the recorder's tests read too.
//!
//! Joint data travels as `[f64]` slices sized by n, with these types as the
//! iceoryx2 user header; the setpoint does not scale with n and is a plain struct.

use iceoryx2::prelude::ZeroCopySend;

/// Version of the wire protocol (`docs/protocol.md`). It is part of every
/// type name iceoryx2 compares (`polyarm::v1::StateHeader`, …), so a process
/// built for another version is refused when it opens a service.
pub const PROTOCOL_VERSION: u32 = 1;

/// Publication stamps (CLOCK_MONOTONIC ns) of each stage a cycle passed; 0 = not yet.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("polyarm::v1::Stamps")]
pub struct Stamps {
    /// The state this message answers: in a command, the one `safety` filtered
    /// against; upstream, the one the planner started from.
    pub state_ns: u64,
    pub planner_ns: u64,
    pub ik_ns: u64,
    pub safety_ns: u64,
    /// In a command: the state the planner started the reference from, `lead`
    /// cycles before `state_ns` (the same state in lockstep). 0 upstream.
    pub lead_state_ns: u64,
}

/// Run phase, set by `arm_sim`, which owns the clock.
pub mod phase {
    /// The loop is not closed yet; the arm holds still.
    pub const WARMUP: u32 = 0;
    /// `run_cycle` counts from 0; the task runs.
    pub const RUNNING: u32 = 1;
    /// The run is over; nodes exit.
    pub const DONE: u32 = 2;
}

/// Bits of `flags` in setpoints, references and commands.
pub mod flags {
    /// The task is finished: forward and exit.
    pub const DONE: u32 = 1;
    /// The setpoint carries a shape hint (structure and line).
    pub const HAS_SHAPE: u32 = 2;
    /// `safety` is braking for lack of a fresh, valid reference.
    pub const STALE: u32 = 4;
    /// `safety` fell back to braking after a QP failure.
    pub const FALLBACK: u32 = 8;
    /// The QP ran this cycle (the reference violated a limit).
    pub const QP_ACTIVE: u32 = 16;
    /// The command is the drive's brake: the drive brakes from its own
    /// velocity, and goes on braking until a command for its present state
    /// comes (`safety` sends it when stale, after a QP failure, and when the
    /// certificate refused the QP's answer).
    pub const BRAKE: u32 = 32;
    /// A setpoint the planner sent again (task time stood still), and a
    /// reference made from one or sent again by the IK: its first copy went
    /// out earlier. Safety puts a lead miss that such a copy ends on the IK,
    /// not on the planner's stamp of the copy (`safety::lead`).
    pub const REPEAT: u32 = 64;
}

/// Bits of `StateHeader::flags`.
pub mod state_flags {
    /// The tick that produced this state did not apply a pipeline command
    /// built for its own state (it held the last one, or braked: arm_sim's
    /// own after its hold, a brake from `safety`, or a controlled stop): task
    /// time did not advance, and the planner holds its setpoint still.
    pub const BRAKING: u32 = 1;
    /// Published by the bench's copy-forward floor arm_sim. A floor stage refuses
    /// any state without it, so the unfiltered floor never drives a real arm.
    pub const FLOOR: u32 = 2;
}

/// Cycles after a disturbance (a late or missing command, or one a limit, a
/// fallback or a stale brake changed) until tracking counts as undisturbed again: with the default feedback gain 0.5 an error
/// halves each cycle, so 50 cycles take any error below 1e-15 of its size.
pub const SETTLE_CYCLES: u32 = 50;

/// Header of `arm/state`; payload `[q (n), q̇ (n)]`, rad and rad/s.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("polyarm::v1::StateHeader")]
pub struct StateHeader {
    /// Tick counter of `arm_sim`, from 0 at its start.
    pub cycle: u64,
    /// Task time in cycles: from 0 when the loop closed, advanced by every tick
    /// that did not brake (see [`state_flags::BRAKING`]); −1 in warm-up.
    pub run_cycle: i64,
    pub phase: u32,
    pub links: u32,
    /// Cycles since the last disturbed one (see [`SETTLE_CYCLES`]; u32::MAX: never).
    /// Lets the planner tell tracking error from scheduling disturbance.
    pub cycles_since_disturbance: u32,
    /// [`state_flags`] bits.
    pub flags: u32,
    pub config_hash: u64,
    /// Hash of the task `arm_sim` started from, so the planner can refuse a mismatch.
    pub task_hash: u64,
    /// When the clock's next tick is due, CLOCK_MONOTONIC ns (0: unknown).
    /// The next state follows it at once: `safety` polls from shortly before.
    pub next_tick_ns: u64,
    pub stamps: Stamps,
}

/// `planner/setpoint`: the tip setpoint at task time (`run_cycle` + 1)·dt, the
/// target of the tick that starts from a state of task cycle `run_cycle`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("polyarm::v1::SetpointMsg")]
pub struct SetpointMsg {
    /// The pipeline cycle the planner expects this setpoint to be used at
    /// (its state's cycle + the lead); the key is `run_cycle`.
    pub cycle: u64,
    /// Equal to `cycle` (kept for the layout; the command's is the one counted).
    pub since_cycle: u64,
    /// Task cycle r this setpoint is for (−1: the warm-up hold). The key every
    /// stage downstream files it under: the state of task cycle r uses it.
    pub run_cycle: i64,
    pub config_hash: u64,
    pub stamps: Stamps,
    pub flags: u32,
    /// Index of the running stage.
    pub stage: u32,
    /// Tip position, velocity, acceleration: m, m/s, m/s².
    pub position: [f64; 2],
    pub velocity: [f64; 2],
    pub acceleration: [f64; 2],
    /// Shape hint (valid with `flags::HAS_SHAPE`): m, k, order (0 arc first, 1 line first), mirrored.
    pub arc_links: u32,
    pub line_links: u32,
    pub order: u32,
    pub mirrored: u32,
    /// θ_rk and the bend of link m+1 with their rates and accelerations: rad, rad/s, rad/s².
    pub line: [f64; 3],
    pub bend: [f64; 3],
    /// Planner compute time this cycle, ns.
    pub compute_ns: u64,
}

/// Header of `ik/reference`; payload `[q_ref, q̇_ref, q̈_ref]`, 3n values.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("polyarm::v1::ReferenceHeader")]
pub struct ReferenceHeader {
    /// The setpoint's `cycle`.
    pub cycle: u64,
    /// The setpoint's `since_cycle`.
    pub since_cycle: u64,
    /// Task cycle r this reference is for: `safety` keeps it until the state
    /// of task cycle r comes, and filters it against that state.
    pub run_cycle: i64,
    pub config_hash: u64,
    pub stamps: Stamps,
    pub links: u32,
    pub flags: u32,
    /// `IkSolver::code()` of the producing IK.
    pub solver: u32,
    pub _reserved: u32,
    pub compute_ns: u64,
}

/// Header of `safety/command`; payload q̇_cmd, n values in rad/s.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("polyarm::v1::CommandHeader")]
pub struct CommandHeader {
    /// The pipeline cycle: the state the planner started this command from.
    pub cycle: u64,
    /// The state every limit row was built against: `arm_sim` applies the
    /// command only while the arm's velocity is still the one of that state.
    pub state_cycle: u64,
    /// Oldest pipeline cycle this message answers for: the ones a stage dropped
    /// because a newer input came in the same wake are superseded by it.
    pub since_cycle: u64,
    pub run_cycle: i64,
    pub config_hash: u64,
    pub stamps: Stamps,
    pub links: u32,
    pub flags: u32,
    pub compute_ns: u64,
    /// Barrier rows that bound the QP's answer this cycle: met with equality
    /// (or not met, in a relaxed answer). 0 when the QP did not run or the
    /// command is a brake.
    pub binding_rows: u32,
    pub _reserved: u32,
    /// The links those rows keep apart from an obstacle or from each other:
    /// link i (0-based) is bit `i % 64` of word `i / 64` ([`CommandHeader::binds`]).
    pub binding_links: [u64; BINDING_WORDS],
}

/// Words of [`CommandHeader::binding_links`]: one bit for each of up to
/// 1024 links (the most a configuration may have).
pub const BINDING_WORDS: usize = 16;

impl CommandHeader {
    /// Whether a barrier row of link `i` (0-based) bound the QP's answer.
    pub fn binds(&self, i: usize) -> bool {
        link_bit(&self.binding_links, i)
    }
}

/// Bit `i % 64` of word `i / 64` of a link mask (false past its end).
pub fn link_bit(words: &[u64], i: usize) -> bool {
    words.get(i / 64).is_some_and(|w| w & (1 << (i % 64)) != 0)
}

/// Sets bit `i % 64` of word `i / 64` (nothing past the mask's end).
pub fn set_link_bit(words: &mut [u64], i: usize) {
    if let Some(w) = words.get_mut(i / 64) {
        *w |= 1 << (i % 64);
    }
}

/// Header of `arm/trace`: what `arm_sim` did in the tick that produced the
/// state of the same `cycle`, for recorders and monitors (nobody in the loop
/// reads it). Payload `[q, q̇, q̈, q̇_applied]`, 4n values: rad, rad/s, rad/s², rad/s.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("polyarm::v1::TraceHeader")]
pub struct TraceHeader {
    /// The state this tick produced (its `StateHeader::cycle`).
    pub cycle: u64,
    /// That state's `run_cycle`.
    pub run_cycle: i64,
    /// Time since the loop closed, s.
    pub t_s: f64,
    /// Tip position of the state, m.
    pub tip: [f64; 2],
    /// Distance to the nearest obstacle, m (NaN without obstacles).
    pub clearance_m: f64,
    /// Distance between the nearest non-adjacent links, m (NaN: not checked).
    pub self_clearance_m: f64,
    /// State publication to command arrival of the command applied, ns (0: none applied).
    pub end_to_end_ns: u64,
    /// Cycles between the applied command's state and this tick (u64::MAX: none yet).
    pub command_age: u64,
    /// Largest |q̇_i| / q̇_max,i and |q̈_i| / q̈_max,i of the state.
    pub speed_ratio: f64,
    pub accel_ratio: f64,
    pub links: u32,
    /// The state's [`state_flags`] bits.
    pub flags: u32,
    /// The state's `cycles_since_disturbance`.
    pub cycles_since_disturbance: u32,
    pub _reserved: u32,
    /// The state's `stamps.state_ns`.
    pub state_ns: u64,
}

/// `planner/tracking`: the planner's measure of tracking for one running
/// state, the one its report sums up. For observers; nobody in the loop reads it.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("polyarm::v1::TrackingMsg")]
pub struct TrackingMsg {
    /// The state's `cycle`.
    pub cycle: u64,
    /// The state's `run_cycle` r.
    pub run_cycle: i64,
    /// The state's tip, m.
    pub tip: [f64; 2],
    /// The planned tip at task time r·dt, m.
    pub target: [f64; 2],
    /// |tip − target|, m.
    pub error_m: f64,
    /// The state's `stamps.state_ns`.
    pub state_ns: u64,
    /// Index of the running stage.
    pub stage: u32,
    /// 1: no disturbance in the last [`SETTLE_CYCLES`] cycles (counts for
    /// the undisturbed maximum).
    pub undisturbed: u32,
}

/// Every message's layout as the compiler laid it out: type name, size,
/// alignment and each field's name, type, offset and size, in declaration
/// order. The copies of the layouts (`docs/protocol.md`, the Python example's
/// ctypes structs, the recorder's JSON forms) are checked against this in
/// tests; the test here checks that the fields listed fill each struct, so a
/// field added to a message must be added here too.
pub mod layout {
    use std::mem::{align_of, offset_of, size_of};

    use iceoryx2::prelude::ZeroCopySend;

    use super::{
        CommandHeader, ReferenceHeader, SetpointMsg, Stamps, StateHeader, TraceHeader, TrackingMsg,
    };

    /// One field of a message.
    #[derive(Debug, Clone, PartialEq, Eq)]
    pub struct Field {
        pub name: &'static str,
        /// As Rust writes it: `u64`, `[f64; 2]`, `Stamps`, …
        pub ty: String,
        pub offset: usize,
        pub size: usize,
    }

    /// One message.
    #[derive(Debug, Clone, PartialEq, Eq)]
    pub struct Layout {
        /// The Rust struct's name (`StateHeader`).
        pub name: &'static str,
        /// The name iceoryx2 compares (`polyarm::v1::StateHeader`).
        pub type_name: &'static str,
        pub size: usize,
        pub align: usize,
        pub fields: Vec<Field>,
    }

    impl Layout {
        /// The field called `name`.
        pub fn field(&self, name: &str) -> Option<&Field> {
            self.fields.iter().find(|f| f.name == name)
        }
    }

    /// The types message fields have, by name.
    trait FieldType {
        fn name() -> String;
    }

    macro_rules! field_type {
        ($($t:ty),*) => { $(impl FieldType for $t { fn name() -> String { stringify!($t).to_string() } })* };
    }
    field_type!(u32, u64, i64, f64, Stamps);

    impl<const N: usize> FieldType for [f64; N] {
        fn name() -> String {
            format!("[f64; {N}]")
        }
    }

    impl<const N: usize> FieldType for [u64; N] {
        fn name() -> String {
            format!("[u64; {N}]")
        }
    }

    fn type_of<F: FieldType>(_: &F) -> String {
        F::name()
    }

    /// `layout!(T { field, … })`: types, offsets and sizes from the compiler.
    macro_rules! layout {
        ($t:ident { $($f:ident),* $(,)? }) => {{
            let v = $t::default();
            Layout {
                name: stringify!($t),
                // SAFETY: only reads the name the derive wrote.
                type_name: unsafe { <$t as ZeroCopySend>::type_name() },
                size: size_of::<$t>(),
                align: align_of::<$t>(),
                fields: vec![$(Field {
                    name: stringify!($f),
                    ty: type_of(&v.$f),
                    offset: offset_of!($t, $f),
                    size: std::mem::size_of_val(&v.$f),
                }),*],
            }
        }};
    }

    /// Every message type, `Stamps` first.
    pub fn all() -> Vec<Layout> {
        vec![
            layout!(Stamps {
                state_ns,
                planner_ns,
                ik_ns,
                safety_ns,
                lead_state_ns
            }),
            layout!(StateHeader {
                cycle,
                run_cycle,
                phase,
                links,
                cycles_since_disturbance,
                flags,
                config_hash,
                task_hash,
                next_tick_ns,
                stamps,
            }),
            layout!(SetpointMsg {
                cycle,
                since_cycle,
                run_cycle,
                config_hash,
                stamps,
                flags,
                stage,
                position,
                velocity,
                acceleration,
                arc_links,
                line_links,
                order,
                mirrored,
                line,
                bend,
                compute_ns,
            }),
            layout!(ReferenceHeader {
                cycle,
                since_cycle,
                run_cycle,
                config_hash,
                stamps,
                links,
                flags,
                solver,
                _reserved,
                compute_ns,
            }),
            layout!(CommandHeader {
                cycle,
                state_cycle,
                since_cycle,
                run_cycle,
                config_hash,
                stamps,
                links,
                flags,
                compute_ns,
                binding_rows,
                _reserved,
                binding_links,
            }),
            layout!(TrackingMsg {
                cycle,
                run_cycle,
                tip,
                target,
                error_m,
                state_ns,
                stage,
                undisturbed,
            }),
            layout!(TraceHeader {
                cycle,
                run_cycle,
                t_s,
                tip,
                clearance_m,
                self_clearance_m,
                end_to_end_ns,
                command_age,
                speed_ratio,
                accel_ratio,
                links,
                flags,
                cycles_since_disturbance,
                _reserved,
                state_ns,
            }),
        ]
    }

    /// The layout of the message called `name` (`StateHeader`).
    pub fn of(name: &str) -> Option<Layout> {
        all().into_iter().find(|l| l.name == name)
    }

    #[cfg(test)]
    mod tests {
        use super::*;

        /// Fields listed in declaration order, back to back, filling the
        /// struct: a field added to a message and not listed changes its size.
        #[test]
        fn the_fields_listed_fill_each_message() {
            for l in all() {
                let mut end = 0;
                for f in &l.fields {
                    assert_eq!(
                        f.offset, end,
                        "{}.{}: a gap or a field out of order",
                        l.name, f.name
                    );
                    end += f.size;
                }
                assert_eq!(end, l.size, "{}: the fields listed do not fill it", l.name);
                assert_eq!(l.align, 8, "{}", l.name);
            }
        }
    }
}
