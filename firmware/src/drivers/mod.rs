//! Sensor drivers: the two cameras' configuration interfaces over I2C.
//!
//! Both drivers are generic over the `embedded-hal` 1.0 traits
//! ([`embedded_hal::i2c::I2c`], [`embedded_hal::delay::DelayNs`]), so a
//! board hands them its HAL's bus and timer and the host tests hand them
//! scripted mocks. They only *configure*: pixels arrive over the camera
//! interface (DVP) and SPI with DMA, decoded by `orbpose_core::frame` and
//! `orbpose_core::vospi`.
//!
//! - [`ov5640`]: the visible sensor, over SCCB (I2C at 0x3C, 16-bit
//!   register addresses): reset, chip-ID check, RGB565/YUV422 output and the
//!   ISP scaler's output size (200×160 on the boards).
//! - [`lepton`]: the FLIR Lepton 3.5's Command and Control Interface (I2C
//!   at 0x2A): BUSY-polled GET/SET/RUN commands, ping, uptime, serial
//!   number, telemetry rows, RAW14 video.
//!
//! Every wait is a bounded number of polls and every failure is a value
//! ([`ov5640::Ov5640Error`], [`lepton::LeptonError`]): a sensor that never
//! answers, or answers wrongly, cannot hang or panic the firmware.

pub mod lepton;
pub mod ov5640;
