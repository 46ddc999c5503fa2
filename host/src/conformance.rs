//! The conformance runner: int8 kernel cases in the shared JSON format
//! (`shared/conformance/README.md`) run through the core's reference
//! kernels and compared element by element.
//!
//! A case file is `{"case", "family", "config": {...}, "arrays": {name:
//! {"dtype", "data"}}}`. Anything malformed (missing keys, values out of
//! range, lengths that disagree) makes that case fail with a message; the
//! runner itself never panics on a case file.

use std::fmt;
use std::path::Path;

use orbpose_core::kernels::reference::{
    self as k, AddParams, ConvParams, ConvWeights, FullyConnectedParams, MulParams, Padding4, PoolParams,
};
use orbpose_core::kernels::{ConvKernel, Geometry};
use orbpose_core::quant::Requantization;
use orbpose_core::{Activation, KernelError, Requant, Shape, Tensor, TensorMut};
use serde_json::{Map, Value};

/// The families this runner knows.
pub const FAMILIES: &[&str] = &[
    "conv_s8",
    "depthwise_conv_s8",
    "transpose_conv_s8",
    "reverse_transpose_conv_s8",
    "fully_connected_s8",
    "avgpool_s8",
    "maxpool_s8",
    "add_s8",
    "mul_s8",
    "pad_s8",
];

/// How one case went.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    /// The kernel ran; `differing` of `total` outputs differ from the
    /// expected ones (the case passes when none do).
    Compared {
        /// Outputs that differ.
        differing: usize,
        /// Outputs compared.
        total: usize,
    },
    /// The case could not be run: unknown family, malformed file, or a
    /// kernel that rejected the parameters.
    Error(String),
}

/// The result of one case file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CaseReport {
    /// The file's stem (unique within a folder).
    pub name: String,
    /// The case's family, or `?` when the file has none.
    pub family: String,
    /// What happened.
    pub outcome: Outcome,
}

impl CaseReport {
    /// Whether every output matched.
    #[must_use]
    pub fn passed(&self) -> bool {
        matches!(self.outcome, Outcome::Compared { differing: 0, .. })
    }
}

impl fmt::Display for CaseReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let verdict = if self.passed() { "PASS" } else { "FAIL" };
        match &self.outcome {
            Outcome::Compared { differing, total } => {
                write!(f, "{verdict} {} [{}]: {differing} of {total} outputs differ", self.name, self.family)
            }
            Outcome::Error(e) => write!(f, "{verdict} {} [{}]: {e}", self.name, self.family),
        }
    }
}

/// Runs every `*.json` file directly in `dir`, in file-name order.
pub fn run_dir(dir: &Path) -> Result<Vec<CaseReport>> {
    let entries = std::fs::read_dir(dir).map_err(|e| format!("cannot read {}: {e}", dir.display()))?;
    let mut paths = Vec::new();
    for entry in entries {
        let path = entry.map_err(|e| format!("cannot read {}: {e}", dir.display()))?.path();
        if path.is_file() && path.extension().is_some_and(|x| x == "json") {
            paths.push(path);
        }
    }
    if paths.is_empty() {
        return Err(format!("no case files (*.json) in {}", dir.display()));
    }
    paths.sort();
    Ok(paths.iter().map(|p| run_file(p)).collect())
}

/// Runs one case file.
#[must_use]
pub fn run_file(path: &Path) -> CaseReport {
    let name = path.file_stem().map_or_else(|| path.display().to_string(), |s| s.to_string_lossy().into_owned());
    let parsed = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read file: {e}"))
        .and_then(|text| serde_json::from_str::<Value>(&text).map_err(|e| format!("not JSON: {e}")));
    match parsed {
        Ok(value) => run_case(name, &value),
        Err(e) => CaseReport { name, family: "?".into(), outcome: Outcome::Error(e) },
    }
}

/// Runs one parsed case.
#[must_use]
pub fn run_case(name: String, value: &Value) -> CaseReport {
    let family = value.get("family").and_then(Value::as_str).unwrap_or("?").to_owned();
    let outcome = match Case::parse(value).and_then(|case| case.run(&family)) {
        Ok((got, expected)) => compare(&got, &expected),
        Err(e) => Outcome::Error(e),
    };
    CaseReport { name, family, outcome }
}

fn compare(got: &[i8], expected: &[i8]) -> Outcome {
    if got.len() != expected.len() {
        return Outcome::Error(format!("produced {} outputs, expected {}", got.len(), expected.len()));
    }
    let differing = got.iter().zip(expected).filter(|(a, b)| a != b).count();
    Outcome::Compared { differing, total: expected.len() }
}

type Result<T> = std::result::Result<T, String>;

fn kernel(e: KernelError) -> String {
    format!("kernel rejected the case: {e}")
}

/// A case's `config` and `arrays`, with typed accessors.
struct Case<'a> {
    config: &'a Map<String, Value>,
    arrays: &'a Map<String, Value>,
}

impl<'a> Case<'a> {
    fn parse(value: &'a Value) -> Result<Self> {
        let object =
            |key: &str| value.get(key).and_then(Value::as_object).ok_or_else(|| format!("missing object `{key}`"));
        Ok(Self { config: object("config")?, arrays: object("arrays")? })
    }

    fn int(&self, key: &str) -> Result<i64> {
        let v = self.config.get(key).ok_or_else(|| format!("missing config `{key}`"))?;
        v.as_i64().ok_or_else(|| format!("config `{key}` is not an integer"))
    }

    fn int_or(&self, key: &str, default: i64) -> Result<i64> {
        if self.config.contains_key(key) { self.int(key) } else { Ok(default) }
    }

    fn i32(&self, key: &str) -> Result<i32> {
        i32::try_from(self.int(key)?).map_err(|_| format!("config `{key}` does not fit i32"))
    }

    fn usize(&self, key: &str) -> Result<usize> {
        usize::try_from(self.int(key)?).map_err(|_| format!("config `{key}` is negative"))
    }

    fn activation(&self, min: &str, max: &str) -> Result<Activation> {
        Activation::new(self.i32(min)?, self.i32(max)?).map_err(kernel)
    }

    /// The first of `keys` present in `arrays`, as values of type `T`.
    fn array<T: TryFrom<i64>>(&self, keys: &[&str], dtype: &str) -> Result<Option<Vec<T>>> {
        let Some((key, array)) = keys.iter().find_map(|k| self.arrays.get(*k).map(|a| (*k, a))) else {
            return Ok(None);
        };
        let found = array.get("dtype").and_then(Value::as_str);
        if found != Some(dtype) {
            return Err(format!("array `{key}` has dtype {found:?}, expected {dtype}"));
        }
        let data = array.get("data").and_then(Value::as_array).ok_or_else(|| format!("array `{key}` has no data"))?;
        data.iter()
            .map(|v| {
                v.as_i64().and_then(|x| T::try_from(x).ok()).ok_or_else(|| format!("array `{key}`: {v} is not {dtype}"))
            })
            .collect::<Result<Vec<T>>>()
            .map(Some)
    }

    fn required<T: TryFrom<i64>>(&self, keys: &[&str], dtype: &str) -> Result<Vec<T>> {
        self.array(keys, dtype)?.ok_or_else(|| format!("missing array `{}`", keys.join("` or `")))
    }

    fn run(&self, family: &str) -> Result<(Vec<i8>, Vec<i8>)> {
        match family {
            "conv_s8" | "depthwise_conv_s8" | "transpose_conv_s8" | "reverse_transpose_conv_s8" => self.conv(family),
            "fully_connected_s8" => self.fully_connected(),
            "avgpool_s8" | "maxpool_s8" => self.pool(family),
            "add_s8" | "mul_s8" => self.elementwise(family),
            "pad_s8" => self.pad(),
            other => Err(format!("unknown family `{other}` (known: {})", FAMILIES.join(", "))),
        }
    }

    fn conv(&self, family: &str) -> Result<(Vec<i8>, Vec<i8>)> {
        let (batches, in_ch, out_ch) = (self.usize("input_batches")?, self.usize("in_ch")?, self.usize("out_ch")?);
        let input_shape = Shape::new(batches, self.usize("input_h")?, self.usize("input_w")?, in_ch);
        let output_shape = Shape::new(batches, self.usize("output_h")?, self.usize("output_w")?, out_ch);
        let (fy, fx) = (self.usize("filter_y")?, self.usize("filter_x")?);
        let depthwise = family == "depthwise_conv_s8";
        let filter_shape = if depthwise { Shape::new(1, fy, fx, out_ch) } else { Shape::new(out_ch, fy, fx, in_ch) };
        let geometry = Geometry {
            stride_h: self.usize("stride_y")?,
            stride_w: self.usize("stride_x")?,
            pad_h: self.usize("pad_y")?,
            pad_w: self.usize("pad_x")?,
            dilation_h: usize::try_from(self.int_or("dilation_y", 1)?).map_err(|e| e.to_string())?,
            dilation_w: usize::try_from(self.int_or("dilation_x", 1)?).map_err(|e| e.to_string())?,
        };
        if depthwise && self.config.contains_key("ch_mult") && self.usize("ch_mult")? * in_ch != out_ch {
            return Err("ch_mult * in_ch != out_ch".into());
        }
        let params = ConvParams {
            geometry,
            input_offset: self.i32("input_offset")?,
            output_offset: self.i32("output_offset")?,
            activation: self.activation("out_activation_min", "out_activation_max")?,
        };
        let input: Vec<i8> = self.required(&["input"], "i8")?;
        let filter: Vec<i8> = self.required(&["weights"], "i8")?;
        let bias: Option<Vec<i32>> = self.array(&["biases", "bias"], "i32")?;
        let multipliers: Vec<i32> = self.required(&["output_mult"], "i32")?;
        let shifts: Vec<i32> = self.required(&["output_shift"], "i32")?;
        let expected: Vec<i8> = self.required(&["output_ref", "output"], "i8")?;

        let weights = ConvWeights {
            filter: Tensor::new(filter_shape, &filter).map_err(kernel)?,
            bias: bias.as_deref(),
            requant: Requantization::PerChannel { multipliers: &multipliers, shifts: &shifts },
        };
        let input = Tensor::new(input_shape, &input).map_err(kernel)?;
        let mut out = vec![0i8; output_shape.elements().map_err(kernel)?];
        let output = TensorMut::new(output_shape, &mut out).map_err(kernel)?;
        let run = match family {
            "depthwise_conv_s8" => k::depthwise_conv2d,
            "conv_s8" => k::conv2d,
            _ => k::transpose_conv2d,
        };
        run(input, &weights, &params, output).map_err(kernel)?;
        // The kernels the executor runs must give the reference's bytes.
        let optimized: Option<ConvKernel> = match family {
            "conv_s8" => Some(orbpose_core::kernels::optimized::conv2d),
            "transpose_conv_s8" => Some(orbpose_core::kernels::optimized::transpose_conv2d),
            _ => None,
        };
        if let Some(optimized) = optimized {
            let mut bytes = vec![0i8; out.len()];
            optimized(input, &weights, &params, TensorMut::new(output_shape, &mut bytes).map_err(kernel)?)
                .map_err(kernel)?;
            if bytes != out {
                return Err(format!("the optimised {family} kernel's output differs from the reference kernel's"));
            }
        }
        Ok((out, expected))
    }

    fn fully_connected(&self) -> Result<(Vec<i8>, Vec<i8>)> {
        let batches = self.usize("input_batches")?;
        let (depth, out_ch) = (self.usize("accumulation_depth")?, self.usize("out_ch")?);
        let params = FullyConnectedParams {
            input_offset: self.i32("input_offset")?,
            filter_offset: i32::try_from(self.int_or("filter_offset", 0)?).map_err(|e| e.to_string())?,
            output_offset: self.i32("output_offset")?,
            activation: self.activation("out_activation_min", "out_activation_max")?,
        };
        let input: Vec<i8> = self.required(&["input"], "i8")?;
        let filter: Vec<i8> = self.required(&["weights"], "i8")?;
        let bias: Option<Vec<i32>> = self.array(&["biases", "bias"], "i32")?;
        let multipliers: Option<Vec<i32>> = self.array(&["output_multiplier"], "i32")?;
        let shifts: Option<Vec<i32>> = self.array(&["output_shift"], "i32")?;
        let expected: Vec<i8> = self.required(&["output_ref", "output"], "i8")?;
        let requant = match (&multipliers, &shifts) {
            (Some(m), Some(s)) => Requantization::PerChannel { multipliers: m, shifts: s },
            (None, None) => {
                let r = Requant::new(self.i32("output_multiplier")?, self.i32("output_shift")?).map_err(kernel)?;
                Requantization::PerTensor(r)
            }
            _ => return Err("per-channel output_multiplier and output_shift must come together".into()),
        };
        let weights = ConvWeights {
            filter: Tensor::new(Shape::new(out_ch, 1, 1, depth), &filter).map_err(kernel)?,
            bias: bias.as_deref(),
            requant,
        };
        let input = Tensor::new(Shape::new(batches, 1, 1, depth), &input).map_err(kernel)?;
        let output_shape = Shape::new(batches, 1, 1, out_ch);
        let mut out = vec![0i8; output_shape.elements().map_err(kernel)?];
        k::fully_connected(input, &weights, &params, TensorMut::new(output_shape, &mut out).map_err(kernel)?)
            .map_err(kernel)?;
        Ok((out, expected))
    }

    fn pool(&self, family: &str) -> Result<(Vec<i8>, Vec<i8>)> {
        let (batches, channels) = (self.usize("batch_size")?, self.usize("input_c")?);
        let input_shape = Shape::new(batches, self.usize("input_h")?, self.usize("input_w")?, channels);
        let output_shape = Shape::new(batches, self.usize("output_h")?, self.usize("output_w")?, channels);
        if self.config.contains_key("output_c") && self.usize("output_c")? != channels {
            return Err("output_c != input_c".into());
        }
        let params = PoolParams {
            window_h: self.usize("filter_h")?,
            window_w: self.usize("filter_w")?,
            stride_h: self.usize("stride_h")?,
            stride_w: self.usize("stride_w")?,
            pad_h: self.usize("padding_h")?,
            pad_w: self.usize("padding_w")?,
            activation: self.activation("activation_min", "activation_max")?,
        };
        let input: Vec<i8> = self.required(&["input_tensor", "input"], "i8")?;
        let expected: Vec<i8> = self.required(&["output", "output_ref"], "i8")?;
        let input = Tensor::new(input_shape, &input).map_err(kernel)?;
        let mut out = vec![0i8; output_shape.elements().map_err(kernel)?];
        let output = TensorMut::new(output_shape, &mut out).map_err(kernel)?;
        let run = if family == "maxpool_s8" { k::max_pool } else { k::avg_pool };
        run(input, &params, output).map_err(kernel)?;
        Ok((out, expected))
    }

    fn elementwise(&self, family: &str) -> Result<(Vec<i8>, Vec<i8>)> {
        let a: Vec<i8> = self.required(&["input1"], "i8")?;
        let b: Vec<i8> = self.required(&["input2"], "i8")?;
        let expected: Vec<i8> = self.required(&["output_ref", "output"], "i8")?;
        let requant =
            |m: &str, s: &str| -> Result<Requant> { Requant::new(self.i32(m)?, self.i32(s)?).map_err(kernel) };
        let activation = self.activation("out_activation_min", "out_activation_max")?;
        let mut out = vec![0i8; a.len()];
        if family == "add_s8" {
            let params = AddParams {
                input1_offset: self.i32("input1_offset")?,
                input1: requant("input1_mult", "input1_shift")?,
                input2_offset: self.i32("input2_offset")?,
                input2: requant("input2_mult", "input2_shift")?,
                left_shift: u32::try_from(self.int("left_shift")?).map_err(|e| e.to_string())?,
                output: requant("output_mult", "output_shift")?,
                output_offset: self.i32("output_offset")?,
                activation,
            };
            k::add(&a, &b, &params, &mut out).map_err(kernel)?;
        } else {
            let params = MulParams {
                input1_offset: self.i32("input1_offset")?,
                input2_offset: self.i32("input2_offset")?,
                output: requant("output_mult", "output_shift")?,
                output_offset: self.i32("output_offset")?,
                activation,
            };
            k::mul(&a, &b, &params, &mut out).map_err(kernel)?;
        }
        Ok((out, expected))
    }

    fn pad(&self) -> Result<(Vec<i8>, Vec<i8>)> {
        let dims = ["n", "h", "w", "c"];
        let get = |prefix: &str| -> Result<[usize; 4]> {
            let mut v = [0usize; 4];
            for (slot, d) in v.iter_mut().zip(dims) {
                *slot = self.usize(&format!("{prefix}{d}"))?;
            }
            Ok(v)
        };
        let (ins, before, after) = (get("input_")?, get("pre_pad_")?, get("post_pad_")?);
        let value = i8::try_from(self.int("pad_value")?).map_err(|e| e.to_string())?;
        let mut outs = [0usize; 4];
        for (o, ((i, b), a)) in outs.iter_mut().zip(ins.iter().zip(&before).zip(&after)) {
            *o = i + b + a;
        }
        let input: Vec<i8> = self.required(&["input_tensor", "input"], "i8")?;
        let expected: Vec<i8> = self.required(&["output", "output_ref"], "i8")?;
        let input = Tensor::new(Shape::new(ins[0], ins[1], ins[2], ins[3]), &input).map_err(kernel)?;
        let output_shape = Shape::new(outs[0], outs[1], outs[2], outs[3]);
        let mut out = vec![0i8; output_shape.elements().map_err(kernel)?];
        k::pad(input, &Padding4 { before, after }, value, TensorMut::new(output_shape, &mut out).map_err(kernel)?)
            .map_err(kernel)?;
        Ok((out, expected))
    }
}
