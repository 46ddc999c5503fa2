//! Static memory plans: where each tensor of a description lives in one
//! arena, computed at compile time.
//!
//! Each tensor is live from the layer that writes it to the last layer that
//! reads it (graph input from the first layer, graph outputs to the end);
//! each layer's scratch is live during that layer only. Live intervals that
//! meet never share bytes: a layer's inputs, output and scratch are always
//! disjoint, which is what lets the executor borrow them as separate slices.
//! Placement is greedy first-fit in order of decreasing size, offsets aligned
//! to [`ALIGN`].

use super::arch::{Arch, MAX_LAYERS, MAX_TENSORS, Op};

/// Alignment of every planned buffer, bytes.
pub const ALIGN: usize = 8;

const MAX_ITEMS: usize = MAX_TENSORS + MAX_LAYERS;

/// Scratch bytes layer `i` of `arch` needs beside its inputs and output.
#[must_use]
pub const fn scratch_len(arch: &Arch, i: usize) -> usize {
    let l = arch.layer(i);
    match l.op {
        // Pooled vector and gate: 2 * n * c.
        Op::Eca { .. } => 2 * arch.shape(l.output).c,
        // Pooled vector, squeezed vector, channel gate, spatial gate and the
        // two branch products (ScseParams::scratch_len).
        Op::Scse { reduction } => {
            let s = arch.shape(l.output);
            let r = if reduction == 0 { 0 } else { s.c / reduction as usize };
            2 * s.c + r + s.h * s.w + 2 * s.h * s.w * s.c
        }
        _ => 0,
    }
}

/// Where everything of one description lives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Plan {
    offsets: [usize; MAX_TENSORS],
    lens: [usize; MAX_TENSORS],
    scratch_offsets: [usize; MAX_LAYERS],
    scratch_lens: [usize; MAX_LAYERS],
    arena_len: usize,
    tensor_bytes: usize,
}

const fn align(x: usize) -> usize {
    x.div_ceil(ALIGN) * ALIGN
}

// Indices are bounded by the item count, itself at most MAX_ITEMS; the plan
// is computed in const context, where an out-of-bounds index is a build
// error, not a run-time panic.
#[allow(clippy::indexing_slicing)]
impl Plan {
    /// Plans `arch`. A description with a build error gets an empty plan.
    #[must_use]
    pub const fn new(arch: &Arch) -> Self {
        let mut plan = Self {
            offsets: [0; MAX_TENSORS],
            lens: [0; MAX_TENSORS],
            scratch_offsets: [0; MAX_LAYERS],
            scratch_lens: [0; MAX_LAYERS],
            arena_len: 0,
            tensor_bytes: 0,
        };
        if arch.error().is_some() {
            return plan;
        }
        let n_tensors = arch.tensor_count();
        let n_layers = arch.layer_count();
        // Items: tensors first, then one scratch item per layer.
        let mut size = [0usize; MAX_ITEMS];
        let mut start = [0usize; MAX_ITEMS];
        let mut end = [0usize; MAX_ITEMS];
        let mut t = 0;
        while t < n_tensors {
            let s = arch.shape(t as u8);
            size[t] = s.n * s.h * s.w * s.c;
            plan.lens[t] = size[t];
            plan.tensor_bytes += size[t];
            t += 1;
        }
        let mut i = 0;
        while i < n_layers {
            let l = arch.layer(i);
            let out = l.output as usize;
            start[out] = i;
            end[out] = i;
            let mut k = 0;
            while k < l.n_inputs as usize {
                let input = l.inputs[k] as usize;
                if end[input] < i {
                    end[input] = i;
                }
                k += 1;
            }
            let s = scratch_len(arch, i);
            size[MAX_TENSORS + i] = s;
            start[MAX_TENSORS + i] = i;
            end[MAX_TENSORS + i] = i;
            plan.scratch_lens[i] = s;
            i += 1;
        }
        let mut o = 0;
        while o < arch.output_count() {
            end[arch.output_at(o) as usize] = n_layers;
            o += 1;
        }

        let mut offset = [0usize; MAX_ITEMS];
        let mut placed = [false; MAX_ITEMS];
        loop {
            // The largest unplaced item that needs space.
            let mut pick = MAX_ITEMS;
            let mut j = 0;
            while j < MAX_ITEMS {
                if !placed[j] && size[j] > 0 && (pick == MAX_ITEMS || size[j] > size[pick]) {
                    pick = j;
                }
                j += 1;
            }
            if pick == MAX_ITEMS {
                break;
            }
            // Lowest candidate offset (0 or the end of a conflicting item)
            // that overlaps no conflicting placed item.
            let mut best = usize::MAX;
            let mut c = 0;
            while c <= MAX_ITEMS {
                let candidate = if c == MAX_ITEMS {
                    0
                } else if placed[c] && start[c] <= end[pick] && start[pick] <= end[c] {
                    align(offset[c] + size[c])
                } else {
                    usize::MAX
                };
                if candidate < best {
                    let mut fits = true;
                    let mut q = 0;
                    while q < MAX_ITEMS {
                        let conflicts = placed[q] && start[q] <= end[pick] && start[pick] <= end[q];
                        if conflicts && candidate < offset[q] + size[q] && offset[q] < candidate + size[pick] {
                            fits = false;
                        }
                        q += 1;
                    }
                    if fits {
                        best = candidate;
                    }
                }
                c += 1;
            }
            offset[pick] = best;
            placed[pick] = true;
            if best + size[pick] > plan.arena_len {
                plan.arena_len = best + size[pick];
            }
        }
        let mut t = 0;
        while t < n_tensors {
            plan.offsets[t] = offset[t];
            t += 1;
        }
        let mut i = 0;
        while i < n_layers {
            plan.scratch_offsets[i] = offset[MAX_TENSORS + i];
            i += 1;
        }
        plan.arena_len = align(plan.arena_len);
        plan
    }

    /// Arena bytes the description needs.
    #[must_use]
    pub const fn arena_len(&self) -> usize {
        self.arena_len
    }

    /// Sum of all tensor sizes: the arena a plan without reuse would need.
    #[must_use]
    pub const fn tensor_bytes(&self) -> usize {
        self.tensor_bytes
    }

    /// Byte range of tensor `t` in the arena.
    #[must_use]
    pub const fn tensor(&self, t: u8) -> core::ops::Range<usize> {
        let t = t as usize;
        if t < MAX_TENSORS { self.offsets[t]..self.offsets[t] + self.lens[t] } else { 0..0 }
    }

    /// Byte range of layer `i`'s scratch in the arena (empty if none).
    #[must_use]
    pub const fn scratch(&self, i: usize) -> core::ops::Range<usize> {
        if i < MAX_LAYERS { self.scratch_offsets[i]..self.scratch_offsets[i] + self.scratch_lens[i] } else { 0..0 }
    }
}
