//! What every board bin runs, in order, and how it reports.
//!
//! [`run`] does the smoke run ([`smoke::run`]), then, when the build
//! embedded a camera [`fixture`], the [`flight`] program (the frame loop on
//! the scripted frames with the shipped weights), and prints the lines of
//! [`report`] for both. A bin only supplies its output stream, its
//! instruction counter and the buffers (its statics), so both boards run
//! the same sequence.

use core::fmt::Write;

use crate::flight::{self, FlightBuffers, Scenes};
use crate::{fixture, report, smoke};

/// Runs the smoke network and, with a fixture, the flight program,
/// counting each with `counter` and printing the report to `out`.
/// `buffers` is `None` when the bin could not get its buffers (already
/// taken), which is a failure only when there is a fixture to run.
///
/// Returns whether every run succeeded (every scripted frame had its
/// expected outcome) and the whole report was printed.
pub fn run<W: Write>(
    out: &mut W,
    board: &str,
    buffers: Option<FlightBuffers<'_>>,
    mut counter: impl FnMut() -> u64,
) -> bool {
    let start = counter();
    let smoke = smoke::run();
    let instructions = counter().saturating_sub(start);
    let mut pass = smoke.is_ok();
    let smoke_printed = report::write_smoke(out, board, &smoke, instructions);

    let flight_printed = if !fixture::is_present() {
        report::write_vipe_absent(out)
    } else {
        match (buffers, flight::shipped_blobs()) {
            (Some(buffers), Some(blobs)) => {
                let scenes = Scenes { visible: fixture::VISIBLE_FRAMES, infrared: fixture::INFRARED_SEGMENTS };
                pass &= flight::run(out, scenes, blobs, buffers, &mut counter);
                Ok(())
            }
            (None, _) => {
                pass = false;
                writeln!(out, "error=flight: buffers already taken")
            }
            (_, None) => {
                pass = false;
                writeln!(out, "error=flight: no shipped weights")
            }
        }
    };

    let printed = smoke_printed.and(flight_printed).and(report::write_result(out, pass));
    pass && printed.is_ok()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::string::String;

    #[test]
    fn without_fixture_vipe_is_absent() {
        if fixture::is_present() {
            return; // built with ORBPOSE_VIPE_FIXTURE: the QEMU tests cover that case.
        }
        let mut text = String::new();
        let mut ticks = 0;
        let pass = run(&mut text, "host", None, || {
            ticks += 100;
            ticks
        });
        assert!(pass, "{text}");
        assert!(text.starts_with("board=host\noutput="), "{text}");
        assert!(text.ends_with("instructions=100\nvipe=absent\nresult=pass\n"), "{text}");
    }
}
