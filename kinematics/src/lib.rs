//! Kinematics of planar hyper-redundant arms controlled as a *variable structure
//! regular polygon* (VSRP): an arc P_m (half a regular 2m-gon, bent by the
//! extension α and turned by θ_rm) plus a straight line L_k.
//!
//! This crate is pure math on nalgebra. It must never do I/O, read clocks,
//! allocate in its per-cycle functions (those take caller-owned buffers), or
//! panic on bad input: fallible functions return typed errors.
//!
//! Equations cite the paper ("Shape Control of Hyper-Redundant Modularized
//! Manipulator Using Variable Structure Regular Polygon"); where the printed form
//! is wrong, the corrected form from `docs/paper-notes.md` is used and tested against
//! forward kinematics.
//!
//! ```
//! use kinematics::{Arm, Structure, ShapeParams};
//! use nalgebra::Vector2;
//!
//! let arm = Arm::new(5, 1.0).unwrap();
//! let p3l2: Structure = "P3L2".parse().unwrap();
//! let shape = p3l2.inverse(arm.link_length(), Vector2::new(2.0, 2.5), 0.3).unwrap();
//! let mut joints = vec![0.0; 5];
//! p3l2.joint_angles_into(&shape, &mut joints).unwrap();
//! assert!((arm.tip(&joints) - Vector2::new(2.0, 2.5)).norm() < 1e-12);
//! ```

pub mod arm;
pub mod brake;
pub mod change;
pub mod collision;
pub mod drive;
pub mod pinv;
pub mod polygon;
pub mod profile;
pub mod shape;
pub mod structure;

pub use arm::{unwrap_angle, Arm, ArmError};
pub use brake::braked;
pub use change::{ChangeError, ChangeSample, StructureChange};
pub use drive::Drive;
pub use pinv::{Damping, PinvError, PositionSettings, PositionSolve, PseudoInverse};
pub use profile::{shortest_duration, Profile};
pub use shape::{ShapeError, ShapeParams};
pub use structure::{enumerate, Order, Structure, StructureError};
