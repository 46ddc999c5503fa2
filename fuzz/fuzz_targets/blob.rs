//! Arbitrary bytes as a weights blob. Each input is validated as it is
//! against the description its header names (any known one; the test
//! network otherwise), and again with every CRC repaired so that the
//! fuzzer also reaches the structure and parameter checks behind them. A
//! blob that validates is then evaluated on an input taken from the same
//! bytes. Nothing may panic or read out of bounds; the corpus is seeded with
//! a real exported blob and truncated and bit-flipped copies of it.
#![no_main]

use libfuzzer_sys::fuzz_target;
use orbpose_core::model::blob::{self, CRC32, ENTRY_LEN, HEADER_LEN};
use orbpose_core::model::testnet::TEST_NET;
use orbpose_core::model::{self, Arch, Plan, ValidatedModel};

fn arch_for(bytes: &[u8]) -> &'static Arch {
    let hash = bytes.get(16..24).and_then(|h| h.try_into().ok()).map(u64::from_le_bytes).unwrap_or(0);
    model::find(hash).unwrap_or(&TEST_NET)
}

/// Header CRC, every in-bounds entry CRC, and the trailer recomputed.
fn repair(bytes: &mut [u8]) {
    if bytes.len() < HEADER_LEN + 4 {
        return;
    }
    let count = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
    for i in 0..count.min((bytes.len() - HEADER_LEN) / ENTRY_LEN) {
        let at = HEADER_LEN + i * ENTRY_LEN;
        let offset = u32::from_le_bytes(bytes[at + 4..at + 8].try_into().unwrap()) as usize;
        let n = u32::from_le_bytes(bytes[at + 8..at + 12].try_into().unwrap()) as usize;
        let size = match bytes[at + 3] {
            1 => 1,
            2 | 3 => 4,
            _ => continue,
        };
        let Some(end) = n.checked_mul(size).and_then(|l| l.checked_add(offset)) else { continue };
        if end <= bytes.len() {
            let crc = CRC32.checksum(&bytes[offset..end]);
            bytes[at + 12..at + 16].copy_from_slice(&crc.to_le_bytes());
        }
    }
    let len = bytes.len() as u32;
    bytes[36..40].copy_from_slice(&len.to_le_bytes());
    let header_crc = CRC32.checksum(&bytes[..44]);
    bytes[44..48].copy_from_slice(&header_crc.to_le_bytes());
    let end = bytes.len() - 4;
    let crc = CRC32.checksum(&bytes[..end]);
    bytes[end..].copy_from_slice(&crc.to_le_bytes());
}

/// Validates `bytes` (copied to 16-aligned storage) and, if it validates,
/// runs it on an input made from `seed`.
fn check(bytes: &[u8], seed: &[u8]) {
    let arch = arch_for(bytes);
    let mut words = vec![0u128; bytes.len().div_ceil(16)];
    // SAFETY: u128 storage viewed as bytes, within its length.
    let aligned = unsafe { core::slice::from_raw_parts_mut(words.as_mut_ptr().cast::<u8>(), words.len() * 16) };
    aligned[..bytes.len()].copy_from_slice(bytes);
    let blob = &aligned[..bytes.len()];
    let mut arena = vec![0i8; Plan::new(arch).arena_len()];
    let Ok(model) = ValidatedModel::new(arch, blob, &mut arena) else { return };
    // What the header alone says agrees with what validated.
    assert_eq!(blob::arch_hash(blob), Ok(arch.hash()));
    let input_len = arch.shape(arch.input()).elements().unwrap_or(0);
    let input: Vec<i8> = seed.iter().map(|&b| b as i8).cycle().take(input_len).collect();
    if input.len() == input_len {
        model.run_on(&mut arena, &input).expect("a validated model must run");
    }
}

/// Networks above this many MACs are checked as they come but not with
/// repaired CRCs: a repaired mutant of a full network validates and runs
/// (tens of millions of MACs) on nearly every input, which would starve
/// the fuzzer. The test network covers every operator at a fraction of it.
const REPAIR_MAX_MACS: u64 = 1_000_000;

fuzz_target!(|data: &[u8]| {
    check(data, data);
    if arch_for(data).macs() <= REPAIR_MAX_MACS {
        let mut repaired = data.to_vec();
        repair(&mut repaired);
        check(&repaired, data);
    }
    let _ = blob::parse_header(data);
});
