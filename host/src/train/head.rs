//! Least-squares refit of a VIPE pose network's position heads (the XY
//! and Z fully connected layers over the shared hidden layer) on training
//! pairs, every other weight kept.
//!
//! The position terms are well under 1 % of the pose loss (the
//! orientation cross-entropy drives the shared trunk), and the shipped
//! checkpoints showed it: run as at inference, the mean of epochs 30–33
//! under-estimated depth by 19 mm on average over 4,096 of its own
//! training pairs (22 mm on the test split), and single epochs' mean depth
//! error on the test split ranged from −45 to +16 mm. Both
//! heads are linear in the hidden layer's activations, so the readout that
//! minimises their training loss for the trunk as it ended is one
//! least-squares solve: ridge regression of the regression targets on the
//! hidden activations (with a constant), the ridge only there to keep dead
//! hidden units from making it singular.

use std::path::Path;

use candle_core::{Device, Tensor};
use nalgebra::{DMatrix, DVector};
use orbpose_core::model::vipe::{XY_OUTPUT, Z_OUTPUT};
use orbpose_core::model::{Arch, Fused, Op};

use super::{Result, c};
use crate::float::FloatNet;

/// Ridge weight, relative to the mean diagonal of the activations' Gram
/// matrix.
pub const RIDGE: f64 = 1e-6;

/// What [`refit`] did, on the pairs it was fitted on.
#[derive(Debug, Clone, PartialEq)]
pub struct HeadReport {
    /// Pairs fitted on.
    pub pairs: usize,
    /// Mean error (prediction − truth) of the regression targets x, y, z
    /// before and after, in target units (metres for the default scaling).
    pub bias: [[f64; 3]; 2],
    /// Root-mean-square error of each, before and after.
    pub rms: [[f64; 3]; 2],
}

/// The fully connected head layer that writes output `o` of `arch`, and
/// the tensor it reads.
fn head(arch: &Arch, o: usize) -> Result<(usize, u8)> {
    let t = *arch.outputs().get(o).ok_or_else(|| format!("the description has no output {o}"))?;
    let (i, l) = arch
        .layers()
        .iter()
        .enumerate()
        .find(|(_, l)| l.output == t)
        .ok_or_else(|| format!("no layer writes output {o}"))?;
    match l.op {
        Op::FullyConnected { fused: Fused::None } => Ok((i, l.inputs()[0])),
        _ => Err(format!("output {o} is not a linear fully connected layer")),
    }
}

/// Refits the XY and Z heads of the pose network `arch` in `checkpoint` on
/// `batches` (network input `[n, 3, h, w]` and the regression targets of
/// each pair, as in training: `[x / xy_m, y / xy_m, (z − z_offset_m) /
/// z_m]`), running the network as at inference, and writes it to `out`.
pub fn refit(
    arch: &Arch,
    checkpoint: &Path,
    batches: impl IntoIterator<Item = Result<(Tensor, Vec<[f32; 3]>)>>,
    out: &Path,
) -> Result<HeadReport> {
    let device = Device::Cpu;
    let (xy, hidden) = head(arch, XY_OUTPUT)?;
    let (z, z_hidden) = head(arch, Z_OUTPUT)?;
    if hidden != z_hidden {
        return Err("the XY and Z heads read different layers".into());
    }
    let (net, varmap) = c(FloatNet::load(arch, checkpoint, &device))?;
    let width = arch.shape(hidden).c * arch.shape(hidden).h * arch.shape(hidden).w;
    // Rows: hidden activations, then a 1 for the bias.
    let (mut features, mut targets, mut before) = (Vec::new(), Vec::new(), Vec::new());
    for batch in batches {
        let (x, truth) = batch?;
        let acts = c(net.forward(&x, false))?;
        let rows = |t: u8| -> Result<Vec<f32>> {
            let a = &acts.tensors[usize::from(t)];
            // NHWC flattening, as the fully connected layer reads it.
            c(a.permute((0, 2, 3, 1)).and_then(|a| a.flatten_all()).and_then(|a| a.to_vec1::<f32>()))
        };
        let h = rows(hidden)?;
        let (pxy, pz) = (rows(arch.outputs()[XY_OUTPUT])?, rows(arch.outputs()[Z_OUTPUT])?);
        if h.len() != truth.len() * width || pz.len() != truth.len() {
            return Err(format!("a batch of {} pairs has {} targets", h.len() / width.max(1), truth.len()));
        }
        for (k, t) in truth.iter().enumerate() {
            features.extend(h[k * width..(k + 1) * width].iter().map(|&v| f64::from(v)));
            features.push(1.0);
            targets.push(t.map(f64::from));
            before.push([pxy[2 * k], pxy[2 * k + 1], pz[k]].map(f64::from));
        }
    }
    let n = targets.len();
    if n <= width + 1 {
        return Err(format!("{n} pairs cannot fit {} weights per head", width + 1));
    }
    let f = DMatrix::from_row_slice(n, width + 1, &features);
    let mut gram = f.transpose() * &f;
    let ridge = RIDGE * gram.diagonal().iter().take(width).sum::<f64>() / width as f64;
    for d in 0..width {
        gram[(d, d)] += ridge;
    }
    let solver = gram.cholesky().ok_or("the activations' Gram matrix is not positive definite")?;
    let mut fitted = [DVector::zeros(width + 1), DVector::zeros(width + 1), DVector::zeros(width + 1)];
    for (axis, w) in fitted.iter_mut().enumerate() {
        let y = DVector::from_iterator(n, targets.iter().map(|t| t[axis]));
        *w = solver.solve(&(f.transpose() * y));
    }
    let after: Vec<[f64; 3]> = (0..n).map(|r| [0, 1, 2].map(|a| (f.row(r) * &fitted[a])[(0, 0)])).collect();
    let stats = |pred: &[[f64; 3]]| {
        let mut bias = [0.0; 3];
        let mut rms = [0.0; 3];
        for (p, t) in pred.iter().zip(&targets) {
            for a in 0..3 {
                bias[a] += (p[a] - t[a]) / n as f64;
                rms[a] += (p[a] - t[a]).powi(2) / n as f64;
            }
        }
        (bias, rms.map(f64::sqrt))
    };
    let ((b0, r0), (b1, r1)) = (stats(&before), stats(&after));

    let vars = varmap.data().lock().map_err(|_| "var map poisoned".to_string())?;
    let set = |name: String, values: Vec<f64>, dims: &[usize]| -> Result<()> {
        let slot = vars.get(&name).ok_or_else(|| format!("no variable `{name}`"))?;
        if slot.dims() != dims {
            return Err(format!("`{name}` is {:?}, not {dims:?}", slot.dims()));
        }
        let values: Vec<f32> = values.into_iter().map(|v| v as f32).collect();
        c(slot.set(&c(Tensor::from_vec(values, dims, &device))?))
    };
    let weights = |axes: &[usize]| axes.iter().flat_map(|&a| fitted[a].iter().take(width).copied()).collect();
    let biases = |axes: &[usize]| axes.iter().map(|&a| fitted[a][width]).collect();
    set(format!("l{xy}.weight"), weights(&[0, 1]), &[2, width])?;
    set(format!("l{xy}.bias"), biases(&[0, 1]), &[2])?;
    set(format!("l{z}.weight"), weights(&[2]), &[1, width])?;
    set(format!("l{z}.bias"), biases(&[2]), &[1])?;
    drop(vars);
    c(net.save(&varmap, out))?;
    Ok(HeadReport { pairs: n, bias: [b0, b1], rms: [r0, r1] })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::inspect::arch_by_name;
    use candle_nn::VarMap;

    fn noise(len: usize, seed: &mut u64) -> Vec<f32> {
        (0..len)
            .map(|_| {
                *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((*seed >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
            })
            .collect()
    }

    /// Targets that are exactly linear in the hidden activations are
    /// recovered (to the ridge), with nothing but the two heads changed.
    #[test]
    fn recovers_a_linear_readout_and_keeps_the_trunk() {
        let arch = arch_by_name("vipe-pose").unwrap();
        let dir = tempfile::tempdir().unwrap();
        let varmap = VarMap::new();
        let net = FloatNet::new(arch, &varmap, 3, &Device::Cpu).unwrap();
        let ck = dir.path().join("net.safetensors");
        net.save(&varmap, &ck).unwrap();
        let (_, hidden) = head(arch, XY_OUTPUT).unwrap();
        let s = arch.shape(0);
        let width = arch.shape(hidden).c;
        let mut seed = 9;
        let readout: Vec<f32> = noise(3 * width, &mut seed).iter().map(|v| v * 0.05).collect();
        let offsets = [0.2f32, -0.1, 0.3];
        let mut batches = Vec::new();
        for _ in 0..40 {
            let x = Tensor::from_vec(noise(8 * s.c * s.h * s.w, &mut seed), (8, s.c, s.h, s.w), &Device::Cpu).unwrap();
            let acts = net.forward(&x, false).unwrap();
            let h = acts.tensors[usize::from(hidden)].flatten_from(1).unwrap().to_vec2::<f32>().unwrap();
            let truth: Vec<[f32; 3]> = h
                .iter()
                .map(|row| {
                    [0, 1, 2]
                        .map(|a| offsets[a] + row.iter().zip(&readout[a * width..]).map(|(h, w)| h * w).sum::<f32>())
                })
                .collect();
            batches.push((x, truth));
        }
        let out = dir.path().join("refit.safetensors");
        let report = refit(arch, &ck, batches.clone().into_iter().map(Ok), &out).unwrap();
        assert_eq!(report.pairs, 320);
        for a in 0..3 {
            assert!(report.rms[1][a] < 1e-3 * report.rms[0][a].max(1e-3), "{report:?}");
            assert!(report.bias[1][a].abs() < 1e-4, "{report:?}");
        }
        // The written network predicts the targets.
        let (fitted, _) = FloatNet::load(arch, &out, &Device::Cpu).unwrap();
        let (x, truth) = &batches[0];
        let acts = fitted.forward(x, false).unwrap();
        let xy = acts.tensors[usize::from(arch.outputs()[XY_OUTPUT])].flatten_from(1).unwrap().to_vec2::<f32>();
        let z = acts.tensors[usize::from(arch.outputs()[Z_OUTPUT])].flatten_from(1).unwrap().to_vec2::<f32>();
        for (k, t) in truth.iter().enumerate() {
            let p = [xy.as_ref().unwrap()[k][0], xy.as_ref().unwrap()[k][1], z.as_ref().unwrap()[k][0]];
            for a in 0..3 {
                assert!((p[a] - t[a]).abs() < 1e-3, "pair {k} axis {a}: {} vs {}", p[a], t[a]);
            }
        }
        // Only the heads' variables differ.
        let (xy_layer, _) = head(arch, XY_OUTPUT).unwrap();
        let (z_layer, _) = head(arch, Z_OUTPUT).unwrap();
        let heads = [xy_layer, z_layer].map(|i| format!("l{i}."));
        let (a, b) = (
            candle_core::safetensors::load(&ck, &Device::Cpu).unwrap(),
            candle_core::safetensors::load(&out, &Device::Cpu).unwrap(),
        );
        for (name, t) in &a {
            let same = t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
                == b[name].flatten_all().unwrap().to_vec1::<f32>().unwrap();
            assert_eq!(same, !heads.iter().any(|h| name.starts_with(h.as_str())), "{name}");
        }
    }

    #[test]
    fn refuses_too_few_pairs_and_other_networks() {
        let arch = arch_by_name("vipe-pose").unwrap();
        let dir = tempfile::tempdir().unwrap();
        let varmap = VarMap::new();
        FloatNet::new(arch, &varmap, 3, &Device::Cpu)
            .unwrap()
            .save(&varmap, &dir.path().join("n.safetensors"))
            .unwrap();
        let s = arch.shape(0);
        let x = Tensor::zeros((2, s.c, s.h, s.w), candle_core::DType::F32, &Device::Cpu).unwrap();
        let out = dir.path().join("o.safetensors");
        let err = refit(arch, &dir.path().join("n.safetensors"), [Ok((x, vec![[0.0; 3]; 2]))], &out).unwrap_err();
        assert!(err.contains("cannot fit"), "{err}");
        assert!(!out.exists());
        let fusion = arch_by_name("vipe-fusion").unwrap();
        let err = refit(fusion, &dir.path().join("n.safetensors"), std::iter::empty(), &out).unwrap_err();
        assert!(err.contains("output"), "{err}");
    }
}
