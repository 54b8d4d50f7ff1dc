//! Why an IK request failed.

use kinematics::{PinvError, ShapeError};
use thiserror::Error;

use crate::weights::NnError;

/// Why an IK request failed.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum IkError {
    #[error(transparent)]
    Shape(#[from] ShapeError),
    #[error(transparent)]
    Pinv(#[from] PinvError),
    #[error(transparent)]
    Nn(#[from] NnError),
    #[error("structure {structure} has {links} links, the arm has {arm_links}")]
    StructureMismatch {
        structure: String,
        links: usize,
        arm_links: usize,
    },
}
