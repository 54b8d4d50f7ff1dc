//! The Zenoh session a half opens: peer mode, only the endpoints given.

use anyhow::{anyhow, Context};
use config::LinkConfig;

/// The Zenoh config of a half: `link.zenoh_config` (if any), then peer mode,
/// `link.listen` and `link.connect`, and no scouting: a half reaches exactly
/// the endpoints it was given, and nobody else on the network by multicast.
///
/// # Errors
/// An unreadable Zenoh config file, or a value Zenoh refuses, named.
pub fn zenoh_config(half: &LinkConfig) -> anyhow::Result<zenoh::Config> {
    let mut config = match &half.zenoh_config {
        Some(path) => zenoh::Config::from_file(path)
            .map_err(|e| anyhow!("{e}"))
            .with_context(|| format!("reading the Zenoh config {path}"))?,
        None => zenoh::Config::default(),
    };
    let list = |endpoints: &[String]| {
        serde_json::to_string(endpoints).unwrap_or_else(|_| "[]".to_string())
    };
    let mut set = |key: &str, value: String| {
        config
            .insert_json5(key, &value)
            .map_err(|e| anyhow!("Zenoh config {key} = {value}: {e}"))
    };
    set("mode", "\"peer\"".into())?;
    if !half.listen.is_empty() {
        set("listen/endpoints", list(&half.listen))?;
    }
    if !half.connect.is_empty() {
        set("connect/endpoints", list(&half.connect))?;
        // Keep trying until the other half listens: the halves start in any order.
        set("connect/timeout_ms", "-1".into())?;
        set("connect/exit_on_failure", "false".into())?;
    }
    set("scouting/multicast/enabled", "false".into())?;
    set("scouting/gossip/enabled", "false".into())?;
    Ok(config)
}
