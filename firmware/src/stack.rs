//! Stack high-water mark by painting: at boot the unused stack is filled
//! with a pattern, at the end the deepest word that no longer holds it
//! says how far the stack grew.
//!
//! The region is the board's stack region from the linker script (bottom:
//! cortex-m-rt's `_stack_end`, riscv-rt's `__estack`; top: `_stack_start`),
//! painted from its bottom up to a margin below the painting function's
//! own frame, so nothing live is overwritten. A word that a program happens
//! to write with the pattern's value would read as unused; the pattern is
//! chosen to be an unlikely value (not a small integer, not an address in
//! the boards' memory maps, not a float the pipeline produces often), and
//! the figure is a measurement of this run, not a proof for every run.

/// The paint.
pub const PAINT: u32 = 0xC5A3_5A3C;

/// Bytes below the current frame left unpainted.
const MARGIN: usize = 256;

/// Paints `[bottom, top)` below the caller's stack frame.
///
/// # Safety
///
/// `[bottom, top)` must be this core's stack region (4-aligned, growing
/// down from `top`), and the caller must be running on it with nothing
/// live below its own frame (call it first thing in `main`).
pub unsafe fn paint(bottom: *mut u32, top: *mut u32) {
    let here = core::ptr::addr_of!(bottom) as usize;
    let end = here.saturating_sub(MARGIN).min(top as usize) & !3;
    let mut p = bottom;
    while (p as usize) < end {
        // SAFETY: `bottom ≤ p < end ≤ here − MARGIN`: unused stack below
        // the current frame, inside the region the caller vouched for.
        unsafe {
            p.write_volatile(PAINT);
            p = p.add(1);
        }
    }
}

/// The stack's high-water mark in bytes: from `top` down to the lowest word
/// of `[bottom, top)` that no longer holds [`PAINT`].
///
/// # Safety
///
/// `[bottom, top)` must be readable (the stack region [`paint`] painted).
#[must_use]
pub unsafe fn high_water(bottom: *const u32, top: *const u32) -> usize {
    // SAFETY: the caller's guarantee, passed on.
    unsafe { high_water_of(bottom, top, PAINT) }
}

/// [`high_water`] for a stack another painter filled with `paint` (e.g.
/// cortex-m-rt's `paint-stack` feature, `0xCCCC_CCCC`).
///
/// # Safety
///
/// As [`high_water`].
#[must_use]
pub unsafe fn high_water_of(bottom: *const u32, top: *const u32, paint: u32) -> usize {
    let mut p = bottom;
    while (p as usize) < (top as usize) {
        // SAFETY: `bottom ≤ p < top`, inside the readable region.
        if unsafe { p.read_volatile() } != paint {
            break;
        }
        // SAFETY: `p < top`, so `p + 1 ≤ top`.
        p = unsafe { p.add(1) };
    }
    (top as usize).saturating_sub(p as usize)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::vec;

    #[test]
    fn high_water_finds_the_deepest_overwritten_word() {
        // A stand-in region: the scan itself only needs memory, not a stack.
        let mut region = vec![PAINT; 64];
        let scan = |region: &[u32]| {
            let (bottom, top) = (region.as_ptr(), region.as_ptr().wrapping_add(region.len()));
            // SAFETY: `[bottom, top)` is exactly the readable vector.
            unsafe { high_water(bottom, top) }
        };
        assert_eq!(scan(&region), 0);
        region[40] = 7;
        assert_eq!(scan(&region), (64 - 40) * 4);
        region[3] = 0;
        assert_eq!(scan(&region), (64 - 3) * 4);
    }
}
