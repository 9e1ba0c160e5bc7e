//! Training the MRTA-CT policies in Rust, on CPU, with candle.
//!
//! - [`backend`]: the architectures of `mrta_policy::arch` computed with candle tensors (the
//!   same definition the ONNX writer uses, so the exported file is the trained network).
//! - [`data`]: states and the expert's answers recorded from expert episodes.

pub mod backend;
pub mod data;

#[cfg(test)]
mod tests;
