//! Training and evaluation of the implicit-pose family.

pub mod data;
pub mod detect;
pub mod eval;
pub mod train;
