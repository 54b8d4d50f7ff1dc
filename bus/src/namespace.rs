//! A stack's namespace as one process sees it: the iceoryx2 file prefix its
//! nodes and services live under, which topics cross to the other half of a
//! split stack (and so need room for the link's ports), which nodes are
//! alive, and the cleanup of what dead ones left in /dev/shm and /tmp/iceoryx2.

use std::fmt;

use config::StackConfig;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

use crate::error::BusError;
use crate::split::{crossing, ExtraPorts};
use crate::topics::Topic;

/// Where a process's nodes and services live. Built once from the config
/// ([`Namespace::of`]) and passed to every node and port it opens, so that
/// every process of a half opens the same services with the same QoS.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Namespace {
    name: String,
    /// `link.domain`: the file prefix's word in place of the name.
    domain: Option<String>,
    /// Paths of the topics that cross to the other half.
    crossing: Vec<&'static str>,
}

impl Namespace {
    /// The namespace of `config`, with its half's domain and crossing topics.
    pub fn of(config: &StackConfig) -> Self {
        Self {
            name: config.namespace.clone(),
            domain: config.link.domain.clone(),
            crossing: crossing(&config.link).iter().map(|t| t.path).collect(),
        }
    }

    /// A namespace whose whole stack runs here, under its own name (tools
    /// that attach to a stack by name, and tests).
    pub fn local(name: impl Into<String>) -> Self {
        Self {
            name: name.into(),
            domain: None,
            crossing: Vec::new(),
        }
    }

    /// The namespace's name: services are `polyarm/<name>/…`.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Full service name of `topic`, `polyarm/<namespace>/<path>`.
    pub fn service_name(&self, topic: &Topic) -> String {
        crate::topics::service_name(&self.name, topic)
    }

    /// File prefix of everything this namespace puts in /dev/shm and
    /// /tmp/iceoryx2: `iox2_<namespace>_`, or `iox2_<domain>_` in a half
    /// with `link.domain`.
    pub fn file_prefix(&self) -> String {
        format!("iox2_{}_", self.domain.as_deref().unwrap_or(&self.name))
    }

    /// Room `topic`'s services keep for the link's ports (none unless it crosses).
    pub fn extra_ports(&self, topic: &Topic) -> ExtraPorts {
        if self.crossing.contains(&topic.path) {
            ExtraPorts::CROSSING
        } else {
            ExtraPorts::default()
        }
    }

    /// The iceoryx2 configuration: defaults with the namespace's file prefix.
    ///
    /// # Errors
    /// [`BusError::Node`] if the prefix is not a valid file name.
    pub fn iceoryx_config(&self) -> Result<Config, BusError> {
        let mut config = Config::default();
        config.global.prefix =
            FileName::new(self.file_prefix().as_bytes()).map_err(|e| BusError::Node {
                role: self.name.clone(),
                reason: format!("namespace is not a valid file prefix: {e:?}"),
            })?;
        Ok(config)
    }

    /// Creates this process's node `name`, with files under the namespace's prefix.
    ///
    /// # Errors
    /// [`BusError::Node`] with iceoryx2's reason.
    pub fn create_node(&self, name: &str) -> Result<Node<ipc::Service>, BusError> {
        let err = |reason: String| BusError::Node {
            role: name.to_string(),
            reason,
        };
        let config = self.iceoryx_config()?;
        let node_name = NodeName::new(name).map_err(|e| err(format!("{e:?}")))?;
        NodeBuilder::new()
            .config(&config)
            .name(&node_name)
            .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
            .create::<ipc::Service>()
            .map_err(|e| err(format!("{e:?}")))
    }

    /// Removes what dead processes of the namespace left behind and, when no
    /// node of it is alive, its global management segment, so that a finished
    /// stack leaves no file in /dev/shm or /tmp/iceoryx2.
    ///
    /// # Errors
    /// [`BusError::Node`] if the node list cannot be read.
    pub fn clean(&self) -> Result<Cleanup, BusError> {
        let config = self.iceoryx_config()?;
        let mut cleanup = Cleanup::default();
        let mut dead = Vec::new();
        Node::<ipc::Service>::list(&config, |state| {
            match state {
                NodeState::Alive(_) => cleanup.alive += 1,
                NodeState::Dead(view) => dead.push(view),
                _ => {}
            }
            CallbackProgression::Continue
        })
        .map_err(|e| BusError::Node {
            role: self.name.clone(),
            reason: format!("listing nodes: {e:?}"),
        })?;
        for view in dead {
            if view
                .blocking_remove_stale_resources(std::time::Duration::from_secs(1))
                .is_ok()
            {
                cleanup.dead_removed += 1;
            }
        }
        if cleanup.alive == 0 {
            // A process killed while it created a service leaves its static
            // config, which no dead node's files name; the next process to open
            // the service then waits on it forever (`HangsInCreation`). With no
            // node alive, no service of the namespace is in use or in creation.
            cleanup.orphaned_services = remove_service_configs(&config);
            // SAFETY: no node of this namespace is alive, and the namespace's prefix
            // is used by polyarm alone, so no process uses the segment.
            cleanup.segment_removed =
                unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&config) }
                    .unwrap_or(false);
        }
        Ok(cleanup)
    }

    /// Whether a node called `name` is alive. A stopped (SIGSTOP) process is
    /// alive; a killed one is not. Unreadable lists count as alive, so that a
    /// transient error never ends a stage.
    pub fn node_alive(&self, name: &str) -> bool {
        self.find_node(name).unwrap_or(true)
    }

    /// Whether a node called `name` is listed alive; `None` when the node
    /// list cannot be read.
    pub fn find_node(&self, name: &str) -> Option<bool> {
        let config = self.iceoryx_config().ok()?;
        let mut alive = false;
        Node::<ipc::Service>::list(&config, |state| {
            if let NodeState::Alive(view) = &state {
                if view
                    .details()
                    .as_ref()
                    .is_some_and(|d| d.name().as_str() == name)
                {
                    alive = true;
                    return CallbackProgression::Stop;
                }
            }
            CallbackProgression::Continue
        })
        .ok()?;
        Some(alive)
    }

    /// The alive nodes: name and PID (0 when iceoryx2 cannot tell).
    pub fn alive_nodes(&self) -> Vec<(String, i32)> {
        let Ok(config) = self.iceoryx_config() else {
            return Vec::new();
        };
        let mut nodes = Vec::new();
        let _ = Node::<ipc::Service>::list(&config, |state| {
            if let NodeState::Alive(view) = &state {
                let name = view
                    .details()
                    .as_ref()
                    .map_or_else(String::new, |d| d.name().as_str().to_string());
                let pid = view.id().pid::<ipc::Service>().map_or(0, |p| p.value());
                nodes.push((name, pid));
            }
            CallbackProgression::Continue
        });
        nodes
    }
}

impl fmt::Display for Namespace {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.name)
    }
}

/// What [`Namespace::clean`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Cleanup {
    /// Nodes still running in the namespace (nothing shared is removed then).
    pub alive: usize,
    /// Dead nodes whose stale files were removed.
    pub dead_removed: usize,
    /// Whether the namespace's global management segment was removed.
    pub segment_removed: bool,
    /// Static service configs left without an owner (a process that died
    /// while it created the service), removed once no node was alive.
    pub orphaned_services: usize,
}

/// Removes the namespace's static service configs; how many.
fn remove_service_configs(config: &Config) -> usize {
    let dir = std::path::PathBuf::from(config.global.service_dir().to_string());
    let prefix = config.global.prefix.to_string();
    let suffix = config
        .global
        .service
        .static_config_storage_suffix
        .to_string();
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return 0;
    };
    entries
        .flatten()
        .filter(|e| {
            let name = e.file_name();
            let name = name.to_string_lossy();
            name.starts_with(&prefix) && name.ends_with(&suffix)
        })
        .filter(|e| std::fs::remove_file(e.path()).is_ok())
        .count()
}
