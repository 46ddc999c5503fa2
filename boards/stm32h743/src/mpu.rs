//! MPU and caches: SRAM1–3 (the DMA buffers) non-cacheable, then the I- and
//! D-caches on for everything else.
//!
//! ## Why non-cacheable rather than invalidate-after-transfer
//!
//! The other way to make a DMA buffer's bytes visible on the M7 is to
//! invalidate its D-cache lines after the transfer
//! (`SCB::invalidate_dcache_by_slice`). It is correct only if no line of the
//! buffer is dirty when the DMA starts and none is refilled while it runs:
//! the M7 may fetch speculatively from any Normal, cacheable memory, so a
//! line refilled mid-transfer would hold stale bytes that the CPU then
//! reads. Mapping the buffers' region non-cacheable removes both hazards
//! and all per-frame maintenance; the price is that the decoders read the
//! frame (64 KB visible, 10 KB a segment) once from SRAM instead of the
//! cache, a few hundred µs a frame beside seconds of network.
//! [`NonCacheable`] is the proof that the region is set up: the DMA drivers
//! need one, and they refuse (as a transfer fault) a buffer outside it.

use cortex_m::asm;
use cortex_m::peripheral::{CPUID, MPU, SCB};

/// Base of SRAM1 (SRAM2 and SRAM3 follow it contiguously).
pub const SRAM123_BASE: usize = 0x3000_0000;
/// Bytes of SRAM1 + SRAM2 + SRAM3.
pub const SRAM123_LEN: usize = 288 * 1024;
/// The MPU region: the power of two that covers SRAM1–3, aligned to its
/// size as the ARMv7-M MPU requires (the top 224 KiB of it is reserved
/// address space, never accessed).
const REGION_LOG2: u32 = 19; // 512 KiB

/// Evidence that SRAM1–3 is mapped non-cacheable.
#[derive(Debug, Clone, Copy)]
pub struct NonCacheable {
    _private: (),
}

impl NonCacheable {
    /// Whether `ptr..ptr + len` lies inside SRAM1–3.
    #[must_use]
    pub fn contains(self, ptr: *const u8, len: usize) -> bool {
        let start = ptr as usize;
        start >= SRAM123_BASE && start.checked_add(len).is_some_and(|end| end <= SRAM123_BASE + SRAM123_LEN)
    }
}

/// MPU region 0: SRAM1–3 as Normal memory, non-cacheable, shareable,
/// read-write, never executed; the default map for everything else. Then
/// the caches are enabled.
pub fn configure(mpu: &mut MPU, scb: &mut SCB, cpuid: &mut CPUID) -> NonCacheable {
    const ENABLE: u32 = 1;
    const PRIVDEFENA: u32 = 1 << 2;
    const XN: u32 = 1 << 28;
    const AP_FULL: u32 = 0b011 << 24;
    // TEX = 0b001, C = 0, B = 0: Normal memory, non-cacheable.
    const TEX_NORMAL_NON_CACHEABLE: u32 = 0b001 << 19;
    const SHAREABLE: u32 = 1 << 18;
    const SIZE: u32 = (REGION_LOG2 - 1) << 1;
    asm::dmb();
    // SAFETY: the MPU is programmed before anything uses SRAM1–3 (no DMA
    // runs yet, and the region's statics are untouched until `Placed::take`)
    // and before the D-cache is enabled, so no cache line of the region can
    // exist. Region 0 with PRIVDEFENA keeps the default map for every other
    // address, so code, stack and data stay accessible while it changes.
    unsafe {
        mpu.ctrl.write(0);
        mpu.rnr.write(0);
        mpu.rbar.write(SRAM123_BASE as u32);
        mpu.rasr.write(XN | AP_FULL | TEX_NORMAL_NON_CACHEABLE | SHAREABLE | SIZE | ENABLE);
        mpu.ctrl.write(PRIVDEFENA | ENABLE);
    }
    asm::dsb();
    asm::isb();
    scb.enable_icache();
    scb.enable_dcache(cpuid);
    NonCacheable { _private: () }
}
