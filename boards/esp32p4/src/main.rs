//! # orbpose on the ESP32-P4 (RISC-V, ESP32-P4-Function-EV-Board)
//!
//! The flight program on a real RISC-V MCU: the same [`FrameLoop`] as the
//! QEMU boards with the shipped weights, a FLIR Lepton 3.5 on SPI2 +
//! AXI-GDMA, the sensors configured over I2C0, one report per frame on
//! UART0. The ESP32-P4 is a dual-core RV32IMAFC at up to 400 MHz with
//! 768 KB of on-chip L2MEM and 32 MB of in-package PSRAM (ESP32-P4NRW32),
//! and DVP and MIPI-CSI camera interfaces; esp-hal 1.2 supports it (chip
//! revision v3.0 and later) but has no camera driver for it yet, so the
//! visible link is [`dma_memory::NoCameraDriver`] (see the README: every
//! frame then ends in a visible capture timeout, after the IR segments are
//! read).
//!
//! ## Boot, in order
//!
//! 1. esp-hal: clocks at their maximum, watchdogs off; PSRAM mapped.
//! 2. UART0 (GPIO37 TX, GPIO38 RX, 115200 8N1): telemetry.
//! 3. I2C0 (GPIO7 SDA, GPIO8 SCL, shared): the OV5640 (0x3C), then the
//!    Lepton (0x2A: booted, RAW14, AGC off, GPIO3 = VSYNC). A sensor that
//!    does not answer is reported and the loop runs anyway.
//! 4. The buffers ([`placed`](orbpose_firmware::placed), [`dma_memory`]): arena, fused V, grid IR,
//!    orientation scratch and the reassembler in L2MEM (`.bss`); the fused
//!    RGB image in the L2MEM the bootloader leaves free (`.dram2_uninit`);
//!    the four DMA buffers in PSRAM, whole 128-byte lines. The stack is the
//!    rest of L2MEM RAM (esp-hal's `.stack`).
//! 5. SPI2 (GPIO20 SCK, GPIO21 MISO, GPIO22 CS, mode 3, 20 MHz) with
//!    AXI-GDMA channel 0; GPIO23 (the Lepton's VSYNC) latching rising edges.
//! 6. The pipeline validated once, the two captures, the loop, forever.
#![no_std]
#![no_main]

mod dma_memory;
mod lepton_spi;

use core::convert::Infallible;
use core::fmt::{self, Write};
use core::panic::PanicInfo;

use esp_hal::delay::Delay;
use esp_hal::dma::DmaDescriptor;
use esp_hal::dma::aligned::DmaAlignedMut;
use esp_hal::gpio::{Event, Input, InputConfig, Level, Output, OutputConfig, Pull};
use esp_hal::i2c::master::{Config as I2cConfig, I2c};
use esp_hal::psram::{Psram, PsramConfig};
use esp_hal::spi::Mode;
use esp_hal::spi::master::{Config as SpiConfig, Spi};
use esp_hal::time::{Instant, Rate};
use esp_hal::uart::{Config as UartConfig, Uart};
use orbpose_core::camera::Capture;
use orbpose_core::model::pipeline::PipelineError;
use orbpose_core::vospi::Reassembler;
use orbpose_firmware::drivers::{lepton, ov5640};
use orbpose_firmware::frame_loop::{
    FrameLoop, LoopBuffers, LoopConfig, SEGMENT_BUFFER_LEN, SEGMENT_LEN, VISIBLE_FRAME_LEN,
};
use orbpose_firmware::static_buffer::StaticBuffer;
use orbpose_firmware::vipe::{ARENA_LEN, INFRARED_LEN, ORIENTATION_LEN, PIXELS, VISIBLE_LEN};
use orbpose_firmware::{flight, report};

use crate::dma_memory::NoCameraDriver;
use crate::lepton_spi::LeptonSpiDma;
use orbpose_firmware::placed::{Placed, Slot, zeroed};

esp_bootloader_esp_idf::esp_app_desc!();

/// A capture gives up after this many µs without progress (the Lepton
/// sends a segment every 9.4 ms).
const CAPTURE_TIMEOUT_US: u32 = 250_000;
/// OEM GPIO mode (`LEP_CID_OEM_GPIO_MODE_SELECT`), set to VSYNC (5).
const LEPTON_GPIO_MODE: u16 = 0x4854;
const LEPTON_GPIO_VSYNC: [u16; 2] = [5, 0];
/// Descriptors for one segment: 9,840 bytes in chunks of at most 4,092,
/// rounded up to a whole 64-byte cache line of descriptors (4 × 16 bytes).
const DESCRIPTORS: usize = 4;

// ## The buffers.

// L2MEM, zeroed by the runtime with the rest of `.bss`.
#[unsafe(link_section = ".bss.l2mem.arena")]
static ARENA: StaticBuffer<i8, ARENA_LEN> = StaticBuffer::new([0; ARENA_LEN]);
#[unsafe(link_section = ".bss.l2mem.fused_value")]
static FUSED_VALUE: StaticBuffer<u8, PIXELS> = StaticBuffer::new([0; PIXELS]);
#[unsafe(link_section = ".bss.l2mem.infrared")]
static INFRARED: StaticBuffer<u8, INFRARED_LEN> = StaticBuffer::new([0; INFRARED_LEN]);
#[unsafe(link_section = ".bss.l2mem.orientation")]
static ORIENTATION: StaticBuffer<f32, ORIENTATION_LEN> = StaticBuffer::new([0.0; ORIENTATION_LEN]);
#[unsafe(link_section = ".bss.l2mem.reassembler")]
static REASSEMBLER_SLOT: Slot<Reassembler> = Slot::new();
static REASSEMBLER: Placed<Reassembler> = Placed::new(&REASSEMBLER_SLOT);
// The L2MEM the second-stage bootloader used (NOLOAD: `Placed` zeroes it).
#[unsafe(link_section = ".dram2_uninit")]
static FUSED_RGB_SLOT: Slot<[u8; VISIBLE_LEN]> = Slot::new();
static FUSED_RGB: Placed<[u8; VISIBLE_LEN]> = Placed::new(&FUSED_RGB_SLOT);

/// The segment transfer's descriptors: one 64-byte cache line of their own.
#[repr(C, align(64))]
struct DescriptorLine([DmaDescriptor; DESCRIPTORS]);

/// Plain data the DMA reads; only the one owner `take` hands it to touches
/// it.
struct SendDescriptors(DescriptorLine);
// SAFETY: the raw pointers inside are addresses for the DMA engine, never
// dereferenced by the CPU; the value is reached only through the single
// `&mut` that `Placed::take` hands out.
unsafe impl Send for SendDescriptors {}

#[unsafe(link_section = ".bss.l2mem.descriptors")]
static DESCRIPTOR_SLOT: Slot<SendDescriptors> = Slot::new();
static DESCRIPTOR_LIST: Placed<SendDescriptors> = Placed::new(&DESCRIPTOR_SLOT);

/// Why the program stopped before its loop.
#[derive(Debug, Clone, Copy)]
enum BootError {
    Uart,
    I2c,
    Spi,
    Buffers,
    Psram,
    Weights,
    Pipeline(PipelineError),
    Config,
}

impl fmt::Display for BootError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Uart => f.write_str("UART0 configuration"),
            Self::I2c => f.write_str("I2C0 configuration"),
            Self::Spi => f.write_str("SPI2 configuration"),
            Self::Buffers => f.write_str("buffers already taken or not DMA-capable"),
            Self::Psram => f.write_str("PSRAM too small for the DMA buffers"),
            Self::Weights => f.write_str("no shipped weights"),
            Self::Pipeline(e) => write!(f, "weights refused: {e}"),
            Self::Config => f.write_str("loop configuration"),
        }
    }
}

/// Microseconds since boot.
fn micros() -> u64 {
    Instant::now().duration_since_epoch().as_micros()
}

#[esp_hal::main]
fn main() -> ! {
    let _ = run();
    halt()
}

/// Boots, then runs the frame loop forever; returns only on a boot error
/// (after reporting it on the UART when that is up).
fn run() -> Result<Infallible, BootError> {
    // 1. Clocks, PSRAM.
    let peripherals = esp_hal::init(esp_hal::Config::default());
    let psram = Psram::new(peripherals.PSRAM, PsramConfig::default());

    // 2. Telemetry.
    let mut tx = Uart::new(peripherals.UART0, UartConfig::default())
        .map_err(|_| BootError::Uart)?
        .with_tx(peripherals.GPIO37)
        .with_rx(peripherals.GPIO38);
    let _ = writeln!(tx, "board=esp32p4");
    let result = boot_and_loop(
        &mut tx,
        Parts {
            i2c: peripherals.I2C0,
            sda: peripherals.GPIO7,
            scl: peripherals.GPIO8,
            spi: peripherals.SPI2,
            sck: peripherals.GPIO20,
            miso: peripherals.GPIO21,
            cs: peripherals.GPIO22,
            vsync: peripherals.GPIO23,
            dma: peripherals.DMA_AXI_CH0,
            psram,
        },
    );
    let Err(e) = result;
    let _ = writeln!(tx, "error=boot: {e}");
    Err(e)
}

/// What the rest of the boot takes.
struct Parts {
    i2c: esp_hal::peripherals::I2C0<'static>,
    sda: esp_hal::peripherals::GPIO7<'static>,
    scl: esp_hal::peripherals::GPIO8<'static>,
    spi: esp_hal::peripherals::SPI2<'static>,
    sck: esp_hal::peripherals::GPIO20<'static>,
    miso: esp_hal::peripherals::GPIO21<'static>,
    cs: esp_hal::peripherals::GPIO22<'static>,
    vsync: esp_hal::peripherals::GPIO23<'static>,
    dma: esp_hal::peripherals::DMA_AXI_CH0<'static>,
    psram: Psram,
}

/// Steps 3 to 6: sensors, buffers, the IR link, pipeline, loop.
fn boot_and_loop<W: Write>(tx: &mut W, p: Parts) -> Result<Infallible, BootError> {
    // 3. Sensors, one after the other on the shared bus.
    let i2c = I2c::new(p.i2c, I2cConfig::default().with_frequency(Rate::from_khz(100)))
        .map_err(|_| BootError::I2c)?
        .with_sda(p.sda)
        .with_scl(p.scl);
    let mut camera = ov5640::Ov5640::new(i2c, Delay::new());
    if let Err(e) = camera.init(&ov5640::Config::BOARD) {
        let _ = writeln!(tx, "error=ov5640: {e}");
    }
    let (bus, delay) = camera.release();
    let mut lepton = lepton::Lepton::new(bus, delay);
    if let Err(e) = lepton.init(&lepton::Config::BOARD).and_then(|()| lepton.set(LEPTON_GPIO_MODE, &LEPTON_GPIO_VSYNC))
    {
        let _ = writeln!(tx, "error=lepton: {e}");
    }

    // 4. Buffers.
    let arena = ARENA.take().ok_or(BootError::Buffers)?;
    let fused_value = FUSED_VALUE.take().ok_or(BootError::Buffers)?;
    let infrared = INFRARED.take().ok_or(BootError::Buffers)?;
    let orientation = ORIENTATION.take().ok_or(BootError::Buffers)?;
    let fused_rgb = FUSED_RGB.take(zeroed).ok_or(BootError::Buffers)?;
    let reassembler = REASSEMBLER
        .take(|slot| {
            slot.write(Reassembler::new(false));
        })
        .ok_or(BootError::Buffers)?;
    let descriptors = DESCRIPTOR_LIST
        .take(|slot| {
            slot.write(SendDescriptors(DescriptorLine([DmaDescriptor::EMPTY; DESCRIPTORS])));
        })
        .ok_or(BootError::Buffers)?;
    let descriptors = DmaAlignedMut::new(&mut descriptors.0.0).map_err(|_| BootError::Buffers)?.unsize();
    let mut window = dma_memory::Psram::new(p.psram.raw_parts());
    let [v0, v1] = window.carve::<VISIBLE_FRAME_LEN>().ok_or(BootError::Psram)?;
    let [i0, i1] = window.carve::<SEGMENT_BUFFER_LEN>().ok_or(BootError::Psram)?;

    // 5. The IR link.
    let spi = Spi::new(p.spi, SpiConfig::default().with_frequency(Rate::from_mhz(20)).with_mode(Mode::_3))
        .map_err(|_| BootError::Spi)?
        .with_sck(p.sck)
        .with_miso(p.miso)
        .with_dma(p.dma);
    let cs = Output::new(p.cs, Level::High, OutputConfig::default());
    let mut vsync = Input::new(p.vsync, InputConfig::default().with_pull(Pull::Down));
    vsync.listen(Event::RisingEdge);
    let infrared_dma = LeptonSpiDma::new(spi, descriptors, cs, vsync, SEGMENT_LEN);

    // 6. The pipeline, the captures, the loop.
    let blobs = flight::shipped_blobs().ok_or(BootError::Weights)?;
    let start = micros();
    let vipe = blobs.validate(&mut arena[..]).map_err(BootError::Pipeline)?;
    let _ = writeln!(tx, "validate_us={}", micros().saturating_sub(start));
    let config = LoopConfig::boresighted().map_err(|_| BootError::Config)?;
    let visible =
        Capture::new(NoCameraDriver, [v0, v1], VISIBLE_FRAME_LEN, CAPTURE_TIMEOUT_US).map_err(|_| BootError::Config)?;
    let infrared_capture =
        Capture::new(infrared_dma, [i0, i1], SEGMENT_LEN, CAPTURE_TIMEOUT_US).map_err(|_| BootError::Config)?;
    let mut buffers = LoopBuffers { arena, infrared, fused_value, fused_rgb, orientation, reassembler };
    let mut frame_loop = FrameLoop::new(visible, infrared_capture, config, blobs, vipe);
    loop {
        let result = frame_loop.step(&mut buffers, micros);
        let _ = report::write_frame(tx, &result, result.outcome.is_ok());
    }
}

/// Stops here.
fn halt() -> ! {
    loop {
        core::hint::spin_loop();
    }
}

#[panic_handler]
fn panic(_info: &PanicInfo<'_>) -> ! {
    halt()
}
