//! Why a bus resource could not be set up or used.

use thiserror::Error;

#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[non_exhaustive]
pub enum BusError {
    #[error("cannot create iceoryx2 node '{role}': {reason}")]
    Node { role: String, reason: String },
    #[error("cannot open service {service}: {reason}")]
    Service { service: String, reason: String },
    #[error("{service} already has its one publisher (max_publishers = 1): another {role} is running in this namespace")]
    PublisherTaken { service: String, role: String },
    #[error("cannot create a port on {service}: {reason}")]
    Port { service: String, reason: String },
    #[error("send on {service} failed: {reason}")]
    Send { service: String, reason: String },
}
