//! What each channel of a recording holds: its topic, its JSON Schema, and
//! the JSON form of its messages. Wire messages keep every header field and
//! name their payload's parts (`/planner/tracking` is the planner's own tip
//! error, state by state); derived channels carry one plottable value per
//! field. Non-finite numbers are written as `null` (JSON has no NaN).
//!
//! Each JSON form is declared once, field by field with its description
//! (`json_form!`): the struct that is serialised and its schema come from
//! that one list. [`Channel::wire`] says how a wire channel's form covers its
//! bus message, and the tests check it against `bus::messages::layout`, so a
//! field added to a bus message fails them until the recorder records it or
//! says why not.

use serde_json::{json, Map, Value};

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

/// How a wire channel's JSON form covers its bus message: every field of
/// `message` is in the form under its own name except those `left_out`, and
/// the form adds `payload`, the message's joint data by part.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Wire {
    /// The bus message's struct (`StateHeader`).
    pub message: &'static str,
    pub left_out: &'static [&'static str],
    pub payload: &'static [&'static str],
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

    /// The fields of the channel's JSON form, in order.
    pub(crate) fn fields(self) -> &'static [Field] {
        match self {
            Channel::State => StateJson::FIELDS,
            Channel::Setpoint => SetpointJson::FIELDS,
            Channel::Reference => ReferenceJson::FIELDS,
            Channel::Command => CommandJson::FIELDS,
            Channel::Trace => TraceJson::FIELDS,
            Channel::Tracking => TrackingJson::FIELDS,
            Channel::Latency => LatencyJson::FIELDS,
            Channel::Qp => QpJson::FIELDS,
            Channel::Margins => MarginsJson::FIELDS,
        }
    }

    /// The JSON Schema of the channel's messages.
    pub fn schema(self) -> Value {
        json!({
            "title": self.schema_name(),
            "type": "object",
            "properties": properties(self.fields()),
        })
    }

    /// The bus message a wire channel records (`None` for a derived channel).
    /// Left out: the hashes (they identify the configuration and the task,
    /// which `polyarm run` attaches to the file whole); `links` (the length
    /// of each payload part); `state_ns` (the message's log time); `_reserved`
    /// (padding).
    pub fn wire(self) -> Option<Wire> {
        let (message, left_out, payload): (&str, &[&str], &[&str]) = match self {
            Channel::State => ("StateHeader", &["config_hash", "task_hash"], &["q", "qd"]),
            // `since_cycle` equals `cycle` in a setpoint.
            Channel::Setpoint => ("SetpointMsg", &["since_cycle", "config_hash"], &[]),
            // `since_cycle` is the setpoint's.
            Channel::Reference => (
                "ReferenceHeader",
                &["since_cycle", "config_hash", "links", "_reserved"],
                &["q_ref", "qd_ref", "qdd_ref"],
            ),
            Channel::Command => ("CommandHeader", &["config_hash", "links"], &["qd_cmd"]),
            Channel::Trace => (
                "TraceHeader",
                &["links", "_reserved", "state_ns"],
                &["q", "qd", "qdd", "qd_applied"],
            ),
            Channel::Tracking => ("TrackingMsg", &["state_ns"], &[]),
            Channel::Latency | Channel::Qp | Channel::Margins => return None,
        };
        Some(Wire {
            message,
            left_out,
            payload,
        })
    }
}

/// The schema's `properties`: each field's schema, with its description.
fn properties(fields: &[Field]) -> Value {
    let mut props = Map::new();
    for f in fields {
        let mut s = f.kind.schema();
        if !f.doc.is_empty() {
            s["description"] = json!(f.doc);
        }
        props.insert(f.name.to_string(), s);
    }
    Value::Object(props)
}

/// One field of a JSON form: its name, what its schema says it is, and its
/// description (also the field's doc comment).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Field {
    pub name: &'static str,
    pub kind: Kind,
    pub doc: &'static str,
}

/// What a field's schema says it is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Kind {
    Int,
    /// A number, or `null` where it was not finite.
    Num,
    Bool,
    /// An array of numbers (or `null`s).
    Array,
    Xy,
    Stamps,
}

impl Kind {
    fn schema(self) -> Value {
        match self {
            Kind::Int => json!({"type": "integer"}),
            Kind::Num => json!({"type": ["number", "null"]}),
            Kind::Bool => json!({"type": "boolean"}),
            Kind::Array => json!({"type": "array", "items": Kind::Num.schema()}),
            Kind::Xy => json!({"type": "object", "properties": properties(Xy::FIELDS)}),
            Kind::Stamps => {
                json!({"type": "object", "properties": properties(StampsJson::FIELDS)})
            }
        }
    }
}

/// The [`Kind`] of each Rust type a JSON form's field has.
trait JsonKind {
    const KIND: Kind;
}

macro_rules! json_kind {
    ($kind:ident: $($t:ty),*) => { $(impl JsonKind for $t { const KIND: Kind = Kind::$kind; })* };
}
json_kind!(Int: u8, u32, u64, i64);
json_kind!(Num: f64, Option<f64>);
json_kind!(Bool: bool);
json_kind!(Array: Vec<f64>);
json_kind!(Xy: Xy);
json_kind!(Stamps: StampsJson);

impl<const N: usize> JsonKind for [f64; N] {
    const KIND: Kind = Kind::Array;
}

/// `json_form! { #[…] pub struct Name { field: Type = "description", … } }`
/// (the description is optional): the struct, serialised in field order with
/// each description as the field's doc, and `Name::FIELDS`, the schema's
/// properties, from one list.
macro_rules! json_form {
    (
        $(#[$m:meta])*
        pub struct $name:ident { $($f:ident: $t:ty $(= $doc:literal)?),* $(,)? }
    ) => {
        $(#[$m])*
        #[derive(::serde::Serialize, ::serde::Deserialize)]
        pub struct $name {
            $($(#[doc = $doc])? pub $f: $t,)*
        }

        impl $name {
            /// The fields, in order, as the schema describes them.
            pub(crate) const FIELDS: &'static [$crate::channels::Field] = &[$($crate::channels::Field {
                name: stringify!($f),
                kind: <$t as $crate::channels::JsonKind>::KIND,
                doc: concat!($($doc)?),
            }),*];
        }
    };
}

mod forms;
pub use forms::{
    CommandJson, LatencyJson, MarginsJson, QpJson, ReferenceJson, SetpointJson, StampsJson,
    StateJson, TraceJson, TrackingJson, Xy,
};

#[cfg(test)]
mod tests {
    use std::collections::BTreeSet;

    use bus::messages::{
        layout, CommandHeader, ReferenceHeader, SetpointMsg, StateHeader, TraceHeader, TrackingMsg,
    };
    use serde::Serialize;

    use super::*;
    use crate::derive::Deriver;

    /// Whether a bus field of type `ty` may be recorded as `kind`.
    fn records_as(ty: &str, kind: Kind) -> bool {
        matches!(
            (ty, kind),
            ("u32" | "u64" | "i64", Kind::Int)
                | ("u32", Kind::Bool)
                | ("f64", Kind::Num)
                | ("[f64; 2]", Kind::Xy)
                | ("[f64; 3]", Kind::Array)
                | ("Stamps", Kind::Stamps)
        )
    }

    fn names(fields: &[Field]) -> BTreeSet<&'static str> {
        fields.iter().map(|f| f.name).collect()
    }

    /// Every field of a wire channel's bus message is recorded under its own
    /// name with a matching kind, or listed as left out; the rest is payload.
    #[test]
    fn each_wire_channel_covers_its_bus_message() {
        for c in Channel::ALL {
            let Some(w) = c.wire() else { continue };
            let l = layout::of(w.message).unwrap_or_else(|| panic!("no bus message {}", w.message));
            let fields = c.fields();
            let mut want = BTreeSet::new();
            for bf in &l.fields {
                if w.left_out.contains(&bf.name) {
                    continue;
                }
                let f = fields
                    .iter()
                    .find(|f| f.name == bf.name)
                    .unwrap_or_else(|| {
                        panic!(
                            "{}: {}.{} is neither recorded nor left out",
                            c.topic(),
                            w.message,
                            bf.name
                        )
                    });
                assert!(
                    records_as(&bf.ty, f.kind),
                    "{}: {} ({}) recorded as {:?}",
                    c.topic(),
                    bf.name,
                    bf.ty,
                    f.kind
                );
                want.insert(bf.name);
            }
            for name in w.left_out {
                assert!(
                    l.field(name).is_some(),
                    "{}: no field {name} to leave out",
                    c.topic()
                );
            }
            for name in w.payload {
                assert!(
                    l.field(name).is_none(),
                    "{}: payload {name} is a header field",
                    c.topic()
                );
                want.insert(name);
            }
            assert_eq!(names(fields), want, "{}", c.topic());
        }
    }

    #[test]
    fn the_stamps_are_recorded_field_by_field() {
        let l = layout::of("Stamps").unwrap();
        let bus: Vec<&str> = l.fields.iter().map(|f| f.name).collect();
        let json: Vec<&str> = StampsJson::FIELDS.iter().map(|f| f.name).collect();
        assert_eq!(json, bus);
        assert!(StampsJson::FIELDS.iter().all(|f| f.kind == Kind::Int));
    }

    fn keys<T: Serialize>(m: &T) -> BTreeSet<String> {
        match serde_json::to_value(m).unwrap() {
            Value::Object(o) => o.keys().cloned().collect(),
            v => panic!("not an object: {v}"),
        }
    }

    /// A serialised message has exactly the keys its schema describes.
    #[test]
    fn each_message_serialises_to_its_schema_keys() {
        let links = |n: u32| StateHeader {
            links: n,
            ..Default::default()
        };
        let command = CommandHeader::default();
        let trace = TraceHeader::default();
        let serialised = [
            (Channel::State, keys(&StateJson::new(&links(1), &[0.0; 2]))),
            (
                Channel::Setpoint,
                keys(&SetpointJson::new(&SetpointMsg::default())),
            ),
            (
                Channel::Reference,
                keys(&ReferenceJson::new(&ReferenceHeader::default(), &[])),
            ),
            (Channel::Command, keys(&CommandJson::new(&command, &[]))),
            (Channel::Trace, keys(&TraceJson::new(&trace, &[]))),
            (
                Channel::Tracking,
                keys(&TrackingJson::new(&TrackingMsg::default())),
            ),
            (Channel::Latency, keys(&Deriver::latency(&command))),
            (Channel::Qp, keys(&Deriver::qp(&command))),
            (
                Channel::Margins,
                keys(&Deriver::new(vec![], vec![]).margins(&trace, &[])),
            ),
        ];
        assert_eq!(serialised.len(), Channel::ALL.len());
        for (c, got) in serialised {
            let schema = c.schema();
            let want: BTreeSet<String> = schema["properties"]
                .as_object()
                .unwrap()
                .keys()
                .cloned()
                .collect();
            assert_eq!(got, want, "{}", c.topic());
        }
        assert_eq!(
            keys(&Xy::default()),
            names(Xy::FIELDS).into_iter().map(String::from).collect()
        );
    }
}
