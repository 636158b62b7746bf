//! taskplace: where to put a task (or the robot) so that a serial arm follows its path with the most
//! manipulability and the least mechanical power — Santos, Steffen & Saramago (2010), as specified in
//! `METHOD.md`.

pub mod domain;
pub mod experiments;
pub mod plots;
pub mod progress;
