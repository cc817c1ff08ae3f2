//! The files fulcrum writes for other tools to read, each encoded by hand over the one protobuf
//! encoder here (the formats are small; the crates that wrap them are stale or pull a protobuf
//! runtime with a history of advisories):
//!
//! - [`proto`]: protobuf's wire format, write-only (varints, fixed-width numbers, nested
//!   messages, packed repeated fields);
//! - [`tensorboard`]: event files (`events.out.tfevents.*`) of scalar summaries, read by
//!   TensorBoard while a run goes on;
//! - [`onnx`]: a policy (trunk and acting head, its greedy action) as an ONNX model;
//! - [`safetensors`]: a network's raw weights, named and shaped as PyTorch's `nn.Linear`.
//!
//! Invariant: no IO beyond the file a function is handed; depends on `nn` only (a network's
//! shape and params layout), never on the code that trains it.

pub mod onnx;
pub mod proto;
pub mod safetensors;
pub mod tensorboard;
