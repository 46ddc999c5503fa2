//! A small description that uses every operator once: for tests, the blob
//! fuzz target and quick tooling checks, where the full networks would be
//! slow.

use super::arch::{Arch, Fused};
use crate::layout::Shape;

/// The test network: `[1, 4, 6, 2]` through conv, ECA, an implicit query
/// decoded by a 1×1 conv, transposed conv, add, scSE, bilinear resize,
/// concat, sigmoid, max pool and a fully connected layer of 5 outputs.
pub const TEST_NET: Arch = {
    let mut a = Arch::new("test-net", Shape::new(1, 4, 6, 2));
    let x = a.input();
    let c1 = a.conv(x, 4, 3, 2, 1, Fused::Relu, true);
    let e = a.eca(c1, 3);
    let q = a.implicit_query(e, 2, 1);
    let decoded = a.conv(q, 4, 1, 1, 1, Fused::Relu, false);
    let t = a.transpose_conv(e, 4, 2, 2, Fused::Relu, false);
    let c2 = a.conv(x, 4, 3, 1, 1, Fused::None, false);
    let s = a.add(t, c2, Fused::None);
    let attended = a.scse(s, 2);
    let resized = a.resize_bilinear(e, 2);
    let cat = a.concat(&[attended, decoded, resized, x]);
    let sig = a.sigmoid(cat);
    let pooled = a.max_pool(sig, 2, 2);
    let fc = a.fully_connected(pooled, 5, Fused::None);
    a.output(fc);
    a.output(sig);
    a
};

const _: () = assert!(TEST_NET.check().is_ok(), "test network is malformed");
