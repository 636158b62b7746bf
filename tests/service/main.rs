//! Black-box tests: the real server on an ephemeral port, real HTTP and gRPC clients.
//!
//! Tests that need the optimiser (`domain::solve`) to produce results are marked in their doc comment
//! "needs the optimiser"; everything else holds whatever the solver answers.

mod bad_input;
mod common;
mod grpc;
mod openapi;
mod rest;
mod restart;
mod resume_finished;
