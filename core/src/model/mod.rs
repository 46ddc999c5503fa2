//! Networks as data: architecture descriptions, their static memory plans,
//! the weights blob that binds parameters to a description, and the int8
//! executor that runs a validated blob.
//!
//! One [`arch::Arch`] per network drives everything: the executor here, the
//! candle float model and the exporter on the host, and the blob validator.
//! An ablation variant is another description, never a fork.

pub mod arch;
pub mod blob;
pub mod bytes;
pub mod exec;
pub mod implicit;
pub mod pipeline;
pub mod plan;
pub mod testnet;
pub mod vipe;

pub use arch::{Arch, ArchError, Fused, Layer, Op, TensorId, implicit_frequency};
pub use blob::ModelError;
pub use exec::{BlobIntegrity, TensorQuant, ValidatedModel, blob_crcs, verify_blob};
pub use plan::Plan;

/// Every description this build knows: the VIPE defaults, the paper's
/// ablations (no ECA, no MSF, M in {5, 7, 11}), the implicit-pose detector
/// and pose networks with their variants (bilinear pyramid, plain RT head,
/// deeper backbone) and the [`testnet::TEST_NET`].
pub static KNOWN: [Arch; 14] = [
    vipe::FUSION,
    vipe::FUSION_NO_ECA,
    vipe::POSE,
    vipe::POSE_NO_MSF,
    vipe::POSE_M5,
    vipe::POSE_M7,
    vipe::POSE_M11,
    implicit::DETECTOR,
    implicit::POSE,
    implicit::POSE_BILINEAR,
    implicit::POSE_PLAIN_RT,
    implicit::POSE_BILINEAR_PLAIN_RT,
    implicit::POSE_DEEP,
    testnet::TEST_NET,
];

/// The known description whose [`Arch::hash`] is `hash`: how a tool finds
/// the network a blob was exported for.
#[must_use]
pub fn find(hash: u64) -> Option<&'static Arch> {
    KNOWN.iter().find(|a| a.hash() == hash)
}
