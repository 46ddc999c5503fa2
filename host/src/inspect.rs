//! `orbpose inspect`: what a weights blob holds and what it costs on board.

use orbpose_core::model::blob::{self, DType, EntrySpec, MAX_ENTRIES, Role};
use orbpose_core::model::{self, Arch, Op, Plan, ValidatedModel};
use serde_json::{Value, json};

use crate::parity::AlignedBlob;

/// Host names of the known descriptions, in [`model::KNOWN`] order.
pub const MODEL_NAMES: [&str; 14] = [
    "vipe-fusion",
    "vipe-fusion-no-eca",
    "vipe-pose",
    "vipe-pose-no-msf",
    "vipe-pose-m5",
    "vipe-pose-m7",
    "vipe-pose-m11",
    "implicit-detect",
    "implicit-pose",
    "implicit-pose-bilinear",
    "implicit-pose-plain-rt",
    "implicit-pose-bilinear-plain-rt",
    "implicit-pose-deep",
    "test-net",
];

/// The description called `name`.
#[must_use]
pub fn arch_by_name(name: &str) -> Option<&'static Arch> {
    MODEL_NAMES.iter().position(|&n| n == name).and_then(|i| model::KNOWN.get(i))
}

/// The host name of `arch`, if it is a known description.
#[must_use]
pub fn name_of(arch: &Arch) -> Option<&'static str> {
    model::KNOWN.iter().position(|a| a.hash() == arch.hash()).and_then(|i| MODEL_NAMES.get(i).copied())
}

fn op_name(op: &Op) -> String {
    match op {
        Op::Conv2d { kernel, stride, dilation, .. } => format!("conv2d {kernel}x{kernel} s{stride} d{dilation}"),
        Op::TransposeConv2d { kernel, stride, .. } => format!("transpose_conv2d {kernel}x{kernel} s{stride}"),
        Op::FullyConnected { .. } => "fully_connected".into(),
        Op::Eca { kernel } => format!("eca k{kernel}"),
        Op::Add { .. } => "add".into(),
        Op::Concat => "concat".into(),
        Op::Sigmoid => "sigmoid".into(),
        Op::MaxPool { window, stride } => format!("max_pool {window}x{window} s{stride}"),
        Op::Scse { reduction } => format!("scse r{reduction}"),
        Op::ImplicitQuery { factor, frequencies } => format!("implicit_query x{factor} K{frequencies}"),
        Op::ResizeBilinear { factor } => format!("resize_bilinear x{factor}"),
    }
}

/// Validates `bytes` (against the known description its hash names) and
/// describes it: `{"model", "arch_hash", "macs", "arena_bytes",
/// "weights_bytes", "blob_bytes", "layers": [...]}`. `weights_bytes` counts
/// the parameter entries (weights, biases, requantisation, tables);
/// `blob_bytes` adds header, table and padding.
pub fn inspect(bytes: &[u8]) -> Result<Value, String> {
    let header = blob::parse_header(bytes).map_err(|e| format!("not a valid blob: {e}"))?;
    let arch = model::find(header.arch_hash)
        .ok_or_else(|| format!("architecture hash {:#018x} is not a description this build knows", header.arch_hash))?;
    let plan = Plan::new(arch);
    let aligned = AlignedBlob::new(bytes);
    let mut arena = vec![0i8; plan.arena_len()];
    ValidatedModel::new(arch, aligned.bytes(), &mut arena).map_err(|e| format!("blob refused: {e}"))?;
    let mut specs = [EntrySpec { layer: 0, role: Role::Weights, dtype: DType::I8, count: 0 }; MAX_ENTRIES];
    let n = blob::expected_entries(arch, &mut specs);
    let weights_bytes: usize =
        specs[..n].iter().filter(|s| s.layer != blob::NETWORK_LAYER).map(|s| s.count as usize * s.dtype.size()).sum();
    let layers: Vec<Value> = arch
        .layers()
        .iter()
        .enumerate()
        .map(|(i, l)| {
            let s = arch.shape(l.output);
            json!({
                "index": i,
                "op": op_name(&l.op),
                "inputs": l.inputs(),
                "output": l.output,
                "shape": [s.n, s.h, s.w, s.c],
                "macs": arch.layer_macs(i),
                "parameter_bytes": arch.layer_parameter_bytes(i),
            })
        })
        .collect();
    Ok(json!({
        "model": name_of(arch).unwrap_or(arch.name()),
        "arch_hash": format!("{:#018x}", arch.hash()),
        "macs": arch.macs(),
        "arena_bytes": plan.arena_len(),
        "weights_bytes": weights_bytes,
        "blob_bytes": bytes.len(),
        "layers": layers,
    }))
}

/// The manifest written beside a blob: what it is, its sha256, and the
/// exact command (with seeds) that produced it.
#[must_use]
pub fn manifest(bytes: &[u8], path: &std::path::Path, command: &str, settings: Value) -> Value {
    use sha2::{Digest, Sha256};
    let hash = blob::parse_header(bytes).map(|h| h.arch_hash).unwrap_or(0);
    let digest = Sha256::digest(bytes);
    let sha256: String = digest.iter().map(|b| format!("{b:02x}")).collect();
    json!({
        "file": path.file_name().map(|f| f.to_string_lossy().into_owned()),
        "model": model::find(hash).and_then(name_of),
        "arch_hash": format!("{hash:#018x}"),
        "bytes": bytes.len(),
        "sha256": sha256,
        "command": command,
        "settings": settings,
        "generator": concat!("orbpose ", env!("CARGO_PKG_VERSION")),
    })
}
