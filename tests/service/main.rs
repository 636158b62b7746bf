//! Black-box tests: the real server on an ephemeral port, real HTTP and gRPC clients.
//!
//! Tests that need the optimiser (`domain::solve`) to produce results are marked in their doc comment
//! "needs the optimiser"; everything else holds whatever the solver answers.

mod abandoned;
mod access;
mod bad_input;
mod cell;
#[path = "../support/cell_robot.rs"]
mod cell_robot;
mod common;
mod crash;
mod fairness;
mod grpc;
mod import;
mod limits;
mod logs;
mod openapi;
mod overload;
mod process;
mod rest;
mod restart;
mod resume_finished;
mod retention;
mod share_k;
mod store_faults;
mod studies;
mod subscriber;
mod why_infeasible;
