//! The observers' channels, once: what the recorder writes into `run.mcap`
//! and what the live viewer serves to Foxglove, so that a file and a live
//! session show the same topics with the same schemas.
//!
//! [`channels`] defines every channel (topic, schema name and bytes, the
//! form of its messages, and whether the file, the live view or both carry
//! it); [`proto`] builds the protobuf schemas and decodes messages back;
//! [`derive`] computes the derived channels (latency, QP activity, margins,
//! joint velocity against its limit) from wire messages; [`world`] is the
//! task's world as the scene draws it, [`draw`] the drawing, and [`scene`]
//! when to draw (the arm at [`scene::SCENE_HZ`] of the stack's clock, the
//! world once a second of it).
//!
//! It is a library for the two observers: it must never open a bus port or
//! a socket, write a file (it reads only the task file it is named, for the
//! world), keep a clock of its own, or be used by a stage of the stack
//! (arm_sim, safety, planner, ik).

pub mod channels;
pub mod derive;
pub mod draw;
pub mod proto;
pub mod scene;
pub mod world;
