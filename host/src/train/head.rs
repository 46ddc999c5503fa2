//! Re-centring of a VIPE pose network's position heads (the XY and Z
//! fully connected layers over the shared hidden layer) on training pairs:
//! each head's bias moved by the mean error it makes on them, every other
//! weight kept.
//!
//! The position terms are well under 1 % of the pose loss (the
//! orientation cross-entropy drives the shared trunk), and the shipped
//! checkpoints showed it: run as at inference, the mean of epochs 30–33
//! under-estimated depth by 19 mm on average over 4,096 of its own
//! training pairs (22 mm on the test split), and single epochs' mean depth
//! error on the test split ranged from −45 to +25 mm. The heads are linear,
//! so moving their biases by that mean is the least-squares fit of the
//! biases with everything else fixed. A full least-squares refit of the
//! heads' weights as well was tried and left out: it took little more off
//! the training error (z rms 39.0 → 37.6 mm against 37.9 for the biases
//! alone) and made the int8 network 11 % worse than float on the 64-pair
//! render, against 10 % allowed.

use std::path::Path;

use candle_core::{Device, Tensor};
use candle_nn::VarMap;
use orbpose_core::model::vipe::{XY_OUTPUT, Z_OUTPUT};
use orbpose_core::model::{Arch, Fused, Op};

use super::{Result, c};
use crate::float::FloatNet;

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

/// The fully connected head layer that writes output `o` of `arch`.
fn head(arch: &Arch, o: usize) -> Result<usize> {
    let t = *arch.outputs().get(o).ok_or_else(|| format!("the description has no output {o}"))?;
    let (i, l) = arch
        .layers()
        .iter()
        .enumerate()
        .find(|(_, l)| l.output == t)
        .ok_or_else(|| format!("no layer writes output {o}"))?;
    match l.op {
        Op::FullyConnected { fused: Fused::None } => Ok(i),
        _ => Err(format!("output {o} is not a linear fully connected layer")),
    }
}

/// Re-centres the XY and Z heads of the pose network `arch` in
/// `checkpoint` on `batches` (network input `[n, 3, h, w]` and the
/// regression targets of each pair, as in training: `[x / xy_m, y / xy_m,
/// (z − z_offset_m) / z_m]`), running the network as at inference, and
/// writes it to `out`. `batches` is called twice: to fit, and to measure
/// the re-centred network on the same pairs.
pub fn refit<I>(arch: &Arch, checkpoint: &Path, batches: impl Fn() -> I, out: &Path) -> Result<HeadReport>
where
    I: IntoIterator<Item = Result<(Tensor, Vec<[f32; 3]>)>>,
{
    // A description without the two heads is refused before the
    // checkpoint is read (whatever network it holds).
    let _ = (head(arch, XY_OUTPUT)?, head(arch, Z_OUTPUT)?);
    let (net, varmap) = c(FloatNet::load(arch, checkpoint, &Device::Cpu))?;
    refit_net(arch, &net, &varmap, batches, out)
}

/// Each pair's error (prediction − truth) of the three regression targets,
/// the network run as at inference.
fn errors<I>(arch: &Arch, net: &FloatNet, batches: I) -> Result<Vec<[f64; 3]>>
where
    I: IntoIterator<Item = Result<(Tensor, Vec<[f32; 3]>)>>,
{
    let mut errors: Vec<[f64; 3]> = Vec::new();
    for batch in batches {
        let (x, truth) = batch?;
        let acts = c(net.forward(&x, false))?;
        let rows =
            |o: usize| c(acts.tensors[usize::from(arch.outputs()[o])].flatten_all().and_then(|t| t.to_vec1::<f32>()));
        let (pxy, pz) = (rows(XY_OUTPUT)?, rows(Z_OUTPUT)?);
        if pz.len() != truth.len() {
            return Err(format!("a batch of {} pairs has {} targets", pz.len(), truth.len()));
        }
        for (k, t) in truth.iter().enumerate() {
            let p = [pxy[2 * k], pxy[2 * k + 1], pz[k]];
            errors.push([0, 1, 2].map(|a| f64::from(p[a]) - f64::from(t[a])));
        }
    }
    if errors.is_empty() {
        return Err("no pairs to fit the heads on".into());
    }
    Ok(errors)
}

/// The mean and the root-mean-square of `errors`, per target.
fn moments(errors: &[[f64; 3]]) -> ([f64; 3], [f64; 3]) {
    let n = errors.len() as f64;
    let mut mean = [0.0; 3];
    let mut square = [0.0; 3];
    for e in errors {
        for a in 0..3 {
            mean[a] += e[a] / n;
            square[a] += e[a] * e[a] / n;
        }
    }
    (mean, square.map(f64::sqrt))
}

/// [`refit`] on a network already loaded (`net` and its `varmap`, which
/// the new biases are written into), e.g. one whose batch norms
/// [`FloatNet::precise_batch_norm`] has just measured.
///
/// # Errors
/// As [`refit`].
pub fn refit_net<I>(
    arch: &Arch,
    net: &FloatNet,
    varmap: &VarMap,
    batches: impl Fn() -> I,
    out: &Path,
) -> Result<HeadReport>
where
    I: IntoIterator<Item = Result<(Tensor, Vec<[f32; 3]>)>>,
{
    let device = Device::Cpu;
    let (xy, z) = (head(arch, XY_OUTPUT)?, head(arch, Z_OUTPUT)?);
    let before = errors(arch, net, batches())?;
    let (bias, rms) = moments(&before);

    let vars = varmap.data().lock().map_err(|_| "var map poisoned".to_string())?;
    for (layer, axes) in [(xy, &[0usize, 1][..]), (z, &[2][..])] {
        let name = format!("l{layer}.bias");
        let slot = vars.get(&name).ok_or_else(|| format!("no variable `{name}`"))?;
        let old = c(slot.as_tensor().to_vec1::<f32>())?;
        if old.len() != axes.len() {
            return Err(format!("`{name}` has {} values, not {}", old.len(), axes.len()));
        }
        let new: Vec<f32> = old.iter().zip(axes).map(|(&b, &a)| (f64::from(b) - bias[a]) as f32).collect();
        c(slot.set(&c(Tensor::from_vec(new, old.len(), &device))?))?;
    }
    drop(vars);
    // Measured again with the new biases (the variables the network reads),
    // not derived from the first pass.
    let after = errors(arch, net, batches())?;
    if after.len() != before.len() {
        return Err(format!("the second pass over the pairs gave {} pairs, the first {}", after.len(), before.len()));
    }
    let (bias_after, rms_after) = moments(&after);
    c(net.save(varmap, out))?;
    Ok(HeadReport { pairs: before.len(), bias: [bias, bias_after], rms: [rms, rms_after] })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::inspect::arch_by_name;

    fn noise(len: usize, seed: &mut u64) -> Vec<f32> {
        (0..len)
            .map(|_| {
                *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((*seed >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
            })
            .collect()
    }

    /// Targets that are the network's own predictions moved by a constant
    /// come out exactly, with nothing but the two heads' biases changed.
    #[test]
    fn removes_a_constant_offset_and_keeps_the_rest() {
        let arch = arch_by_name("vipe-pose").unwrap();
        let dir = tempfile::tempdir().unwrap();
        let varmap = VarMap::new();
        let net = FloatNet::new(arch, &varmap, 3, &Device::Cpu).unwrap();
        let ck = dir.path().join("net.safetensors");
        net.save(&varmap, &ck).unwrap();
        let s = arch.shape(0);
        let offsets = [0.2f32, -0.1, 0.3];
        let predict = |net: &FloatNet, x: &Tensor| -> Vec<[f32; 3]> {
            let acts = net.forward(x, false).unwrap();
            let get = |o: usize| acts.tensors[usize::from(arch.outputs()[o])].flatten_from(1).unwrap();
            let (xy, z) = (get(XY_OUTPUT).to_vec2::<f32>().unwrap(), get(Z_OUTPUT).to_vec2::<f32>().unwrap());
            xy.iter().zip(&z).map(|(xy, z)| [xy[0], xy[1], z[0]]).collect()
        };
        let mut seed = 9;
        let mut batches = Vec::new();
        for _ in 0..6 {
            let x = Tensor::from_vec(noise(4 * s.c * s.h * s.w, &mut seed), (4, s.c, s.h, s.w), &Device::Cpu).unwrap();
            let truth: Vec<[f32; 3]> = predict(&net, &x).iter().map(|p| [0, 1, 2].map(|a| p[a] - offsets[a])).collect();
            batches.push((x, truth));
        }
        let out = dir.path().join("refit.safetensors");
        let report = refit(arch, &ck, || batches.clone().into_iter().map(Ok), &out).unwrap();
        assert_eq!(report.pairs, 24);
        for (a, &offset) in offsets.iter().enumerate() {
            let (bias, after) = (report.bias[0][a], report.bias[1][a]);
            assert!((bias - f64::from(offset)).abs() < 1e-5, "{report:?}");
            assert!((report.rms[0][a] - f64::from(offset).abs()).abs() < 1e-5, "{report:?}");
            assert!(after.abs() < 1e-5 && report.rms[1][a] < 1e-5, "{report:?}");
        }
        let (fitted, _) = FloatNet::load(arch, &out, &Device::Cpu).unwrap();
        for (x, truth) in &batches {
            for (p, t) in predict(&fitted, x).iter().zip(truth) {
                for a in 0..3 {
                    assert!((p[a] - t[a]).abs() < 1e-5, "{} vs {}", p[a], t[a]);
                }
            }
        }
        let heads = [head(arch, XY_OUTPUT).unwrap(), head(arch, Z_OUTPUT).unwrap()].map(|i| format!("l{i}.bias"));
        let (a, b) = (
            candle_core::safetensors::load(&ck, &Device::Cpu).unwrap(),
            candle_core::safetensors::load(&out, &Device::Cpu).unwrap(),
        );
        assert_eq!(a.len(), b.len());
        for (name, t) in &a {
            let same = t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
                == b[name].flatten_all().unwrap().to_vec1::<f32>().unwrap();
            assert_eq!(same, !heads.contains(name), "{name}");
        }
    }

    #[test]
    fn refuses_no_pairs_and_other_networks() {
        let arch = arch_by_name("vipe-pose").unwrap();
        let dir = tempfile::tempdir().unwrap();
        let varmap = VarMap::new();
        let ck = dir.path().join("n.safetensors");
        FloatNet::new(arch, &varmap, 3, &Device::Cpu).unwrap().save(&varmap, &ck).unwrap();
        let out = dir.path().join("o.safetensors");
        let err = refit(arch, &ck, std::iter::empty, &out).unwrap_err();
        assert!(err.contains("no pairs"), "{err}");
        let s = arch.shape(0);
        let x = Tensor::zeros((2, s.c, s.h, s.w), candle_core::DType::F32, &Device::Cpu).unwrap();
        let err = refit(arch, &ck, || [Ok((x.clone(), vec![[0.0; 3]; 3]))], &out).unwrap_err();
        assert!(err.contains("targets"), "{err}");
        assert!(!out.exists());
        let fusion = arch_by_name("vipe-fusion").unwrap();
        let err = refit(fusion, &ck, std::iter::empty, &out).unwrap_err();
        assert!(err.contains("output"), "{err}");
    }
}
