//! The protobuf side of a recording: each channel's schema as a
//! FileDescriptorSet (what Foxglove and MCAP's `protobuf` encoding expect),
//! built from the descriptor `foxglove::Encode` derives for its form, and a
//! reader that decodes a message with the schema found in the file into a
//! JSON value, field by field, for the forms' `Deserialize`.
//!
//! The reader knows the wire format and the descriptor, nothing of polyarm:
//! a field the file's schema has and the form lacks is ignored, one the form
//! has and the file lacks takes its default. Bad bytes are an error, never a
//! panic.

use std::collections::BTreeMap;

use foxglove::prost_types::field_descriptor_proto::{Label, Type};
use foxglove::prost_types::{
    DescriptorProto, FieldDescriptorProto, FileDescriptorProto, FileDescriptorSet,
    OneofDescriptorProto,
};
use prost::Message;
use serde_json::{Map, Number, Value};

/// Why a protobuf message or schema did not decode.
#[derive(Debug, thiserror::Error)]
pub enum ProtoError {
    #[error("the schema is not a FileDescriptorSet: {0}")]
    Schema(String),
    #[error("the schema has no message {0}")]
    NoMessage(String),
    #[error("field {field}: {reason}")]
    Field { field: String, reason: String },
    #[error("truncated message")]
    Truncated,
}

/// The schema of `message` (named `name` in package `package`) as the bytes
/// of a FileDescriptorSet, each nested type's name made absolute so that any
/// reader resolves it the same way.
pub fn schema_bytes(package: &str, name: &str, mut message: DescriptorProto) -> Vec<u8> {
    message.name = Some(name.to_string());
    qualify(&mut message, &format!(".{package}.{name}"));
    let file = FileDescriptorProto {
        name: Some(format!("{}/{name}.proto", package.replace('.', "/"))),
        package: Some(package.to_string()),
        syntax: Some("proto3".to_string()),
        message_type: vec![message],
        ..FileDescriptorProto::default()
    };
    FileDescriptorSet { file: vec![file] }.encode_to_vec()
}

/// Marks the field `name` of `message` `optional` (explicit presence: an
/// absent one reads as absent, not 0), with the synthetic oneof protoc adds.
pub fn mark_optional(message: &mut DescriptorProto, name: &str) {
    let oneof = i32::try_from(message.oneof_decl.len()).unwrap_or(i32::MAX);
    if let Some(f) = message.field.iter_mut().find(|f| f.name() == name) {
        if f.proto3_optional() {
            return;
        }
        f.proto3_optional = Some(true);
        f.oneof_index = Some(oneof);
        message.oneof_decl.push(OneofDescriptorProto {
            name: Some(format!("_{name}")),
            ..OneofDescriptorProto::default()
        });
    }
}

/// Makes each field's type name that names a nested type of `message` absolute.
fn qualify(message: &mut DescriptorProto, scope: &str) {
    let nested: Vec<String> = message
        .nested_type
        .iter()
        .map(|n| n.name().to_string())
        .collect();
    for f in &mut message.field {
        if let Some(t) = &f.type_name {
            if !t.starts_with('.') && nested.iter().any(|n| n == t) {
                f.type_name = Some(format!("{scope}.{t}"));
            }
        }
    }
    for n in &mut message.nested_type {
        let inner = format!("{scope}.{}", n.name());
        qualify(n, &inner);
    }
}

/// A decoder for the messages of one schema.
pub struct Decoder {
    /// Every message type of the schema's files, by absolute name (`.pkg.Msg`).
    types: BTreeMap<String, DescriptorProto>,
    root: String,
}

impl Decoder {
    /// For the message `name` (`polyarm.v1.State`) of the FileDescriptorSet `schema`.
    ///
    /// # Errors
    /// Bytes that are not a FileDescriptorSet, or one without that message.
    pub fn new(schema: &[u8], name: &str) -> Result<Self, ProtoError> {
        let set =
            FileDescriptorSet::decode(schema).map_err(|e| ProtoError::Schema(e.to_string()))?;
        let mut types = BTreeMap::new();
        for file in &set.file {
            let scope = match file.package() {
                "" => String::new(),
                p => format!(".{p}"),
            };
            for m in &file.message_type {
                collect(&mut types, &scope, m);
            }
        }
        let root = format!(".{name}");
        if !types.contains_key(&root) {
            return Err(ProtoError::NoMessage(name.to_string()));
        }
        Ok(Decoder { types, root })
    }

    /// One message as a JSON object: every field of the schema under its
    /// name, absent ones at their default (`null` for an `optional` one).
    ///
    /// # Errors
    /// Bytes that do not parse as the message.
    pub fn to_value(&self, bytes: &[u8]) -> Result<Value, ProtoError> {
        self.message(&self.root, bytes, 0)
    }

    fn message(&self, name: &str, bytes: &[u8], depth: usize) -> Result<Value, ProtoError> {
        let desc = self
            .types
            .get(name)
            .ok_or_else(|| ProtoError::NoMessage(name.to_string()))?;
        if depth > 16 {
            return Err(ProtoError::NoMessage(format!("{name} nested too deep")));
        }
        let mut found: BTreeMap<i32, Vec<Value>> = BTreeMap::new();
        let mut r = Reader { bytes, at: 0 };
        while !r.done() {
            let key = r.varint()?;
            let (number, wire) = ((key >> 3) as i32, (key & 7) as u8);
            let Some(field) = desc.field.iter().find(|f| f.number() == number) else {
                r.skip(wire)?;
                continue;
            };
            let values = found.entry(number).or_default();
            self.field(field, wire, &mut r, values, depth)?;
        }
        let mut out = Map::new();
        for f in &desc.field {
            let repeated = f.label() == Label::Repeated;
            let v = match found.remove(&f.number()) {
                Some(vs) if repeated => Value::Array(vs),
                Some(mut vs) => vs.pop().unwrap_or(Value::Null),
                None if repeated => Value::Array(Vec::new()),
                None if f.proto3_optional() => Value::Null,
                None => self.default(f, depth)?,
            };
            out.insert(f.name().to_string(), v);
        }
        Ok(Value::Object(out))
    }

    /// Reads one occurrence of `field` (a packed run of them, for a
    /// repeated scalar) into `values`.
    fn field(
        &self,
        field: &FieldDescriptorProto,
        wire: u8,
        r: &mut Reader<'_>,
        values: &mut Vec<Value>,
        depth: usize,
    ) -> Result<(), ProtoError> {
        let err = |reason: String| ProtoError::Field {
            field: field.name().to_string(),
            reason,
        };
        let ty = field.r#type();
        match (ty, wire) {
            (Type::Message, 2) => {
                let inner = r.bytes()?;
                values.push(self.message(field.type_name(), inner, depth + 1)?);
            }
            (Type::String, 2) => {
                let s = std::str::from_utf8(r.bytes()?).map_err(|e| err(e.to_string()))?;
                values.push(Value::String(s.to_string()));
            }
            (Type::Bytes, 2) => {
                let b = r.bytes()?;
                values.push(Value::Array(b.iter().map(|&x| Value::from(x)).collect()));
            }
            // A packed run of scalars.
            (_, 2) => {
                let mut packed = Reader {
                    bytes: r.bytes()?,
                    at: 0,
                };
                while !packed.done() {
                    values.push(scalar(ty, scalar_wire(ty), &mut packed).map_err(err)?);
                }
            }
            _ => values.push(scalar(ty, wire, r).map_err(err)?),
        }
        Ok(())
    }

    /// What an absent field reads as in proto3.
    fn default(&self, f: &FieldDescriptorProto, depth: usize) -> Result<Value, ProtoError> {
        Ok(match f.r#type() {
            Type::Message => self.message(f.type_name(), &[], depth + 1)?,
            Type::Bool => Value::Bool(false),
            Type::String => Value::String(String::new()),
            Type::Bytes => Value::Array(Vec::new()),
            Type::Double | Type::Float => Value::from(0.0),
            _ => Value::from(0),
        })
    }
}

/// Adds `m` and its nested types under their absolute names.
fn collect(types: &mut BTreeMap<String, DescriptorProto>, scope: &str, m: &DescriptorProto) {
    let name = format!("{scope}.{}", m.name());
    for n in &m.nested_type {
        collect(types, &name, n);
    }
    // Relative type names resolve in this message's scope first: make them absolute.
    let mut m = m.clone();
    qualify(&mut m, &name);
    types.insert(name, m);
}

/// The wire type a scalar of `ty` has outside a packed run.
fn scalar_wire(ty: Type) -> u8 {
    match ty {
        Type::Double | Type::Fixed64 | Type::Sfixed64 => 1,
        Type::Float | Type::Fixed32 | Type::Sfixed32 => 5,
        _ => 0,
    }
}

fn scalar(ty: Type, wire: u8, r: &mut Reader<'_>) -> Result<Value, String> {
    if wire != scalar_wire(ty) {
        return Err(format!("{ty:?} with wire type {wire}"));
    }
    let truncated = |_| "truncated".to_string();
    Ok(match ty {
        Type::Double => float(f64::from_le_bytes(r.fixed::<8>().map_err(truncated)?)),
        Type::Float => float(f64::from(f32::from_le_bytes(
            r.fixed::<4>().map_err(truncated)?,
        ))),
        Type::Fixed64 => Value::from(u64::from_le_bytes(r.fixed::<8>().map_err(truncated)?)),
        Type::Sfixed64 => Value::from(i64::from_le_bytes(r.fixed::<8>().map_err(truncated)?)),
        Type::Fixed32 => Value::from(u32::from_le_bytes(r.fixed::<4>().map_err(truncated)?)),
        Type::Sfixed32 => Value::from(i32::from_le_bytes(r.fixed::<4>().map_err(truncated)?)),
        _ => {
            let v = r.varint().map_err(truncated)?;
            match ty {
                Type::Bool => Value::Bool(v != 0),
                Type::Uint64 => Value::from(v),
                Type::Uint32 => Value::from(v as u32),
                Type::Int64 => Value::from(v as i64),
                Type::Int32 | Type::Enum => Value::from(v as i32),
                Type::Sint64 | Type::Sint32 => Value::from((v >> 1) as i64 ^ -((v & 1) as i64)),
                other => return Err(format!("unsupported type {other:?}")),
            }
        }
    })
}

/// A double as JSON: `null` where it is not finite (JSON has no NaN).
fn float(v: f64) -> Value {
    Number::from_f64(v).map_or(Value::Null, Value::Number)
}

/// A cursor over a message's bytes.
struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn done(&self) -> bool {
        self.at >= self.bytes.len()
    }

    fn varint(&mut self) -> Result<u64, ProtoError> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let b = *self.bytes.get(self.at).ok_or(ProtoError::Truncated)?;
            self.at += 1;
            v |= u64::from(b & 0x7f) << shift;
            if b & 0x80 == 0 {
                return Ok(v);
            }
        }
        Err(ProtoError::Truncated)
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], ProtoError> {
        let end = self.at.checked_add(n).ok_or(ProtoError::Truncated)?;
        let s = self.bytes.get(self.at..end).ok_or(ProtoError::Truncated)?;
        self.at = end;
        Ok(s)
    }

    fn fixed<const N: usize>(&mut self) -> Result<[u8; N], ProtoError> {
        let mut out = [0u8; N];
        out.copy_from_slice(self.take(N)?);
        Ok(out)
    }

    fn bytes(&mut self) -> Result<&'a [u8], ProtoError> {
        let n = usize::try_from(self.varint()?).map_err(|_| ProtoError::Truncated)?;
        self.take(n)
    }

    /// Skips a field the schema does not name.
    fn skip(&mut self, wire: u8) -> Result<(), ProtoError> {
        match wire {
            0 => self.varint().map(drop),
            1 => self.take(8).map(drop),
            2 => self.bytes().map(drop),
            5 => self.take(4).map(drop),
            w => Err(ProtoError::Field {
                field: "?".into(),
                reason: format!("wire type {w} (groups are not read)"),
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::channels::Channel;

    fn decoder(c: Channel) -> Decoder {
        Decoder::new(&c.schema(), &c.schema_name()).unwrap()
    }

    /// A field the schema does not name is skipped; a repeated double reads
    /// packed as well as one by one; bad bytes are errors, not panics.
    #[test]
    fn unknown_packed_and_bad_bytes() {
        let tracking = decoder(Channel::Tracking);
        // cycle (1) = 300, then an unknown field 99 = 1.
        let v = tracking
            .to_value(&[0x08, 0xac, 0x02, 0x98, 0x06, 0x01])
            .unwrap();
        assert_eq!(v["cycle"], 300);
        assert_eq!(v["tip"]["x"], 0.0);
        assert_eq!(v["undisturbed"], false);
        assert!(tracking.to_value(&[0x08, 0xac]).is_err());
        // target (4), 127 bytes long, with none to follow.
        assert!(tracking.to_value(&[0x22, 0x7f]).is_err());
        // A group (wire type 3) is not read.
        assert!(tracking.to_value(&[0x0b]).is_err());

        let state = decoder(Channel::State);
        let mut packed = vec![0x4a, 16];
        packed.extend(1.5f64.to_le_bytes());
        packed.extend((-2.0f64).to_le_bytes());
        let v = state.to_value(&packed).unwrap();
        assert_eq!(v["q"], serde_json::json!([1.5, -2.0]));
        assert_eq!(v["qd"], serde_json::json!([]));

        assert!(Decoder::new(b"\xff\xff", "polyarm.v1.State").is_err());
        let missing = Decoder::new(&Channel::State.schema(), "polyarm.v1.Nope");
        assert!(matches!(missing, Err(ProtoError::NoMessage(_))));
    }
}
