//! embedded-hal 1.0 I2C over the HAL's embedded-hal 0.2 blocking I2C.
//!
//! stm32h7xx-hal 0.16 implements the 0.2 traits (`Write`, `Read`,
//! `WriteRead`); the sensor drivers (`orbpose_firmware::drivers`) take the
//! 1.0 `I2c`. [`Eh1I2c`] maps the transaction shapes the drivers use —
//! one write, one read, a write then a read with a repeated start — onto
//! the 0.2 calls, which do exactly those bus sequences. Any other shape is
//! refused as an [`I2cError::Unsupported`] value before the bus is touched
//! (a repeated-start chain of three or more operations has no 0.2
//! equivalent).

use embedded_hal::i2c::{self as eh1, ErrorKind, NoAcknowledgeSource, Operation};
use stm32h7xx_hal::hal::blocking::i2c::{Read, Write, WriteRead};
use stm32h7xx_hal::i2c::Error as HalError;

/// Why an I2C transaction failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum I2cError {
    /// A bus error (misplaced START or STOP).
    Bus,
    /// Arbitration lost.
    Arbitration,
    /// The device did not acknowledge its address or a byte.
    NotAcknowledge,
    /// A transaction shape the adapter cannot express (module docs).
    Unsupported,
}

impl From<HalError> for I2cError {
    fn from(e: HalError) -> Self {
        match e {
            HalError::Bus => Self::Bus,
            HalError::Arbitration => Self::Arbitration,
            HalError::NotAcknowledge => Self::NotAcknowledge,
            // The HAL's enum is non-exhaustive; nothing else is defined.
            _ => Self::Bus,
        }
    }
}

impl eh1::Error for I2cError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Bus => ErrorKind::Bus,
            Self::Arbitration => ErrorKind::ArbitrationLoss,
            Self::NotAcknowledge => ErrorKind::NoAcknowledge(NoAcknowledgeSource::Unknown),
            Self::Unsupported => ErrorKind::Other,
        }
    }
}

/// A 0.2 I2C bus seen as a 1.0 one.
pub struct Eh1I2c<I>(pub I);

impl<I> eh1::ErrorType for Eh1I2c<I> {
    type Error = I2cError;
}

impl<I> eh1::I2c for Eh1I2c<I>
where
    I: Write<Error = HalError> + Read<Error = HalError> + WriteRead<Error = HalError>,
{
    fn read(&mut self, address: u8, read: &mut [u8]) -> Result<(), Self::Error> {
        Read::read(&mut self.0, address, read).map_err(I2cError::from)
    }

    fn write(&mut self, address: u8, write: &[u8]) -> Result<(), Self::Error> {
        Write::write(&mut self.0, address, write).map_err(I2cError::from)
    }

    fn write_read(&mut self, address: u8, write: &[u8], read: &mut [u8]) -> Result<(), Self::Error> {
        WriteRead::write_read(&mut self.0, address, write, read).map_err(I2cError::from)
    }

    fn transaction(&mut self, address: u8, operations: &mut [Operation<'_>]) -> Result<(), Self::Error> {
        match operations {
            [] => Ok(()),
            [Operation::Write(bytes)] => self.write(address, bytes),
            [Operation::Read(bytes)] => self.read(address, bytes),
            [Operation::Write(w), Operation::Read(r)] => self.write_read(address, w, r),
            _ => Err(I2cError::Unsupported),
        }
    }
}
