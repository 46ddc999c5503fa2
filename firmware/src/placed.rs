//! Statics in sections the runtime does not initialise (a board's NOLOAD
//! sections: the STM32H743's `.axisram` and `.sram123`, the ESP32-P4's
//! `.dram2_uninit`), each borrowed mutably at most once.
//!
//! A NOLOAD section is neither zeroed nor copied at boot, so its bytes are
//! whatever the SRAM held: a [`Placed`] keeps its value as
//! [`MaybeUninit`] and only its *taken* flag lives in `.bss` (zeroed by
//! the runtime). [`Placed::take`] flips the flag atomically, writes the
//! initial value, and only then hands out the one `&'static mut` — the same
//! contract as [`crate::static_buffer::StaticBuffer`], which would
//! put its flag (and so the whole static) in `.bss`.
//!
//! The initial value is built in place by `init`, never as a constant image
//! in flash, so a 280 KB arena costs no flash.

use core::cell::UnsafeCell;
use core::mem::MaybeUninit;
use core::sync::atomic::{AtomicBool, Ordering};

/// A `T` in a section the runtime does not initialise.
pub struct Slot<T>(UnsafeCell<MaybeUninit<T>>);

impl<T> Slot<T> {
    /// An uninitialised slot (put it in a NOLOAD section with
    /// `#[unsafe(link_section = ...)]`).
    #[must_use]
    pub const fn new() -> Self {
        Self(UnsafeCell::new(MaybeUninit::uninit()))
    }
}

impl<T> Default for Slot<T> {
    fn default() -> Self {
        Self::new()
    }
}

// SAFETY: the slot is only reached through `Placed::take`, which hands out
// at most one `&mut T`, guarded by an atomic flag; moving that borrow to
// another context moves `T` there, hence `T: Send`.
unsafe impl<T: Send> Sync for Slot<T> {}

/// The flag that guards one [`Slot`] (in `.bss`).
pub struct Placed<T: 'static> {
    taken: AtomicBool,
    slot: &'static Slot<T>,
}

impl<T: 'static> Placed<T> {
    /// Guards `slot`; nothing is written until [`Self::take`].
    #[must_use]
    pub const fn new(slot: &'static Slot<T>) -> Self {
        Self { taken: AtomicBool::new(false), slot }
    }

    /// The slot's value, initialised by `init` (which gets a pointer to the
    /// uninitialised slot and must fully initialise it), the first time;
    /// `None` ever after.
    #[expect(clippy::mut_from_ref, reason = "the atomic `taken` flag makes this the only `&mut`, handed out once")]
    pub fn take(&'static self, init: impl FnOnce(&mut MaybeUninit<T>)) -> Option<&'static mut T> {
        if self.taken.swap(true, Ordering::AcqRel) {
            return None;
        }
        // SAFETY: `taken` was false and this call set it, atomically: this is
        // the only call that ever gets here for this slot, so the reference
        // below is the only one to its contents, now and for the rest of the
        // program. `MaybeUninit` has no validity requirement on the bytes.
        let uninit = unsafe { &mut *self.slot.0.get() };
        init(uninit);
        // SAFETY: `init` initialised the value (its contract; every `init` in
        // this crate writes every byte: `zeroed` for plain arrays, `write`
        // for the rest).
        Some(unsafe { uninit.assume_init_mut() })
    }
}

/// Fills `slot` with zero bytes: a valid value for the integer and float
/// arrays and the [`orbpose_core::camera::DmaBuffer`]s that use it.
pub fn zeroed<T: Zeroable>(slot: &mut MaybeUninit<T>) {
    // SAFETY: `slot` is valid for writes of `size_of::<T>()` bytes; `T:
    // Zeroable` says the all-zero pattern is a valid `T`.
    unsafe { slot.as_mut_ptr().write_bytes(0, 1) };
}

/// Types for which all-zero bytes are a valid value.
///
/// # Safety
/// Implement only for types whose every field is an integer, a float, or an
/// array or `repr(C)` struct of those.
pub unsafe trait Zeroable {}

// SAFETY: integer and float arrays.
unsafe impl<const N: usize> Zeroable for [i8; N] {}
// SAFETY: integer array.
unsafe impl<const N: usize> Zeroable for [u8; N] {}
// SAFETY: float array (0.0).
unsafe impl<const N: usize> Zeroable for [f32; N] {}
// SAFETY: a `DmaBuffer` is `repr(C)` around a byte array.
unsafe impl<const N: usize, const K: usize> Zeroable for [orbpose_core::camera::DmaBuffer<N>; K] {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_slot_is_initialised_and_lent_once() {
        static SLOT: Slot<[u8; 64]> = Slot::new();
        static PLACED: Placed<[u8; 64]> = Placed::new(&SLOT);
        let Some(first) = PLACED.take(zeroed) else { panic!("first take failed") };
        assert!(first.iter().all(|&b| b == 0));
        first[5] = 9;
        assert!(PLACED.take(zeroed).is_none());
        assert_eq!(first[5], 9);
    }
}
