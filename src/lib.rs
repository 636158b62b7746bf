//! taskplace: where to put a task (or the robot) so that a serial arm follows its path with the most
//! manipulability and the least mechanical power — Santos, Steffen & Saramago (2010), as specified in
//! `docs/method.md`.
//!
//! Layers: [`domain`] (the numeric core, no I/O) ← [`jobs`] (the job service, over a [`store::Store`])
//! ← [`api`] (REST and gRPC adapters) ← [`server`] (both on one port).

pub mod api;
pub mod domain;
pub mod error;
pub mod experiments;
pub mod jobs;
pub mod plots;
pub mod progress;
pub mod server;
pub mod store;
