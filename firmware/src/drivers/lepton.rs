//! FLIR Lepton 3.5: the Command and Control Interface (CCI) over I2C.
//!
//! The CCI is a set of 16-bit registers at I2C address [`ADDRESS`] (0x2A),
//! addresses and values big-endian on the wire (FLIR, "Lepton Software
//! Interface Description Document", the CCI register section; FLIR's
//! Lepton SDK `LEPTON_I2C_Reg.h`):
//!
//! | register | address | |
//! |---|---|---|
//! | STATUS | 0x0002 | bit 0 BUSY, bit 1 boot mode, bit 2 booted, bits 15:8 the last command's result (`i8`, 0 = OK) |
//! | COMMAND | 0x0004 | writing it starts a command |
//! | DATA LENGTH | 0x0006 | the command's data, in 16-bit words |
//! | DATA 0..15 | 0x0008..0x0026 | the data, word 0 first |
//!
//! A command word is `module ID | command ID | type` with the type in bits
//! 1:0 (GET 0, SET 1, RUN 2); the OEM and RAD modules also carry bit 14.
//! The protocol (the SDK's `LEP_I2C_GetAttribute`, `LEP_I2C_SetAttribute`,
//! `LEP_I2C_RunCommand`): wait until STATUS is not BUSY; for SET write the
//! data to DATA 0..; write DATA LENGTH (0 for RUN); write COMMAND; wait until
//! not BUSY again; a non-zero result byte is an error; for GET read the data
//! back from DATA 0... Multi-word values are sent least significant word
//! first (a 32-bit enum is `[value & 0xFFFF, value >> 16]`).
//!
//! Every wait here is a bounded number of STATUS polls with a
//! [`POLL_INTERVAL_US`] delay between them ([`DEFAULT_BUSY_POLLS`],
//! [`DEFAULT_BOOT_POLLS`], adjustable with [`Lepton::with_poll_limits`]):
//! a camera stuck BUSY gives [`LeptonError::Timeout`], never a hang.

use core::fmt;

use embedded_hal::delay::DelayNs;
use embedded_hal::i2c::I2c;

/// 7-bit I2C address of the CCI.
pub const ADDRESS: u8 = 0x2A;
/// Data words a command can carry in the DATA registers.
pub const MAX_DATA_WORDS: usize = 16;
/// Delay between two STATUS polls, in µs.
pub const POLL_INTERVAL_US: u32 = 1_000;
/// STATUS polls before a command gives up waiting for BUSY to clear (about
/// one second).
pub const DEFAULT_BUSY_POLLS: u32 = 1_000;
/// STATUS polls before [`Lepton::wait_for_boot`] gives up (about five
/// seconds; the camera needs about one after power-up or reset).
pub const DEFAULT_BOOT_POLLS: u32 = 5_000;

/// CCI register addresses.
pub mod reg {
    /// Power on/off control.
    pub const POWER: u16 = 0x0000;
    /// Status: BUSY, boot state, last result.
    pub const STATUS: u16 = 0x0002;
    /// Command word.
    pub const COMMAND: u16 = 0x0004;
    /// Data length in 16-bit words.
    pub const DATA_LENGTH: u16 = 0x0006;
    /// First data register; DATA n is at `DATA_0 + 2n`.
    pub const DATA_0: u16 = 0x0008;
}

/// STATUS bits.
pub mod status {
    /// A command is in progress.
    pub const BUSY: u16 = 0x0001;
    /// Booted from the internal ROM (normal mode).
    pub const BOOT_MODE: u16 = 0x0002;
    /// Boot complete.
    pub const BOOTED: u16 = 0x0004;
}

/// Command IDs (type bits zero) from the Software IDD, as the SDK's
/// `LEPTON_SYS.h`, `LEPTON_AGC.h` and `LEPTON_OEM.h` name them.
pub mod command {
    /// AGC enable state (`LEP_CID_AGC_ENABLE_STATE`, 2 words: 0 off, 1 on).
    pub const AGC_ENABLE: u16 = 0x0100;
    /// Ping (`LEP_CID_SYS_PING`, RUN, no data).
    pub const SYS_PING: u16 = 0x0200;
    /// Camera status (`LEP_CID_SYS_CAM_STATUS`, 4 words).
    pub const SYS_CAM_STATUS: u16 = 0x0204;
    /// FLIR serial number (`LEP_CID_SYS_FLIR_SERIAL_NUMBER`, 4 words, u64).
    pub const SYS_SERIAL_NUMBER: u16 = 0x0208;
    /// Uptime in ms (`LEP_CID_SYS_CAM_UPTIME`, 2 words, u32).
    pub const SYS_UPTIME: u16 = 0x020C;
    /// Telemetry enable state (`LEP_CID_SYS_TELEMETRY_ENABLE_STATE`, 2
    /// words: 0 off, 1 on).
    pub const SYS_TELEMETRY_ENABLE: u16 = 0x0218;
    /// Telemetry location (`LEP_CID_SYS_TELEMETRY_LOCATION`, 2 words: 0
    /// header, 1 footer).
    pub const SYS_TELEMETRY_LOCATION: u16 = 0x021C;
    /// Video output format (`LEP_CID_OEM_VIDEO_OUTPUT_FORMAT`: OEM module
    /// 0x0800, OEM bit 0x4000, command 0x28; 2 words, [`super::VideoFormat`]).
    pub const OEM_VIDEO_OUTPUT_FORMAT: u16 = 0x4828;
}

/// What a command does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[repr(u16)]
pub enum CommandType {
    /// Read an attribute.
    Get = 0,
    /// Write an attribute.
    Set = 1,
    /// Run an action.
    Run = 2,
}

/// The command word of `id` (its type bits ignored) with `kind`.
#[must_use]
pub const fn command_word(id: u16, kind: CommandType) -> u16 {
    (id & !0x0003) | kind as u16
}

/// Video output formats (`LEP_OEM_VIDEO_OUTPUT_FORMAT_E`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[repr(u16)]
pub enum VideoFormat {
    /// 24-bit pseudo-colour (needs AGC).
    Rgb888 = 3,
    /// 14-bit counts, what `orbpose_core::vospi` and `orbpose_core::ir`
    /// take.
    Raw14 = 7,
}

/// Where the telemetry rows go, if anywhere.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Telemetry {
    /// No telemetry rows (60 packets a segment).
    Disabled,
    /// Telemetry before the image.
    Header,
    /// Telemetry after the image (61 packets a segment:
    /// `orbpose_core::vospi::Reassembler::new(true)`).
    Footer,
}

/// What [`Lepton::init`] sets up. AGC is always turned off and the video
/// format set to RAW14: the pipeline does its own AGC on 14-bit counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Config {
    /// Telemetry rows.
    pub telemetry: Telemetry,
}

impl Config {
    /// What the boards use: no telemetry.
    pub const BOARD: Self = Self { telemetry: Telemetry::Disabled };
}

impl Default for Config {
    fn default() -> Self {
        Self::BOARD
    }
}

/// Why a CCI command failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum LeptonError<E> {
    /// The bus failed.
    I2c(E),
    /// STATUS stayed BUSY (or not booted) for the whole poll budget.
    Timeout,
    /// The camera refused the command: its result code (`LEP_RESULT`, e.g.
    /// −3 range error, −7 undefined function, −10 command not allowed).
    Camera {
        /// The result byte of STATUS, as a signed value.
        code: i8,
    },
    /// More data words than the DATA registers hold ([`MAX_DATA_WORDS`]).
    DataLength {
        /// The words asked for.
        words: usize,
    },
    /// A GET returned a value outside its enumeration.
    BadResponse {
        /// The value read.
        value: u32,
    },
}

impl<E: fmt::Debug> fmt::Display for LeptonError<E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::I2c(e) => write!(f, "Lepton CCI: I2C error: {e:?}"),
            Self::Timeout => f.write_str("Lepton CCI: camera stayed busy or did not boot"),
            Self::Camera { code } => write!(f, "Lepton CCI: command failed with result {code}"),
            Self::DataLength { words } => write!(f, "Lepton CCI: {words} data words, at most {MAX_DATA_WORDS}"),
            Self::BadResponse { value } => write!(f, "Lepton CCI: unexpected value {value}"),
        }
    }
}

impl<E: fmt::Debug> core::error::Error for LeptonError<E> {}

/// The Lepton's CCI on an I2C bus.
#[derive(Debug)]
pub struct Lepton<I2C, D> {
    i2c: I2C,
    delay: D,
    busy_polls: u32,
    boot_polls: u32,
}

impl<I2C: I2c, D: DelayNs> Lepton<I2C, D> {
    /// The driver with the default poll budgets; touches nothing until
    /// called.
    pub const fn new(i2c: I2C, delay: D) -> Self {
        Self { i2c, delay, busy_polls: DEFAULT_BUSY_POLLS, boot_polls: DEFAULT_BOOT_POLLS }
    }

    /// Other poll budgets (each at least 1).
    #[must_use]
    pub fn with_poll_limits(self, busy_polls: u32, boot_polls: u32) -> Self {
        Self { busy_polls: busy_polls.max(1), boot_polls: boot_polls.max(1), ..self }
    }

    /// Gives the bus and the delay back.
    pub fn release(self) -> (I2C, D) {
        (self.i2c, self.delay)
    }

    /// Reads one CCI register.
    pub fn read_register(&mut self, register: u16) -> Result<u16, LeptonError<I2C::Error>> {
        let mut value = [0u8; 2];
        self.i2c.write_read(ADDRESS, &register.to_be_bytes(), &mut value).map_err(LeptonError::I2c)?;
        Ok(u16::from_be_bytes(value))
    }

    /// Writes one CCI register.
    pub fn write_register(&mut self, register: u16, value: u16) -> Result<(), LeptonError<I2C::Error>> {
        let ([r_hi, r_lo], [v_hi, v_lo]) = (register.to_be_bytes(), value.to_be_bytes());
        self.i2c.write(ADDRESS, &[r_hi, r_lo, v_hi, v_lo]).map_err(LeptonError::I2c)
    }

    /// The STATUS register.
    pub fn status(&mut self) -> Result<u16, LeptonError<I2C::Error>> {
        self.read_register(reg::STATUS)
    }

    /// Polls STATUS until BUSY clears, at most `busy_polls` times.
    fn wait_idle(&mut self) -> Result<u16, LeptonError<I2C::Error>> {
        for _ in 0..self.busy_polls {
            let s = self.status()?;
            if s & status::BUSY == 0 {
                return Ok(s);
            }
            self.delay.delay_us(POLL_INTERVAL_US);
        }
        Err(LeptonError::Timeout)
    }

    /// Polls STATUS until the camera reports booted and not busy, at most
    /// `boot_polls` times. The bus may NACK while the camera boots: such
    /// errors count as "not yet", and the last one is returned if the
    /// budget runs out on it.
    pub fn wait_for_boot(&mut self) -> Result<(), LeptonError<I2C::Error>> {
        let mut last = LeptonError::Timeout;
        for _ in 0..self.boot_polls {
            match self.status() {
                Ok(s) if s & status::BOOTED != 0 && s & status::BUSY == 0 => return Ok(()),
                Ok(_) => last = LeptonError::Timeout,
                Err(e) => last = e,
            }
            self.delay.delay_us(POLL_INTERVAL_US);
        }
        Err(last)
    }

    /// Runs one command (module docs: the protocol). `data` is written for
    /// SET, filled for GET, and must be empty for RUN.
    fn command(&mut self, id: u16, kind: CommandType, data: &mut [u16]) -> Result<(), LeptonError<I2C::Error>> {
        let words = data.len();
        if words > MAX_DATA_WORDS || (kind == CommandType::Run && words != 0) {
            return Err(LeptonError::DataLength { words });
        }
        self.wait_idle()?;
        let mut buf = [0u8; 2 + 2 * MAX_DATA_WORDS];
        if kind == CommandType::Set {
            let (head, body) = buf.split_at_mut(2);
            head.copy_from_slice(&reg::DATA_0.to_be_bytes());
            for (dst, w) in body.chunks_exact_mut(2).zip(data.iter()) {
                dst.copy_from_slice(&w.to_be_bytes());
            }
            let frame = buf.get(..2 + 2 * words).unwrap_or(&[]);
            self.i2c.write(ADDRESS, frame).map_err(LeptonError::I2c)?;
        }
        // words ≤ 16 (checked above), so the cast is exact.
        self.write_register(reg::DATA_LENGTH, words as u16)?;
        self.write_register(reg::COMMAND, command_word(id, kind))?;
        let s = self.wait_idle()?;
        let code = (s >> 8) as u8 as i8;
        if code != 0 {
            return Err(LeptonError::Camera { code });
        }
        if kind == CommandType::Get && words > 0 {
            let bytes = buf.get_mut(..2 * words).unwrap_or(&mut []);
            self.i2c.write_read(ADDRESS, &reg::DATA_0.to_be_bytes(), bytes).map_err(LeptonError::I2c)?;
            for (w, b) in data.iter_mut().zip(bytes.chunks_exact(2)) {
                if let [hi, lo] = *b {
                    *w = u16::from_be_bytes([hi, lo]);
                }
            }
        }
        Ok(())
    }

    /// GET: reads `out.len()` (≤ 16) words of attribute `id`.
    pub fn get(&mut self, id: u16, out: &mut [u16]) -> Result<(), LeptonError<I2C::Error>> {
        self.command(id, CommandType::Get, out)
    }

    /// SET: writes `data` (≤ 16 words) to attribute `id`.
    pub fn set(&mut self, id: u16, data: &[u16]) -> Result<(), LeptonError<I2C::Error>> {
        let mut copy = [0u16; MAX_DATA_WORDS];
        let Some(words) = copy.get_mut(..data.len()) else {
            return Err(LeptonError::DataLength { words: data.len() });
        };
        words.copy_from_slice(data);
        self.command(id, CommandType::Set, words)
    }

    /// RUN: runs action `id`.
    pub fn run(&mut self, id: u16) -> Result<(), LeptonError<I2C::Error>> {
        self.command(id, CommandType::Run, &mut [])
    }

    fn get_u32(&mut self, id: u16) -> Result<u32, LeptonError<I2C::Error>> {
        let mut w = [0u16; 2];
        self.get(id, &mut w)?;
        Ok(u32::from(w[1]) << 16 | u32::from(w[0]))
    }

    fn set_u32(&mut self, id: u16, value: u32) -> Result<(), LeptonError<I2C::Error>> {
        self.set(id, &[value as u16, (value >> 16) as u16])
    }

    /// SYS ping: the camera answers a RUN with result OK.
    pub fn ping(&mut self) -> Result<(), LeptonError<I2C::Error>> {
        self.run(command::SYS_PING)
    }

    /// Milliseconds since the camera booted.
    pub fn uptime_ms(&mut self) -> Result<u32, LeptonError<I2C::Error>> {
        self.get_u32(command::SYS_UPTIME)
    }

    /// The FLIR serial number.
    pub fn serial_number(&mut self) -> Result<u64, LeptonError<I2C::Error>> {
        let mut w = [0u16; 4];
        self.get(command::SYS_SERIAL_NUMBER, &mut w)?;
        Ok(w.iter().rev().fold(0u64, |acc, &x| acc << 16 | u64::from(x)))
    }

    /// Turns AGC on or off (off for RAW14 counts).
    pub fn set_agc(&mut self, enabled: bool) -> Result<(), LeptonError<I2C::Error>> {
        self.set_u32(command::AGC_ENABLE, u32::from(enabled))
    }

    /// Sets the VoSPI video format.
    pub fn set_video_format(&mut self, format: VideoFormat) -> Result<(), LeptonError<I2C::Error>> {
        self.set_u32(command::OEM_VIDEO_OUTPUT_FORMAT, format as u32)
    }

    /// Enables telemetry rows at a location, or disables them.
    pub fn set_telemetry(&mut self, telemetry: Telemetry) -> Result<(), LeptonError<I2C::Error>> {
        let location = match telemetry {
            Telemetry::Disabled => return self.set_u32(command::SYS_TELEMETRY_ENABLE, 0),
            Telemetry::Header => 0,
            Telemetry::Footer => 1,
        };
        self.set_u32(command::SYS_TELEMETRY_LOCATION, location)?;
        self.set_u32(command::SYS_TELEMETRY_ENABLE, 1)
    }

    /// The telemetry setting the camera reports.
    pub fn telemetry(&mut self) -> Result<Telemetry, LeptonError<I2C::Error>> {
        match self.get_u32(command::SYS_TELEMETRY_ENABLE)? {
            0 => return Ok(Telemetry::Disabled),
            1 => {}
            value => return Err(LeptonError::BadResponse { value }),
        }
        match self.get_u32(command::SYS_TELEMETRY_LOCATION)? {
            0 => Ok(Telemetry::Header),
            1 => Ok(Telemetry::Footer),
            value => Err(LeptonError::BadResponse { value }),
        }
    }

    /// Waits for boot, pings, turns AGC off, selects RAW14 and sets up
    /// telemetry.
    pub fn init(&mut self, config: &Config) -> Result<(), LeptonError<I2C::Error>> {
        self.wait_for_boot()?;
        self.ping()?;
        self.set_agc(false)?;
        self.set_video_format(VideoFormat::Raw14)?;
        self.set_telemetry(config.telemetry)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use embedded_hal::i2c::ErrorKind;
    use embedded_hal_mock::eh1::delay::{CheckedDelay, NoopDelay, Transaction as DelayTransaction};
    use embedded_hal_mock::eh1::i2c::{Mock as I2cMock, Transaction as I2cTransaction};
    use std::vec;
    use std::vec::Vec;

    /// Booted from ROM, not busy, result OK.
    const IDLE: u16 = status::BOOTED | status::BOOT_MODE;

    fn status_read(value: u16) -> I2cTransaction {
        I2cTransaction::write_read(ADDRESS, vec![0x00, 0x02], value.to_be_bytes().to_vec())
    }

    fn reg_write(register: u16, value: u16) -> I2cTransaction {
        let mut bytes = register.to_be_bytes().to_vec();
        bytes.extend(value.to_be_bytes());
        I2cTransaction::write(ADDRESS, bytes)
    }

    fn data_write(words: &[u16]) -> I2cTransaction {
        let mut bytes = vec![0x00, 0x08];
        bytes.extend(words.iter().flat_map(|w| w.to_be_bytes()));
        I2cTransaction::write(ADDRESS, bytes)
    }

    fn data_read(words: &[u16]) -> I2cTransaction {
        I2cTransaction::write_read(ADDRESS, vec![0x00, 0x08], words.iter().flat_map(|w| w.to_be_bytes()).collect())
    }

    /// The transactions of a SET of `words` with command word `word`.
    fn set(word: u16, words: &[u16]) -> Vec<I2cTransaction> {
        vec![
            status_read(IDLE),
            data_write(words),
            reg_write(0x0006, words.len() as u16),
            reg_write(0x0004, word),
            status_read(IDLE),
        ]
    }

    #[test]
    fn init_runs_the_documented_commands() {
        let mut expected = vec![
            // Boot: not yet booted, then booted.
            status_read(status::BOOT_MODE),
            status_read(IDLE),
            // Ping: RUN 0x0202, no data; the camera is busy for one poll.
            status_read(IDLE),
            reg_write(0x0006, 0),
            reg_write(0x0004, 0x0202),
            status_read(IDLE | status::BUSY),
            status_read(IDLE),
        ];
        // AGC off: SET 0x0101 [0, 0].
        expected.extend(set(0x0101, &[0, 0]));
        // RAW14: SET 0x4829 [7, 0].
        expected.extend(set(0x4829, &[7, 0]));
        // Telemetry off: SET 0x0219 [0, 0].
        expected.extend(set(0x0219, &[0, 0]));
        let mut i2c = I2cMock::new(&expected);
        let mut delay = CheckedDelay::new(&[DelayTransaction::delay_us(1_000), DelayTransaction::delay_us(1_000)]);
        let mut camera = Lepton::new(i2c.clone(), delay.clone());
        assert_eq!(camera.init(&Config::BOARD), Ok(()));
        i2c.done();
        delay.done();
    }

    #[test]
    fn telemetry_footer_sets_location_then_enables() {
        let mut expected = set(0x021D, &[1, 0]);
        expected.extend(set(0x0219, &[1, 0]));
        // Read back: GET 0x0218 → 1, GET 0x021C → 1.
        for word in [0x0218, 0x021C] {
            expected.extend([
                status_read(IDLE),
                reg_write(0x0006, 2),
                reg_write(0x0004, word),
                status_read(IDLE),
                data_read(&[1, 0]),
            ]);
        }
        let mut i2c = I2cMock::new(&expected);
        let mut camera = Lepton::new(i2c.clone(), NoopDelay::new());
        assert_eq!(camera.set_telemetry(Telemetry::Footer), Ok(()));
        assert_eq!(camera.telemetry(), Ok(Telemetry::Footer));
        i2c.done();
    }

    #[test]
    fn uptime_and_serial_are_least_significant_word_first() {
        let get = |word: u16, words: &[u16]| {
            vec![
                status_read(IDLE),
                reg_write(0x0006, words.len() as u16),
                reg_write(0x0004, word),
                status_read(IDLE),
                data_read(words),
            ]
        };
        let mut expected = get(0x020C, &[0x5678, 0x1234]);
        expected.extend(get(0x0208, &[0x4444, 0x3333, 0x2222, 0x1111]));
        let mut i2c = I2cMock::new(&expected);
        let mut camera = Lepton::new(i2c.clone(), NoopDelay::new());
        assert_eq!(camera.uptime_ms(), Ok(0x1234_5678));
        assert_eq!(camera.serial_number(), Ok(0x1111_2222_3333_4444));
        i2c.done();
    }

    #[test]
    fn busy_forever_is_a_timeout_not_a_hang() {
        // Three polls, each BUSY, a delay after each: then Timeout, and the
        // command is never written.
        let expected =
            [status_read(IDLE | status::BUSY), status_read(IDLE | status::BUSY), status_read(IDLE | status::BUSY)];
        let mut i2c = I2cMock::new(&expected);
        let mut delay = CheckedDelay::new(&vec![DelayTransaction::delay_us(1_000); 3]);
        let mut camera = Lepton::new(i2c.clone(), delay.clone()).with_poll_limits(3, 2);
        assert_eq!(camera.ping(), Err(LeptonError::Timeout));
        i2c.done();
        delay.done();
        // Boot that never completes: NACKs count as "not yet"; the budget
        // runs out on the last one.
        let expected = [
            status_read(status::BOOT_MODE),
            status_read(0).with_error(ErrorKind::NoAcknowledge(embedded_hal::i2c::NoAcknowledgeSource::Address)),
        ];
        let mut i2c = I2cMock::new(&expected);
        let mut camera = Lepton::new(i2c.clone(), NoopDelay::new()).with_poll_limits(3, 2);
        assert_eq!(
            camera.wait_for_boot(),
            Err(LeptonError::I2c(ErrorKind::NoAcknowledge(embedded_hal::i2c::NoAcknowledgeSource::Address)))
        );
        i2c.done();
    }

    #[test]
    fn camera_errors_and_bad_lengths_are_values() {
        // The camera answers a SET with result −3 (LEP_RANGE_ERROR).
        let mut expected = set(0x4829, &[7, 0]);
        expected[4] = status_read(IDLE | 0xFD00);
        let mut i2c = I2cMock::new(&expected);
        let mut camera = Lepton::new(i2c.clone(), NoopDelay::new());
        assert_eq!(camera.set_video_format(VideoFormat::Raw14), Err(LeptonError::Camera { code: -3 }));
        // Too much data: refused before any bus traffic.
        assert_eq!(camera.set(0x0100, &[0; 17]), Err(LeptonError::DataLength { words: 17 }));
        assert_eq!(camera.get(0x0100, &mut [0; 17]), Err(LeptonError::DataLength { words: 17 }));
        i2c.done();
        assert_eq!(command_word(0x4828, CommandType::Set), 0x4829);
        assert_eq!(command_word(0x0203, CommandType::Run), 0x0202);
        let text = std::format!("{}", LeptonError::<ErrorKind>::Camera { code: -3 });
        assert_eq!(text, "Lepton CCI: command failed with result -3");
    }
}
