//! Generated Rust types and gRPC stubs for the Asterism edge ↔ server link.
//!
//! The source of truth is `proto/asterism/v1/edge_link.proto`; every field is
//! documented there with its unit and frame.

/// Version 1 of the protocol (`asterism.v1`).
#[allow(missing_docs, clippy::all)]
pub mod v1 {
    tonic::include_proto!("asterism.v1");
}

pub use prost_types::Timestamp;

mod convert;

pub use convert::{mount_from_message, mounting_message, ns_from_timestamp, timestamp_from_ns};
