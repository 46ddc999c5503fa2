//! Warm starts: a network begins from another network's checkpoint for
//! every layer the two descriptions share, and from its seed for the rest.
//!
//! Two layers are interchangeable when they compute the same operator from
//! the same input shapes to the same output shape. The layers two
//! descriptions share are the longest common subsequence of their weighted
//! layers' signatures, so a description that changes a head (the VIPE pose
//! network with M = 5 instead of 9) keeps everything but that head, and one
//! that replaces blocks inside the trunk (single-branch ConvBlocks instead
//! of multi-scale ones) keeps the stem, the downsampling convolutions and
//! the heads around them.

use std::path::{Path, PathBuf};

use candle_core::Device;
use candle_nn::VarMap;
use orbpose_core::layout::Shape;
use orbpose_core::model::{Arch, Op};

use crate::float::FloatNet;
use crate::train::{Result, c};

/// The checkpoint a run starts from, and the description it was trained as.
#[derive(Debug, Clone)]
pub struct WarmStart {
    /// Checkpoint (`.safetensors`) of `arch`.
    pub checkpoint: PathBuf,
    /// Its description.
    pub arch: Arch,
}

/// What a warm start took over.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Transfer {
    /// `(layer of the new network, layer of the checkpoint's)` pairs whose
    /// weights were copied, in order.
    pub shared: Vec<(usize, usize)>,
    /// Weighted layers of the new network that kept their seeded weights.
    pub fresh: Vec<usize>,
}

fn has_weights(op: &Op) -> bool {
    matches!(
        op,
        Op::Conv2d { .. } | Op::TransposeConv2d { .. } | Op::FullyConnected { .. } | Op::Eca { .. } | Op::Scse { .. }
    )
}

fn signature(arch: &Arch, layer: usize) -> Option<(Op, Vec<Shape>, Shape)> {
    let l = arch.layers().get(layer)?;
    Some((l.op, l.inputs().iter().map(|&t| arch.shape(t)).collect(), arch.shape(l.output)))
}

/// The weighted layers of `to` that `from` shares, paired with their
/// counterparts: the longest common subsequence of the two descriptions'
/// weighted-layer signatures (operator, input shapes, output shape).
#[must_use]
pub fn shared_layers(to: &Arch, from: &Arch) -> Vec<(usize, usize)> {
    let weighted = |a: &Arch| -> Vec<usize> {
        a.layers().iter().enumerate().filter(|(_, l)| has_weights(&l.op)).map(|(i, _)| i).collect()
    };
    let (a, b) = (weighted(to), weighted(from));
    let same = |i: usize, j: usize| signature(to, a[i]) == signature(from, b[j]);
    // lcs[i][j]: the longest common subsequence of a[i..] and b[j..].
    let mut lcs = vec![vec![0usize; b.len() + 1]; a.len() + 1];
    for i in (0..a.len()).rev() {
        for j in (0..b.len()).rev() {
            lcs[i][j] = if same(i, j) { lcs[i + 1][j + 1] + 1 } else { lcs[i + 1][j].max(lcs[i][j + 1]) };
        }
    }
    let (mut i, mut j, mut pairs) = (0, 0, Vec::new());
    while i < a.len() && j < b.len() {
        if same(i, j) && lcs[i][j] == lcs[i + 1][j + 1] + 1 {
            pairs.push((a[i], b[j]));
            (i, j) = (i + 1, j + 1);
        } else if lcs[i + 1][j] >= lcs[i][j + 1] {
            i += 1;
        } else {
            j += 1;
        }
    }
    pairs
}

/// Copies into `varmap` (the variables of a [`FloatNet`] of `to`, names
/// `l{i}.…`) the weights, biases and batch-norm statistics of every layer
/// `start.arch` shares with `to`, read from `start.checkpoint`.
///
/// # Errors
/// The checkpoint cannot be read or is not a `start.arch` network.
pub fn warm_start(varmap: &VarMap, to: &Arch, start: &WarmStart, device: &Device) -> Result<Transfer> {
    let (_, source) = FloatNet::load(&start.arch, &start.checkpoint, device)
        .map_err(|e| format!("--init {}: {e}", start.checkpoint.display()))?;
    let source = source.data().lock().map_err(|_| "var map poisoned")?;
    let target = varmap.data().lock().map_err(|_| "var map poisoned")?;
    let shared = shared_layers(to, &start.arch);
    for &(i, j) in &shared {
        let prefix = format!("l{i}.");
        for (name, var) in target.iter().filter(|(n, _)| n.starts_with(&prefix)) {
            let from = format!("l{j}.{}", &name[prefix.len()..]);
            let value = source.get(&from).ok_or_else(|| format!("--init: no `{from}` for `{name}`"))?;
            c(var.set(value.as_tensor()))?;
        }
    }
    let fresh = to
        .layers()
        .iter()
        .enumerate()
        .filter(|(i, l)| has_weights(&l.op) && !shared.iter().any(|&(s, _)| s == *i))
        .map(|(i, _)| i)
        .collect();
    Ok(Transfer { shared, fresh })
}

/// The sidecar's record of a warm start.
#[must_use]
pub fn record(start: &WarmStart, transfer: &Transfer, model: &str) -> serde_json::Value {
    serde_json::json!({
        "checkpoint": start.checkpoint.display().to_string(),
        "model": model,
        "shared_layers": transfer.shared.len(),
        "fresh_layers": transfer.fresh,
    })
}

/// One line for the log: how much came from where.
#[must_use]
pub fn summary(transfer: &Transfer, checkpoint: &Path) -> String {
    let fresh: Vec<String> = transfer.fresh.iter().map(|i| format!("l{i}")).collect();
    format!(
        "init: {} layers from {}; seeded: {}",
        transfer.shared.len(),
        checkpoint.display(),
        if fresh.is_empty() { "none".to_string() } else { fresh.join(" ") }
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use orbpose_core::model::vipe::{FUSION, FUSION_NO_ECA, POSE, POSE_M5, POSE_NO_MSF};

    fn weighted(a: &Arch) -> Vec<usize> {
        a.layers().iter().enumerate().filter(|(_, l)| has_weights(&l.op)).map(|(i, _)| i).collect()
    }

    #[test]
    fn the_weighted_layers_are_those_the_float_network_gives_variables() {
        // `has_weights` restates FloatNet::new's choice; drift would leave a
        // new operator's weights out of every warm start.
        let d = Device::Cpu;
        for arch in &orbpose_core::model::KNOWN {
            let net = FloatNet::new(arch, &VarMap::new(), 1, &d).unwrap();
            for (i, l) in arch.layers().iter().enumerate() {
                let float = !matches!(net.layer(i), Some(crate::float::FloatLayer::None));
                assert_eq!(has_weights(&l.op), float, "{} layer {i} ({:?})", arch.name(), l.op);
            }
        }
    }

    #[test]
    fn a_description_shares_every_layer_with_itself() {
        let all: Vec<(usize, usize)> = weighted(&POSE).into_iter().map(|i| (i, i)).collect();
        assert_eq!(shared_layers(&POSE, &POSE), all);
    }

    #[test]
    fn another_head_is_the_only_layer_left_out() {
        let pairs = shared_layers(&POSE_M5, &POSE);
        let w = weighted(&POSE_M5);
        let last = *w.last().unwrap();
        // Same positions (M changes only the last layer's width), all but it.
        assert_eq!(pairs, w[..w.len() - 1].iter().map(|&i| (i, i)).collect::<Vec<_>>());
        assert!(pairs.iter().all(|&(i, _)| i != last));
    }

    #[test]
    fn single_branch_blocks_keep_the_stem_the_downsampling_and_the_heads() {
        let pairs = shared_layers(&POSE_NO_MSF, &POSE);
        let (to, from) = (weighted(&POSE_NO_MSF), weighted(&POSE));
        // Stem s1 s2, d1, d2, bottleneck, hidden and three heads: nine; the
        // three single-branch convolutions are not in the multi-scale net.
        assert_eq!(pairs.len(), 9);
        assert_eq!(pairs[..2], [(to[0], from[0]), (to[1], from[1])]);
        let n = to.len();
        assert_eq!(pairs[pairs.len() - 4..], [3, 2, 1, 0].map(|k| (to[n - 1 - k], from[from.len() - 1 - k])));
        for &(i, j) in &pairs {
            assert_eq!(signature(&POSE_NO_MSF, i), signature(&POSE, j));
        }
        // The fusion network without ECA keeps every convolution.
        let fusion = shared_layers(&FUSION_NO_ECA, &FUSION);
        assert_eq!(fusion.len(), weighted(&FUSION_NO_ECA).len());
        // Networks of different inputs share nothing at the input.
        assert!(shared_layers(&POSE, &FUSION).iter().all(|&(i, _)| i != weighted(&POSE)[0]));
    }

    #[test]
    fn a_warm_start_copies_the_shared_layers_and_seeds_the_rest() {
        let d = Device::Cpu;
        let dir = std::env::temp_dir().join(format!("orbpose-warm-start-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let checkpoint = dir.join("pose.safetensors");
        let source = VarMap::new();
        FloatNet::new(&POSE, &source, 7, &d).unwrap().save(&source, &checkpoint).unwrap();

        let target = VarMap::new();
        FloatNet::new(&POSE_M5, &target, 1, &d).unwrap();
        let start = WarmStart { checkpoint: checkpoint.clone(), arch: POSE };
        let transfer = warm_start(&target, &POSE_M5, &start, &d).unwrap();
        let last = *weighted(&POSE_M5).last().unwrap();
        assert_eq!(transfer.fresh, vec![last]);
        let value = |m: &VarMap, n: &str| {
            m.data().lock().unwrap()[n].as_tensor().flatten_all().unwrap().to_vec1::<f32>().unwrap()
        };
        assert_eq!(value(&target, "l0.weight"), value(&source, "l0.weight"));
        assert_eq!(value(&target, "l0.bn.running_var"), value(&source, "l0.bn.running_var"));
        let hidden = last - 3;
        assert_eq!(value(&target, &format!("l{hidden}.weight")), value(&source, &format!("l{hidden}.weight")));
        // The new head keeps its own seeded weights.
        let seeded = VarMap::new();
        FloatNet::new(&POSE_M5, &seeded, 1, &d).unwrap();
        let head = format!("l{last}.weight");
        assert_eq!(value(&target, &head), value(&seeded, &head));
        assert!(summary(&transfer, &checkpoint).ends_with(&format!("seeded: l{last}")));

        // A checkpoint of another description is refused.
        let wrong = WarmStart { checkpoint: checkpoint.clone(), arch: FUSION };
        assert!(warm_start(&target, &POSE_M5, &wrong, &d).unwrap_err().starts_with("--init"));
        let missing = WarmStart { checkpoint: dir.join("missing"), arch: POSE };
        assert!(warm_start(&target, &POSE_M5, &missing, &d).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
