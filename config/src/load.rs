//! Loading: the compiled-in defaults, then a TOML file, then `key=value`
//! overrides, then validation; and the old count-of-cycles keys read as times.

use std::path::Path;

use crate::{ConfigError, StackConfig};

impl StackConfig {
    /// Defaults, then the file (if any), then each `key=value` override in order, validated.
    ///
    /// # Errors
    /// [`ConfigError`] naming the file, the key or the override at fault.
    pub fn load(path: Option<&Path>, overrides: &[String]) -> Result<Self, ConfigError> {
        let mut value =
            toml::Value::try_from(StackConfig::default()).map_err(|e| ConfigError::Parse {
                source_name: "defaults".into(),
                reason: e.to_string(),
            })?;
        let mut user_keys: Vec<String> = Vec::new();
        if let Some(path) = path {
            let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Read {
                path: path.display().to_string(),
                reason: e.to_string(),
            })?;
            let file: toml::Table = toml::from_str(&text).map_err(|e| ConfigError::Parse {
                source_name: path.display().to_string(),
                reason: one_line(&e.to_string()),
            })?;
            user_keys.extend(file.keys().cloned());
            merge(&mut value, toml::Value::Table(file));
        }
        for text in overrides {
            apply_override(&mut value, text)?;
            if let Some((key, _)) = text.split_once('=') {
                user_keys.push(key.trim().to_string());
            }
        }
        let warnings = read_counts_of_cycles(&mut value, &user_keys)?;
        let mut config: StackConfig =
            value
                .try_into()
                .map_err(|e: toml::de::Error| ConfigError::Parse {
                    source_name: path.map_or("overrides".to_string(), |p| p.display().to_string()),
                    reason: one_line(&e.to_string()),
                })?;
        config.warnings = warnings;
        config.validate()?;
        Ok(config)
    }

    /// Parses a complete TOML document (e.g. the compiled-in defaults).
    ///
    /// # Errors
    /// [`ConfigError::Parse`] or a validation error.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let parse = |e: String| ConfigError::Parse {
            source_name: "text".into(),
            reason: one_line(&e),
        };
        let table: toml::Table = toml::from_str(text).map_err(|e| parse(e.to_string()))?;
        let user_keys: Vec<String> = table.keys().cloned().collect();
        let mut value = toml::Value::Table(table);
        let warnings = read_counts_of_cycles(&mut value, &user_keys)?;
        let mut config: StackConfig = value
            .try_into()
            .map_err(|e: toml::de::Error| parse(e.to_string()))?;
        config.warnings = warnings;
        config.validate()?;
        Ok(config)
    }
}

fn one_line(text: &str) -> String {
    text.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// The old keys `deadline_cycles` and `lead_cycles` (counts of cycles,
/// which shrink in time as the rate grows) are read as that many periods at
/// the configured rate, into `deadline_ms` and `lead_ms`, with one warning
/// line each; given beside the new key they are refused.
fn read_counts_of_cycles(
    value: &mut toml::Value,
    user_keys: &[String],
) -> Result<Vec<String>, ConfigError> {
    let mut warnings = Vec::new();
    let Some(root) = value.as_table_mut() else {
        return Ok(warnings);
    };
    let rate = match root.get("rate_hz") {
        Some(toml::Value::Float(r)) => *r,
        Some(toml::Value::Integer(r)) => *r as f64,
        _ => StackConfig::default().rate_hz,
    };
    for (old, new) in [
        ("deadline_cycles", "deadline_ms"),
        ("lead_cycles", "lead_ms"),
    ] {
        let Some(count) = root.remove(old) else {
            continue;
        };
        let invalid = |reason: String| ConfigError::Invalid {
            key: old.into(),
            reason,
        };
        if user_keys.iter().any(|k| k == new) {
            return Err(invalid(format!(
                "and {new} are both set: {new} alone says the same at every rate"
            )));
        }
        let cycles = count
            .as_integer()
            .filter(|c| *c >= 0)
            .ok_or_else(|| invalid(format!("= {count} must be a whole number >= 0")))?;
        let ms = cycles as f64 * 1e3 / rate;
        warnings.push(format!(
            "config: {old} = {cycles} counts cycles, which shrink as the rate grows; read as {new} = {ms} (at rate_hz = {rate}): set {new} instead"
        ));
        root.insert(new.into(), toml::Value::Float(ms));
    }
    Ok(warnings)
}

fn merge(base: &mut toml::Value, over: toml::Value) {
    match (base, over) {
        (toml::Value::Table(b), toml::Value::Table(o)) => {
            for (k, v) in o {
                match b.get_mut(&k) {
                    Some(slot @ toml::Value::Table(_)) if v.is_table() => merge(slot, v),
                    _ => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (b, o) => *b = o,
    }
}

/// `a.b.c=value`: the value is read as TOML (number, bool, array, quoted string),
/// or else taken as a bare string.
fn apply_override(root: &mut toml::Value, text: &str) -> Result<(), ConfigError> {
    let (key, raw) = text
        .split_once('=')
        .ok_or_else(|| ConfigError::SetSyntax { text: text.into() })?;
    let key = key.trim();
    if key.is_empty() {
        return Err(ConfigError::SetSyntax { text: text.into() });
    }
    let value = toml::from_str::<toml::Table>(&format!("v = {}", raw.trim()))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(raw.trim().to_string()));
    let mut slot = root;
    let parts: Vec<&str> = key.split('.').collect();
    for (i, part) in parts.iter().enumerate() {
        let table = slot.as_table_mut().ok_or_else(|| ConfigError::Invalid {
            key: key.into(),
            reason: "is not a table path".into(),
        })?;
        if i + 1 == parts.len() {
            table.insert(part.to_string(), value);
            return Ok(());
        }
        slot = table
            .entry(part.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    }
    Ok(())
}
