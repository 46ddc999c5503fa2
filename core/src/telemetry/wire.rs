//! Big-endian cursors over a packet's data field: reads that cannot go past
//! the slice (a short slice is an error value) and writes that cannot either.

use super::DecodeError;

/// Reads big-endian fields off the front of a data field. Running out of
/// bytes is [`DecodeError::BadLength`]: the data field is shorter than its
/// kind.
pub(super) struct Reader<'a>(&'a [u8]);

impl<'a> Reader<'a> {
    pub(super) const fn new(bytes: &'a [u8]) -> Self {
        Self(bytes)
    }

    /// The next `N` bytes (nothing is consumed if fewer remain).
    pub(super) fn array<const N: usize>(&mut self) -> Result<[u8; N], DecodeError> {
        let (head, rest) = self.0.split_first_chunk::<N>().ok_or(DecodeError::BadLength)?;
        self.0 = rest;
        Ok(*head)
    }

    pub(super) fn u8(&mut self) -> Result<u8, DecodeError> {
        self.array::<1>().map(|[b]| b)
    }

    pub(super) fn i8(&mut self) -> Result<i8, DecodeError> {
        self.array().map(i8::from_be_bytes)
    }

    pub(super) fn u16(&mut self) -> Result<u16, DecodeError> {
        self.array().map(u16::from_be_bytes)
    }

    pub(super) fn u32(&mut self) -> Result<u32, DecodeError> {
        self.array().map(u32::from_be_bytes)
    }

    pub(super) fn i32(&mut self) -> Result<i32, DecodeError> {
        self.array().map(i32::from_be_bytes)
    }

    pub(super) fn u64(&mut self) -> Result<u64, DecodeError> {
        self.array().map(u64::from_be_bytes)
    }

    /// `Ok` if every byte was read: bytes left over are
    /// [`DecodeError::BadLength`] too.
    pub(super) const fn finish(&self) -> Result<(), DecodeError> {
        if self.0.is_empty() { Ok(()) } else { Err(DecodeError::BadLength) }
    }
}

/// Writes big-endian fields to the front of a slice. The encoders size the
/// slice to exactly the fields they write (the data field length is fixed
/// by the packet kind), so a write never meets the end; if one did, it would
/// be dropped and [`Writer::written`] would come up short, which the
/// round-trip tests would see.
pub(super) struct Writer<'a> {
    rest: &'a mut [u8],
    written: usize,
}

impl<'a> Writer<'a> {
    pub(super) const fn new(buf: &'a mut [u8]) -> Self {
        Self { rest: buf, written: 0 }
    }

    pub(super) fn bytes(&mut self, bytes: &[u8]) {
        if self.rest.len() < bytes.len() {
            return;
        }
        let rest = core::mem::take(&mut self.rest);
        if let Some((head, tail)) = rest.split_at_mut_checked(bytes.len()) {
            head.copy_from_slice(bytes);
            self.rest = tail;
            self.written += bytes.len();
        }
    }

    pub(super) fn u8(&mut self, v: u8) {
        self.bytes(&[v]);
    }

    pub(super) fn i8(&mut self, v: i8) {
        self.bytes(&v.to_be_bytes());
    }

    pub(super) fn u16(&mut self, v: u16) {
        self.bytes(&v.to_be_bytes());
    }

    pub(super) fn u32(&mut self, v: u32) {
        self.bytes(&v.to_be_bytes());
    }

    pub(super) fn i32(&mut self, v: i32) {
        self.bytes(&v.to_be_bytes());
    }

    pub(super) fn u64(&mut self, v: u64) {
        self.bytes(&v.to_be_bytes());
    }

    /// Bytes written so far.
    #[cfg_attr(not(test), allow(dead_code))]
    pub(super) const fn written(&self) -> usize {
        self.written
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_and_writes_are_big_endian_and_bounded() {
        let mut buf = [0u8; 7];
        let mut w = Writer::new(&mut buf);
        w.u16(0x0102);
        w.i32(-2);
        w.u8(9);
        w.u8(10); // no room: dropped
        assert_eq!(w.written(), 7);
        assert_eq!(buf, [1, 2, 0xFF, 0xFF, 0xFF, 0xFE, 9]);
        let mut r = Reader::new(&buf);
        assert_eq!(r.u16(), Ok(0x0102));
        assert_eq!(r.i32(), Ok(-2));
        assert_eq!(r.finish(), Err(DecodeError::BadLength));
        assert_eq!(r.u16(), Err(DecodeError::BadLength));
        assert_eq!(r.u8(), Ok(9));
        assert_eq!(r.finish(), Ok(()));
        assert_eq!(r.u8(), Err(DecodeError::BadLength));
    }
}
