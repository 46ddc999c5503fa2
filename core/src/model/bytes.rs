//! Typed views of a blob's bytes, in place. The only `unsafe` of the model
//! code lives here, behind functions that check size and alignment.

#[cfg(target_endian = "big")]
compile_error!("weights blobs are little-endian; a big-endian target needs byte-swapping views");

/// The bytes as `i8`.
#[must_use]
pub fn as_i8(bytes: &[u8]) -> &[i8] {
    // SAFETY: i8 and u8 have the same size and alignment and every bit
    // pattern is a valid i8; the length and lifetime are the input's.
    unsafe { core::slice::from_raw_parts(bytes.as_ptr().cast::<i8>(), bytes.len()) }
}

/// An `i8` buffer (an arena) as bytes, e.g. to use a free arena as scratch
/// for decoding camera frames before the networks run.
#[must_use]
pub fn as_u8_mut(values: &mut [i8]) -> &mut [u8] {
    // SAFETY: u8 and i8 have the same size and alignment and every bit
    // pattern is valid for both; the exclusive borrow, length and lifetime
    // are the input's.
    unsafe { core::slice::from_raw_parts_mut(values.as_mut_ptr().cast::<u8>(), values.len()) }
}

/// The bytes as little-endian `i32`s, if their address is 4-aligned and
/// their length a multiple of 4.
#[must_use]
pub fn as_i32(bytes: &[u8]) -> Option<&[i32]> {
    // SAFETY: every bit pattern is a valid i32; `align_to` only puts
    // correctly aligned, whole elements in the middle part, and we use it
    // only when nothing is left over on either side.
    let (head, body, tail) = unsafe { bytes.align_to::<i32>() };
    (head.is_empty() && tail.is_empty()).then_some(body)
}

/// The bytes as little-endian `f32`s, if 4-aligned and a multiple of 4 long.
#[must_use]
pub fn as_f32(bytes: &[u8]) -> Option<&[f32]> {
    // SAFETY: as for `as_i32`: every bit pattern is a valid f32 (NaNs
    // included; callers check values).
    let (head, body, tail) = unsafe { bytes.align_to::<f32>() };
    (head.is_empty() && tail.is_empty()).then_some(body)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn views_check_alignment_and_length() {
        let words = [1u32, 0xffff_ffff, 3];
        // SAFETY: viewing initialised u32s as bytes.
        let bytes = unsafe { core::slice::from_raw_parts(words.as_ptr().cast::<u8>(), 12) };
        assert_eq!(as_i32(bytes), Some(&[1, -1, 3][..]));
        assert_eq!(as_i32(&bytes[1..9]), None);
        assert_eq!(as_i32(&bytes[..6]), None);
        assert_eq!(as_i8(&bytes[4..6]), &[-1, -1]);
    }
}
