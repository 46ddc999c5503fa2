//! # orbpose-host
//!
//! The host side of orbpose (std): the `orbpose` command-line tool and the
//! pieces behind it, in data-flow order:
//!
//! - [`render`]: BVPE-synth, the deterministic visible + LWIR renderer of a
//!   spacecraft target (training and test data, the paper's conditions);
//! - [`float`]: the candle float networks built from the core's
//!   architecture descriptions;
//! - [`quantize`]: calibration, batch-norm folding, int8 export to a
//!   weights blob;
//! - [`parity`]: the int8 core against the float reference;
//! - [`inspect`]: what a blob holds and costs;
//! - [`train`]: the paper's two training stages on rendered data;
//! - [`eval`]: the paper's pose and image-fusion metrics;
//! - [`plots`]: error histograms, polar angle views, image grids and pose
//!   overlays, as PNG;
//! - [`samples`]: the committed sample pairs, built in;
//! - [`conformance`]: the core's kernels against TFLite reference vectors;
//! - [`commands`]: the CLI subcommands over all of these.

pub mod commands;
pub mod conformance;
pub mod eval;
pub mod float;
pub mod implicit;
pub mod inspect;
pub mod parity;
pub mod plots;
pub mod quantize;
pub mod render;
pub mod samples;
pub mod train;
