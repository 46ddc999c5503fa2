//! The implicit pyramid's query with its latents' requantisation read from
//! a table.

use crate::KernelError;
use crate::kernels::reference::Lut;
use crate::kernels::reference::implicit::{ImplicitQueryParams, implicit_query_mapped};
use crate::layout::{Tensor, TensorMut};

/// [`reference::implicit_query`](crate::kernels::reference::implicit_query)'s
/// signature, checks and outputs, bit for bit. Each output pixel copies
/// four input pixels' latents requantised to the output's scale, an
/// int8-to-int8 map: here a 256-entry table of it, built once, where the
/// reference requantises every copy (each input value is copied
/// `4 · factor²` times).
pub fn implicit_query(
    input: Tensor<'_>,
    params: &ImplicitQueryParams<'_>,
    output: TensorMut<'_>,
) -> Result<(), KernelError> {
    let mut table = [0i8; 256];
    for (slot, v) in table.iter_mut().zip(i8::MIN..=i8::MAX) {
        *slot = params.latent(v);
    }
    let table = Lut::from_table(table);
    implicit_query_mapped(input, params, output, |v| table.lookup(v))
}

#[cfg(test)]
mod tests {
    extern crate std;

    use std::vec;

    use super::*;
    use crate::kernels::reference::implicit::{AxisTable, encoding_len, output_channels, query_axis};
    use crate::layout::Shape;
    use crate::quant::{Requant, quantize_multiplier};

    /// Every int8 latent, through every kind of requantisation and both
    /// offsets' extremes: the reference's bytes, and its errors.
    #[test]
    fn equals_the_reference_kernel() {
        let freqs = [core::f32::consts::PI, 2.0 * core::f32::consts::PI];
        let (e, c) = (encoding_len(freqs.len()), 64);
        let (mut index, mut codes) = (vec![0i32; 2 * 2 * 2], vec![0i8; 2 * 2 * 2 * e]);
        query_axis(2, 2, &freqs, 1.0 / 100.0, -3, &mut index, &mut codes).unwrap();
        let table = AxisTable { index: &index, codes: &codes };
        // 2 × 2 pixels of 64 channels: the 256 int8 values.
        let input: std::vec::Vec<i8> = (i8::MIN..=i8::MAX).collect();
        let shape = Shape::new(1, 4, 4, output_channels(c, freqs.len()));
        let scales = [1e-3, 0.25, 0.5, 0.999, 1.0, 3.7, 1e3];
        for (scale, (input_offset, output_offset)) in
            scales.iter().flat_map(|&s| [(-128, 127), (0, 0), (128, -128), (-7, 5)].map(|o| (s, o)))
        {
            let params = ImplicitQueryParams {
                factor: 2,
                encoding: e,
                rows: table,
                cols: table,
                input_offset,
                requant: quantize_multiplier(scale).unwrap(),
                output_offset,
            };
            let (mut expected, mut got) = (vec![0i8; shape.elements().unwrap()], vec![1i8; shape.elements().unwrap()]);
            let x = || Tensor::new(Shape::new(1, 2, 2, c), &input).unwrap();
            crate::kernels::reference::implicit_query(x(), &params, TensorMut::new(shape, &mut expected).unwrap())
                .unwrap();
            implicit_query(x(), &params, TensorMut::new(shape, &mut got).unwrap()).unwrap();
            assert_eq!(got, expected, "scale {scale}, offsets {input_offset}, {output_offset}");
            let bad = ImplicitQueryParams { input_offset: 300, requant: Requant::IDENTITY, ..params };
            assert_eq!(
                implicit_query(x(), &bad, TensorMut::new(shape, &mut got).unwrap()),
                crate::kernels::reference::implicit_query(x(), &bad, TensorMut::new(shape, &mut expected).unwrap())
            );
        }
    }
}
