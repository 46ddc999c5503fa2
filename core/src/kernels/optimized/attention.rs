//! scSE with its two gated products and their sum in one pass.

use super::elementwise::AddTables;
use crate::KernelError;
use crate::kernels::reference::ScseParams;
use crate::kernels::reference::attention::ScseScratch;
use crate::layout::{Tensor, TensorMut};

/// scSE: [`reference::scse`](crate::kernels::reference::scse)'s signature,
/// checks (in its order, so the same error for the same bad input, and
/// nothing written to `output` before it) and outputs, bit for bit.
///
/// The reference writes the input times the channel gate and the input
/// times the spatial gate to scratch through the broadcasting multiply,
/// each element finding its gate through the broadcast's index
/// arithmetic, and then adds the two tensors. Here the two gates are
/// computed as there, and each output element is the same three
/// elementwise operations ([`MulParams`](crate::kernels::reference::MulParams)
/// twice, then [`AddParams`](crate::kernels::reference::AddParams), its
/// inputs' rescales read from tables as in [`add`](super::add)) on one input byte, its
/// channel's gate and its pixel's gate, read in one pass over the input.
pub fn scse(
    input: Tensor<'_>,
    params: &ScseParams<'_>,
    scratch: &mut [i8],
    output: TensorMut<'_>,
) -> Result<(), KernelError> {
    let s = input.shape();
    let mut b = ScseScratch::take(scratch, s, params)?;
    b.channel_branch(input, params)?;
    // The broadcasting multiply's checks: the gates' shapes fit by
    // construction, so its parameters'.
    params.channel_scale.check()?;
    b.spatial_branch(input, params)?;
    params.spatial_scale.check()?;
    if output.shape() != s {
        return Err(KernelError::ShapeMismatch);
    }
    params.combine.check()?;
    let (x, out) = (input.data(), output.into_data());
    if x.len() != out.len() {
        return Err(KernelError::LengthMismatch);
    }
    let (channel, spatial) = (&params.channel_scale, &params.spatial_scale);
    let combine = AddTables::new(&params.combine);
    let pixels = s.h * s.w;
    // Extents are at least 1 (`Shape::elements`), so no chunk length is 0.
    let images = x.chunks_exact(pixels * s.c).zip(out.chunks_exact_mut(pixels * s.c));
    let gates = b.channel_gate.chunks_exact(s.c).zip(b.spatial_gate.chunks_exact(pixels));
    for ((x, out), (channel_gate, spatial_gate)) in images.zip(gates) {
        for ((x, out), &g) in x.chunks_exact(s.c).zip(out.chunks_exact_mut(s.c)).zip(spatial_gate) {
            for ((slot, &v), &cg) in out.iter_mut().zip(x).zip(channel_gate.iter()) {
                *slot = combine.apply(channel.apply(v, cg), spatial.apply(v, g));
            }
        }
    }
    Ok(())
}
