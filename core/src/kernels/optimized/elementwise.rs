//! Elementwise add with each input's rescale read from a table.

use crate::KernelError;
use crate::kernels::reference::AddParams;
use crate::kernels::reference::activation::table_index;

/// The two inputs' values at the common scale ([`AddParams`]'
/// `input1`/`input2` rescales of `(x + offset) << left_shift`) for every
/// int8 `x`: an add is then two loads and one requantisation an element
/// where it was three requantisations.
pub(crate) struct AddTables<'p> {
    params: &'p AddParams,
    first: [i32; 256],
    second: [i32; 256],
}

impl<'p> AddTables<'p> {
    /// The tables of `params` (checked by the caller).
    pub(crate) fn new(params: &'p AddParams) -> Self {
        let mut tables = Self { params, first: [0; 256], second: [0; 256] };
        for ((x, first), second) in (i8::MIN..=i8::MAX).zip(&mut tables.first).zip(&mut tables.second) {
            (*first, *second) = (params.scaled_first(x), params.scaled_second(x));
        }
        tables
    }

    /// [`AddParams`]' sum of `a` and `b`, bit for bit.
    #[inline]
    pub(crate) fn apply(&self, a: i8, b: i8) -> i8 {
        let at = |table: &[i32; 256], x: i8| table.get(table_index(x)).copied().unwrap_or(0);
        self.params.finish(at(&self.first, a).wrapping_add(at(&self.second, b)))
    }
}

/// Elements below which the tables cost more than they save (512
/// rescales to build them, two an element saved).
const TABLE_MIN_ELEMENTS: usize = 512;

/// Elementwise add: [`reference::add`](crate::kernels::reference::add)'s
/// signature, checks (its own) and outputs, bit for bit. From 512
/// elements on, each input's rescaled values come from a table of all 256
/// (built from the same [`AddParams`] methods the reference calls), so an
/// element costs two loads and one requantisation instead of three.
pub fn add(a: &[i8], b: &[i8], params: &AddParams, out: &mut [i8]) -> Result<(), KernelError> {
    if a.len() < TABLE_MIN_ELEMENTS {
        return crate::kernels::reference::add(a, b, params, out);
    }
    params.check()?;
    if a.len() != b.len() || a.len() != out.len() {
        return Err(KernelError::LengthMismatch);
    }
    let tables = AddTables::new(params);
    for ((o, &x), &y) in out.iter_mut().zip(a).zip(b) {
        *o = tables.apply(x, y);
    }
    Ok(())
}
