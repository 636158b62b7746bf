//! The transports: thin adapters over [`crate::jobs::JobService`].

pub mod auth;
pub mod console;
pub mod grpc;
pub mod rest;
