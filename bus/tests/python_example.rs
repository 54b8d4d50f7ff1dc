//! The Python example's ctypes structs (`examples/python-ik/messages.py`)
//! against the code: each class's type name, its fields (name, order, type)
//! and the size its import-time check expects. The file is read as text, so
//! the test needs no Python. A message the example does not use may be left
//! out of it; one it declares must match the Rust struct exactly.

use std::collections::BTreeMap;

use bus::messages::{layout, PROTOCOL_VERSION};

const PY: &str = include_str!("../../examples/python-ik/messages.py");

/// One `class X(ctypes.Structure)` of the file.
#[derive(Debug)]
struct PyStruct {
    name: String,
    /// The name given to `_named(…)`.
    named: Option<String>,
    /// (field, type as Rust writes it)
    fields: Vec<(String, String)>,
}

/// The ctypes scalar types as Rust writes them.
fn ctypes_scalar(name: &str) -> Option<&'static str> {
    Some(match name {
        "c_uint32" => "u32",
        "c_uint64" => "u64",
        "c_int64" => "i64",
        "c_double" => "f64",
        _ => return None,
    })
}

/// Aliases such as `c_u64 = ctypes.c_uint64` (also written as one tuple
/// assignment), each with the Rust type it stands for.
fn aliases() -> BTreeMap<String, &'static str> {
    let mut out = BTreeMap::new();
    for line in PY.lines() {
        let Some((lhs, rhs)) = line.split_once(" = ") else {
            continue;
        };
        let targets: Vec<&str> = rhs.split(',').map(str::trim).collect();
        if !targets.iter().all(|t| t.starts_with("ctypes.c_")) {
            continue;
        }
        for (alias, target) in lhs.split(',').map(str::trim).zip(targets) {
            let scalar = ctypes_scalar(&target["ctypes.".len()..])
                .unwrap_or_else(|| panic!("messages.py: {target} has no Rust counterpart here"));
            out.insert(alias.to_string(), scalar);
        }
    }
    out
}

/// A field's ctypes type as Rust writes it: `c_u64` → `u64`, `c_f64 * 2` →
/// `[f64; 2]`, `Stamps` → `Stamps`.
fn rust_type(py: &str, aliases: &BTreeMap<String, &'static str>) -> String {
    let scalar = |t: &str| {
        let t = t.trim();
        aliases
            .get(t)
            .copied()
            .or_else(|| t.strip_prefix("ctypes.").and_then(ctypes_scalar))
            .map_or_else(|| t.to_string(), str::to_string)
    };
    match py.split_once('*') {
        Some((t, n)) => format!("[{}; {}]", scalar(t), n.trim()),
        None => scalar(py),
    }
}

/// The text between the first `open` in `s` and the next `close` after it.
fn between<'a>(s: &'a str, open: &str, close: &str) -> Option<&'a str> {
    let start = s.find(open)? + open.len();
    let len = s[start..].find(close)?;
    Some(&s[start..start + len])
}

fn structs() -> Vec<PyStruct> {
    let aliases = aliases();
    let mut out = Vec::new();
    let classes: Vec<&str> = PY.split("\nclass ").skip(1).collect();
    for class in classes {
        let Some((name, body)) = class.split_once("(ctypes.Structure):") else {
            continue;
        };
        let name = name.trim().to_string();
        let list = between(body, "_fields_ = [", "\n    ]")
            .unwrap_or_else(|| panic!("messages.py: {name} has no _fields_ list"));
        let fields = list
            .lines()
            .map(str::trim)
            .filter(|l| !l.is_empty() && !l.starts_with('#'))
            .map(|l| {
                let inner = between(l, "(", "),")
                    .unwrap_or_else(|| panic!("messages.py: {name}: cannot read {l:?}"));
                let (field, ty) = inner.split_once(',').unwrap();
                (
                    field.trim().trim_matches('"').to_string(),
                    rust_type(ty, &aliases),
                )
            })
            .collect();
        let named = between(body, "_named(\"", "\")").map(str::to_string);
        out.push(PyStruct {
            name,
            named,
            fields,
        });
    }
    out
}

/// `(Stamps, 40), …` of the import-time size check.
fn checked_sizes() -> BTreeMap<String, usize> {
    let line = PY
        .lines()
        .find(|l| l.starts_with("for _t, _size in "))
        .expect("messages.py has no size check");
    line.split('(')
        .filter_map(|part| {
            let (name, size) = part.split_once(')')?.0.split_once(',')?;
            Some((name.trim().to_string(), size.trim().parse().ok()?))
        })
        .collect()
}

#[test]
fn the_python_example_carries_the_protocol_version() {
    assert!(
        PY.lines()
            .any(|l| l == format!("PROTOCOL_VERSION = {PROTOCOL_VERSION}")),
        "messages.py should say PROTOCOL_VERSION = {PROTOCOL_VERSION}"
    );
}

#[test]
fn every_python_struct_matches_the_rust_one() {
    let structs = structs();
    assert!(!structs.is_empty(), "no ctypes struct found in messages.py");
    let sizes = checked_sizes();
    for s in &structs {
        let l = layout::of(&s.name)
            .unwrap_or_else(|| panic!("messages.py: {} is no message of the protocol", s.name));
        let want: Vec<(String, String)> = l
            .fields
            .iter()
            .map(|f| (f.name.to_string(), f.ty.clone()))
            .collect();
        assert_eq!(
            s.fields, want,
            "messages.py: the fields of {} (name, Rust type) should be those of the Rust struct",
            s.name
        );
        let named = s
            .named
            .as_deref()
            .map(|n| format!("polyarm::v{PROTOCOL_VERSION}::{n}"));
        assert_eq!(
            named.as_deref(),
            Some(l.type_name),
            "messages.py: type name of {}",
            s.name
        );
        assert_eq!(
            sizes.get(&s.name),
            Some(&l.size),
            "messages.py: size checked for {}",
            s.name
        );
    }
    assert_eq!(
        sizes.len(),
        structs.len(),
        "messages.py checks the size of a struct it does not declare: {sizes:?}"
    );
}
