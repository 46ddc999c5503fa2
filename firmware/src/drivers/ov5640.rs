//! OmniVision OV5640 visible sensor: configuration over SCCB.
//!
//! SCCB is I2C for our purposes: 7-bit address [`ADDRESS`] (0x3C; 0x78 as
//! an 8-bit write address), 16-bit register addresses sent most significant
//! byte first, 8-bit values. A write is one transfer `[addr_hi, addr_lo,
//! value]`; a read writes the address and reads one byte back
//! (`write_read`, with a repeated start, as the Linux driver does).
//!
//! [`Ov5640::init`] brings the sensor from power-on to streaming the frame
//! the boards use (200×160 RGB565 on the DVP port, [`Config::BOARD`]):
//!
//! 1. validate the requested size (nothing touches the bus if it is bad);
//! 2. read the chip ID (0x300A/0x300B must be 0x56 0x40), so that a wrong
//!    device on the address is never written to;
//! 3. software reset ([`reg::SYSTEM_CTRL0`] = 0x82), wait
//!    [`RESET_DELAY_MS`], then software power-down (0x42) while
//!    configuring;
//! 4. [`INIT`]: clocks, pads, the analog core, the ISP, exposure control;
//! 5. [`WINDOW`]: a 2:1-subsampled 5:4 window of the array (1200×960),
//!    which the ISP scaler reduces to the output size (0x3808..0x380B);
//! 6. the output format (0x4300 and 0x501F);
//! 7. power up (0x3008 = 0x02).
//!
//! ## Where the values come from
//!
//! The register meanings are the OV5640 datasheet's (OmniVision,
//! "OV5640 datasheet", register tables of the system control, timing
//! control, format control and ISP top blocks). Values OmniVision documents
//! only by example (the analog core, the PLL, the AEC steps) are those of
//! the two well-known open-source drivers, cited per group below:
//! Linux `drivers/media/i2c/ov5640.c` (`ov5640_init_setting`,
//! `ov5640_dvp_formats`) and Espressif's `esp32-camera`
//! (`sensors/ov5640.c`, `sensors/private_include/ov5640_settings.h`:
//! `sensor_default_regs`, `set_pll`, `ratio_table`, `set_image_options`),
//! the latter being the one that drives the sensor over DVP at small sizes
//! from a microcontroller, as we do. The table here is our own selection:
//! no JPEG, no MIPI, no autofocus, no mains-flicker banding (there is no
//! mains light in orbit).

use core::fmt;

use embedded_hal::delay::DelayNs;
use embedded_hal::i2c::I2c;

/// 7-bit I2C (SCCB) address.
pub const ADDRESS: u8 = 0x3C;
/// The value of the chip-ID registers 0x300A (high) and 0x300B (low).
pub const CHIP_ID: u16 = 0x5640;
/// Wait after the software reset before the next access, in ms
/// (esp32-camera waits 10 ms).
pub const RESET_DELAY_MS: u32 = 10;
/// Widest output: the subsampled [`WINDOW`] is 1200 pixels wide and the ISP
/// scaler only scales down.
pub const MAX_WIDTH: u16 = 1200;
/// Tallest output (the [`WINDOW`]'s 960 lines).
pub const MAX_HEIGHT: u16 = 960;

/// Register addresses this driver names (OV5640 datasheet).
pub mod reg {
    /// SYSTEM CTROL0: bit 7 software reset, bit 6 software power-down.
    pub const SYSTEM_CTRL0: u16 = 0x3008;
    /// Chip ID, high byte (0x56).
    pub const CHIP_ID_HIGH: u16 = 0x300A;
    /// Chip ID, low byte (0x40).
    pub const CHIP_ID_LOW: u16 = 0x300B;
    /// SCCB SYSTEM CTRL1: bit 1 selects the PLL (1) or the pad clock (0).
    pub const SCCB_SYSTEM_CTRL1: u16 = 0x3103;
    /// TIMING DVPHO: DVP output width, bits 11:8 here, 7:0 at 0x3809.
    pub const TIMING_DVPHO: u16 = 0x3808;
    /// TIMING DVPVO: DVP output height, bits 10:8 here, 7:0 at 0x380B.
    pub const TIMING_DVPVO: u16 = 0x380A;
    /// FORMAT CONTROL 00: output format and byte order.
    pub const FORMAT_CONTROL00: u16 = 0x4300;
    /// ISP FORMAT MUX CONTROL: which ISP output feeds the formatter.
    pub const ISP_FORMAT_MUX: u16 = 0x501F;
    /// ISP CONTROL 01: bit 5 enables the scaler.
    pub const ISP_CONTROL01: u16 = 0x5001;
}

/// System-control values of [`reg::SYSTEM_CTRL0`].
const SW_RESET: u8 = 0x82;
const SW_POWER_DOWN: u8 = 0x42;
const SW_POWER_UP: u8 = 0x02;
/// [`reg::SCCB_SYSTEM_CTRL1`] = 0x11: system clock from the pad, before the
/// PLL is set up (first entry of Linux's `ov5640_init_setting`).
const CLOCK_FROM_PAD: u8 = 0x11;

/// Written after the reset, in order: `(register, value)`.
pub const INIT: &[(u16, u8)] = &[
    // Clock source: the PLL (Linux ov5640_init_setting: 0x3103 = 0x03).
    (0x3103, 0x03),
    // Pads: DVP data, VSYNC, HREF and PCLK as outputs, drive strength, and
    // the DVP polarity (esp32-camera sensor_default_regs: 0x3017/0x3018 =
    // 0xFF, DRIVE_CAPABILITY 0x302C = 0xC3, CLOCK_POL_CONTROL 0x4740 = 0x21).
    (0x3017, 0xFF),
    (0x3018, 0xFF),
    (0x302C, 0xC3),
    (0x4740, 0x21),
    // Analog core: OmniVision's reference values, undocumented in the
    // datasheet (Linux ov5640_init_setting; 0x3600/0x3601 and 0x3634 as in
    // esp32-camera sensor_default_regs too).
    (0x3630, 0x36),
    (0x3631, 0x0E),
    (0x3632, 0xE2),
    (0x3633, 0x12),
    (0x3621, 0xE0),
    (0x3704, 0xA0),
    (0x3703, 0x5A),
    (0x3715, 0x78),
    (0x3717, 0x01),
    (0x370B, 0x60),
    (0x3705, 0x1A),
    (0x3905, 0x02),
    (0x3906, 0x10),
    (0x3901, 0x0A),
    (0x3731, 0x12),
    (0x3600, 0x08),
    (0x3601, 0x33),
    (0x302D, 0x60),
    (0x3620, 0x52),
    (0x371B, 0x20),
    (0x471C, 0x50),
    (0x3635, 0x13),
    (0x3636, 0x03),
    (0x3634, 0x40),
    (0x3622, 0x01),
    (0x370C, 0x02),
    // System resets and clock enables: the JPEG and MIPI blocks stay in
    // reset with their clocks off for uncompressed DVP output
    // (esp32-camera sensor_default_regs: 0x3000 = 0x00, 0x3002 = 0x1C,
    // 0x3004 = 0xFF, 0x3006 = 0xC3).
    (0x3000, 0x00),
    (0x3002, 0x1C),
    (0x3004, 0xFF),
    (0x3006, 0xC3),
    // PLL for a small DVP frame from a 20–24 MHz XCLK (esp32-camera
    // set_pll for frames below QVGA: multiplier 20, system divider 1,
    // pre-divider 1, PCLK root divider 2, manual PCLK divider 8):
    // 0x3034 10-bit charge-pump mode, 0x3035 system/MIPI dividers,
    // 0x3036 multiplier, 0x3037 pre-divider and root divider,
    // 0x3108 PCLK/SCLK root dividers, 0x3824 DVP PCLK divider,
    // 0x460C manual PCLK divider and no JPEG footer.
    (0x3039, 0x00),
    (0x3034, 0x1A),
    (0x3035, 0x11),
    (0x3036, 0x14),
    (0x3037, 0x01),
    (0x3108, 0x16),
    (0x3824, 0x08),
    (0x460C, 0x22),
    // ISP: lens correction, gamma, black/white pixel cancelling, colour
    // interpolation (0x5000 = 0xA7); special digital effects, the scaler
    // (bit 5), UV average, colour matrix, AWB (0x5001 = 0xA3)
    // (esp32-camera sensor_default_regs).
    (0x5000, 0xA7),
    (reg::ISP_CONTROL01, 0xA3),
    // AEC/AGC: target window, step and gain ceiling (values shared by
    // Linux ov5640_init_setting and esp32-camera sensor_default_regs).
    (0x3A02, 0x03),
    (0x3A03, 0xD8),
    (0x3A08, 0x01),
    (0x3A09, 0x27),
    (0x3A0A, 0x00),
    (0x3A0B, 0xF6),
    (0x3A0D, 0x04),
    (0x3A0E, 0x03),
    (0x3A0F, 0x30),
    (0x3A10, 0x28),
    (0x3A11, 0x60),
    (0x3A13, 0x43),
    (0x3A14, 0x03),
    (0x3A15, 0xD8),
    (0x3A18, 0x00),
    (0x3A19, 0xF8),
    (0x3A1B, 0x30),
    (0x3A1E, 0x26),
    (0x3A1F, 0x14),
    // Black level calibration (both drivers: 0x4001 = 0x02, 0x4004 = 0x02).
    (0x4001, 0x02),
    (0x4004, 0x02),
];

/// The sensor window, 2:1 subsampled: array columns 80..=2543 and rows
/// 0..=1951 (esp32-camera `ratio_table`, 5:4 row), offsets and totals
/// halved for subsampling as esp32-camera `set_framesize` does, binning
/// on and no flip/mirror (`set_image_options`). 1200×960 before scaling.
pub const WINDOW: &[(u16, u8)] = &[
    // X start 80, Y start 0, X end 2543, Y end 1951.
    (0x3800, 0x00),
    (0x3801, 0x50),
    (0x3802, 0x00),
    (0x3803, 0x00),
    (0x3804, 0x09),
    (0x3805, 0xEF),
    (0x3806, 0x07),
    (0x3807, 0x9F),
    // ISP offsets 16, 8.
    (0x3810, 0x00),
    (0x3811, 0x10),
    (0x3812, 0x00),
    (0x3813, 0x08),
    // HTS 2060, VTS 984.
    (0x380C, 0x08),
    (0x380D, 0x0C),
    (0x380E, 0x03),
    (0x380F, 0xD8),
    // X/Y increments: odd 3, even 1 (2:1 subsampling).
    (0x3814, 0x31),
    (0x3815, 0x31),
    // TIMING TC REG20/21: vertical and horizontal binning, no flip, no
    // mirror; 0x4514/0x4520 the values that go with binning.
    (0x3820, 0x01),
    (0x3821, 0x01),
    (0x4514, 0xAA),
    (0x4520, 0x0B),
];

/// DVP output format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum PixelFormat {
    /// RGB565, most significant byte first (`{r[4:0], g[5:3]}, {g[2:0],
    /// b[4:0]}`): `orbpose_core::frame::ByteOrder::BigEndian`.
    Rgb565,
    /// YUV 4:2:2 in YUYV order, as `orbpose_core::frame::yuv422_to_rgb888`
    /// expects.
    Yuv422,
}

impl PixelFormat {
    /// `(FORMAT CONTROL 00, ISP FORMAT MUX)` (Linux `ov5640_dvp_formats`:
    /// `MEDIA_BUS_FMT_RGB565_2X8_BE` = 0x61 with the RGB mux (1),
    /// `MEDIA_BUS_FMT_YUYV8_2X8` = 0x30 with the YUV422 mux (0)).
    #[must_use]
    pub const fn registers(self) -> (u8, u8) {
        match self {
            Self::Rgb565 => (0x61, 0x01),
            Self::Yuv422 => (0x30, 0x00),
        }
    }
}

/// What [`Ov5640::init`] sets up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Config {
    /// Output format.
    pub format: PixelFormat,
    /// Output width in pixels: even, `2..=MAX_WIDTH`.
    pub width: u16,
    /// Output height in lines: `1..=MAX_HEIGHT`.
    pub height: u16,
}

impl Config {
    /// What the boards use: 200×160 RGB565.
    pub const BOARD: Self = Self { format: PixelFormat::Rgb565, width: 200, height: 160 };
}

impl Default for Config {
    fn default() -> Self {
        Self::BOARD
    }
}

/// Why the sensor could not be configured.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum Ov5640Error<E> {
    /// The bus failed.
    I2c(E),
    /// The chip-ID registers do not read 0x5640: no OV5640 at the address.
    WrongChipId {
        /// What 0x300A/0x300B held.
        found: u16,
    },
    /// An output size of zero, an odd width, or larger than
    /// [`MAX_WIDTH`]×[`MAX_HEIGHT`].
    OutputSize {
        /// The width asked for.
        width: u16,
        /// The height asked for.
        height: u16,
    },
}

impl<E: fmt::Debug> fmt::Display for Ov5640Error<E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::I2c(e) => write!(f, "OV5640: I2C error: {e:?}"),
            Self::WrongChipId { found } => write!(f, "OV5640: chip ID {found:#06x}, expected {CHIP_ID:#06x}"),
            Self::OutputSize { width, height } => write!(f, "OV5640: output size {width}x{height} not supported"),
        }
    }
}

impl<E: fmt::Debug> core::error::Error for Ov5640Error<E> {}

/// The OV5640 on an I2C bus.
#[derive(Debug)]
pub struct Ov5640<I2C, D> {
    i2c: I2C,
    delay: D,
}

impl<I2C: I2c, D: DelayNs> Ov5640<I2C, D> {
    /// The driver; touches nothing until called.
    pub const fn new(i2c: I2C, delay: D) -> Self {
        Self { i2c, delay }
    }

    /// Gives the bus and the delay back.
    pub fn release(self) -> (I2C, D) {
        (self.i2c, self.delay)
    }

    /// Reads one register.
    pub fn read_register(&mut self, register: u16) -> Result<u8, Ov5640Error<I2C::Error>> {
        let mut value = [0u8];
        self.i2c.write_read(ADDRESS, &register.to_be_bytes(), &mut value).map_err(Ov5640Error::I2c)?;
        let [value] = value;
        Ok(value)
    }

    /// Writes one register.
    pub fn write_register(&mut self, register: u16, value: u8) -> Result<(), Ov5640Error<I2C::Error>> {
        let [hi, lo] = register.to_be_bytes();
        self.i2c.write(ADDRESS, &[hi, lo, value]).map_err(Ov5640Error::I2c)
    }

    fn write_table(&mut self, table: &[(u16, u8)]) -> Result<(), Ov5640Error<I2C::Error>> {
        table.iter().try_for_each(|&(register, value)| self.write_register(register, value))
    }

    /// The chip ID, high byte first (0x5640 for an OV5640).
    pub fn chip_id(&mut self) -> Result<u16, Ov5640Error<I2C::Error>> {
        let high = self.read_register(reg::CHIP_ID_HIGH)?;
        let low = self.read_register(reg::CHIP_ID_LOW)?;
        Ok(u16::from_be_bytes([high, low]))
    }

    /// Resets and configures the sensor (module docs: the sequence). On an
    /// error the sensor may be half configured: call `init` again.
    pub fn init(&mut self, config: &Config) -> Result<(), Ov5640Error<I2C::Error>> {
        check_size(config.width, config.height)?;
        let found = self.chip_id()?;
        if found != CHIP_ID {
            return Err(Ov5640Error::WrongChipId { found });
        }
        self.write_register(reg::SCCB_SYSTEM_CTRL1, CLOCK_FROM_PAD)?;
        self.write_register(reg::SYSTEM_CTRL0, SW_RESET)?;
        self.delay.delay_ms(RESET_DELAY_MS);
        self.write_register(reg::SYSTEM_CTRL0, SW_POWER_DOWN)?;
        self.write_table(INIT)?;
        self.write_table(WINDOW)?;
        self.set_output_size(config.width, config.height)?;
        self.set_format(config.format)?;
        self.write_register(reg::SYSTEM_CTRL0, SW_POWER_UP)
    }

    /// Sets the output format.
    pub fn set_format(&mut self, format: PixelFormat) -> Result<(), Ov5640Error<I2C::Error>> {
        let (control, mux) = format.registers();
        self.write_register(reg::FORMAT_CONTROL00, control)?;
        self.write_register(reg::ISP_FORMAT_MUX, mux)
    }

    /// Sets the DVP output size, which the ISP scaler produces from the
    /// [`WINDOW`]. Refused (nothing written) unless the width is even and in
    /// `2..=MAX_WIDTH` and the height in `1..=MAX_HEIGHT`.
    pub fn set_output_size(&mut self, width: u16, height: u16) -> Result<(), Ov5640Error<I2C::Error>> {
        check_size(width, height)?;
        let ([w_hi, w_lo], [h_hi, h_lo]) = (width.to_be_bytes(), height.to_be_bytes());
        self.write_table(&[
            (reg::TIMING_DVPHO, w_hi),
            (reg::TIMING_DVPHO + 1, w_lo),
            (reg::TIMING_DVPVO, h_hi),
            (reg::TIMING_DVPVO + 1, h_lo),
        ])
    }
}

fn check_size<E>(width: u16, height: u16) -> Result<(), Ov5640Error<E>> {
    if width == 0 || !width.is_multiple_of(2) || width > MAX_WIDTH || height == 0 || height > MAX_HEIGHT {
        return Err(Ov5640Error::OutputSize { width, height });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use embedded_hal::i2c::ErrorKind;
    use embedded_hal_mock::eh1::delay::{CheckedDelay, NoopDelay, Transaction as DelayTransaction};
    use embedded_hal_mock::eh1::i2c::{Mock as I2cMock, Transaction as I2cTransaction};
    use std::vec;
    use std::vec::Vec;

    fn write(register: u16, value: u8) -> I2cTransaction {
        let [hi, lo] = register.to_be_bytes();
        I2cTransaction::write(ADDRESS, vec![hi, lo, value])
    }

    fn read(register: u16, value: u8) -> I2cTransaction {
        I2cTransaction::write_read(ADDRESS, register.to_be_bytes().to_vec(), vec![value])
    }

    #[test]
    fn init_writes_the_documented_sequence() {
        let mut expected =
            vec![read(0x300A, 0x56), read(0x300B, 0x40), write(0x3103, 0x11), write(0x3008, 0x82), write(0x3008, 0x42)];
        expected.extend(INIT.iter().map(|&(r, v)| write(r, v)));
        expected.extend(WINDOW.iter().map(|&(r, v)| write(r, v)));
        expected.extend([
            // 200 × 160.
            write(0x3808, 0x00),
            write(0x3809, 0xC8),
            write(0x380A, 0x00),
            write(0x380B, 0xA0),
            // RGB565, big-endian, from the ISP's RGB output.
            write(0x4300, 0x61),
            write(0x501F, 0x01),
            write(0x3008, 0x02),
        ]);
        let mut i2c = I2cMock::new(&expected);
        let mut delay = CheckedDelay::new(&[DelayTransaction::delay_ms(10)]);
        let mut camera = Ov5640::new(i2c.clone(), delay.clone());
        assert_eq!(camera.init(&Config::BOARD), Ok(()));
        i2c.done();
        delay.done();
        // The entries the output depends on.
        assert!(INIT.contains(&(0x5001, 0xA3)), "ISP scaler enabled (0x5001 bit 5)");
        assert!(INIT.contains(&(0x3103, 0x03)), "system clock from the PLL");
        assert_eq!(Config::default(), Config { format: PixelFormat::Rgb565, width: 200, height: 160 });
        // Every table register is written once (no accidental duplicates).
        let mut regs: Vec<u16> = INIT.iter().chain(WINDOW).map(|&(r, _)| r).collect();
        regs.sort_unstable();
        assert!(regs.windows(2).all(|w| w[0] != w[1]));
    }

    #[test]
    fn wrong_chip_id_is_an_error_and_nothing_is_written() {
        // An OV2640-like answer: 0x26 0x42.
        let expected = [read(0x300A, 0x26), read(0x300B, 0x42)];
        let mut i2c = I2cMock::new(&expected);
        let mut camera = Ov5640::new(i2c.clone(), NoopDelay::new());
        assert_eq!(camera.init(&Config::BOARD), Err(Ov5640Error::WrongChipId { found: 0x2642 }));
        i2c.done();
    }

    #[test]
    fn yuv422_and_other_sizes() {
        let expected = [
            write(0x4300, 0x30),
            write(0x501F, 0x00),
            write(0x3808, 0x04),
            write(0x3809, 0xB0),
            write(0x380A, 0x03),
            write(0x380B, 0xC0),
        ];
        let mut i2c = I2cMock::new(&expected);
        let mut camera = Ov5640::new(i2c.clone(), NoopDelay::new());
        assert_eq!(camera.set_format(PixelFormat::Yuv422), Ok(()));
        assert_eq!(camera.set_output_size(MAX_WIDTH, MAX_HEIGHT), Ok(()));
        // Refused before any bus traffic: the mock has no more expectations.
        for (w, h) in [(0, 160), (201, 160), (1202, 960), (200, 0), (200, 961)] {
            assert_eq!(camera.set_output_size(w, h), Err(Ov5640Error::OutputSize { width: w, height: h }));
            let bad = Config { width: w, height: h, ..Config::BOARD };
            assert_eq!(camera.init(&bad), Err(Ov5640Error::OutputSize { width: w, height: h }));
        }
        i2c.done();
    }

    #[test]
    fn bus_errors_are_values() {
        let expected = [read(0x300A, 0x56), read(0x300B, 0x40), write(0x3103, 0x11).with_error(ErrorKind::Other)];
        let mut i2c = I2cMock::new(&expected);
        let mut camera = Ov5640::new(i2c.clone(), NoopDelay::new());
        let err = camera.init(&Config::BOARD);
        assert_eq!(err, Err(Ov5640Error::I2c(ErrorKind::Other)));
        i2c.done();
        let text = std::format!("{}", Ov5640Error::<ErrorKind>::WrongChipId { found: 0x2642 });
        assert_eq!(text, "OV5640: chip ID 0x2642, expected 0x5640");
    }
}
