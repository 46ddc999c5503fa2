//! Arbitrary bytes as a stored registration map, and as the coefficients of
//! a map built directly, then registering a small source image (RGB or
//! grey, of an arbitrary size, sometimes with the wrong length) with it.
//! Nothing may panic or overflow; a valid map survives its own encoding; an
//! error leaves the output untouched, and success writes every byte.
#![no_main]

use libfuzzer_sys::fuzz_target;
use orbpose_core::register::{GRID_PIXELS, MAP_LEN, RegistrationMap, register_grey, register_rgb};

fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else { return };
    let (candidate, rest) = rest.split_at(rest.len().min(MAP_LEN));
    // The decoder is total on any bytes.
    let decoded = RegistrationMap::from_bytes(candidate);
    // The same bytes as six Q16.16 coefficients through the constructor,
    // so the fuzzer reaches valid maps without forging a CRC.
    let mut words = [0i32; 6];
    for (w, chunk) in words.iter_mut().zip(candidate.chunks(4)) {
        let mut b = [0u8; 4];
        b[..chunk.len()].copy_from_slice(chunk);
        *w = i32::from_le_bytes(b);
    }
    let built = RegistrationMap::new(words);
    if let Ok(map) = built {
        assert_eq!(RegistrationMap::from_bytes(&map.to_bytes()), Ok(map));
        assert_eq!(map.coefficients(), words);
    }
    let Some(map) = decoded.ok().or(built.ok()) else { return };

    let (dims, pixels) = rest.split_at(rest.len().min(2));
    let (w, h) = match dims {
        [a, b] => (1 + usize::from(a % 48), 1 + usize::from(b % 40)),
        _ => (1, 1),
    };
    let channels = if mode & 1 == 0 { 3 } else { 1 };
    let src: Vec<u8> = if mode & 2 == 0 {
        // Exactly the right size: the pixels given, repeated or zero-padded.
        (0..w * h * channels).map(|k| pixels.get(k % pixels.len().max(1)).copied().unwrap_or(0)).collect()
    } else {
        pixels.to_vec()
    };
    let run = |out: &mut [u8]| {
        if channels == 3 { register_rgb(&map, &src, w, h, out) } else { register_grey(&map, &src, w, h, out) }
    };
    let mut first = vec![0xA5u8; GRID_PIXELS * channels];
    match run(&mut first) {
        Err(_) => assert!(first.iter().all(|&b| b == 0xA5)),
        Ok(()) => {
            let mut second = vec![0x5Au8; GRID_PIXELS * channels];
            assert_eq!(run(&mut second), Ok(()));
            assert_eq!(first, second, "an output byte was left unwritten");
        }
    }
});
