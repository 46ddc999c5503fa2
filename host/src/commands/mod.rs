//! The `orbpose` subcommands that have options of their own: argument
//! structs (clap) and what each runs. `main.rs` only dispatches.

pub mod eval;
pub mod implicit;
pub mod parity;
pub mod quantize;
pub mod results;
pub mod run;
pub mod tm;
pub mod train;
