//! The weights blob: a blob written for a description validates and runs;
//! truncating, extending or flipping any single bit of it makes validation
//! fail; a blob for another description is refused.

mod common;

use common::Data;
use orbpose_core::kernels::reference::Lut;
use orbpose_core::kernels::reference::activation::LutQuant;
use orbpose_core::model::blob::{self, DType, EntrySpec, ModelError, Role};
use orbpose_core::model::testnet::TEST_NET as TINY;
use orbpose_core::model::{Arch, Fused, Op, Plan, ValidatedModel};

/// Gives the outputs of pools and resizes their input's quantisation, as
/// the validator requires.
fn keep_quant<T: Copy>(v: &mut [T]) {
    for l in TINY.layers() {
        if matches!(l.op, Op::MaxPool { .. } | Op::ResizeBilinear { .. }) {
            v[usize::from(l.output)] = v[usize::from(l.inputs()[0])];
        }
    }
}

/// Fills every entry with valid, seeded values.
fn fill(seed: u64) -> impl FnMut(&EntrySpec, &mut [u8]) -> Result<(), ModelError> {
    let mut d = Data::new(seed);
    let lut = Lut::sigmoid(&LutQuant {
        input_scale: 0.05,
        input_zero_point: 0,
        output_scale: 1.0 / 256.0,
        output_zero_point: -128,
    })
    .expect("valid table");
    move |spec, bytes| {
        let n = spec.count as usize;
        let ints: Vec<i32> = match (spec.role, spec.dtype) {
            (Role::Scales, DType::F32) => {
                let mut scales: Vec<f32> = (0..n).map(|_| 0.02f32 + d.range(0, 10) as f32 * 0.01).collect();
                keep_quant(&mut scales);
                bytes.copy_from_slice(&scales.iter().flat_map(|s| s.to_le_bytes()).collect::<Vec<u8>>());
                return Ok(());
            }
            (Role::ZeroPoints, _) => {
                let mut zero_points: Vec<i32> = (0..n).map(|_| d.range(-10, 10) as i32).collect();
                keep_quant(&mut zero_points);
                zero_points
            }
            (Role::Weights, _) | (Role::Table, _) => {
                let v: Vec<u8> = if spec.role == Role::Table {
                    lut.table().iter().cycle().take(n).map(|&x| x as u8).collect()
                } else {
                    (0..n).map(|_| d.range(-127, 127) as i8 as u8).collect()
                };
                bytes.copy_from_slice(&v);
                return Ok(());
            }
            (Role::Bias, _) => (0..n).map(|_| d.range(-500, 500) as i32).collect(),
            (Role::Multiplier, _) => (0..n).map(|_| d.range(1 << 30, i32::MAX as i64) as i32).collect(),
            (Role::Shift, _) => (0..n).map(|_| d.range(-9, -7) as i32).collect(),
            (Role::Params, _) => match TINY.layer(usize::from(spec.layer)).op {
                // bias, conv (m, s), conv zero point, scale (m, s), gate zero point
                Op::Eca { .. } => vec![3, 1 << 30, -8, 0, 1 << 30, -7, -128, 0],
                // input1 (m, s), input2 (m, s), left shift, output (m, s)
                Op::Add { .. } => vec![1 << 30, 0, 1 << 30, 0, 20, 1 << 30, -20, 0],
                // squeeze, excite and spatial (bias, m, s) per channel, then
                // the zero points, products and sum (blob::SCSE_SCALARS)
                Op::Scse { reduction } => {
                    let c = TINY.shape(TINY.layer(usize::from(spec.layer)).output).c;
                    let mut v = Vec::new();
                    for channels in [c / usize::from(reduction), c, 1] {
                        v.extend(std::iter::repeat_n(d.range(-50, 50) as i32, channels));
                        v.extend(std::iter::repeat_n(1 << 30, channels));
                        v.extend(std::iter::repeat_n(-8, channels));
                    }
                    v.extend([0, 0, -128, 1 << 30, -7, 0, 0, -128, 1 << 30, -7, 0]);
                    v.extend([1 << 30, 0, 1 << 30, 0, 20, 1 << 30, -20, 0, 0]);
                    v
                }
                // latent requantisation (m, s), then neighbour indices (0:
                // always inside the input)
                Op::ImplicitQuery { .. } => [1 << 30, 0].into_iter().chain(std::iter::repeat_n(0, n - 2)).collect(),
                // identity (m, s) per concatenated input
                _ => (0..n).map(|i| if i % 2 == 0 { 1 << 30 } else { 1 }).collect(),
            },
            _ => return Err(ModelError::Table),
        };
        bytes.copy_from_slice(&ints.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>());
        Ok(())
    }
}

/// A 16-aligned copy of `bytes` (validation reads int32 entries in place).
fn aligned(bytes: &[u8]) -> Vec<u128> {
    let mut words = vec![0u128; bytes.len().div_ceil(16)];
    bytemuck::cast_slice_mut::<u128, u8>(&mut words)[..bytes.len()].copy_from_slice(bytes);
    words
}

/// The test network's blob of [`fill`]`(seed)`.
fn write(seed: u64) -> Vec<u8> {
    write_edited(seed, |_, _| {})
}

/// The test network's blob of [`fill`]`(seed)` with `edit` applied to each
/// entry's bytes after filling, CRCs computed over the edited bytes.
fn write_edited(seed: u64, mut edit: impl FnMut(&EntrySpec, &mut [u8])) -> Vec<u8> {
    let mut inner = fill(seed);
    let mut out = vec![0u8; blob::blob_len(&TINY)];
    blob::write_blob(
        &TINY,
        |spec, bytes| {
            inner(spec, bytes)?;
            edit(spec, bytes);
            Ok(())
        },
        &mut out,
    )
    .expect("write blob");
    out
}

fn validate(arch: &Arch, bytes: &[u8]) -> Result<Vec<i8>, ModelError> {
    let words = aligned(bytes);
    let blob = &bytemuck::cast_slice::<u128, u8>(&words)[..bytes.len()];
    let mut arena = vec![0i8; Plan::new(arch).arena_len()];
    let model = ValidatedModel::new(arch, blob, &mut arena)?;
    let input: Vec<i8> =
        (0..arch.shape(arch.input()).elements().unwrap()).map(|i| (i * 37 % 256) as u8 as i8).collect();
    model.run_on(&mut arena, &input)?;
    Ok(model.output(&arena, 0)?.to_vec())
}

#[test]
fn written_blob_validates_and_runs_deterministically() {
    let bytes = write(1);
    let first = validate(&TINY, &bytes).expect("valid blob");
    assert_eq!(first.len(), 5);
    assert_eq!(validate(&TINY, &bytes).unwrap(), first);
    let other = validate(&TINY, &write(2)).unwrap();
    assert_ne!(first, other, "different weights, same output: the executor ignores its parameters");
}

#[test]
fn every_truncation_extension_and_bit_flip_is_refused() {
    let bytes = write(3);
    assert!(validate(&TINY, &bytes).is_ok());
    for len in 0..bytes.len() {
        assert!(validate(&TINY, &bytes[..len]).is_err(), "truncated to {len} bytes was accepted");
    }
    for extra in 1..=16 {
        let mut longer = bytes.clone();
        longer.extend(std::iter::repeat_n(0u8, extra));
        assert!(validate(&TINY, &longer).is_err(), "extended by {extra} bytes was accepted");
    }
    let mut flipped = bytes.clone();
    for i in 0..bytes.len() {
        for bit in 0..8 {
            flipped[i] ^= 1 << bit;
            assert!(validate(&TINY, &flipped).is_err(), "bit {bit} of byte {i} flipped was accepted");
            flipped[i] ^= 1 << bit;
        }
    }
    println!(
        "{} bytes: {} truncations, 16 extensions, {} bit flips all refused",
        bytes.len(),
        bytes.len(),
        bytes.len() * 8
    );
}

#[test]
fn blob_for_another_description_is_refused() {
    let mut b = TINY;
    let x = b.input();
    let c = b.conv(x, 3, 1, 1, 1, Fused::None, false);
    b.output(c);
    assert_eq!(validate(&b, &write(4)), Err(ModelError::ArchHash));
}

#[test]
fn out_of_range_parameters_are_refused_even_with_good_crcs() {
    // A shift of 40 written by a buggy exporter: CRCs are right, the value is not.
    let bad = write_edited(5, |spec, bytes| {
        if spec.role == Role::Shift {
            bytes[..4].copy_from_slice(&40i32.to_le_bytes());
        }
    });
    assert_eq!(validate(&TINY, &bad), Err(ModelError::Parameter));
}

/// A zero point among an ECA or scSE layer's scalars outside int8 (the
/// fuzzer's `i32::MIN`, whose negation overflowed) is a bad parameter, with
/// good CRCs: each of the scalars that are zero points, one at a time.
#[test]
fn operator_zero_points_outside_int8_are_refused() {
    let cases = [3, 6].into_iter().map(|i| (true, i));
    let cases = cases.chain([0, 1, 2, 5, 6, 7, 10].into_iter().map(|i| (false, i)));
    for (eca, at) in cases {
        for bad_value in [i32::MIN, 128, -129] {
            let bad = write_edited(6, |spec, bytes| {
                let op = TINY.layer(usize::from(spec.layer)).op;
                let index = match (spec.role, op) {
                    (Role::Params, Op::Eca { .. }) if eca => at,
                    (Role::Params, Op::Scse { .. }) if !eca => spec.count as usize - blob::SCSE_SCALARS + at,
                    _ => return,
                };
                bytes[4 * index..4 * index + 4].copy_from_slice(&bad_value.to_le_bytes());
            });
            assert_ne!(bad, write(6), "{eca} {at}: nothing changed");
            assert_eq!(
                validate(&TINY, &bad),
                Err(ModelError::Parameter),
                "{} scalar {at} = {bad_value}",
                if eca { "ECA" } else { "scSE" }
            );
        }
    }
}

#[test]
fn unaligned_blob_and_small_arena_are_refused() {
    let bytes = write(6);
    let words = aligned(&[&[0u8][..], &bytes].concat());
    let shifted = &bytemuck::cast_slice::<u128, u8>(&words)[1..=bytes.len()];
    let mut arena = vec![0i8; Plan::new(&TINY).arena_len()];
    assert_eq!(ValidatedModel::new(&TINY, shifted, &mut arena).err(), Some(ModelError::Misaligned));
    let words = aligned(&bytes);
    let blob = &bytemuck::cast_slice::<u128, u8>(&words)[..bytes.len()];
    let mut small = vec![0i8; Plan::new(&TINY).arena_len() - 1];
    assert_eq!(ValidatedModel::new(&TINY, blob, &mut small).err(), Some(ModelError::Arena));
}

#[test]
fn in_flight_integrity_check_sees_every_bit_flip() {
    let bytes = write(5);
    let words = aligned(&bytes);
    let blob = &bytemuck::cast_slice::<u128, u8>(&words)[..bytes.len()];
    let mut arena = vec![0i8; Plan::new(&TINY).arena_len()];
    let model = ValidatedModel::new(&TINY, blob, &mut arena).expect("valid blob");
    let intact = model.verify_integrity().expect("intact blob");
    // The CRC it reports is the blob's trailing whole-blob CRC-32, computed
    // independently here.
    let crc = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC).checksum(&bytes[..bytes.len() - 4]);
    assert_eq!((intact.crc, intact.len), (crc, bytes.len()));
    // What a bit flip after boot looks like to the check: every flipped
    // copy is refused with a CRC error.
    let mut flipped = bytes.clone();
    for i in 0..bytes.len() {
        for bit in 0..8 {
            flipped[i] ^= 1 << bit;
            let err = orbpose_core::model::verify_blob(&flipped).expect_err("flip not seen");
            assert!(
                matches!(err, ModelError::HeaderCrc | ModelError::BlobCrc | ModelError::Length),
                "byte {i} bit {bit}: {err:?}"
            );
            flipped[i] ^= 1 << bit;
        }
    }
    assert_eq!(orbpose_core::model::verify_blob(&flipped), Ok(intact));
    assert!(orbpose_core::model::verify_blob(&bytes[..bytes.len() - 1]).is_err());
}

#[test]
fn pool_or_resize_with_its_own_quantisation_is_refused() {
    // Max pool and bilinear resize keep their input's quantisation; a blob
    // that gives their output another one (CRCs right) is refused, for
    // either operator and for the scale or the zero point.
    for op_is_pool in [true, false] {
        let layer = TINY
            .layers()
            .iter()
            .find(|l| {
                matches!(l.op, Op::MaxPool { .. }) == op_is_pool
                    && matches!(l.op, Op::MaxPool { .. } | Op::ResizeBilinear { .. })
            })
            .expect("test-net has the operator");
        let t = usize::from(layer.output);
        for role in [Role::Scales, Role::ZeroPoints] {
            let bad = write_edited(7, |spec, bytes| {
                if spec.role == role {
                    let v = &mut bytes[4 * t..4 * t + 4];
                    let changed = match role {
                        Role::Scales => (f32::from_le_bytes(v.try_into().unwrap()) * 1.5).to_le_bytes(),
                        _ => (i32::from_le_bytes(v.try_into().unwrap()) + 1).to_le_bytes(),
                    };
                    v.copy_from_slice(&changed);
                }
            });
            assert_eq!(validate(&TINY, &bad), Err(ModelError::Parameter), "{:?} with another {role:?}", layer.op);
        }
    }
}

#[test]
fn arch_hash_reads_the_checked_header_only() {
    let bytes = write(4);
    assert_eq!(blob::arch_hash(&bytes), Ok(TINY.hash()));
    assert_eq!(blob::parse_header(&bytes).map(|h| h.arch_hash), Ok(TINY.hash()));
    // A flipped payload byte: the header still names the description, the
    // whole blob is refused.
    let mut payload = bytes.clone();
    let last = payload.len() - 5;
    payload[last] ^= 1;
    assert_eq!(blob::arch_hash(&payload), Ok(TINY.hash()));
    assert_eq!(blob::parse_header(&payload), Err(ModelError::BlobCrc));
    // A flipped hash byte is caught by the header CRC.
    let mut header = bytes.clone();
    header[16] ^= 1;
    assert_eq!(blob::arch_hash(&header), Err(ModelError::HeaderCrc));
    assert_eq!(blob::arch_hash(&bytes[..20]), Err(ModelError::Length));
}
