//! # orbpose on the WeAct MiniSTM32H743 (STM32H743VIT6, Cortex-M7)
//!
//! The flight program on real hardware: an OV5640 on the board's 8-bit DVP
//! connector (DCMI + DMA2), a FLIR Lepton 3.5 on SPI2 (+ DMA1), both
//! configured over I2C1, running the same [`FrameLoop`] as the QEMU boards
//! with the shipped weights, one report per frame on USART1.
//!
//! ## Boot, in order
//!
//! 1. MPU: SRAM1–3 non-cacheable (the DMA buffers); I- and D-cache on
//!    ([`mpu`]).
//! 2. Power VOS0, clocks: 25 MHz HSE → PLL1 480 MHz core, 240 MHz AXI/AHB,
//!    `pll1_q_ck` 160 MHz for SPI2's kernel clock; MCO1 = 24 MHz from HSI48
//!    on PA8, the sensor's XCLK. DCMI, SRAM1–3, DMA1/2 clocks on.
//! 3. The DWT cycle counter, the loop's clock ([`clock`]); the independent
//!    watchdog (16 s), fed once a frame.
//! 4. USART1 (PA9 TX, PA10 RX, 115200 8N1): telemetry, the
//!    `orbpose_firmware::report` lines of each frame.
//! 5. I2C1 (PB8 SCL, PB9 SDA, 100 kHz, shared): the OV5640 (0x3C) set to
//!    200×160 RGB565, then the Lepton (0x2A) booted, RAW14, AGC off, and
//!    its GPIO3 set to VSYNC. A sensor that does not answer is reported and
//!    the loop runs anyway (its frames then report capture timeouts).
//! 6. The buffers, from the sections `memory.x` defines ([`placed`](orbpose_firmware::placed)):
//!    arena, grid images, orientation scratch and reassembler in AXI SRAM,
//!    the four DMA buffers in SRAM1–3; the stack alone in DTCM.
//! 7. The pipeline validated once on the shipped blobs, the two captures,
//!    and the loop, forever.
//!
//! ## Pins (the WeAct board's DVP connector; the Lepton on the headers)
//!
//! | signal | pin | | signal | pin |
//! |---|---|---|---|---|
//! | DCMI D0–D7 | PC6 PC7 PE0 PE1 PE4 PD3 PE5 PE6 (AF13) | | Lepton SCK | PB13 (AF5) |
//! | DCMI PIXCLK | PA6 (AF13) | | Lepton MISO | PB14 (AF5) |
//! | DCMI HSYNC | PA4 (AF13) | | Lepton CS | PB12 (GPIO) |
//! | DCMI VSYNC | PB7 (AF13) | | Lepton VSYNC (GPIO3) | PD8 (EXTI8) |
//! | XCLK (MCO1) | PA8 (AF0) | | USART1 TX/RX | PA9/PA10 (AF7) |
//! | sensor PWDN | PA7 (low: on) | | I2C1 SCL/SDA | PB8/PB9 (AF4) |
#![no_std]
#![no_main]

mod clock;
mod dcmi;
mod dma;
mod i2c;
mod lepton_spi;
mod mpu;

use core::convert::Infallible;
use core::fmt::{self, Write};
use core::panic::PanicInfo;

use cortex_m_rt::{ExceptionFrame, entry, exception};
use orbpose_core::camera::{Capture, DmaBuffer};
use orbpose_core::vospi::Reassembler;
use orbpose_firmware::drivers::{lepton, ov5640};
use orbpose_firmware::frame_loop::{
    FrameLoop, LoopBuffers, LoopConfig, SEGMENT_BUFFER_LEN, SEGMENT_LEN, VISIBLE_FRAME_LEN,
};
use orbpose_firmware::vipe::{ARENA_LEN, INFRARED_LEN, ORIENTATION_LEN, PIXELS, VISIBLE_LEN};
use orbpose_firmware::{flight, report, stack};
use stm32h7xx_hal::gpio::{Edge, ExtiPin, Speed};
use stm32h7xx_hal::independent_watchdog::IndependentWatchdog;
use stm32h7xx_hal::rcc::{PllConfigStrategy, ResetEnable};
use stm32h7xx_hal::{pac, prelude::*};

use crate::dcmi::DcmiDma;
use crate::dma::{Controller, Stream, Width, request};
use crate::i2c::Eh1I2c;
use crate::lepton_spi::LeptonSpiDma;
use orbpose_firmware::placed::{Placed, Slot, zeroed};

/// Core clock.
const SYS_CK_HZ: u32 = 480_000_000;
/// A capture gives up after this many cycles without progress (250 ms:
/// the OV5640 sends a frame every 33 ms, the Lepton a segment every 9.4 ms).
const CAPTURE_TIMEOUT: u32 = SYS_CK_HZ / 4;
/// The watchdog's period: a frame takes about 2 s through the reference
/// kernels at 480 MHz.
const WATCHDOG_MS: u32 = 16_000;
/// OEM GPIO mode (`LEP_CID_OEM_GPIO_MODE_SELECT`: OEM module 0x0800 with
/// the OEM bit 0x4000, command 0x54), set to VSYNC (`LEP_OEM_GPIO_MODE_VSYNC`
/// = 5): GPIO3 pulses once a segment is ready.
const LEPTON_GPIO_MODE: u16 = 0x4854;
const LEPTON_GPIO_VSYNC: [u16; 2] = [5, 0];

// ## The buffers, where memory.x puts them.

#[unsafe(link_section = ".axisram.arena")]
static ARENA_SLOT: Slot<[i8; ARENA_LEN]> = Slot::new();
static ARENA: Placed<[i8; ARENA_LEN]> = Placed::new(&ARENA_SLOT);
#[unsafe(link_section = ".axisram.fused_rgb")]
static FUSED_RGB_SLOT: Slot<[u8; VISIBLE_LEN]> = Slot::new();
static FUSED_RGB: Placed<[u8; VISIBLE_LEN]> = Placed::new(&FUSED_RGB_SLOT);
#[unsafe(link_section = ".axisram.fused_value")]
static FUSED_VALUE_SLOT: Slot<[u8; PIXELS]> = Slot::new();
static FUSED_VALUE: Placed<[u8; PIXELS]> = Placed::new(&FUSED_VALUE_SLOT);
#[unsafe(link_section = ".axisram.infrared")]
static INFRARED_SLOT: Slot<[u8; INFRARED_LEN]> = Slot::new();
static INFRARED: Placed<[u8; INFRARED_LEN]> = Placed::new(&INFRARED_SLOT);
#[unsafe(link_section = ".axisram.orientation")]
static ORIENTATION_SLOT: Slot<[f32; ORIENTATION_LEN]> = Slot::new();
static ORIENTATION: Placed<[f32; ORIENTATION_LEN]> = Placed::new(&ORIENTATION_SLOT);
#[unsafe(link_section = ".axisram.reassembler")]
static REASSEMBLER_SLOT: Slot<Reassembler> = Slot::new();
static REASSEMBLER: Placed<Reassembler> = Placed::new(&REASSEMBLER_SLOT);

#[unsafe(link_section = ".sram123.visible")]
static VISIBLE_DMA_SLOT: Slot<[DmaBuffer<VISIBLE_FRAME_LEN>; 2]> = Slot::new();
static VISIBLE_DMA: Placed<[DmaBuffer<VISIBLE_FRAME_LEN>; 2]> = Placed::new(&VISIBLE_DMA_SLOT);
#[unsafe(link_section = ".sram123.infrared")]
static INFRARED_DMA_SLOT: Slot<[DmaBuffer<SEGMENT_BUFFER_LEN>; 2]> = Slot::new();
static INFRARED_DMA: Placed<[DmaBuffer<SEGMENT_BUFFER_LEN>; 2]> = Placed::new(&INFRARED_DMA_SLOT);

// The layout check (memory.x): this symbol exists only in this board's
// memory.x, so a link that found another one fails here.
unsafe extern "C" {
    static __orbpose_stm32h743_layout: u8;
    static _stack_end: u32;
    static _stack_start: u32;
}

/// Why the program stopped before its loop.
#[derive(Debug, Clone, Copy)]
enum BootError {
    /// The peripherals were already taken.
    Peripherals,
    /// The UART could not be configured.
    Uart,
    /// A DMA stream could not be set up.
    Dma,
    /// A buffer was already taken.
    Buffers,
    /// No shipped weights in the build.
    Weights,
    /// The shipped weights did not validate.
    Pipeline(orbpose_core::model::pipeline::PipelineError),
    /// The loop's configuration.
    Config,
}

impl fmt::Display for BootError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Peripherals => f.write_str("peripherals already taken"),
            Self::Uart => f.write_str("USART1 configuration"),
            Self::Dma => f.write_str("DMA stream configuration"),
            Self::Buffers => f.write_str("buffers already taken"),
            Self::Weights => f.write_str("no shipped weights"),
            Self::Pipeline(e) => write!(f, "weights refused: {e}"),
            Self::Config => f.write_str("loop configuration"),
        }
    }
}

/// Free stack: the painted words (cortex-m-rt's `paint-stack`) from the
/// bottom of the stack up to the first one the program has written.
fn stack_free_bytes() -> usize {
    let (bottom, top) = (&raw const _stack_end, &raw const _stack_start);
    // SAFETY: `_stack_end.._stack_start` is the stack region (DTCM),
    // readable and word-aligned, painted by cortex-m-rt at reset.
    let used = unsafe { stack::high_water_of(bottom, top, 0xCCCC_CCCC) };
    (top as usize).saturating_sub(bottom as usize).saturating_sub(used)
}

#[entry]
fn main() -> ! {
    // Only the address is taken (the symbol is the layout check).
    let layout = &raw const __orbpose_stm32h743_layout;
    core::hint::black_box(layout);
    let _ = run();
    halt()
}

/// Boots, then runs the frame loop forever; returns only on a boot error
/// (after reporting it on the UART when that is up).
fn run() -> Result<Infallible, BootError> {
    let mut cp = cortex_m::Peripherals::take().ok_or(BootError::Peripherals)?;
    let dp = pac::Peripherals::take().ok_or(BootError::Peripherals)?;

    // 1. MPU and caches, before anything touches SRAM1–3.
    let dma_region = mpu::configure(&mut cp.MPU, &mut cp.SCB, &mut cp.CPUID);

    // 2. Power and clocks.
    let pwrcfg = dp.PWR.constrain().vos0(&dp.SYSCFG).freeze();
    let ccdr = dp
        .RCC
        .constrain()
        .use_hse(25.MHz())
        // VCOH (192–960 MHz on revision V): the medium-range VCO that the
        // default strategy picks tops out at 420 MHz.
        .pll1_strategy(PllConfigStrategy::Iterative)
        .sys_ck(SYS_CK_HZ.Hz())
        .hclk(240.MHz())
        .pll1_q_ck(160.MHz())
        .mco1_from_hsi48(24.MHz())
        .freeze(pwrcfg, &dp.SYSCFG);
    // SAFETY: RCC_AHB2ENR is not written by anything else after the HAL's
    // clock setup; this sets the DCMI clock and the SRAM1–3 allocation bits
    // (RM0433 §8.7.40), in a critical section, before DCMI or SRAM1–3 are
    // used.
    cortex_m::interrupt::free(|_| unsafe {
        (*pac::RCC::ptr())
            .ahb2enr
            .modify(|_, w| w.dcmien().set_bit().sram1en().set_bit().sram2en().set_bit().sram3en().set_bit());
    });
    let _ = ccdr.peripheral.DMA1.enable();
    let _ = ccdr.peripheral.DMA2.enable();
    let _ = ccdr.peripheral.SPI2.enable().reset();

    // 3. The clock and the watchdog.
    let cycles = clock::Cycles::start(cp.DCB, cp.DWT);
    let mut watchdog = IndependentWatchdog::new(dp.IWDG);
    watchdog.start(WATCHDOG_MS.millis());

    // Pins.
    let gpioa = dp.GPIOA.split(ccdr.peripheral.GPIOA);
    let gpiob = dp.GPIOB.split(ccdr.peripheral.GPIOB);
    let gpioc = dp.GPIOC.split(ccdr.peripheral.GPIOC);
    let gpiod = dp.GPIOD.split(ccdr.peripheral.GPIOD);
    let gpioe = dp.GPIOE.split(ccdr.peripheral.GPIOE);
    let _dcmi_pins = (
        gpioa.pa4.into_alternate::<13>().speed(Speed::VeryHigh),
        gpioa.pa6.into_alternate::<13>().speed(Speed::VeryHigh),
        gpiob.pb7.into_alternate::<13>().speed(Speed::VeryHigh),
        gpioc.pc6.into_alternate::<13>().speed(Speed::VeryHigh),
        gpioc.pc7.into_alternate::<13>().speed(Speed::VeryHigh),
        gpioe.pe0.into_alternate::<13>().speed(Speed::VeryHigh),
        gpioe.pe1.into_alternate::<13>().speed(Speed::VeryHigh),
        gpioe.pe4.into_alternate::<13>().speed(Speed::VeryHigh),
        gpiod.pd3.into_alternate::<13>().speed(Speed::VeryHigh),
        gpioe.pe5.into_alternate::<13>().speed(Speed::VeryHigh),
        gpioe.pe6.into_alternate::<13>().speed(Speed::VeryHigh),
    );
    let _xclk = gpioa.pa8.into_alternate::<0>().speed(Speed::VeryHigh);
    let mut power_down = gpioa.pa7.into_push_pull_output();
    power_down.set_low();
    let _spi_pins = (
        gpiob.pb13.into_alternate::<5>().speed(Speed::VeryHigh),
        gpiob.pb14.into_alternate::<5>().speed(Speed::VeryHigh),
    );
    let cs = gpiob.pb12.into_push_pull_output();
    let mut vsync = gpiod.pd8.into_pull_down_input();
    let mut syscfg = dp.SYSCFG;
    let mut exti = dp.EXTI;
    vsync.make_interrupt_source(&mut syscfg);
    vsync.trigger_on_edge(&mut exti, Edge::Rising);
    vsync.enable_interrupt(&mut exti);

    // 4. Telemetry.
    let serial = dp
        .USART1
        .serial(
            (gpioa.pa9.into_alternate::<7>(), gpioa.pa10.into_alternate::<7>()),
            115_200.bps(),
            ccdr.peripheral.USART1,
            &ccdr.clocks,
        )
        .map_err(|_| BootError::Uart)?;
    let (mut tx, _rx) = serial.split();
    let _ = writeln!(tx, "board=stm32h743 sys_ck={}", ccdr.clocks.sys_ck().raw());

    let result = boot_sensors_and_loop(
        &mut tx,
        BootParts {
            cp_syst: cp.SYST,
            core_hz: ccdr.clocks.c_ck().raw(),
            i2c: dp.I2C1.i2c(
                (gpiob.pb8.into_alternate_open_drain::<4>(), gpiob.pb9.into_alternate_open_drain::<4>()),
                100.kHz(),
                ccdr.peripheral.I2C1,
                &ccdr.clocks,
            ),
            dcmi: dp.DCMI,
            spi: dp.SPI2,
            dma1: dp.DMA1,
            dma2: dp.DMA2,
            dmamux: dp.DMAMUX1,
            cs,
            vsync,
            dma_region,
            cycles,
            watchdog,
        },
    );
    let Err(e) = result;
    let _ = writeln!(tx, "error=boot: {e}");
    Err(e)
}

/// What the second half of the boot takes.
struct BootParts {
    cp_syst: cortex_m::peripheral::SYST,
    /// The CPU clock, SysTick's source.
    core_hz: u32,
    i2c: stm32h7xx_hal::i2c::I2c<pac::I2C1>,
    dcmi: pac::DCMI,
    spi: pac::SPI2,
    dma1: pac::DMA1,
    dma2: pac::DMA2,
    dmamux: pac::DMAMUX1,
    cs: lepton_spi::ChipSelect,
    vsync: lepton_spi::Vsync,
    dma_region: mpu::NonCacheable,
    cycles: clock::Cycles,
    watchdog: IndependentWatchdog,
}

/// Steps 5 to 7: sensors, buffers, pipeline, loop.
fn boot_sensors_and_loop<W: Write>(tx: &mut W, parts: BootParts) -> Result<Infallible, BootError> {
    let BootParts { cp_syst, core_hz, i2c, dcmi, spi, dma1, dma2, dmamux, cs, vsync, dma_region, cycles, mut watchdog } =
        parts;

    // 5. Sensors, one after the other on the shared bus.
    let delay = cortex_m::delay::Delay::new(cp_syst, core_hz);
    let mut camera = ov5640::Ov5640::new(Eh1I2c(i2c), delay);
    if let Err(e) = camera.init(&ov5640::Config::BOARD) {
        let _ = writeln!(tx, "error=ov5640: {e}");
    }
    let (bus, delay) = camera.release();
    let mut lepton = lepton::Lepton::new(bus, delay);
    if let Err(e) = lepton.init(&lepton::Config::BOARD).and_then(|()| lepton.set(LEPTON_GPIO_MODE, &LEPTON_GPIO_VSYNC))
    {
        let _ = writeln!(tx, "error=lepton: {e}");
    }
    watchdog.feed();

    // 6. Buffers.
    let arena = ARENA.take(zeroed).ok_or(BootError::Buffers)?;
    let fused_rgb = FUSED_RGB.take(zeroed).ok_or(BootError::Buffers)?;
    let fused_value = FUSED_VALUE.take(zeroed).ok_or(BootError::Buffers)?;
    let infrared = INFRARED.take(zeroed).ok_or(BootError::Buffers)?;
    let orientation = ORIENTATION.take(zeroed).ok_or(BootError::Buffers)?;
    let reassembler = REASSEMBLER
        .take(|slot| {
            slot.write(Reassembler::new(false));
        })
        .ok_or(BootError::Buffers)?;
    let [v0, v1] = VISIBLE_DMA.take(zeroed).ok_or(BootError::Buffers)?;
    let [i0, i1] = INFRARED_DMA.take(zeroed).ok_or(BootError::Buffers)?;

    // 7. The pipeline, the captures, the loop.
    let blobs = flight::shipped_blobs().ok_or(BootError::Weights)?;
    let start = cycles.now();
    let vipe = blobs.validate(&mut arena[..]).map_err(BootError::Pipeline)?;
    let _ = writeln!(tx, "validate_cycles={}", cycles.now().saturating_sub(start));
    let config = LoopConfig::boresighted().map_err(|_| BootError::Config)?;

    let visible_stream =
        Stream::new(Controller::Dma2(dma2), 1, &dmamux, request::DCMI, DcmiDma::data_register(), Width::Word)
            .ok_or(BootError::Dma)?;
    let infrared_stream =
        Stream::new(Controller::Dma1(dma1), 0, &dmamux, request::SPI2_RX, LeptonSpiDma::data_register(), Width::Byte)
            .ok_or(BootError::Dma)?;
    let visible_dma = DcmiDma::new(dcmi, visible_stream, dma_region, dcmi::Sync::OV5640);
    let infrared_dma = LeptonSpiDma::new(spi, infrared_stream, cs, vsync, dma_region, SEGMENT_LEN);
    let visible =
        Capture::new(visible_dma, [v0, v1], VISIBLE_FRAME_LEN, CAPTURE_TIMEOUT).map_err(|_| BootError::Config)?;
    let infrared_capture =
        Capture::new(infrared_dma, [i0, i1], SEGMENT_LEN, CAPTURE_TIMEOUT).map_err(|_| BootError::Config)?;
    let mut buffers = LoopBuffers { arena, infrared, fused_value, fused_rgb, orientation, reassembler };
    let mut frame_loop = FrameLoop::new(visible, infrared_capture, config, blobs, vipe);
    loop {
        let result = frame_loop.step(&mut buffers, || cycles.now());
        let _ = report::write_frame(tx, &result, result.outcome.is_ok());
        let _ = writeln!(tx, "frame.{}.stack_free={}", result.frame, stack_free_bytes());
        watchdog.feed();
    }
}

/// Stops here; the watchdog, if it runs, resets the board.
fn halt() -> ! {
    loop {
        cortex_m::asm::wfi();
    }
}

#[exception]
unsafe fn HardFault(_frame: &ExceptionFrame) -> ! {
    halt()
}

#[panic_handler]
fn panic(_info: &PanicInfo<'_>) -> ! {
    halt()
}
