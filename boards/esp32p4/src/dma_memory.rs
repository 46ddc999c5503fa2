//! DMA buffers in PSRAM, and the cache maintenance that makes what the DMA
//! wrote visible to the CPU.
//!
//! The ESP32-P4's HP cores reach both the internal L2MEM and the PSRAM
//! through their L1 data cache (64-byte lines), the PSRAM also through the
//! L2 cache (64- or 128-byte lines, set by the bootloader). A buffer the
//! DMA writes must therefore be whole cache lines of its own, and its lines
//! must be invalidated after the transfer ([`invalidate`]). The DMA
//! buffers here are carved out of PSRAM ([`carve`]) at 128-byte boundaries,
//! and both their sizes (64,000 and 9,856 bytes) are multiples of 128.

use orbpose_core::camera::DmaBuffer;

/// The strictest cache line of the memory the DMA writes (the L2 cache's
/// largest setting).
pub const LINE: usize = 128;

/// The internal L2MEM (cached by L1 only).
const L2MEM: core::ops::Range<usize> = 0x4FF0_0000..0x4FFC_0000;

/// ROM cache maps (ESP-IDF `CACHE_MAP_*`, as esp-hal's `soc::esp32p4` uses
/// them).
const CACHE_MAP_L1_DCACHE: u32 = 1 << 4;
const CACHE_MAP_L2_CACHE: u32 = 1 << 5;

unsafe extern "C" {
    /// The ROM's range invalidation (linked through esp-hal's ROM symbol
    /// scripts).
    fn Cache_Invalidate_Addr(map: u32, addr: u32, size: u32);
}

/// Invalidates the data-cache lines of `ptr..ptr + len` in every cache in
/// front of that memory.
pub fn invalidate(ptr: *const u8, len: usize) {
    let addr = ptr as usize;
    let map = if L2MEM.contains(&addr) { CACHE_MAP_L1_DCACHE } else { CACHE_MAP_L1_DCACHE | CACHE_MAP_L2_CACHE };
    let (Ok(addr), Ok(size)) = (u32::try_from(addr), u32::try_from(len)) else { return };
    // SAFETY: a ROM function that drops cached copies of the range; the
    // ranges passed here are DMA buffers made of whole cache lines of
    // their own (module docs), so no other data loses a pending write.
    unsafe { Cache_Invalidate_Addr(map, addr, size) };
}

/// A bump allocator over the PSRAM window esp-hal mapped.
pub struct Psram {
    next: usize,
    end: usize,
}

impl Psram {
    /// The window `(start, len)` from `esp_hal::psram::Psram::raw_parts`.
    #[must_use]
    pub fn new((start, len): (*mut u8, usize)) -> Self {
        let start = start as usize;
        Self { next: start, end: start.saturating_add(len) }
    }

    /// Two zeroed `DmaBuffer<N>`s at the next 128-byte boundary, or `None`
    /// when the window is too small. Each call hands out fresh memory, so
    /// the references never alias.
    pub fn carve<const N: usize>(&mut self) -> Option<[&'static mut DmaBuffer<N>; 2]> {
        const { assert!(N.is_multiple_of(LINE), "a PSRAM DMA buffer is whole 128-byte lines") };
        let start = self.next.checked_next_multiple_of(LINE)?;
        let end = start.checked_add(2 * N)?;
        if end > self.end {
            return None;
        }
        self.next = end;
        let first = start as *mut DmaBuffer<N>;
        // SAFETY: `start..end` lies in the mapped PSRAM window (checked
        // above), is handed out once (`next` moves past it), and is aligned
        // to 128 ≥ `align_of::<DmaBuffer<N>>()` = 32, with `N` a multiple of
        // 128 so the second buffer is aligned too. All-zero bytes are a
        // valid `DmaBuffer` (a `repr(C)` byte array), written before the
        // references are made.
        unsafe {
            first.cast::<u8>().write_bytes(0, 2 * N);
            Some([&mut *first, &mut *first.add(1)])
        }
    }
}

/// The visible camera's link on this board, until esp-hal has a camera
/// driver for the ESP32-P4: no frame ever starts, so each visible capture
/// ends in the capture's timeout (`visible: capture timeout: no frame
/// start`) and the IR link, the weights checks and the telemetry run as
/// on the other boards. See the board README for the gap.
pub struct NoCameraDriver;

// SAFETY: never writes anything.
unsafe impl orbpose_core::camera::FrameDma for NoCameraDriver {
    unsafe fn start(&mut self, _ptr: *mut u8, _len: usize) {}

    fn poll(&mut self) -> orbpose_core::camera::DmaEvent {
        orbpose_core::camera::DmaEvent::Idle
    }

    fn stop(&mut self) {}
}
