//! `Scene::parse`, the firmware's reader of an implicit-pose scene file
//! (the QEMU boards' fixture: a header, then an RGB888 image), on
//! arbitrary bytes. Nothing may panic; a scene it accepts has an image of
//! exactly `width × height × 3` bytes, the bytes after the header, and
//! `Scene::header` writes back the header it was read from, bit for bit
//! (NaN payloads and all: the floats are copied, never computed on).
#![no_main]

use libfuzzer_sys::fuzz_target;
use orbpose_firmware::implicit::{SCENE_HEADER_LEN, Scene};

fuzz_target!(|bytes: &[u8]| {
    let Ok(scene) = Scene::parse(bytes) else {
        return;
    };
    let (width, height) = (scene.camera.width as usize, scene.camera.height as usize);
    assert_eq!(scene.image.len(), width * height * 3);
    assert_eq!(scene.image, &bytes[SCENE_HEADER_LEN..]);
    let header = scene.header().expect("a parsed scene's size fits u16");
    assert_eq!(&header[..], &bytes[..SCENE_HEADER_LEN]);
});
