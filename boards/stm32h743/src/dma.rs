//! One stream of DMA1 or DMA2, peripheral to memory, polled (no
//! interrupts), and the DMAMUX1 request that drives it.
//!
//! RM0433 §15 (DMA) and §17 (DMAMUX): DMA1 stream `k` takes DMAMUX1
//! channel `k`, DMA2 stream `k` channel `8 + k`; a stream is reprogrammed
//! only while its EN bit reads 0, and its flags (in LISR/HISR, cleared in
//! LIFCR/HIFCR) must be clear when it is enabled.

use stm32h7xx_hal::pac::{self, dma1::RegisterBlock};

/// DMAMUX1 request numbers (RM0433 table 121).
pub mod request {
    /// SPI2 receive.
    pub const SPI2_RX: u8 = 39;
    /// The camera interface.
    pub const DCMI: u8 = 75;
}

/// The controller a stream belongs to, moved in so that nothing else
/// reaches its registers.
pub enum Controller {
    /// DMA1 (DMAMUX1 channels 0..8).
    Dma1(pac::DMA1),
    /// DMA2 (DMAMUX1 channels 8..16).
    Dma2(pac::DMA2),
}

/// Bit offset of stream `index`'s flags in LISR/HISR and LIFCR/HIFCR.
const fn flag_shift(index: usize) -> u32 {
    match index % 4 {
        0 => 0,
        1 => 6,
        2 => 16,
        _ => 22,
    }
}

/// A stream's event flags, right-aligned (FEIF at bit 0).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Flags(u32);

impl Flags {
    /// FIFO error (unused in direct mode).
    const FEIF: u32 = 1 << 0;
    /// Direct-mode error: a request came before the last one was served.
    const DMEIF: u32 = 1 << 2;
    /// Transfer error: a bus error on either port.
    const TEIF: u32 = 1 << 3;
    /// Half transfer.
    const HTIF: u32 = 1 << 4;
    /// Transfer complete: NDTR reached 0.
    const TCIF: u32 = 1 << 5;
    const ALL: u32 = Self::FEIF | Self::DMEIF | Self::TEIF | Self::HTIF | Self::TCIF;

    /// A bus error.
    #[must_use]
    pub fn transfer_error(self) -> bool {
        self.0 & Self::TEIF != 0
    }

    /// The peripheral asked faster than the stream served.
    #[must_use]
    pub fn direct_mode_error(self) -> bool {
        self.0 & Self::DMEIF != 0
    }

    /// All items transferred.
    #[must_use]
    pub fn complete(self) -> bool {
        self.0 & Self::TCIF != 0
    }
}

/// Item size on both ports (direct mode needs them equal).
#[derive(Debug, Clone, Copy)]
pub enum Width {
    /// Bytes.
    Byte,
    /// 32-bit words.
    Word,
}

impl Width {
    /// Bytes per item.
    #[must_use]
    pub const fn bytes(self) -> usize {
        match self {
            Self::Byte => 1,
            Self::Word => 4,
        }
    }
}

/// Polls a stream's EN bit this many times when disabling it (a stream
/// finishes its current item first: a few bus cycles).
const DISABLE_POLLS: u32 = 10_000;

/// One DMA stream.
pub struct Stream {
    regs: &'static RegisterBlock,
    index: usize,
    width: Width,
    /// The peripheral's data register.
    peripheral: *const u32,
    /// DMA1RST or DMA2RST in RCC_AHB1RSTR.
    reset_bit: u32,
    /// Items of the transfer armed last.
    items: u16,
}

impl Stream {
    /// Stream `index` (0..8) of `dma` (the one stream made from it),
    /// moving items of `width` from the data register at `peripheral` into
    /// memory, routed to DMAMUX1 `request`. `None` for an index past 7.
    pub fn new(
        dma: Controller,
        index: usize,
        dmamux: &pac::DMAMUX1,
        request: u8,
        peripheral: *const u32,
        width: Width,
    ) -> Option<Self> {
        if index > 7 {
            return None;
        }
        let (regs, channel, reset_bit): (&'static RegisterBlock, usize, u32) = match dma {
            // SAFETY: the caller moved the controller's singleton into this
            // call, where it ends: its registers are reached only through
            // the one `Stream` made from it.
            Controller::Dma1(_) => (unsafe { &*pac::DMA1::ptr() }, index, 1 << 0),
            // SAFETY: as above, for DMA2.
            Controller::Dma2(_) => (unsafe { &*pac::DMA2::ptr() }, 8 + index, 1 << 1),
        };
        let mux = dmamux.ccr.get(channel)?;
        // SAFETY: DMAREQ_ID takes any request number (RM0433 §17.6.1); the
        // others bits (sync, events) stay 0: no synchronisation.
        mux.write(|w| unsafe { w.bits(u32::from(request)) });
        let stream = Self { regs, index, width, peripheral, reset_bit, items: 0 };
        stream.st()?;
        if !stream.disable() {
            stream.reset_controller();
        }
        Some(stream)
    }

    fn st(&self) -> Option<&'static pac::dma1::ST> {
        self.regs.st.get(self.index)
    }

    /// The stream's flags.
    #[must_use]
    pub fn flags(&self) -> Flags {
        let bits = if self.index < 4 { self.regs.lisr.read().bits() } else { self.regs.hisr.read().bits() };
        Flags((bits >> flag_shift(self.index)) & Flags::ALL)
    }

    fn clear_flags(&self) {
        let bits = Flags::ALL << flag_shift(self.index);
        if self.index < 4 {
            // SAFETY: write-1-to-clear bits of this stream only.
            self.regs.lifcr.write(|w| unsafe { w.bits(bits) });
        } else {
            // SAFETY: as above.
            self.regs.hifcr.write(|w| unsafe { w.bits(bits) });
        }
    }

    /// Stops the stream; `true` once EN reads 0 (the DMA no longer
    /// writes), `false` if it did not within the poll budget.
    pub fn disable(&self) -> bool {
        let Some(st) = self.st() else { return false };
        st.cr.modify(|_, w| w.en().clear_bit());
        for _ in 0..DISABLE_POLLS {
            if st.cr.read().en().bit_is_clear() {
                self.clear_flags();
                return true;
            }
        }
        false
    }

    /// Arms a transfer of `items` items into `memory` (peripheral to
    /// memory, memory incremented, no FIFO, polled).
    ///
    /// # Safety
    ///
    /// `memory..memory + items × width` must be valid for DMA writes and
    /// not be accessed otherwise until [`Self::disable`] returned `true` or
    /// the transfer completed.
    pub unsafe fn start(&mut self, memory: *mut u8, items: u16) -> bool {
        let Some(st) = self.st() else { return false };
        if !self.disable() {
            return false;
        }
        let size = match self.width {
            Width::Byte => 0b00,
            Width::Word => 0b10,
        };
        // DIR = 00 peripheral to memory, MINC, PSIZE = MSIZE, PL = very
        // high, no interrupts: the owner polls the flags.
        let cr = (1 << 10) | (size << 11) | (size << 13) | (0b11 << 16);
        self.items = items;
        // SAFETY: M0AR takes any address; the caller vouches for the region
        // (this function's contract). PAR is the data register the owner
        // named. NDTR holds 16 bits. CR's value is a valid configuration
        // (RM0433 §15.5.5), EN set last.
        unsafe {
            st.par.write(|w| w.bits(self.peripheral as u32));
            st.m0ar.write(|w| w.bits(memory as u32));
            st.ndtr.write(|w| w.bits(u32::from(items)));
            // Direct mode (DMDIS = 0).
            st.fcr.write(|w| w.bits(0));
            st.cr.write(|w| w.bits(cr));
            st.cr.write(|w| w.bits(cr | 1));
        }
        true
    }

    /// Resets the whole controller through RCC (the one stream made from
    /// it included): the last resort when a stream does not stop, after
    /// which the DMA certainly no longer writes. The stream is re-armed by
    /// the next [`Self::start`], which rewrites every register it uses
    /// (DMAMUX1 is a separate block, untouched).
    pub fn reset_controller(&self) {
        // SAFETY: RCC_AHB1RSTR is touched here only, in a critical section
        // (nothing else in this program writes it after the HAL's clock
        // setup), and only this controller's reset bit is pulsed.
        cortex_m::interrupt::free(|_| unsafe {
            let rcc = &*pac::RCC::ptr();
            rcc.ahb1rstr.modify(|r, w| w.bits(r.bits() | self.reset_bit));
            rcc.ahb1rstr.modify(|r, w| w.bits(r.bits() & !self.reset_bit));
        });
        self.clear_flags();
    }

    /// Bytes written by the armed transfer so far.
    #[must_use]
    pub fn transferred(&self) -> usize {
        let remaining = self.st().map_or(0, |st| st.ndtr.read().bits() & 0xFFFF);
        usize::from(self.items).saturating_sub(remaining as usize) * self.width.bytes()
    }
}
